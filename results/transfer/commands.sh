# The command that reproduces each cell; run from the folder that train.compare ran in (each makes a new runs/<task>/<algo>/<model>/<seed>-<time>).
# pretrain-arena_3v3-mappo-hgap-s0
python -m train.mappo task=arena_3v3 model=hgap seed=0 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# pretrain-arena_3v3-mappo-hgap-s1
python -m train.mappo task=arena_3v3 model=hgap seed=1 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# pretrain-arena_3v3-mappo-hgap-s2
python -m train.mappo task=arena_3v3 model=hgap seed=2 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# scratch-arena_5v5-mappo-hgap-s0
python -m train.mappo task=arena_5v5 model=hgap seed=0 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# scratch-arena_5v5-mappo-hgap-s1
python -m train.mappo task=arena_5v5 model=hgap seed=1 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# scratch-arena_5v5-mappo-hgap-s2
python -m train.mappo task=arena_5v5 model=hgap seed=2 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# scratch-arena_8v9-mappo-hgap-s0
python -m train.mappo task=arena_8v9 model=hgap seed=0 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# scratch-arena_8v9-mappo-hgap-s1
python -m train.mappo task=arena_8v9 model=hgap seed=1 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# scratch-arena_8v9-mappo-hgap-s2
python -m train.mappo task=arena_8v9 model=hgap seed=2 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null
# finetune-arena_5v5-mappo-hgap-s0
python -m train.mappo task=arena_5v5 model=hgap seed=0 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null init_from=results/transfer/cells/pretrain-arena_3v3-mappo-hgap-s0/checkpoints/last.pt
# finetune-arena_5v5-mappo-hgap-s1
python -m train.mappo task=arena_5v5 model=hgap seed=1 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null init_from=results/transfer/cells/pretrain-arena_3v3-mappo-hgap-s1/checkpoints/last.pt
# finetune-arena_5v5-mappo-hgap-s2
python -m train.mappo task=arena_5v5 model=hgap seed=2 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null init_from=results/transfer/cells/pretrain-arena_3v3-mappo-hgap-s2/checkpoints/last.pt
# finetune-arena_8v9-mappo-hgap-s0
python -m train.mappo task=arena_8v9 model=hgap seed=0 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null init_from=results/transfer/cells/pretrain-arena_3v3-mappo-hgap-s0/checkpoints/last.pt
# finetune-arena_8v9-mappo-hgap-s1
python -m train.mappo task=arena_8v9 model=hgap seed=1 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null init_from=results/transfer/cells/pretrain-arena_3v3-mappo-hgap-s1/checkpoints/last.pt
# finetune-arena_8v9-mappo-hgap-s2
python -m train.mappo task=arena_8v9 model=hgap seed=2 total_steps=512000 eval.every=25600 eval.episodes=50 eval.stop_at=null torch_threads=1 env_threads=1 move_std_cap=null init_from=results/transfer/cells/pretrain-arena_3v3-mappo-hgap-s2/checkpoints/last.pt
