# Replays the operator of an earlier run (its operator_log.npz) through the same
# loop: run experiment3 first (teleop-drake run experiment3), then this.
name: teleop_replay
description: "Replays the operator of an earlier experiment3 run (its operator_log.npz) through the loop."
duration_s: 25.0
keyframe: models/toro/paper_keyframe.yaml
teleop:
  enabled: true
  operator: replay
  replay_file: output/experiment3/operator_log.npz
