# Three against three in a small arena: the quick task for first runs and tests.
learner_units: [trooper, trooper, trooper]
opponent_units: [trooper, trooper, trooper]
arena_width: 6.0
arena_height: 4.5
episode_limit: 300
