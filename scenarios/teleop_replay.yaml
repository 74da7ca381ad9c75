# Replays the operator of an earlier run (its operator_log.npz) through the same
# loop: run experiment3 first (teleop-drake run experiment3), then this.
name: teleop_replay
duration_s: 25.0
keyframe: models/toro/paper_keyframe.yaml
teleop:
  enabled: true
  operator: replay
  replay_file: output/experiment3/operator_log.npz
  haptics:
    hand_limit_m: 0.9
    hand_activation_distance_m: 0.8
  nullspace:
    max_com_angular_speed_rad_s: 0.05
