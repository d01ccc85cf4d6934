# SMACv2-style: unit mixes drawn per episode from the pool, and "reflect" or "surround" spawns.
learner_units: [trooper, trooper, trooper, trooper, trooper]
opponent_units: [trooper, trooper, trooper, trooper, trooper]
unit_pool: [trooper, scout, tank, sniper, medic]
unit_probs: [0.35, 0.2, 0.2, 0.15, 0.1]
formation: random
arena_width: 9.0
arena_height: 7.0
