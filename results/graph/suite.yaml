name: graph
total_steps: 512000
overrides:
- eval.every=51200
- eval.episodes=50
- eval.stop_at=null
- torch_threads=1
- env_threads=1
algo_overrides:
  mappo:
  - move_std_cap=null
model_overrides: {}
grids:
- tasks:
  - arena_5v5
  - arena_5v5_fullinfo
  models:
  - hgap
  algos:
  - mappo
  seeds:
  - 0
  - 1
  - 2
  label: sensed
  overrides: []
  init_from: null
- tasks:
  - arena_5v5
  - arena_5v5_fullinfo
  models:
  - hgap
  algos:
  - mappo
  seeds:
  - 0
  - 1
  - 2
  label: complete
  overrides:
  - model.graph=complete
  init_from: null
