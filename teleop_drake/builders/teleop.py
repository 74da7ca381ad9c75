"""The teleoperation Diagram (paper Fig. 2): operator, HUG master, haptic feedback and
velocity scaling, null-space CoM integrator, on top of the compliance balancer.

    operator ──F_h──▶ hug_master ──v_m──▶ haptic_feedback ──v_h, nu_des──▶ null_space_integrator
       ▲                  ▲                    │  ▲                               │ desired poses
       └──────F_m─────────┴────────F_m─────────┘  │ kinematics, support polygon    ▼
                                                   └──────────────────── compliance_balancer ──τ──▶ plant

:func:`build_teleop_diagram` returns the whole Diagram; :func:`add_teleop_systems`
adds the upper block to a builder that already holds the balancing systems.
Exported ports (world frame, right arm then left arm):

- outputs ``operator_force`` (12, F_h [tau; f], N m and N; not with ``operator: external``,
  where it is an input), ``master_twist`` (12, the handles' twists v_m [w; v], rad/s and m/s),
  ``observed_energy`` (1, J, the passivity observer's E on the port (F_h, v_m)),
  ``com_position_W`` (3, p_WCm, m) and ``end_effector_positions_W`` (12, right sole, left sole,
  right hand, left hand, m);
- with ``operator: external``, the input ``operator_force`` (12) in place of a human source;
- with ``analysis_ports=True`` also the inputs ``hand_position_offset`` (6, m, added to the
  desired hand positions; teleop_drake.blocks.hand_command_offset and .pelvis_push) and ``pelvis_force`` (3, N, at the
  pelvis's origin).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem, OutputPort
from pydrake.systems.primitives import Adder, ConstantVectorSource, Selector, SelectorParams

from teleop_drake.blocks.hand_command_offset import HandCommandOffset
from teleop_drake.blocks.haptic_feedback import HapticFeedback
from teleop_drake.blocks.hug_master import HugMaster
from teleop_drake.blocks.null_space_integrator import NullSpaceIntegrator
from teleop_drake.blocks.operator import HumanOperator, MeshcatOperator, ReplayOperator, ScriptedOperator
from teleop_drake.blocks.operator_clock import OperatorClock
from teleop_drake.blocks.passivity_controller import PassivityController
from teleop_drake.blocks.passivity_observer import PassivityObserver
from teleop_drake.blocks.pelvis_push import PelvisPush
from teleop_drake.blocks.teleop_visualizer import TeleopVisualizer
from teleop_drake.builders.balancing import (
    BalancingSystems,
    add_balancing_systems,
    initial_desired_poses,
    resolve_repo_path,
    scenario_limits,
)
from teleop_drake.builders.scenario import Scenario, validate_scenario
from teleop_drake.common.errors import UserError
from teleop_drake.common.meshcat_lifetime import new_meshcat
from teleop_drake.maths.operator_disturbance import operator_disturbance_log


@dataclass
class TeleopSystems:
    """Handles to the teleoperation blocks (and the balancing ones under them)."""

    balancing: BalancingSystems
    master: HugMaster
    operator: LeafSystem | None
    haptics: HapticFeedback
    integrator: NullSpaceIntegrator
    visualizer: TeleopVisualizer | None
    passivity_observer: PassivityObserver
    #: F_m as the master renders it (12, [tau; f] per arm, N m and N): the cue force, plus the
    #: passivity controller's damping when it is on.
    rendered_force: OutputPort
    passivity_controller: PassivityController | None = None
    hand_command_offset: HandCommandOffset | None = None
    pelvis_push: PelvisPush | None = None


def _make_operator(scenario: Scenario, handles0: dict, dt: float, meshcat: Meshcat | None) -> tuple:
    """(the scenario's operator source, not yet in a Diagram, or None for operator: external;
    the Meshcat, made here for the interactive operator when none is given)."""
    config = scenario.teleop
    if config.operator == "external":
        return None, meshcat
    if config.operator == "human":
        return HumanOperator(config.human, handles0, dt), meshcat
    if config.operator == "scripted":
        return ScriptedOperator(config.scripted, handles0, dt), meshcat
    if config.operator == "interactive":
        meshcat = new_meshcat() if meshcat is None else meshcat
        return MeshcatOperator(meshcat, handles0, config.interactive, dt), meshcat
    if config.operator == "disturbance":
        return ReplayOperator(operator_disturbance_log(config.disturbance, scenario.duration_s, dt)), meshcat
    # As given if it exists, else relative to the repository (like the model and keyframe).
    return ReplayOperator(resolve_repo_path(config.replay_file)), meshcat


def add_desired_positions_selector(builder: DiagramBuilder, integrator: NullSpaceIntegrator) -> OutputPort:
    """The desired CoM's and hands' positions (9, world, m) as a Drake Selector of the integrator's
    three pose ports (each (p, quaternion wxyz): its first three entries), named
    "desired_positions": what the integrator's desired_positions_W port gives, without a call
    into Python each step. Returns the selector's output port, "desired_positions_W"."""
    params = SelectorParams()
    params.inputs = [
        SelectorParams.InputPortParams(name=port.get_name(), size=7)
        for port in integrator.pose_outputs.values()
    ]
    params.outputs = [
        SelectorParams.OutputPortParams(
            name="desired_positions_W",
            selections=[
                SelectorParams.OutputSelection(input_port_index=k, input_offset=i)
                for k in range(len(params.inputs))
                for i in range(3)
            ],
        )
    ]
    selector = builder.AddNamedSystem("desired_positions", Selector(params))
    for k, port in enumerate(integrator.pose_outputs.values()):
        builder.Connect(port, selector.get_input_port(k))
    return selector.get_output_port(0)


