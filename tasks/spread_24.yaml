# Cooperative navigation: 24 robots cover 24 landmarks (hgap_mj/env/scenarios/spread.py); no opponents.
scenario: spread
learner_units: [trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper,
                trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper]
opponent_units: []
formation: scatter
arena_width: 11.0
arena_height: 8.0
episode_limit: 400
obstacles:
  - {kind: cylinder, x: 0.0, y: 0.0, size: [0.4]}
  - {kind: box, x: -2.8, y: 2.0, size: [0.15, 0.8]}
  - {kind: box, x: 2.8, y: -2.0, size: [0.15, 0.8]}
  - {kind: cylinder, x: 2.8, y: 2.2, size: [0.3]}
  - {kind: cylinder, x: -2.8, y: -2.2, size: [0.3]}
