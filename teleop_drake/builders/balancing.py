"""The balancing Diagram: plant, shared kinematics, compliance balancer, support polygon,
scripted targets and pushes, and Meshcat (robot, support polygon, CoM)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from pydrake.geometry import Meshcat, MeshcatVisualizer, SceneGraph
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder

from teleop_drake.blocks.balance_visualizer import BalanceVisualizer
from teleop_drake.blocks.compliance_balancer import ComplianceBalancer
from teleop_drake.blocks.push_source import PushSource
from teleop_drake.blocks.robot_kinematics import RobotKinematics
from teleop_drake.blocks.scripted_targets import ScriptedTargets
from teleop_drake.blocks.support_polygon import SupportPolygon
from teleop_drake.builders.plant import add_standing_systems
from teleop_drake.builders.scenario import Scenario, StanceConfig
from teleop_drake.common.errors import UserError
from teleop_drake.maths.command_limits import CommandLimitsConfig, effective_limits
from teleop_drake.maths.compliance import GRAVITY_M_S2
from teleop_drake.maths.rotations import yaw_of
from teleop_drake.maths.wrench_distribution import CopRectangle
from teleop_drake.robot.kinematics import FEET, KinematicsResults, compute_robot_kinematics
from teleop_drake.robot.model import DEFAULT_KEYFRAME, DEFAULT_URDF, REPO_ROOT, Keyframe

#: How far (m, rad) the stance's feet may be from where the keyframe puts them.
STANCE_TOLERANCE = 0.005


@dataclass
class BalancingSystems:
    """Handles to the parts of the balancing diagram."""

    plant: MultibodyPlant
    scene_graph: SceneGraph
    kinematics: RobotKinematics
    balancer: ComplianceBalancer | None
    support_polygon: SupportPolygon
    targets: ScriptedTargets | None
    pushes: PushSource | None
    visualizer: MeshcatVisualizer | None
    balance_visualizer: BalanceVisualizer | None
    keyframe: Keyframe
    initial_kinematics: KinematicsResults
    cops: list[CopRectangle]
    weight_N: float


def resolve_repo_path(path: str) -> Path:
    """A scenario's file path: as given if it exists, else relative to the repository."""
    candidate = Path(path)
    if candidate.is_absolute() or candidate.exists():
        return candidate
    in_repo = REPO_ROOT / candidate
    return in_repo if in_repo.exists() else candidate


def stance_cops(stance: StanceConfig) -> list[CopRectangle]:
    return [
        CopRectangle(f.cop_x_min_m, f.cop_x_max_m, f.cop_y_min_m, f.cop_y_max_m)
        for f in (stance.right_foot, stance.left_foot)
    ]


def feet_match(a: StanceConfig, b: StanceConfig) -> bool:
    """Whether two stances put both feet at the same planar poses (within STANCE_TOLERANCE)."""
    return all(
        abs(getattr(getattr(a, side), name) - getattr(getattr(b, side), name)) <= STANCE_TOLERANCE
        for side in ("right_foot", "left_foot")
        for name in ("x_m", "y_m", "yaw_rad")
    )


def scenario_keyframe(scenario: Scenario) -> Path:
    """The keyframe file a scenario starts from: its ``keyframe`` when it names one; else the
    shipped keyframe when the stance's feet are where it puts them (the default stance's), and
    otherwise the keyframe solved for the stance (teleop_drake.builders.stance_keyframe, cached)."""
    if scenario.keyframe:
        return resolve_repo_path(scenario.keyframe)
    if feet_match(scenario.stance, StanceConfig()):
        return DEFAULT_KEYFRAME
    from teleop_drake.builders.stance_keyframe import stance_keyframe

    urdf = resolve_repo_path(scenario.model) if scenario.model else DEFAULT_URDF
    return stance_keyframe(scenario.stance, scenario.balancer.f_min_N, DEFAULT_KEYFRAME, urdf)


def check_stance_matches(kin: KinematicsResults, stance: StanceConfig) -> None:
    """The stance's feet must be where the keyframe puts them (UserError naming the field otherwise)."""
    for name, side in zip(FEET, ("right_foot", "left_foot"), strict=True):
        foot = getattr(stance, side)
        X = kin.end_effectors[name].X_WE
        p, yaw = X.translation(), yaw_of(X.rotation())
        for field_name, want, have in (
            ("x_m", foot.x_m, p[0]),
            ("y_m", foot.y_m, p[1]),
            ("yaw_rad", foot.yaw_rad, yaw),
        ):
            if abs(want - have) > STANCE_TOLERANCE:
                raise UserError(
                    f"stance.{side}.{field_name} = {want} but the keyframe puts that foot at {have:.4f}; "
                    "give a keyframe with the feet there (teleop-drake keyframe SCENARIO --output FILE "
                    "writes one), or leave keyframe unset to have it solved for the stance"
                )


