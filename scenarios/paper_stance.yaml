# The paper's stance (Sec. IV): feet side by side 0.20 m apart, CoP rectangles
# x in [-0.03, 0.07] m and y in [-0.05, 0.05] m in each sole frame, f_min = 50 N:
# the support polygon spans x = -3 cm to +7 cm.
name: paper_stance
description: "The paper's stance: feet side by side 0.20 m apart, its CoP rectangles, f_min = 50 N."
duration_s: 10.0
controller: balancer
stance:
  right_foot: {x_m: 0.0, y_m: -0.10, yaw_rad: 0.0, cop_x_min_m: -0.03, cop_x_max_m: 0.07, cop_y_min_m: -0.04, cop_y_max_m: 0.04}
  left_foot: {x_m: 0.0, y_m: 0.10, yaw_rad: 0.0, cop_x_min_m: -0.03, cop_x_max_m: 0.07, cop_y_min_m: -0.04, cop_y_max_m: 0.04}
balancer:
  f_min_N: 50.0
