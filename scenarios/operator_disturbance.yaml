# Experiment III's loop (guidance and the null-space balancer on) with no human: band-limited
# random forces (up to 3 Hz) of 15 N rms and torques of 0.3 N m rms per axis straight on both
# handles, no grip model. The robot must keep its balance (issue: balance no operator can break).
base: experiment3
name: operator_disturbance
description: "Experiment III's loop with band-limited random forces on both handles instead of a human."
duration_s: 20.0
teleop:
  operator: disturbance
  disturbance:
    random_force_rms_N: 15.0
    random_torque_rms_N_m: 0.3
    random_bandwidth_hz: 3.0
    seed: 0
