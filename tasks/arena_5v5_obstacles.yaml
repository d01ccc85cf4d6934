# As arena_5v5, with occluding pillars and wall segments in the middle.
learner_units: [trooper, trooper, trooper, trooper, trooper]
opponent_units: [trooper, trooper, trooper, trooper, trooper]
arena_width: 8.0
arena_height: 6.0
obstacles:
  - {kind: cylinder, x: 0.0, y: 0.0, size: [0.35]}
  - {kind: box, x: 0.0, y: 1.9, size: [0.15, 0.6]}
  - {kind: box, x: 0.0, y: -1.9, size: [0.15, 0.6]}
  - {kind: cylinder, x: -0.6, y: 1.0, size: [0.2]}
  - {kind: cylinder, x: 0.6, y: -1.0, size: [0.2]}
