name: agents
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
  - arena_3v3
  - arena_5v5
  models:
  - hgap
  - hpn
  - updet
  - deepset
  - gru
  algos:
  - mappo
  seeds:
  - 0
  - 1
  - 2
  label: ''
  overrides: []
  init_from: null
