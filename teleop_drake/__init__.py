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

The public API is importable from here (``from teleop_drake import load_scenario``).
"""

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
from teleop_drake.maths.human_arm import HumanOperatorConfig, MeshcatOperatorConfig, ScriptedOperatorConfig
from teleop_drake.maths.master import MasterConfig
from teleop_drake.maths.null_space import NullSpaceConfig
from teleop_drake.maths.passivity import PassivityConfig
from teleop_drake.maths.polygon import support_polygon
from teleop_drake.maths.wrench_distribution import solve_wrench_distribution
from teleop_drake.robot.kinematics import KinematicsResults, compute_robot_kinematics
from teleop_drake.simulation.run import RunOptions, RunResult, run_scenario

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
