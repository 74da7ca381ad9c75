# A 150 N push for 0.1 s at the pelvis, sideways (to the robot's left), while standing.
name: push_sideways
description: "A 150 N push for 0.1 s at the pelvis, sideways (to the robot's left), while standing."
duration_s: 5.0
pushes:
  - {body: pelvis, force_N: [0.0, 150.0, 0.0], start_s: 1.0, duration_s: 0.1}
