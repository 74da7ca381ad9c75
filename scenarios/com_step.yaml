# The desired CoM steps 3 cm forward (inside the support polygon) at t = 0.5 s.
name: com_step
description: "The desired CoM steps 3 cm forward (inside the support polygon) at t = 0.5 s."
duration_s: 3.0
target_moves:
  - {target: com, start_s: 0.5, duration_s: 0.0, offset_m: [0.03, 0.0, 0.0]}
