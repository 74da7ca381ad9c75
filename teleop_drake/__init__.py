"""teleop-drake: task-relevant haptic shared control for humanoid teleoperation, in Drake.

An open, simulated implementation of Abi-Farraj et al., "Task-relevant haptic
feedback for humanoid teleoperation" (IROS 2018), on a TORO-like humanoid.

The package's layers, lowest first (a module imports only from its own layer and those below):

- ``common``: errors, value checks, the operator log, figure helpers;
- ``robot``: the robot model and keyframes, the kinematics results every block reads;
- ``maths``: the pure functions and the configuration they take (support polygon, potentials,
  the wrench QP, the balancer's law, eq. 19, the master's dynamics, command limits, passivity);
- ``blocks``: the LeafSystems, each a thin shell over the maths, one module per block named as
  the block is in the Diagram (``hug_master``: ``HugMaster``);
- ``builders``: scenarios and the Diagrams (``build_teleop_diagram``);
- ``simulation``: running a scenario, its log, summary and figures;
- ``analysis``: linearisation, frequency response, passivity, robustness, the experiments;
- ``apps``: the command line, the benchmark, diagram export, the keyframe tool.

The public API is importable from here (``from teleop_drake import load_scenario``), each name
imported on its first use.
"""

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from teleop_drake.analysis.robustness import RobustnessOptions, analyze_robustness
    from teleop_drake.analysis.sweep import Vary, parse_vary, run_sweep
    from teleop_drake.blocks.balance_visualizer import BalanceVisualizer
    from teleop_drake.blocks.compliance_balancer import ComplianceBalancer
    from teleop_drake.blocks.contact_force_monitor import ContactForceMonitor
    from teleop_drake.blocks.hand_command_offset import HandCommandOffset
    from teleop_drake.blocks.haptic_feedback import HapticFeedback
    from teleop_drake.blocks.hug_master import HugMaster
    from teleop_drake.blocks.null_space_integrator import NullSpaceIntegrator
    from teleop_drake.blocks.operator import HumanOperator, MeshcatOperator, ReplayOperator, ScriptedOperator
    from teleop_drake.blocks.operator_clock import OperatorClock
    from teleop_drake.blocks.passivity_controller import PassivityController
    from teleop_drake.blocks.passivity_observer import PassivityObserver
    from teleop_drake.blocks.pelvis_push import PelvisPush
    from teleop_drake.blocks.push_source import PushSource
    from teleop_drake.blocks.robot_kinematics import RobotKinematics
    from teleop_drake.blocks.scripted_targets import ScriptedTargets
    from teleop_drake.blocks.stand_in_controller import StandInController
    from teleop_drake.blocks.support_polygon import SupportPolygon
    from teleop_drake.blocks.teleop_visualizer import TeleopVisualizer
    from teleop_drake.builders.balancing import build_balancing_diagram
    from teleop_drake.builders.scenario import Scenario, load_scenario, validate_scenario
    from teleop_drake.builders.teleop import build_teleop_diagram
    from teleop_drake.common.errors import UserError
    from teleop_drake.common.meshcat_lifetime import hold_meshcat, new_meshcat, release_unused_meshcats
    from teleop_drake.maths.command_limits import CommandLimitsConfig
    from teleop_drake.maths.compliance import BalancerConfig
    from teleop_drake.maths.haptics import HapticConfig, balance_potential, workspace_potential
    from teleop_drake.maths.human_arm import (
        HumanOperatorConfig,
        MeshcatOperatorConfig,
        ScriptedOperatorConfig,
    )
    from teleop_drake.maths.master import MasterConfig
    from teleop_drake.maths.null_space import NullSpaceConfig
    from teleop_drake.maths.passivity import PassivityConfig
    from teleop_drake.maths.polygon import support_polygon
    from teleop_drake.maths.wrench_distribution import solve_wrench_distribution
    from teleop_drake.robot.kinematics import KinematicsResults, compute_robot_kinematics
    from teleop_drake.simulation.run import RunOptions, RunResult, run_scenario

