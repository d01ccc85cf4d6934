# Cooperative navigation: 12 robots cover 12 landmarks (hgap_mj/env/scenarios/spread.py); no opponents.
scenario: spread
learner_units: [trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper]
opponent_units: []
formation: scatter
arena_width: 8.0
arena_height: 6.0
episode_limit: 400
obstacles:
  - {kind: cylinder, x: 0.0, y: 0.0, size: [0.35]}
  - {kind: box, x: -2.0, y: 1.5, size: [0.15, 0.6]}
  - {kind: box, x: 2.0, y: -1.5, size: [0.15, 0.6]}
  - {kind: cylinder, x: 2.0, y: 1.6, size: [0.25]}
