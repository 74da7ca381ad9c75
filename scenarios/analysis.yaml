# The closed loop of experiment III, for analysis (teleop-drake analyze): the operator's
# force is an input (operator: external), so the loop can be linearised and swept from
# the operator port, the hand command and a push at the pelvis.
name: analysis
duration_s: 5.0
keyframe: models/toro/paper_keyframe.yaml
teleop:
  enabled: true
  operator: external
  haptics:
    hand_limit_m: 0.9
    hand_activation_distance_m: 0.8
    guidance_enabled: true
  nullspace:
    enabled: true
    gain: 0.1
    max_com_speed_m_s: 0.03
    max_com_angular_speed_rad_s: 0.05
# The plant advanced by a discrete (not unrestricted) update, so that one step of the
# whole Diagram is one EvalUniquePeriodicDiscreteUpdate (teleop_drake.linearize).
plant:
  use_sampled_output_ports: false
