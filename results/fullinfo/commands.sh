# The command that reproduces each cell; run from the folder that train.compare ran in (each makes a new runs/<task>/<algo>/<model>/<seed>-<time>).
# arena_5v5_fullinfo-mappo-hgap-s0
python -m train.mappo task=arena_5v5_fullinfo model=hgap seed=0 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5_fullinfo-mappo-hgap-s1
python -m train.mappo task=arena_5v5_fullinfo model=hgap seed=1 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5_fullinfo-mappo-hgap-s2
python -m train.mappo task=arena_5v5_fullinfo model=hgap seed=2 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5_fullinfo-mappo-hpn-s0
python -m train.mappo task=arena_5v5_fullinfo model=hpn seed=0 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5_fullinfo-mappo-hpn-s1
python -m train.mappo task=arena_5v5_fullinfo model=hpn seed=1 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5_fullinfo-mappo-hpn-s2
python -m train.mappo task=arena_5v5_fullinfo model=hpn seed=2 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5_fullinfo-mappo-updet-s0
python -m train.mappo task=arena_5v5_fullinfo model=updet seed=0 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5_fullinfo-mappo-updet-s1
python -m train.mappo task=arena_5v5_fullinfo model=updet seed=1 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5_fullinfo-mappo-updet-s2
python -m train.mappo task=arena_5v5_fullinfo model=updet seed=2 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5_fullinfo-mappo-gru-s0
python -m train.mappo task=arena_5v5_fullinfo model=gru seed=0 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5_fullinfo-mappo-gru-s1
python -m train.mappo task=arena_5v5_fullinfo model=gru seed=1 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# arena_5v5_fullinfo-mappo-gru-s2
python -m train.mappo task=arena_5v5_fullinfo model=gru seed=2 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
