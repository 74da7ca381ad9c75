# The closed loop of experiment III, for analysis (teleop-drake analyze): the operator's
# force is an input (operator: external), so the loop can be linearised and swept from
# the operator port, the hand command and a push at the pelvis.
base: experiment3
name: analysis
description: "Experiment III's loop for analysis: the operator's force an input port (teleop-drake analyze)."
duration_s: 5.0
teleop:
  operator: external
# The plant advanced by a discrete (not unrestricted) update, so that one step of the
# whole Diagram is one EvalUniquePeriodicDiscreteUpdate (teleop_drake.analysis.linearize).
# The default already; said here because the analysis needs it.
plant:
  use_sampled_output_ports: false