def initial_desired_poses(kin: KinematicsResults) -> dict[str, RigidTransform]:
    return {
        "com": kin.X_WC,
        "right_hand": kin.end_effectors["right_hand"].X_WE,
        "left_hand": kin.end_effectors["left_hand"].X_WE,
    }


def scenario_limits(scenario) -> CommandLimitsConfig:
    """The command limits the scenario's balancer and integrator apply (see
    teleop_drake.maths.command_limits.effective_limits)."""
    teleop = scenario.teleop
    return effective_limits(scenario.balancer.limits, teleop.enabled, teleop.haptics.guidance_enabled)


def add_balancing_systems(
    builder: DiagramBuilder,
    scenario: Scenario,
    *,
    meshcat: Meshcat | None = None,
    scripted_targets: bool = True,
) -> BalancingSystems:
    """Adds the robot under the compliance balancer (or the scenario's other controller).

    With ``scripted_targets`` the balancer's desired poses come from the
    scenario's ``target_moves``; otherwise the caller connects them (the
    teleoperation loop does).
    """
    controller = {"balancer": "external", "stand_in": "stand_in", "none": "none"}[scenario.controller]
    standing = add_standing_systems(
        builder,
        controller=controller,
        plant_config=scenario.plant,
        urdf=resolve_repo_path(scenario.model) if scenario.model else DEFAULT_URDF,
        keyframe=scenario_keyframe(scenario),
        meshcat=meshcat,
    )
    plant = standing.plant
    plant_context = plant.CreateDefaultContext()
    kin0 = compute_robot_kinematics(plant, plant_context)
    check_stance_matches(kin0, scenario.stance)
    weight_N = kin0.mass_kg * GRAVITY_M_S2
    cops = stance_cops(scenario.stance)

    kinematics = builder.AddNamedSystem("robot_kinematics", RobotKinematics(plant))
    builder.Connect(plant.get_state_output_port(), kinematics.robot_state_input)
    polygon = builder.AddNamedSystem(
        "support_polygon", SupportPolygon(cops, scenario.balancer.f_min_N, weight_N)
    )
    builder.Connect(kinematics.robot_kinematics_output, polygon.robot_kinematics_input)

    poses0 = initial_desired_poses(kin0)
    balancer = targets = None
    if scenario.controller == "balancer":
        balancer = builder.AddNamedSystem(
            "compliance_balancer",
            ComplianceBalancer(
                plant,
                dataclasses.replace(scenario.balancer, limits=scenario_limits(scenario)),
                cops,
                kin0.q[7:],
                {
                    "desired_com_pose": poses0["com"],
                    "desired_right_hand_pose": poses0["right_hand"],
                    "desired_left_hand_pose": poses0["left_hand"],
                },
                time_step_s=plant.time_step(),
            ),
        )
        builder.Connect(kinematics.robot_kinematics_output, balancer.robot_kinematics_input)
        builder.Connect(polygon.support_polygon_output, balancer.support_polygon_input)
        builder.Connect(balancer.joint_torques_output, plant.get_actuation_input_port())
        if scripted_targets:
            targets = builder.AddNamedSystem(
                "scripted_targets", ScriptedTargets(poses0, scenario.target_moves)
            )
            builder.Connect(targets.outputs["com"], balancer.desired_com_pose_input)
            builder.Connect(targets.outputs["right_hand"], balancer.desired_right_hand_pose_input)
            builder.Connect(targets.outputs["left_hand"], balancer.desired_left_hand_pose_input)

    pushes = None
    if scenario.pushes:
        for push in scenario.pushes:
            if not plant.HasBodyNamed(push.body):
                raise UserError(f"pushes: unknown body {push.body!r}")
        pushes = builder.AddNamedSystem("pushes", PushSource(plant, scenario.pushes))
        builder.Connect(pushes.applied_spatial_forces_output, plant.get_applied_spatial_force_input_port())

    balance_visualizer = None
    if meshcat is not None:
        balance_visualizer = builder.AddNamedSystem("balance_visualizer", BalanceVisualizer(meshcat))
        builder.Connect(polygon.support_polygon_output, balance_visualizer.GetInputPort("support_polygon_W"))
        builder.Connect(kinematics.com_position_output, balance_visualizer.GetInputPort("com_position_W"))

    return BalancingSystems(
        plant=plant,
        scene_graph=standing.scene_graph,
        kinematics=kinematics,
        balancer=balancer,
        support_polygon=polygon,
        targets=targets,
        pushes=pushes,
        visualizer=standing.visualizer,
        balance_visualizer=balance_visualizer,
        keyframe=standing.keyframe,
        initial_kinematics=kin0,
        cops=cops,
        weight_N=weight_N,
    )


def build_balancing_diagram(
    scenario: Scenario, *, meshcat: Meshcat | None = None
) -> tuple[Diagram, BalancingSystems]:
    builder = DiagramBuilder()
    systems = add_balancing_systems(builder, scenario, meshcat=meshcat)
    diagram = builder.Build()
    diagram.set_name(f"teleop_drake_{scenario.name}")
    return diagram, systems
