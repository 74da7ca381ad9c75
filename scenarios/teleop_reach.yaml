# Teleoperation: the scripted operator reaches forward slowly with both hands
# (2 cm/s) through the HUG master, with haptic guidance, command scaling and the
# null-space balancer on.
name: teleop_reach
description: "Teleoperation: the scripted operator reaches forward slowly with both hands."
duration_s: 20.0
teleop:
  enabled: true
  operator: scripted
  scripted:
    right:
      - {start_s: 0.5, goal_velocity_m_s: [0.02, 0.0, 0.0]}
    left:
      - {start_s: 0.5, goal_velocity_m_s: [0.02, 0.0, 0.0]}
  haptics:
    guidance_enabled: true
  nullspace:
    enabled: true
