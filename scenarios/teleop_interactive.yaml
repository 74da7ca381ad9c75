# Interactive teleoperation from the browser: Meshcat sliders move the two hand
# goals of a compliant human arm model (and a gamepad connected to the browser,
# see teleop_drake/blocks/operator.py for its mapping); clutch sliders per arm.
# Run live: teleop-drake run teleop_interactive   (then open the printed URL)
name: teleop_interactive
description: "Interactive teleoperation: Meshcat sliders (or a gamepad) move the hands' goals, live."
duration_s: 600.0
keyframe: models/toro/paper_keyframe.yaml
teleop:
  enabled: true
  operator: interactive
