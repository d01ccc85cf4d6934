# Claim 4 (paper Fig. 11) credits HGAP's robustness to fully informed opponents to its *complete* entity graph,
# where out-of-sight slots stay nodes. HGAP-MAPPO with the sensed-only graph (the default, model.graph=sensed)
# against the paper's complete graph (model.graph=complete), on arena_5v5 and arena_5v5_fullinfo; 12 cells.
# Budget: 512,000 env steps per cell, evaluated every 51,200 on 50 episodes. Wall time on 2 cores with jobs=2:
# ~2.5-3 h, about 25 min per cell two at a time (estimated from the first two cells' undisturbed iterations,
# 59-90 s per 25.6k env steps; docs/compare.md).
name: graph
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
  - {label: sensed, tasks: [arena_5v5, arena_5v5_fullinfo], algos: [mappo], models: [hgap], seeds: [0, 1, 2]}
  - {label: complete, tasks: [arena_5v5, arena_5v5_fullinfo], algos: [mappo], models: [hgap], seeds: [0, 1, 2],
     overrides: [model.graph=complete]}
