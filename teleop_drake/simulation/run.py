"""Runs a scenario: live in Meshcat, and written to an output folder.

Every run writes, whatever its ending (finished, fell, non-finite state):

- ``recording.html``: the Meshcat recording as a self-contained page that
  replays offline (when Meshcat is on);
- ``log.npz``: arrays sampled every ``log_period_s`` (see :data:`LOG_FIELDS`);
- ``run.log``: the run's events in text;
- ``summary.json``: the run's figures (see :func:`summarize`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import LogVectorOutput

from teleop_drake.blocks.contact_force_monitor import ContactForceMonitor
from teleop_drake.builders.balancing import add_balancing_systems
from teleop_drake.builders.scenario import Scenario, scenario_to_dict, validate_scenario
from teleop_drake.common.errors import UserError
from teleop_drake.common.files import prepare_output_dir
from teleop_drake.common.meshcat_lifetime import new_meshcat
from teleop_drake.maths.kernels import edge_margin_kernel
from teleop_drake.maths.kernels import warm_up as warm_up_kernels
from teleop_drake.maths.polygon import signed_distance_to_edges
from teleop_drake.maths.wrench_distribution import constraint_violation
from teleop_drake.simulation.view import frame_camera
from teleop_drake.simulation.warm_up import warm_up_step

#: The pelvis below this height (m) means the robot fell (a fixed floor, for runs that do not
#: know their keyframe: the passivity analysis).
FALL_PELVIS_HEIGHT_M = 0.55
#: The pelvis this far (m) below its initial (keyframe) height means the robot fell: a knee
#: bent to its limit drops it by about 0.2 m (knee 0.7 -> 1.3 rad on 0.45 m shanks and thighs),
#: so 0.3 m is past anything a standing robot does.
FALL_PELVIS_DROP_M = 0.3
#: A foot that should carry load whose ground force stays below this (N) ...
LOST_CONTACT_FORCE_N = 5.0
#: ... for longer than this (s) has lost contact (a 50 ms flicker of a corner is not a step).
LOST_CONTACT_DURATION_S = 0.05
#: Contact forces build up over the first steps: contact is judged from this time on (s).
CONTACT_SETTLING_S = 0.05


class BalanceEvents:
    """The three ways a standing run loses its balance, each with the first time it happened.

    - lost_balance: the CoM's ground projection left the support polygon;
    - contact_lost: a foot (both should carry load in a double stance) carried less than
      LOST_CONTACT_FORCE_N for more than LOST_CONTACT_DURATION_S;
    - fell: the pelvis dropped more than FALL_PELVIS_DROP_M below its initial height.

    :meth:`observe` is called every step and returns the events that happen for the first time.
    """

    NAMES = ("lost_balance", "contact_lost", "fell")

    def __init__(self, initial_pelvis_height_m: float):
        self.fall_height_m = initial_pelvis_height_m - FALL_PELVIS_DROP_M
        self.first_time_s: dict[str, float | None] = dict.fromkeys(self.NAMES)
        self._low_since_s = [None, None]  # per foot, when its force went below the threshold

    def observe(
        self,
        t: float,
        *,
        pelvis_height_m: float,
        foot_normal_forces_N: np.ndarray,
        com_xy_m: np.ndarray,
        polygon_W: np.ndarray,
    ) -> list[tuple[str, str]]:
        """(name, message) of each event first seen at time t (s)."""
        new = []
        first = self.first_time_s
        if first["fell"] is None and pelvis_height_m < self.fall_height_m:
            new.append(
                ("fell", f"the pelvis is at {pelvis_height_m:.3f} m, below {self.fall_height_m:.3f} m")
            )
        if t >= CONTACT_SETTLING_S and first["contact_lost"] is None:
            for k, side in enumerate(("right", "left")):
                force = float(foot_normal_forces_N[k])
                if force >= LOST_CONTACT_FORCE_N:
                    self._low_since_s[k] = None
                    continue
                if self._low_since_s[k] is None:
                    self._low_since_s[k] = t
                if t - self._low_since_s[k] > LOST_CONTACT_DURATION_S:
                    new.append(
                        (
                            "contact_lost",
                            f"the {side} foot carried under {LOST_CONTACT_FORCE_N:.0f} N for "
                            f"{1000 * (t - self._low_since_s[k]):.0f} ms (now {force:.1f} N)",
                        )
                    )
                    break
        if first["lost_balance"] is None and len(polygon_W) >= 3:
            margin, ok = edge_margin_kernel(
                float(com_xy_m[0]), float(com_xy_m[1]), np.asarray(polygon_W, float)
            )
            if not ok:
                margin = float(signed_distance_to_edges(polygon_W, com_xy_m).min())
            if margin < 0.0:
                new.append(
                    (
                        "lost_balance",
                        f"the CoM's ground projection left the support polygon by {-1000 * margin:.1f} mm "
                        f"at x = {com_xy_m[0]:.3f} m",
                    )
                )
        for name, _ in new:
            first[name] = t
        return new


#: What log.npz holds (each sampled every log_period_s; time first).
LOG_FIELDS = {
    "time_s": "sample times, s",
    "q": "plant positions (names in position_names): quaternion, pelvis position (m), joint angles (rad)",
    "v": "plant velocities (names in velocity_names), rad/s and m/s",
    "joint_torques_Nm": "actuation applied to the 25 joints, actuator order, N m",
    "contact_force_on_robot_W_N": "the ground's total force on the robot, world, N",
    "foot_normal_forces_N": "the ground's vertical force on the right and left foot, N",
    "com_position_W_m": "p_WCm, m",
    "end_effector_positions_W_m": "right sole, left sole, right hand, left hand positions, world, m",
    "support_polygon_vertices_W_m": "support polygon vertices (x0, y0, x1, y1, ...), NaN-padded, m",
    "desired_positions_W_m": "desired CoM, right hand, left hand positions in use, world, m (balancer)",
    "foot_wrenches_S": "QP foot wrenches [tau; f] right then left, sole frames, N m and N (balancer)",
    "wrench_residual": "unmet part of the CoM wrench equality, [tau; f], N m and N (balancer)",
    "qp_status": "QP (status 0 = solved, iterations, solve time in us) (balancer)",
    "torque_saturation": "number of joints at their torque limit (balancer)",
    "demand_limited": "1 where a limit changed the desired CoM, right hand, left hand pose (balancer)",
    "hand_wrench_scale": "the share of the hands' compliance wrenches the feet carry, in [0, 1] (balancer)",
    "command_limited": "1 where the integrator limited the desired CoM, right, left hand pose, the hand speeds (teleop)",
    "alpha": "the constraint activation alpha in [0, 1] (teleop)",
    "balance_potential": "H_b (teleop)",
    "workspace_potential": "H_d, both hands (teleop)",
    "feedback_force": "F_m per arm [tau; f], master frame, N m and N (teleop)",
    "guidance_direction": "v_tilde per hand [w; v], world (teleop)",
    "hand_velocity_command": "v_h per hand after scaling [w; v], world, rad/s and m/s (teleop)",
    "master_twist": "the master handles' twists [w; v] per arm, rad/s and m/s (teleop)",
    "master_positions_m": "the master handles' positions, m (teleop)",
    "operator_force": "F_h per arm [tau; f], N m and N (teleop)",
    "clutch": "1 = clutched, right and left (teleop)",
    "operator_fault": "0 none, 1 non-finite operator force, 2 pose jump, 3 timeout (teleop)",
    "com_velocity_command": "v_c of eq. (19) [w; v] (teleop)",
    "observed_energy_J": "the passivity observer's E on the operator port (F_h, v_m), J (teleop)",
    "passivity_damping_force": "the passivity controller's force per arm [tau; f], N m and N (when enabled)",
}


_OUTPUT_FILES = {
    "recording.html",
    "log.npz",
    "run.log",
    "summary.json",
    "operator_log.npz",
    "fig_timeseries.png",
    "fig_sagittal.png",
}


@dataclass
class RunOptions:
    """How to run a scenario.

    Fields:
        output_dir: folder for the recording, log and summary.
        realtime_rate: target real-time rate (1.0: live; 0: as fast as possible).
        meshcat: serve the scene live in Meshcat and record it.
        log_period_s: sampling period of log.npz, s.
        duration_s: overrides the scenario's duration when set (> 0).
        progress: show a progress bar on stderr once a run takes more than 2 s of wall time.
    """

    output_dir: str = "output/stand"
    realtime_rate: float = 1.0
    meshcat: bool = True
    log_period_s: float = 0.01
    duration_s: float | None = None
    progress: bool = False


@dataclass
class RunResult:
    output_dir: Path
    summary: dict
    #: The Meshcat the run drew in (None without Meshcat): its scene and recording stay, so a
    #: caller can move the camera (SetCameraPose) and save another StaticHtml.
    meshcat: Meshcat | None = None


def check_options(options: RunOptions) -> None:
    """Raises UserError naming the field and value of a bad option."""
    d = options.duration_s
    if d is not None and (
        isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or d <= 0
    ):
        raise UserError(f"duration_s must be a positive number of seconds, got {d!r}")
    if not (math.isfinite(options.realtime_rate) and options.realtime_rate >= 0):
        raise UserError(f"realtime_rate must be >= 0, got {options.realtime_rate!r}")
    if not options.log_period_s > 0:
        raise UserError(f"log_period_s must be positive, got {options.log_period_s!r}")


#: ``teleop-drake run``'s exit codes, by what the run showed (the first that applies).
EXIT_SIMULATION_FAILED = 1  # the state turned non-finite, or the simulation raised
EXIT_USER_ERROR = 2  # a bad file, field or value (nothing ran)
EXIT_FELL = 3  # the pelvis dropped below the fall height
EXIT_LOST_BALANCE = 4  # the CoM left the support polygon or a foot lost contact, without a fall
EXIT_OPERATOR_FAULT = 5  # the master stopped on an operator fault (on_operator_fault: stop)


def exit_code(summary: dict) -> int:
    """The exit code of a run from its summary: 0 when it finished balanced, else EXIT_*."""
    if summary["ending"] in ("non_finite_state", "simulation_error"):
        return EXIT_SIMULATION_FAILED
    if summary.get("fell"):
        return EXIT_FELL
    if summary.get("lost_balance") or summary.get("contact_lost"):
        return EXIT_LOST_BALANCE
    if summary["ending"] == "operator_fault":
        return EXIT_OPERATOR_FAULT
    return 0


class _Progress:
    """Progress on stderr, once a run has taken more than ``after_s`` of wall time: on a terminal a
    live one-line bar (redrawn every 0.25 s); otherwise (a file, a pipe, a CI log) a plain line
    every ``line_period_s`` of wall time, so that a log holds a few lines, not thousands of
    carriage-return updates."""

    def __init__(
        self,
        duration_s: float,
        enabled: bool,
        after_s: float = 2.0,
        width: int = 30,
        stream=None,
        line_period_s: float = 5.0,
    ):
        self.duration_s, self.enabled, self.after_s, self.width = duration_s, enabled, after_s, width
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.live = bool(isatty and isatty())
        self.period_s = 0.25 if self.live else line_period_s
        self.start = time.perf_counter()
        self.last = 0.0
        self.shown = False

    def __call__(self, t: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter() - self.start
        if now < self.after_s or (self.shown and now - self.last < self.period_s):
            return
        self.last, self.shown = now, True
        fraction = min(t / self.duration_s, 1.0)
        figures = f"{100 * fraction:5.1f}%  t = {t:6.2f} / {self.duration_s:g} s  ({t / now:4.2f}x real time)"
        if self.live:
            filled = int(round(fraction * self.width))
            bar = "#" * filled + "-" * (self.width - filled)
            print(f"\r[{bar}] {figures}", end="", file=self.stream, flush=True)
        else:
            print(f"progress: {figures}", file=self.stream, flush=True)

    def close(self) -> None:
        if self.shown and self.live:
            print(file=self.stream, flush=True)


class _Events:
    """The run's text log, kept in memory and written at the end."""

    def __init__(self, echo: bool):
        self.lines: list[str] = []
        self.echo = echo

    def __call__(self, t: float, message: str) -> None:
        line = f"[t={t:8.3f} s] {message}"
        self.lines.append(line)
        if self.echo:
            print(line, file=sys.stderr)