def add_teleop_systems(
    builder: DiagramBuilder,
    scenario: Scenario,
    balancing: BalancingSystems,
    *,
    meshcat: Meshcat | None = None,
    analysis_ports: bool = False,
) -> TeleopSystems:
    """Adds operator, master, feedback, integrator and the passivity observer (and controller,
    when enabled), and wires them to the balancer. ``analysis_ports``: see the module docstring."""
    config = scenario.teleop
    # One step of the Diagram is one map: every block steps with the plant.
    dt = balancing.plant.time_step()
    if analysis_ports and balancing.pushes is not None:
        raise UserError(
            "analysis_ports: the scenario's pushes use the plant's applied-force input; remove them"
        )
    kin0 = balancing.initial_kinematics
    poses0 = initial_desired_poses(kin0)
    handles0 = {"right": poses0["right_hand"], "left": poses0["left_hand"]}
    # The operator is made first (it is added to the Diagram below, where it is wired): a live
    # one samples every step (its sample time is the clock), and the master then reads no sample
    # time (HugMaster's docstring), one call into Python a step fewer.
    operator, meshcat = _make_operator(scenario, handles0, dt, meshcat)
    live = operator is not None and operator.SAMPLES_EVERY_STEP
    master = builder.AddNamedSystem(
        "hug_master", HugMaster(config.master, handles0, dt, operator_samples_every_step=live)
    )
    haptics = builder.AddNamedSystem("haptic_feedback", HapticFeedback(config.haptics))
    integrator = builder.AddNamedSystem(
        "null_space_integrator", NullSpaceIntegrator(config.nullspace, poses0, scenario_limits(scenario), dt)
    )

    kinematics_out = balancing.kinematics.robot_kinematics_output
    builder.Connect(kinematics_out, haptics.GetInputPort("robot_kinematics"))
    builder.Connect(
        balancing.support_polygon.support_polygon_output, haptics.GetInputPort("support_polygon_W")
    )
    builder.Connect(master.GetOutputPort("handle_twists"), haptics.GetInputPort("handle_twists"))
    builder.Connect(
        master.GetOutputPort("coupled_handle_twists"), haptics.GetInputPort("coupled_handle_twists")
    )
    observer = builder.AddNamedSystem(
        "passivity_observer", PassivityObserver(12, dt, config.passivity.observer_tolerance_J)
    )
    builder.Connect(master.GetOutputPort("handle_twists"), observer.port_velocity_input)
    controller = None
    if config.passivity.controller_enabled:
        controller = builder.AddNamedSystem(
            "passivity_controller",
            PassivityController(
                12,
                dt,
                config.passivity.controller_max_damping_N_s_per_m,
                entry_max_damping=np.array(
                    (
                        [config.master.rotational_inertia_kg_m2 / dt] * 3
                        + [config.master.translational_mass_kg / dt] * 3
                    )
                    * 2
                ),
            ),
        )
        rendered = builder.AddNamedSystem("rendered_force", Adder(2, 12))
        builder.Connect(master.GetOutputPort("handle_twists"), controller.port_velocity_input)
        builder.Connect(observer.observed_energy_output, controller.observed_energy_input)
        builder.Connect(haptics.GetOutputPort("feedback_force"), rendered.get_input_port(0))
        builder.Connect(controller.damping_force_output, rendered.get_input_port(1))
        rendered_force_port = rendered.get_output_port()
    else:
        rendered_force_port = haptics.GetOutputPort("feedback_force")
    builder.Connect(rendered_force_port, master.GetInputPort("haptic_force"))
    builder.Connect(kinematics_out, integrator.robot_kinematics_input)
    builder.Connect(balancing.support_polygon.support_polygon_output, integrator.support_polygon_input)
    builder.Connect(haptics.GetOutputPort("hand_velocity_command"), integrator.hand_velocity_command_input)
    builder.Connect(haptics.GetOutputPort("desired_state_velocity"), integrator.desired_state_velocity_input)
    desired_positions = add_desired_positions_selector(builder, integrator)
    builder.Connect(desired_positions, haptics.GetInputPort("desired_positions_W"))
    balancer = balancing.balancer
    builder.Connect(integrator.pose_outputs["com"], balancer.desired_com_pose_input)
    hand_command_offset = pelvis_push = None
    if analysis_ports:
        hand_command_offset = builder.AddNamedSystem("hand_command_offset", HandCommandOffset())
        for name in ("right_hand", "left_hand"):
            builder.Connect(integrator.pose_outputs[name], hand_command_offset.pose_inputs[name])
        builder.Connect(
            hand_command_offset.pose_outputs["right_hand"], balancer.desired_right_hand_pose_input
        )
        builder.Connect(hand_command_offset.pose_outputs["left_hand"], balancer.desired_left_hand_pose_input)
        builder.ExportInput(hand_command_offset.hand_position_offset_input, "hand_position_offset")
        pelvis_push = builder.AddNamedSystem("pelvis_push", PelvisPush(balancing.plant))
        builder.Connect(
            pelvis_push.applied_spatial_forces_output, balancing.plant.get_applied_spatial_force_input_port()
        )
        builder.ExportInput(pelvis_push.pelvis_force_input, "pelvis_force")
    else:
        builder.Connect(integrator.pose_outputs["right_hand"], balancer.desired_right_hand_pose_input)
        builder.Connect(integrator.pose_outputs["left_hand"], balancer.desired_left_hand_pose_input)

    if operator is None:
        builder.ExportInput(master.GetInputPort("operator_force"), "operator_force")
        builder.ConnectInput("operator_force", observer.port_force_input)
        clutch = builder.AddNamedSystem("no_clutch", ConstantVectorSource(np.zeros(2)))
        clock = builder.AddNamedSystem("operator_clock", OperatorClock())
        builder.Connect(clutch.get_output_port(), master.GetInputPort("clutch"))
        builder.Connect(clock.time_output, master.GetInputPort("operator_sample_time"))
    else:
        builder.AddNamedSystem("operator", operator)
        for name in ("handle_positions", "handle_quaternions", "handle_twists"):
            if operator.HasInputPort(name):
                builder.Connect(master.GetOutputPort(name), operator.GetInputPort(name))
        if operator.HasInputPort("haptic_force"):
            # The human feels what the master renders: the cue force, plus the passivity
            # controller's damping when it is on.
            builder.Connect(rendered_force_port, operator.GetInputPort("haptic_force"))
        if operator.HasInputPort("end_effector_positions_W"):
            # The human sees the robot's hands.
            builder.Connect(
                balancing.kinematics.end_effector_positions_output,
                operator.GetInputPort("end_effector_positions_W"),
            )
        for name in ("operator_force", "clutch"):
            builder.Connect(operator.GetOutputPort(name), master.GetInputPort(name))
        if not live:
            builder.Connect(
                operator.GetOutputPort("operator_sample_time"), master.GetInputPort("operator_sample_time")
            )
        builder.Connect(operator.GetOutputPort("operator_force"), observer.port_force_input)
        builder.ExportOutput(operator.GetOutputPort("operator_force"), "operator_force")
    builder.ExportOutput(master.GetOutputPort("handle_twists"), "master_twist")
    builder.ExportOutput(observer.observed_energy_output, "observed_energy")
    builder.ExportOutput(balancing.kinematics.com_position_output, "com_position_W")
    builder.ExportOutput(balancing.kinematics.end_effector_positions_output, "end_effector_positions_W")

    visualizer = None
    if meshcat is not None:
        if balancing.balance_visualizer is not None:
            builder.Connect(
                haptics.GetOutputPort("alpha"), balancing.balance_visualizer.GetInputPort("alpha")
            )
        visualizer = builder.AddNamedSystem("teleop_visualizer", TeleopVisualizer(meshcat))
        builder.Connect(desired_positions, visualizer.desired_positions_input)
        builder.Connect(master.GetOutputPort("handle_positions"), visualizer.handle_positions_input)
        builder.Connect(master.GetOutputPort("handle_quaternions"), visualizer.handle_quaternions_input)
        builder.Connect(haptics.GetOutputPort("feedback_force"), visualizer.feedback_force_input)
    return TeleopSystems(
        balancing,
        master,
        operator,
        haptics,
        integrator,
        visualizer,
        observer,
        rendered_force_port,
        controller,
        hand_command_offset,
        pelvis_push,
    )


def build_teleop_diagram(
    config: Scenario, *, meshcat: Meshcat | None = None, analysis_ports: bool = False
) -> tuple[Diagram, TeleopSystems]:
    """The whole closed loop of the paper's Fig. 2 as one Diagram, from a scenario.

    ``config.teleop.enabled`` is implied (the Diagram is built from a copy with it set; ``config``
    itself is not changed). Every block is a named discrete system with the plant's period, so one
    step of the Diagram is one discrete-time map.
    ``analysis_ports``: export the hand command offset and pelvis force inputs (module docstring).
    """
    config = dataclasses.replace(config, teleop=dataclasses.replace(config.teleop, enabled=True))
    validate_scenario(config)
    builder = DiagramBuilder()
    balancing = add_balancing_systems(builder, config, meshcat=meshcat, scripted_targets=False)
    systems = add_teleop_systems(builder, config, balancing, meshcat=meshcat, analysis_ports=analysis_ports)
    diagram = builder.Build()
    diagram.set_name("teleop_drake")
    return diagram, systems
