task:
  name: spread_6
  learner_units:
  - trooper
  - trooper
  - trooper
  - trooper
  - trooper
  - trooper
  opponent_units: []
  unit_pool: []
  unit_probs: []
  arena_width: 6.0
  arena_height: 4.5
  obstacles:
  - kind: cylinder
    x: 0.0
    'y': 0.0
    size:
    - 0.3
  - kind: box
    x: -1.5
    'y': 1.1
    size:
    - 0.15
    - 0.5
  - kind: box
    x: 1.5
    'y': -1.1
    size:
    - 0.15
    - 0.5
  scenario: spread
  formation: scatter
  spawn_jitter: 0.15
  sim:
    backend: batch
    device: cpu
  timestep: 0.01
  substeps: 5
  episode_limit: 300
  sight_radius: null
  fov_deg: null
  lidar_rays: 0
  lidar_range: 3.0
  opponent: scripted
  opponent_difficulty: normal
  opponent_full_info: false
  reward_kill: 10.0
  reward_win: 200.0
  reward_scale: 20.0
  spread_radius: 0.25
  spread_distance_weight: 1.0
  spread_collision_penalty: 1.0
  spread_claim_bonus: 0.5
  spread_conflict_penalty: 0.5
  spread_progress_weight: 100.0
model:
  name: gru
  hidden_dim: 64
  init_log_std: -0.5
  mlp_hidden_dim: 64
  mlp_layers: 2
critic:
  name: mlp
  hidden_dim: 128
  num_layers: 2
seed: 2
total_steps: 102400
num_envs: 64
distributed: none
num_workers: 1
ray:
  address: null
device: cpu
eval:
  every: 25600
  episodes: 50
  num_envs: 50
  deterministic: true
  at_start: true
  seed: null
record:
  every: 0
  episodes: 1
run_dir: results/algos/cells/spread_6-mappo-gru-s2
init_from: null
resume: false
checkpoint_every: 10
torch_threads: 1
env_threads: 1
progress: false
tensorboard: true
rollout_length: 400
gamma: 0.99
gae_lambda: 0.95
epochs: 5
minibatch_size: 4096
chunk_length: 10
clip_coef: 0.2
value_clip_coef: 0.0
huber_delta: 10.0
value_loss_coef: 1.0
ent_coef_move: 0.0
ent_coef_engage: 0.01
lr_actor: 0.0005
lr_critic: 0.0005
adam_eps: 1.0e-05
weight_decay: 0.0
anneal_lr: true
max_grad_norm: 10.0
norm_advantages: true
value_norm: true
target_kl: null
learn_processes: 0