def summarize(
    scenario: Scenario,
    systems,
    arrays: dict,
    ending: dict,
    wall_s: float,
    t_end: float,
    balance: BalanceEvents | None = None,
) -> dict:
    """The run's figures.

    com_error_max_m: the largest distance between the CoM and its desired position
    (balancer runs). normal_force_sum_error_rel: |sum of normal forces - m g| / m g
    at the end. qp_constraint_violation_max: the largest violation of the QP's
    inequalities by a logged solution, relative to m g. qp_solve_us_median.
    ending: why the run ended: "finished" (it ran its duration), or the event that stopped
    it ("lost_balance", "contact_lost", "fell", "non_finite_state", "simulation_error",
    "operator_fault"). lost_balance, contact_lost, fell (with their *_time_s, the first
    time, s): see :class:`BalanceEvents`; each is told whether or not it stopped the run.
    balanced: none of the three happened. demand_limited (with its first time and the fraction
    of samples): a limit of teleop_drake.maths.command_limits changed a desired pose (a demand the robot
    could not meet was limited, not obeyed). hand_wrench_scale_min: the least share of the hands'
    wrenches the feet carried.
    """
    weight = systems.weight_N
    force = arrays["contact_force_on_robot_W_N"]
    fz_end = float(force[-1, 2]) if len(force) else float("nan")
    summary = {
        "scenario": scenario.name,
        "controller": scenario.controller,
        "duration_s": scenario.duration_s,
        "simulated_s": t_end,
        "ending": ending["reason"],
        "stopped_time_s": ending["time_s"],
        "weight_N": weight,
        "normal_force_sum_N": fz_end if math.isfinite(fz_end) else None,
        "normal_force_sum_error_rel": abs(fz_end - weight) / weight if math.isfinite(fz_end) else None,
        "real_time_factor": t_end / wall_s if wall_s > 0 else None,
    }
    times = balance.first_time_s if balance is not None else dict.fromkeys(BalanceEvents.NAMES)
    for name in BalanceEvents.NAMES:
        summary[name] = times[name] is not None
        summary[f"{name}_time_s"] = times[name]
    summary["balanced"] = not any(summary[name] for name in BalanceEvents.NAMES)
    if "desired_positions_W_m" in arrays and len(arrays["time_s"]):
        com = arrays["com_position_W_m"]
        desired = arrays["desired_positions_W_m"][:, :3]
        error = np.linalg.norm(com - desired, axis=1)
        summary["com_error_max_m"] = float(np.nanmax(error))
        summary["com_error_final_m"] = float(error[-1])
        wrenches = arrays["foot_wrenches_S"]
        cfg = scenario.balancer
        violation = max(
            (
                constraint_violation(
                    F, systems.cops, cfg.f_min_N, cfg.friction_coefficient, cfg.torsional_friction_m
                )
                for F in wrenches
            ),
            default=0.0,
        )
        summary["qp_constraint_violation_max"] = violation / weight
        solve_us = arrays["qp_status"][:, 2]
        summary["qp_solve_us_median"] = float(np.median(solve_us))
        summary["qp_solve_us_p99"] = float(np.percentile(solve_us, 99))
        summary["qp_failures"] = int(np.count_nonzero(arrays["qp_status"][:, 0]))
        summary["wrench_residual_max"] = float(np.abs(arrays["wrench_residual"]).max())
        # Demands the robot could not meet, limited instead of obeyed (teleop_drake.maths.command_limits).
        limited = arrays["demand_limited"].max(axis=1) > 0
        if "command_limited" in arrays:
            limited |= arrays["command_limited"][:, :3].max(axis=1) > 0
        summary["demand_limited"] = bool(limited.any())
        summary["demand_limited_time_s"] = (
            float(arrays["time_s"][limited.argmax()]) if limited.any() else None
        )
        summary["demand_limited_fraction"] = float(limited.mean()) if len(limited) else 0.0
        summary["hand_wrench_scale_min"] = float(arrays["hand_wrench_scale"].min())
        settled = arrays["time_s"] >= 0.05  # contact forces build up over the first steps
        summary["min_foot_normal_force_N"] = float(
            np.min(arrays["foot_normal_forces_N"][settled], initial=np.inf)
        )
    if "alpha" in arrays and len(arrays["time_s"]):
        summary["alpha_max"] = float(arrays["alpha"].max())
        summary["peak_cue_force_N"] = float(
            max(
                np.linalg.norm(arrays["feedback_force"][:, 3:6], axis=1).max(),
                np.linalg.norm(arrays["feedback_force"][:, 9:12], axis=1).max(),
            )
        )
        summary["operator_faults"] = int(np.count_nonzero(np.diff(arrays["operator_fault"][:, 0]) > 0))
    return summary


