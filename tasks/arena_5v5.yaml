# Five troopers against five scripted troopers in an open 8 x 6 m arena.
learner_units: [trooper, trooper, trooper, trooper, trooper]
opponent_units: [trooper, trooper, trooper, trooper, trooper]
arena_width: 8.0
arena_height: 6.0
