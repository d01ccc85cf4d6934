# Claim 4 (paper Fig. 11): HGAP copes better than the baselines when the opponents have full information
# (arena_5v5_fullinfo: the scripted AI sees everything). MAPPO with its defaults; 12 cells.
# Budget: 512,000 env steps per cell, evaluated every 51,200 on 50 episodes. Expected wall time on 2 cores with
# jobs=2: about 1-1.5 h (estimated, not measured: ~10 min per cell).
name: fullinfo
total_steps: 512000
overrides:
  - eval.every=51200
  - eval.episodes=50
  - eval.stop_at=null      # every cell trains its whole budget
  - torch_threads=1
  - env_threads=1
algo_overrides:
  mappo: [move_std_cap=null]   # these cells ran without the move-std bound
grids:
  - {tasks: [arena_5v5_fullinfo], algos: [mappo], models: [hgap, hpn, updet, gru], seeds: [0, 1, 2]}
