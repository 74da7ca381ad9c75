# Paper Sec. IV, experiment III: guidance and command scaling ON, null-space
# balancer ON. The operator reaches as far as possible along x with both hands.
# Paper: the CoM stayed near the polygon's centre until both hands were near
# 60 cm; both hands reached 91.4 cm; cue forces were negligible except when the
# hands were beyond about 85 cm.
name: experiment3
duration_s: 25.0
stop_on_lost_balance: true
# The CoM starts over the centre of the support polygon (x = +2 cm), as in the paper.
keyframe: models/toro/paper_keyframe.yaml
teleop:
  enabled: true
  operator: scripted
  scripted:
    right:
      - {start_s: 0.5, goal_velocity_m_s: [0.03, 0.0, 0.0], stop_when_cue_force_above_N: 6.0}
    left:
      - {start_s: 0.5, goal_velocity_m_s: [0.03, 0.0, 0.0], stop_when_cue_force_above_N: 6.0}
  haptics:
    guidance_enabled: true
  nullspace:
    enabled: true
