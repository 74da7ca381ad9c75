# The foundation's stand-in controller (joint PD + static feedforward), for comparison.
name: stand_in
description: "The stand-in controller (joint PD and static feedforward) holding the robot, for comparison."
duration_s: 5.0
controller: stand_in
