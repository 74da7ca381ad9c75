# The right hand's desired pose moves 15 cm forward over 1 s.
name: hand_reach
description: "The right hand's desired pose moves 15 cm forward over 1 s."
duration_s: 4.0
target_moves:
  - {target: right_hand, start_s: 0.5, duration_s: 1.0, offset_m: [0.15, 0.0, 0.0]}
