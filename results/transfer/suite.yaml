name: transfer
total_steps: 512000
overrides:
- eval.every=25600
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
  models:
  - hgap
  algos:
  - mappo
  seeds:
  - 0
  - 1
  - 2
  label: pretrain
  overrides: []
  init_from: null
- tasks:
  - arena_5v5
  - arena_8v9
  models:
  - hgap
  algos:
  - mappo
  seeds:
  - 0
  - 1
  - 2
  label: scratch
  overrides: []
  init_from: null
- tasks:
  - arena_5v5
  - arena_8v9
  models:
  - hgap
  algos:
  - mappo
  seeds:
  - 0
  - 1
  - 2
  label: finetune
  overrides: []
  init_from: pretrain
