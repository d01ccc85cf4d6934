# The machinery check (tests/test_compare.py runs it): arena_3v3 against the scripted AI, with tiny nets, short
# episodes and a tiny budget; 2 models x 2 seeds of MAPPO plus one MADDPG cell. It wins nothing at this budget (its
# returns, in whole shots, can coincide between seeds); it exercises every step: parallel cells, resume, tables, curves.
# Wall time on 2 cores with jobs=2: see docs/compare.md.
name: smoke
total_steps: 640          # env steps per cell: 2 MAPPO iterations of 8 arenas x 40 steps, 4 of MADDPG
final_episodes: 4         # the final policy's own evaluation
overrides:
  - task.episode_limit=50
  - num_envs=8
  - eval.every=320
  - eval.episodes=4
  - eval.num_envs=4
  - eval.stop_at=null      # every cell trains its whole budget
  - model.hidden_dim=16
  - torch_threads=1       # one core per cell: cells run side by side (jobs=2 on 2 cores)
  - env_threads=1
  - tensorboard=false
algo_overrides:
  mappo: [rollout_length=40, epochs=2, critic.hidden_dim=32]
  maddpg: [learning_starts=8, batch_size=8, buffer_size=64, updates_per_iteration=2, critic.embed_dim=16,
           critic.hidden_dim=32]
model_overrides:
  hgap: [model.embed_dim=16]
  gru: [model.mlp_hidden_dim=16]
grids:
  - {tasks: [arena_3v3], algos: [mappo], models: [hgap, gru], seeds: [0, 1]}
  - {tasks: [arena_3v3], algos: [maddpg], models: [hgap], seeds: [0]}
