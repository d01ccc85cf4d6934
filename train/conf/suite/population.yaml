# Team size: HGAP against GRU on cooperative navigation with 3 to 24 robots (spread_N: cover N landmarks; the
# tables report the final landmark coverage, as these tasks have no wins). MAPPO; 24 cells.
# Budget: 102,400 env steps per cell (8 iterations of 64 arenas x 200 steps: half the default rollout, which halves
# the rollout memory of spread_24, 47 entity rows per agent), evaluated every 25,600 on 50 episodes.
# Expected wall time on 2 cores with jobs=2: about 2-3 h (estimated, not measured; the cost grows with the agent
# count, and HGAP's per-entity weights and attention with the entity count: spread_24 cells take most of it).
name: population
total_steps: 102400
overrides:
  - rollout_length=200
  - eval.every=25600
  - eval.episodes=50
  - eval.stop_at=null      # every cell trains its whole budget
  - torch_threads=1
  - env_threads=1
grids:
  - {tasks: [spread_3, spread_6, spread_12, spread_24], algos: [mappo], models: [hgap, gru], seeds: [0, 1, 2]}
