# As arena_5v5, but the opponents see everything (paper §4.6).
learner_units: [trooper, trooper, trooper, trooper, trooper]
opponent_units: [trooper, trooper, trooper, trooper, trooper]
arena_width: 8.0
arena_height: 6.0
opponent_full_info: true
