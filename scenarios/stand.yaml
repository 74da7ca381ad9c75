# The robot standing under the compliance balancer, in the paper's stance
# (CoP rectangles that make the support polygon span x = -3 cm to +7 cm).
# Every field not given here takes its documented default (teleop_drake/builders/scenario.py).
name: stand
description: "The robot standing under the compliance balancer."
duration_s: 5.0
controller: balancer
