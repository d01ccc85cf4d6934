# Claim 3 (paper Fig. 10): a policy pre-trained on a small team transfers to larger teams and saves 60% or more of
# the training. HGAP-MAPPO pre-trained on arena_3v3, then fine-tuned on arena_5v5 and arena_8v9 from the final
# pre-trained checkpoint (init_from), against the same runs from scratch; 15 cells. The fine-tuning cells wait
# for their pre-training cell (same seed). results.md's "Transfer" table gives the env steps saved to 80%.
# Budget: 512,000 env steps per cell (pre-training included), evaluated every 25,600 on 50 episodes (the first
# evaluation, at 0 env steps, is the zero-shot transfer). Expected wall time on 2 cores with jobs=2: about
# 2 h (estimated, not measured: ~6 min per arena_3v3 cell, ~11 min per arena_5v5 cell, ~18 min per arena_8v9 cell).
name: transfer
total_steps: 512000
overrides:
  - eval.every=25600
  - eval.episodes=50
  - eval.stop_at=null      # every cell trains its whole budget
  - torch_threads=1
  - env_threads=1
algo_overrides:
  mappo: [move_std_cap=null]   # these cells ran without the move-std bound
grids:
  - {label: pretrain, tasks: [arena_3v3], algos: [mappo], models: [hgap], seeds: [0, 1, 2]}
  - {label: scratch, tasks: [arena_5v5, arena_8v9], algos: [mappo], models: [hgap], seeds: [0, 1, 2]}
  - {label: finetune, init_from: pretrain, tasks: [arena_5v5, arena_8v9], algos: [mappo], models: [hgap],
     seeds: [0, 1, 2]}
