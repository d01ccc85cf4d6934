# The command that reproduces each cell; run from the folder that train.compare ran in (each makes a new runs/<task>/<algo>/<model>/<seed>-<time>).
# sensed-arena_5v5-mappo-hgap-s0
python -m train.mappo task=arena_5v5 model=hgap seed=0 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# sensed-arena_5v5-mappo-hgap-s1
python -m train.mappo task=arena_5v5 model=hgap seed=1 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# sensed-arena_5v5-mappo-hgap-s2
python -m train.mappo task=arena_5v5 model=hgap seed=2 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# sensed-arena_5v5_fullinfo-mappo-hgap-s0
python -m train.mappo task=arena_5v5_fullinfo model=hgap seed=0 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# sensed-arena_5v5_fullinfo-mappo-hgap-s1
python -m train.mappo task=arena_5v5_fullinfo model=hgap seed=1 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# sensed-arena_5v5_fullinfo-mappo-hgap-s2
python -m train.mappo task=arena_5v5_fullinfo model=hgap seed=2 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# complete-arena_5v5-mappo-hgap-s0
python -m train.mappo task=arena_5v5 model=hgap seed=0 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null model.graph=complete
# complete-arena_5v5-mappo-hgap-s1
python -m train.mappo task=arena_5v5 model=hgap seed=1 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null model.graph=complete
# complete-arena_5v5-mappo-hgap-s2
python -m train.mappo task=arena_5v5 model=hgap seed=2 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null model.graph=complete
# complete-arena_5v5_fullinfo-mappo-hgap-s0
python -m train.mappo task=arena_5v5_fullinfo model=hgap seed=0 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null model.graph=complete
# complete-arena_5v5_fullinfo-mappo-hgap-s1
python -m train.mappo task=arena_5v5_fullinfo model=hgap seed=1 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null model.graph=complete
# complete-arena_5v5_fullinfo-mappo-hgap-s2
python -m train.mappo task=arena_5v5_fullinfo model=hgap seed=2 total_steps=512000 eval.every=51200 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null model.graph=complete
