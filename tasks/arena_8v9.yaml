# Asymmetric: eight learners against nine opponents.
learner_units: [trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper]
opponent_units: [trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper, trooper]
arena_width: 10.0
arena_height: 8.0
episode_limit: 500
