# The per-task baseline table: MAPPO with HGAP on every preset at the budget its task needs, 3 seeds, and
# MADDPG with HGAP on arena_5v5. The reference rows (the scripted controller on the learners' side, the greedy
# spread controller) are docs/solvability.md (python docs/solvability.py). Deterministic evaluations every 128k
# env steps on 100 episodes, no stop rule: every cell trains its whole budget. Not yet run.
name: tasks
total_steps: 1024000
overrides:
  - eval.every=128000
  - eval.episodes=100
  - eval.stop_at=null      # every cell trains its whole budget
  - torch_threads=1        # one core per cell: run with jobs=2 on 2 cores
  - env_threads=1
grids:
  - {tasks: [arena_3v3, arena_5v5, arena_hetero_5v5, arena_5v5_obstacles, hill_3v3], algos: [mappo], models: [hgap],
     seeds: [0, 1, 2]}
  - {tasks: [arena_5v5], algos: [maddpg], models: [hgap], seeds: [0, 1, 2]}
  - {tasks: [arena_8v9], algos: [mappo], models: [hgap], seeds: [0, 1, 2], total_steps: 3072000}
  - {tasks: [spread_3, spread_6], algos: [mappo], models: [hgap], seeds: [0, 1, 2], total_steps: 2048000}
