name: algos
total_steps: 102400
overrides:
- eval.every=25600
- eval.episodes=50
- eval.stop_at=null
- torch_threads=1
- env_threads=1
algo_overrides:
  mappo:
  - move_std_cap=null
  maddpg:
  - noise_decay_steps=51200
model_overrides: {}
grids:
- tasks:
  - arena_5v5
  models:
  - hgap
  - gru
  algos:
  - mappo
  - maddpg
  seeds:
  - 0
  - 1
  - 2
  label: ''
  overrides: []
  init_from: null
- tasks:
  - spread_6
  models:
  - hgap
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
- tasks:
  - spread_6
  models:
  - hgap
  - gru
  algos:
  - maddpg
  seeds:
  - 0
  - 1
  - 2
  label: ''
  overrides:
  - reward_scale=0.02
  - noise_correlation=0.9
  - gamma=0.95
  init_from: null
