# King of the hill: three troopers take and hold the arena's centre against three (hgap_mj/env/scenarios/hill.py).
scenario: hill
learner_units: [trooper, trooper, trooper]
opponent_units: [trooper, trooper, trooper]
arena_width: 6.0
arena_height: 4.5
episode_limit: 300
