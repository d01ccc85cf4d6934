# Cooperative navigation: 6 robots cover 6 landmarks (hgap_mj/env/scenarios/spread.py); no opponents.
scenario: spread
learner_units: [trooper, trooper, trooper, trooper, trooper, trooper]
opponent_units: []
formation: scatter
arena_width: 6.0
arena_height: 4.5
episode_limit: 300
obstacles:
  - {kind: cylinder, x: 0.0, y: 0.0, size: [0.3]}
  - {kind: box, x: -1.5, y: 1.1, size: [0.15, 0.5]}
  - {kind: box, x: 1.5, y: -1.1, size: [0.15, 0.5]}
