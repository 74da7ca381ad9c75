"""teleop-drake: task-relevant haptic shared control for humanoid teleoperation, in Drake.

An open, simulated implementation of Abi-Farraj et al., "Task-relevant haptic
feedback for humanoid teleoperation" (IROS 2018), on a TORO-like humanoid.
"""

__version__ = "0.1.0"
