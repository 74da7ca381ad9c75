# Paper Sec. IV, experiment I: guidance and command scaling OFF, null-space
# balancer OFF: "the user was given unrestricted control over the hands" (no cues, no
# scaling, and none of the balancer's restrictions of the commanded CoM near the polygon's
# edge). In the paper's stance (support polygon from x = -3 cm to +7 cm) the user reaches as
# far as possible along x. Paper: right hand at 52.7 cm when the CoM crossed the front edge;
# then the robot began to tip, losing contact on its right foot.
# The same loop, operator and run as experiment III: only the two switches differ.
base: experiment3
name: experiment1
description: "Paper experiment I: no guidance, no command scaling, no null-space balancer; the robot tips."
teleop:
  haptics:
    guidance_enabled: false
  nullspace:
    enabled: false
