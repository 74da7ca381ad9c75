# Paper Sec. IV, experiment II: guidance and command scaling ON, null-space
# balancer OFF. The operator reaches as far as possible along x with the right
# hand and, as the paper's user did, follows the haptic cue with the left hand
# (which goes back). Paper: the right hand reached 34.9 cm farther than in I
# (87.6 cm) and the robot stayed balanced.
name: experiment2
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
      - {start_s: 0.5, goal_velocity_m_s: [0.0, 0.0, 0.0], follow_cue_gain_m_per_N_s: 0.005}
  haptics:
    guidance_enabled: true
  nullspace:
    enabled: false
