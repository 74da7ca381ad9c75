# Paper Sec. IV, experiment II: guidance and command scaling ON, null-space
# balancer OFF. Paper: the user, feeling the cues, moved the left hand back and reached
# 34.9 cm farther with the right hand than in I (87.6 cm); the robot stayed balanced.
# The same loop, operator and run as experiment III: only the null-space switch differs.
base: experiment3
name: experiment2
description: "Paper experiment II: guidance and command scaling on, the null-space balancer off."
teleop:
  nullspace:
    enabled: false
