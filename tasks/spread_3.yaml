# Cooperative navigation: 3 robots cover 3 landmarks (hgap_mj/env/scenarios/spread.py); no opponents.
scenario: spread
learner_units: [trooper, trooper, trooper]
opponent_units: []
formation: scatter
arena_width: 4.0
arena_height: 3.0
episode_limit: 200
obstacles:
  - {kind: cylinder, x: 0.0, y: 0.0, size: [0.25]}