def run_scenario(scenario: Scenario, options: RunOptions, *, echo: bool = True) -> RunResult:
    """Simulates a scenario; see the module docstring for what is written. ``options.duration_s``
    overrides the scenario's duration in a copy: ``scenario`` itself is not changed."""
    check_options(options)
    if options.duration_s is not None:
        scenario = dataclasses.replace(scenario, duration_s=float(options.duration_s))
    validate_scenario(scenario)
    output_dir = prepare_output_dir(options.output_dir)
    events = _Events(echo)
    # The compiled kernels, compiled or loaded from numba's cache now: not in the first steps,
    # where a compile would stall a run paced at real time.
    warm_up_kernels()

    meshcat = None
    if options.meshcat:
        meshcat = new_meshcat()
        print(f"Meshcat: {meshcat.web_url()}", flush=True)

    builder = DiagramBuilder()
    teleop = None
    if scenario.teleop.enabled:
        from teleop_drake.builders.teleop import add_teleop_systems

        systems = add_balancing_systems(builder, scenario, meshcat=meshcat, scripted_targets=False)
        teleop = add_teleop_systems(builder, scenario, systems, meshcat=meshcat)
    else:
        systems = add_balancing_systems(builder, scenario, meshcat=meshcat)
    plant = systems.plant
    force_monitor = builder.AddNamedSystem("contact_force_monitor", ContactForceMonitor(plant))
    builder.Connect(plant.get_contact_results_output_port(), force_monitor.contact_results_input)
    period = options.log_period_s
    operator_loggers: dict = {}
    loggers = {
        "state": LogVectorOutput(plant.get_state_output_port(), builder, period),
        "joint_torques_Nm": LogVectorOutput(plant.get_net_actuation_output_port(), builder, period),
        "contact_force_on_robot_W_N": LogVectorOutput(force_monitor.contact_force_output, builder, period),
        "foot_normal_forces_N": LogVectorOutput(force_monitor.foot_normal_forces_output, builder, period),
        "com_position_W_m": LogVectorOutput(systems.kinematics.com_position_output, builder, period),
        "end_effector_positions_W_m": LogVectorOutput(
            systems.kinematics.end_effector_positions_output, builder, period
        ),
        "support_polygon_vertices_W_m": LogVectorOutput(
            systems.support_polygon.support_polygon_vertices_output, builder, period
        ),
    }
    if teleop is not None:
        h, m = teleop.haptics, teleop.master
        for name in (
            "alpha",
            "balance_potential",
            "workspace_potential",
            "feedback_force",
            "guidance_direction",
            "hand_velocity_command",
        ):
            loggers[name] = LogVectorOutput(h.GetOutputPort(name), builder, period)
        loggers["master_twist"] = LogVectorOutput(m.GetOutputPort("handle_twists"), builder, period)
        loggers["master_positions_m"] = LogVectorOutput(m.GetOutputPort("handle_positions"), builder, period)
        loggers["operator_fault"] = LogVectorOutput(m.GetOutputPort("operator_fault"), builder, period)
        loggers["command_limited"] = LogVectorOutput(teleop.integrator.demand_limited_output, builder, period)
        loggers["com_velocity_command"] = LogVectorOutput(
            teleop.integrator.com_velocity_command_output, builder, period
        )
        loggers["observed_energy_J"] = LogVectorOutput(
            teleop.passivity_observer.observed_energy_output, builder, period
        )
        if teleop.passivity_controller is not None:
            loggers["passivity_damping_force"] = LogVectorOutput(
                teleop.passivity_controller.damping_force_output, builder, period
            )

        if teleop.operator is not None:
            # operator_log.npz at every step, whatever log_period_s: replaying it is then exact.
            step = scenario.plant.time_step
            operator_loggers = {
                "operator_force": LogVectorOutput(
                    teleop.operator.GetOutputPort("operator_force"), builder, step
                ),
                "clutch": LogVectorOutput(teleop.operator.GetOutputPort("clutch"), builder, step),
            }
            loggers["operator_force"] = LogVectorOutput(
                teleop.operator.GetOutputPort("operator_force"), builder, period
            )
            loggers["clutch"] = LogVectorOutput(teleop.operator.GetOutputPort("clutch"), builder, period)
    if systems.balancer is not None:
        b = systems.balancer
        loggers.update(
            {
                "desired_positions_W_m": LogVectorOutput(b.desired_positions_output, builder, period),
                "foot_wrenches_S": LogVectorOutput(b.foot_wrenches_output, builder, period),
                "wrench_residual": LogVectorOutput(b.wrench_residual_output, builder, period),
                "qp_status": LogVectorOutput(b.qp_status_output, builder, period),
                "torque_saturation": LogVectorOutput(b.torque_saturation_output, builder, period),
                "demand_limited": LogVectorOutput(b.demand_limited_output, builder, period),
                "hand_wrench_scale": LogVectorOutput(b.hand_wrench_scale_output, builder, period),
            }
        )
    diagram = builder.Build()
    diagram.set_name(f"teleop_drake_{scenario.name}")

    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(options.realtime_rate)
    root = simulator.get_mutable_context()
    if teleop is not None and teleop.operator is None:
        diagram.GetInputPort("operator_force").FixValue(root, np.zeros(12))
    plant_context = plant.GetMyContextFromRoot(root)
    ending: dict = {"reason": "finished", "time_s": None}
    progress = _Progress(scenario.duration_s, enabled=options.progress)
    polygon_port = systems.support_polygon.support_polygon_output
    polygon_context = systems.support_polygon.GetMyContextFromRoot(root)
    com_port = systems.kinematics.com_position_output
    kinematics_context = systems.kinematics.GetMyContextFromRoot(root)
    feet_port = force_monitor.foot_normal_forces_output
    force_context = force_monitor.GetMyContextFromRoot(root)

    if meshcat is not None:
        frame_camera(
            meshcat,
            polygon_W=polygon_port.Eval(polygon_context),
            end_effector_positions_W=systems.kinematics.end_effector_positions_output.Eval(
                kinematics_context
            ),
            p_WCm=com_port.Eval(kinematics_context),
            reaching=teleop is not None,
        )
    pelvis_height0 = float(plant.GetPositions(plant_context)[6])
    balance = BalanceEvents(pelvis_height0)

    # Every step (checks at the log's instants were tried and reverted: under a sideways push a
    # foot's force chatters in bursts of 1 to 5 ms, and 10 ms apart the recoveries were missed).
    def monitor(context):
        t = context.get_time()
        progress(t)
        x = plant.GetPositionsAndVelocities(plant_context)
        if not math.isfinite(float(x.sum())):
            ending.update(reason="non_finite_state", time_s=t)
            return EventStatus.ReachedTermination(diagram, "the robot's state is not finite")
        for name, message in balance.observe(
            t,
            pelvis_height_m=float(x[6]),
            foot_normal_forces_N=feet_port.Eval(force_context),
            com_xy_m=com_port.Eval(kinematics_context)[:2],
            polygon_W=polygon_port.Eval(polygon_context),
        ):
            events(t, f"{name.replace('_', ' ')}: {message}")
            if (name == "fell" and scenario.stop_on_fall) or (
                name in ("lost_balance", "contact_lost") and scenario.stop_on_lost_balance
            ):
                ending.update(reason=name, time_s=t, message=message)
                return EventStatus.ReachedTermination(diagram, message)
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    if systems.visualizer is not None:
        systems.visualizer.StartRecording(set_transforms_while_recording=True)
    events(0.0, f"start: scenario {scenario.name}, controller {scenario.controller}, {scenario.duration_s} s")
    fault_state = {"code": 0}
    if teleop is not None:
        master_context = teleop.master.GetMyContextFromRoot(root)
        fault_port = teleop.master.GetOutputPort("operator_fault")
        fault_names = {1: "non-finite operator force", 2: "pose jump", 3: "operator timeout"}

        def teleop_monitor(context, base=monitor):
            code = int(fault_port.Eval(master_context)[0])
            if code != fault_state["code"]:
                if code:
                    events(
                        context.get_time(),
                        f"operator fault {code} ({fault_names.get(code, '?')}): hands hold their pose",
                    )
                else:
                    events(context.get_time(), "operator fault cleared")
                fault_state["code"] = code
                if code and scenario.teleop.master.on_operator_fault == "stop":
                    ending.update(reason="operator_fault", time_s=context.get_time())
                    return EventStatus.ReachedTermination(diagram, "operator fault")
            return base(context)

        simulator.set_monitor(teleop_monitor)
    warm_up_step(diagram, root)
    wall_start = time.perf_counter()
    try:
        simulator.Initialize()
        simulator.AdvanceTo(scenario.duration_s)
    except RuntimeError as e:
        # A failure inside the simulation (for example on a non-finite state) ends
        # the run; the logs up to here are still written.
        ending.update(
            reason="simulation_error", time_s=root.get_time(), message=str(e).strip().splitlines()[0]
        )
    wall = time.perf_counter() - wall_start
    progress.close()
    t_end = root.get_time()
    events(
        t_end,
        "finished"
        if ending["reason"] == "finished"
        else f"stopped: {ending['reason']}: {ending.get('message', '')}".rstrip(": "),
    )

    # Write everything, whatever the ending.
    arrays: dict[str, np.ndarray] = {}
    state = loggers.pop("state").FindLog(root)
    nq = plant.num_positions()
    arrays["time_s"] = state.sample_times()
    arrays["q"] = state.data()[:nq].T
    arrays["v"] = state.data()[nq:].T
    for name, logger in loggers.items():
        arrays[name] = logger.FindLog(root).data().T
    np.savez_compressed(
        output_dir / "log.npz",
        position_names=np.array(plant.GetPositionNames(add_model_instance_prefix=False)),
        velocity_names=np.array(plant.GetVelocityNames(add_model_instance_prefix=False)),
        **arrays,
    )
    if operator_loggers:
        force_log = operator_loggers["operator_force"].FindLog(root)
        np.savez_compressed(
            output_dir / "operator_log.npz",
            time_s=force_log.sample_times(),
            operator_force=force_log.data().T,
            clutch=operator_loggers["clutch"].FindLog(root).data().T,
        )
    summary = summarize(scenario, systems, arrays, ending, wall, t_end, balance)
    if teleop is not None and len(arrays["time_s"]) > 1:
        from teleop_drake.simulation.teleop_metrics import experiment_metrics, write_figures

        summary.update(experiment_metrics(arrays, summary.get("lost_balance_time_s")))
        try:
            write_figures(arrays, output_dir, scenario.name, scenario.teleop.haptics.max_force_N)
        except Exception as e:  # a figure must not cost the run its log
            events(t_end, f"figures not written: {type(e).__name__}: {e}")
    if summary.get("demand_limited"):
        events(
            summary["demand_limited_time_s"],
            f"demand limited: a desired pose the robot could not meet was limited "
            f"({100 * summary['demand_limited_fraction']:.0f} % of the run)",
        )
    summary["scenario_config"] = scenario_to_dict(scenario)
    (output_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    (output_dir / "run.log").write_text("\n".join(events.lines) + "\n")
    if systems.visualizer is not None:
        systems.visualizer.StopRecording()
        systems.visualizer.PublishRecording()
        (output_dir / "recording.html").write_text(meshcat.StaticHtml())
    written = sorted(p.name for p in output_dir.iterdir() if p.name in _OUTPUT_FILES)
    print(f"wrote {output_dir}/ ({', '.join(written)})", flush=True)
    return RunResult(output_dir, summary, meshcat)
