# Claim 1 (paper Table A3, Figs. 5 and 9): HGAP learns faster and wins more than the non-PI/PE agents, and at
# least matches HPN. MAPPO with its defaults against the normal scripted AI; 30 cells.
# Budget: 512,000 env steps per cell (20 iterations of 64 arenas x 400 steps), evaluated every 51,200 on 50
# episodes. Wall time on 2 cores with jobs=2, measured: about 6 h (arena_3v3 cells 4-15 min, arena_5v5 cells
# 22-62 min; docs/compare.md).
name: agents
total_steps: 512000
overrides:
  - eval.every=51200
  - eval.episodes=50
  - eval.stop_at=null      # every cell trains its whole budget
  - torch_threads=1       # one core per cell: run with jobs=2 on 2 cores
  - env_threads=1
algo_overrides:
  mappo: [move_std_cap=null]   # these cells ran without the move-std bound
grids:
  - {tasks: [arena_3v3, arena_5v5], algos: [mappo], models: [hgap, hpn, updet, deepset, gru], seeds: [0, 1, 2]}