#: Where each public name lives: imported on first use (PEP 562), so that ``import teleop_drake``
#: (and the command line's start, which restarts itself once: teleop_drake.apps.huge_pages) does not
#: load Drake, numba and every block before it needs them.
_EXPORTS = {
    "RobustnessOptions": "teleop_drake.analysis.robustness",
    "analyze_robustness": "teleop_drake.analysis.robustness",
    "Vary": "teleop_drake.analysis.sweep",
    "parse_vary": "teleop_drake.analysis.sweep",
    "run_sweep": "teleop_drake.analysis.sweep",
    "BalanceVisualizer": "teleop_drake.blocks.balance_visualizer",
    "ComplianceBalancer": "teleop_drake.blocks.compliance_balancer",
    "ContactForceMonitor": "teleop_drake.blocks.contact_force_monitor",
    "HandCommandOffset": "teleop_drake.blocks.hand_command_offset",
    "HapticFeedback": "teleop_drake.blocks.haptic_feedback",
    "HugMaster": "teleop_drake.blocks.hug_master",
    "NullSpaceIntegrator": "teleop_drake.blocks.null_space_integrator",
    "HumanOperator": "teleop_drake.blocks.operator",
    "MeshcatOperator": "teleop_drake.blocks.operator",
    "ReplayOperator": "teleop_drake.blocks.operator",
    "ScriptedOperator": "teleop_drake.blocks.operator",
    "OperatorClock": "teleop_drake.blocks.operator_clock",
    "PassivityController": "teleop_drake.blocks.passivity_controller",
    "PassivityObserver": "teleop_drake.blocks.passivity_observer",
    "PelvisPush": "teleop_drake.blocks.pelvis_push",
    "PushSource": "teleop_drake.blocks.push_source",
    "RobotKinematics": "teleop_drake.blocks.robot_kinematics",
    "ScriptedTargets": "teleop_drake.blocks.scripted_targets",
    "StandInController": "teleop_drake.blocks.stand_in_controller",
    "SupportPolygon": "teleop_drake.blocks.support_polygon",
    "TeleopVisualizer": "teleop_drake.blocks.teleop_visualizer",
    "build_balancing_diagram": "teleop_drake.builders.balancing",
    "Scenario": "teleop_drake.builders.scenario",
    "load_scenario": "teleop_drake.builders.scenario",
    "validate_scenario": "teleop_drake.builders.scenario",
    "build_teleop_diagram": "teleop_drake.builders.teleop",
    "UserError": "teleop_drake.common.errors",
    "hold_meshcat": "teleop_drake.common.meshcat_lifetime",
    "new_meshcat": "teleop_drake.common.meshcat_lifetime",
    "release_unused_meshcats": "teleop_drake.common.meshcat_lifetime",
    "CommandLimitsConfig": "teleop_drake.maths.command_limits",
    "BalancerConfig": "teleop_drake.maths.compliance",
    "HapticConfig": "teleop_drake.maths.haptics",
    "balance_potential": "teleop_drake.maths.haptics",
    "workspace_potential": "teleop_drake.maths.haptics",
    "HumanOperatorConfig": "teleop_drake.maths.human_arm",
    "MeshcatOperatorConfig": "teleop_drake.maths.human_arm",
    "ScriptedOperatorConfig": "teleop_drake.maths.human_arm",
    "MasterConfig": "teleop_drake.maths.master",
    "NullSpaceConfig": "teleop_drake.maths.null_space",
    "PassivityConfig": "teleop_drake.maths.passivity",
    "support_polygon": "teleop_drake.maths.polygon",
    "solve_wrench_distribution": "teleop_drake.maths.wrench_distribution",
    "KinematicsResults": "teleop_drake.robot.kinematics",
    "compute_robot_kinematics": "teleop_drake.robot.kinematics",
    "RunOptions": "teleop_drake.simulation.run",
    "RunResult": "teleop_drake.simulation.run",
    "run_scenario": "teleop_drake.simulation.run",
}


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'teleop_drake' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


__version__ = "0.1.0"

__all__ = [
    # Scenarios, builders, runs.
    "Scenario",
    "load_scenario",
    "validate_scenario",
    "build_teleop_diagram",
    "build_balancing_diagram",
    "RunOptions",
    "RunResult",
    "run_scenario",
    "UserError",
    # A Meshcat destroyed on its own thread only.
    "new_meshcat",
    "hold_meshcat",
    "release_unused_meshcats",
    # Sweeps and robustness maps on Dask.
    "Vary",
    "parse_vary",
    "run_sweep",
    "RobustnessOptions",
    "analyze_robustness",
    # The blocks.
    "BalanceVisualizer",
    "ComplianceBalancer",
    "ContactForceMonitor",
    "HandCommandOffset",
    "HapticFeedback",
    "HugMaster",
    "HumanOperator",
    "MeshcatOperator",
    "NullSpaceIntegrator",
    "OperatorClock",
    "PassivityController",
    "PassivityObserver",
    "PelvisPush",
    "PushSource",
    "ReplayOperator",
    "RobotKinematics",
    "ScriptedOperator",
    "ScriptedTargets",
    "StandInController",
    "SupportPolygon",
    "TeleopVisualizer",
    # Their configuration.
    "BalancerConfig",
    "CommandLimitsConfig",
    "HapticConfig",
    "HumanOperatorConfig",
    "MasterConfig",
    "MeshcatOperatorConfig",
    "NullSpaceConfig",
    "PassivityConfig",
    "ScriptedOperatorConfig",
    # The maths most used on its own.
    "KinematicsResults",
    "compute_robot_kinematics",
    "support_polygon",
    "balance_potential",
    "workspace_potential",
    "solve_wrench_distribution",
]
