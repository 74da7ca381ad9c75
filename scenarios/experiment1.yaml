# Paper Sec. IV, experiment I: guidance and command scaling OFF, null-space
# balancer OFF. In the paper's stance (support polygon from x = -3 cm to +7 cm)
# the operator reaches as far as possible along x with the right hand; the
# run stops, as in the paper, when the CoM crosses the polygon's edge or a foot
# loses contact. Paper: right hand at 52.7 cm, then the robot began to tip.
name: experiment1
duration_s: 40.0
stop_on_lost_balance: true
# The CoM starts over the centre of the support polygon (x = +2 cm), as in the paper.
keyframe: models/toro/paper_keyframe.yaml
teleop:
  enabled: true
  operator: scripted
  scripted:
    right:
      - {start_s: 0.5, goal_velocity_m_s: [0.03, 0.0, 0.0], stop_when_cue_force_above_N: 6.0}
  haptics:
    guidance_enabled: false
  nullspace:
    enabled: false
