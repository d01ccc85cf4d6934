# Claim 2 (paper Figs. 6 and 8): HGAP helps inside both MAPPO and MADDPG. HGAP against GRU, each algorithm with
# its defaults, on a battle and a navigation task; 24 cells.
# Budget: 102,400 env steps per cell (4 MAPPO iterations of 64 x 400; 80 MADDPG iterations of 64 x 20), evaluated
# every 25,600 on 50 episodes. MADDPG's exploration noise decays over half the budget (its default, 500k, would
# barely decay). MADDPG's updates bound the suite: on 2 cores with jobs=2, seed 0's 8 cells took 33 min
# (MADDPG cells 10.5-16.6 min, MAPPO cells 1.4-3.7 min), so about 1.7 h for all 24.
# MADDPG on spread has the settings under which it learns spread_3 (README, "Using the env"; tests/test_maddpg.py): rewards
# scaled to tens in its targets, less correlated exploration noise, γ 0.95. Its arena cells keep the defaults,
# which the arena needs (noise correlation 0.99).
name: algos
total_steps: 102400
overrides:
  - eval.every=25600
  - eval.episodes=50
  - eval.stop_at=null      # every cell trains its whole budget
  - torch_threads=1
  - env_threads=1
algo_overrides:
  mappo: [move_std_cap=null]   # these cells ran without the move-std bound
  maddpg: [noise_decay_steps=51200]
grids:
  - {tasks: [arena_5v5], algos: [mappo, maddpg], models: [hgap, gru], seeds: [0, 1, 2]}
  - {tasks: [spread_6], algos: [mappo], models: [hgap, gru], seeds: [0, 1, 2]}
  - {tasks: [spread_6], algos: [maddpg], models: [hgap, gru], seeds: [0, 1, 2],
     overrides: [reward_scale=0.02, noise_correlation=0.9, gamma=0.95]}
