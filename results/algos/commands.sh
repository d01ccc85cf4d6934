# The command that reproduces each cell; run from the folder that train.compare ran in (each makes a new runs/<task>/<algo>/<model>/<seed>-<time>).
# arena_5v5-mappo-hgap-s0
python -m train.mappo task=arena_5v5 model=hgap seed=0 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5-mappo-hgap-s1
python -m train.mappo task=arena_5v5 model=hgap seed=1 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5-mappo-hgap-s2
python -m train.mappo task=arena_5v5 model=hgap seed=2 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5-mappo-gru-s0
python -m train.mappo task=arena_5v5 model=gru seed=0 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5-mappo-gru-s1
python -m train.mappo task=arena_5v5 model=gru seed=1 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5-mappo-gru-s2
python -m train.mappo task=arena_5v5 model=gru seed=2 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5-maddpg-hgap-s0
python -m train.maddpg task=arena_5v5 model=hgap seed=0 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 noise_decay_steps=51200
# arena_5v5-maddpg-hgap-s1
python -m train.maddpg task=arena_5v5 model=hgap seed=1 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 noise_decay_steps=51200
# arena_5v5-maddpg-hgap-s2
python -m train.maddpg task=arena_5v5 model=hgap seed=2 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 noise_decay_steps=51200
# arena_5v5-maddpg-gru-s0
python -m train.maddpg task=arena_5v5 model=gru seed=0 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 noise_decay_steps=51200
# arena_5v5-maddpg-gru-s1
python -m train.maddpg task=arena_5v5 model=gru seed=1 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 noise_decay_steps=51200
# arena_5v5-maddpg-gru-s2
python -m train.maddpg task=arena_5v5 model=gru seed=2 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 noise_decay_steps=51200
# spread_6-mappo-hgap-s0
python -m train.mappo task=spread_6 model=hgap seed=0 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# spread_6-mappo-hgap-s1
python -m train.mappo task=spread_6 model=hgap seed=1 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# spread_6-mappo-hgap-s2
python -m train.mappo task=spread_6 model=hgap seed=2 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# spread_6-mappo-gru-s0
python -m train.mappo task=spread_6 model=gru seed=0 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# spread_6-mappo-gru-s1
python -m train.mappo task=spread_6 model=gru seed=1 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# spread_6-mappo-gru-s2
python -m train.mappo task=spread_6 model=gru seed=2 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# spread_6-maddpg-hgap-s0
python -m train.maddpg task=spread_6 model=hgap seed=0 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 noise_decay_steps=51200 reward_scale=0.02 noise_correlation=0.9 gamma=0.95
# spread_6-maddpg-hgap-s1
python -m train.maddpg task=spread_6 model=hgap seed=1 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 noise_decay_steps=51200 reward_scale=0.02 noise_correlation=0.9 gamma=0.95
# spread_6-maddpg-hgap-s2
python -m train.maddpg task=spread_6 model=hgap seed=2 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 noise_decay_steps=51200 reward_scale=0.02 noise_correlation=0.9 gamma=0.95
# spread_6-maddpg-gru-s0
python -m train.maddpg task=spread_6 model=gru seed=0 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 noise_decay_steps=51200 reward_scale=0.02 noise_correlation=0.9 gamma=0.95
# spread_6-maddpg-gru-s1
python -m train.maddpg task=spread_6 model=gru seed=1 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 noise_decay_steps=51200 reward_scale=0.02 noise_correlation=0.9 gamma=0.95
# spread_6-maddpg-gru-s2
python -m train.maddpg task=spread_6 model=gru seed=2 total_steps=102400 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 noise_decay_steps=51200 reward_scale=0.02 noise_correlation=0.9 gamma=0.95
