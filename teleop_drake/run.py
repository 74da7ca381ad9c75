"""Runs a simulation: live in Meshcat, and written to an output folder.

Every run writes, whatever its ending (finished, fell, non-finite state):

- ``recording.html``: the Meshcat recording as a self-contained page that
  replays offline;
- ``log.npz``: time (s), q, v (plant order, names in ``position_names`` and
  ``velocity_names``), joint torques u (N m, actuator order), the ground's
  force on the robot (N, world), sampled every ``log_period_s``;
- ``run.log``: the run's events in text;
- ``summary.json``: the run's figures.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import LogVectorOutput

from teleop_drake.diagram import DEFAULT_KEYFRAME, DEFAULT_URDF, PlantConfig, add_standing_systems
from teleop_drake.errors import UserError
from teleop_drake.monitors import ContactForceMonitor

#: The pelvis below this height (m) means the robot fell.
FALL_PELVIS_HEIGHT_M = 0.55


@dataclass
class RunOptions:
    """Options of one run.

    Fields:
        duration_s: simulated time, s (> 0).
        output_dir: folder for the recording, log and summary.
        realtime_rate: target real-time rate (1.0: live; 0: as fast as possible).
        meshcat: serve the scene live in Meshcat and record it.
        controller: "stand_in" or "none".
        urdf: the robot's model file.
        keyframe: the initial configuration's file.
        log_period_s: sampling period of log.npz, s.
        stop_on_fall: end the run when the robot falls.
    """

    duration_s: float = 5.0
    output_dir: str = "output/stand"
    realtime_rate: float = 1.0
    meshcat: bool = True
    controller: str = "stand_in"
    urdf: str = str(DEFAULT_URDF)
    keyframe: str = str(DEFAULT_KEYFRAME)
    log_period_s: float = 0.01
    stop_on_fall: bool = True
    plant: PlantConfig = field(default_factory=PlantConfig)


@dataclass
class RunResult:
    output_dir: Path
    summary: dict


def check_options(options: RunOptions) -> None:
    """Raises UserError naming the field and value of a bad option."""
    d = options.duration_s
    if not isinstance(d, (int, float)) or isinstance(d, bool) or not math.isfinite(d) or d <= 0:
        raise UserError(f"duration_s must be a positive number of seconds, got {d!r}")
    if not options.realtime_rate >= 0 or not math.isfinite(options.realtime_rate):
        raise UserError(f"realtime_rate must be >= 0, got {options.realtime_rate!r}")
    if not options.log_period_s > 0:
        raise UserError(f"log_period_s must be positive, got {options.log_period_s!r}")
    if options.controller not in ("stand_in", "none"):
        raise UserError(f"controller must be 'stand_in' or 'none', got {options.controller!r}")


def prepare_output_dir(path: Path | str) -> Path:
    """Creates the output folder and checks that it can be written."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise UserError(f"output folder cannot be written: {path} ({e.strerror or e})") from None
    return path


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


def run_standing(options: RunOptions, *, echo: bool = True) -> RunResult:
    """Simulates the robot standing; see the module docstring for what is written."""
    check_options(options)
    output_dir = prepare_output_dir(options.output_dir)
    events = _Events(echo)

    meshcat = None
    if options.meshcat:
        meshcat = Meshcat()
        meshcat.SetCameraPose(
            camera_in_world=np.array([1.5, -1.7, 1.35]), target_in_world=np.array([0.1, 0.0, 0.8])
        )
        print(f"Meshcat: {meshcat.web_url()}", flush=True)

    builder = DiagramBuilder()
    systems = add_standing_systems(
        builder,
        controller=options.controller,
        plant_config=options.plant,
        urdf=options.urdf,
        keyframe=options.keyframe,
        meshcat=meshcat,
    )
    plant = systems.plant
    force_monitor = builder.AddNamedSystem("contact_force_monitor", ContactForceMonitor(plant))
    builder.Connect(plant.get_contact_results_output_port(), force_monitor.contact_results_input)
    state_log = LogVectorOutput(plant.get_state_output_port(), builder, options.log_period_s)
    torque_log = LogVectorOutput(plant.get_net_actuation_output_port(), builder, options.log_period_s)
    force_log = LogVectorOutput(force_monitor.contact_force_output, builder, options.log_period_s)
    diagram = builder.Build()
    diagram.set_name("teleop_drake_standing")

    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(options.realtime_rate)
    root = simulator.get_mutable_context()
    plant_context = plant.GetMyContextFromRoot(root)
    pelvis = plant.GetBodyByName("pelvis")
    p_WP0 = plant.EvalBodyPoseInWorld(plant_context, pelvis).translation().copy()
    weight_N = plant.CalcTotalMass(plant_context) * 9.81

    ending = {"reason": "finished", "time_s": None}

    def monitor(context):
        x = plant.GetPositionsAndVelocities(plant_context)
        if not np.all(np.isfinite(x)):
            ending.update(reason="non_finite_state", time_s=context.get_time())
            return EventStatus.ReachedTermination(diagram, "the robot's state is not finite")
        if options.stop_on_fall and x[6] < FALL_PELVIS_HEIGHT_M:
            ending.update(reason="fell", time_s=context.get_time())
            return EventStatus.ReachedTermination(diagram, "the robot fell")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    if systems.visualizer is not None:
        systems.visualizer.StartRecording(set_transforms_while_recording=True)
    events(0.0, f"start: controller={options.controller}, duration {options.duration_s} s")
    simulator.Initialize()
    wall_start = time.perf_counter()
    try:
        simulator.AdvanceTo(options.duration_s)
    except RuntimeError as e:
        # A solver failure (for example on a non-finite state) ends the run; the
        # logs up to here are still written.
        ending.update(reason="simulation_error", time_s=root.get_time(), message=str(e).splitlines()[0])
    wall = time.perf_counter() - wall_start
    t_end = root.get_time()
    if ending["reason"] != "finished":
        events(t_end, f"stopped: {ending['reason']} {ending.get('message', '')}".rstrip())
    else:
        events(t_end, "finished")

    # Write everything, whatever the ending.
    state = state_log.FindLog(root)
    torque = torque_log.FindLog(root)
    force = force_log.FindLog(root)
    np.savez_compressed(
        output_dir / "log.npz",
        time_s=state.sample_times(),
        q=state.data()[: plant.num_positions()].T,
        v=state.data()[plant.num_positions() :].T,
        position_names=np.array(plant.GetPositionNames(add_model_instance_prefix=False)),
        velocity_names=np.array(plant.GetVelocityNames(add_model_instance_prefix=False)),
        joint_torques_Nm=torque.data().T,
        contact_force_on_robot_W_N=force.data().T,
    )
    p_WP = plant.EvalBodyPoseInWorld(plant_context, pelvis).translation()
    f_W = force.data()[:, -1] if force.num_samples() else np.full(3, np.nan)
    summary = {
        "controller": options.controller,
        "duration_s": options.duration_s,
        "simulated_s": t_end,
        "ending": ending["reason"],
        "fell": ending["reason"] == "fell",
        "stopped_time_s": ending["time_s"],
        "pelvis_drift_m": float(np.linalg.norm(p_WP - p_WP0)) if np.all(np.isfinite(p_WP)) else None,
        "normal_force_sum_N": float(f_W[2]) if np.isfinite(f_W[2]) else None,
        "weight_N": weight_N,
        "normal_force_sum_error_rel": float(abs(f_W[2] - weight_N) / weight_N)
        if np.isfinite(f_W[2])
        else None,
        "real_time_factor": t_end / wall if wall > 0 else None,
        "options": {k: v for k, v in asdict(options).items()},
    }
    (output_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (output_dir / "run.log").write_text("\n".join(events.lines) + "\n")
    if systems.visualizer is not None:
        systems.visualizer.StopRecording()
        systems.visualizer.PublishRecording()
        (output_dir / "recording.html").write_text(meshcat.StaticHtml())
    print(f"wrote {output_dir}/ (recording.html, log.npz, run.log, summary.json)", flush=True)
    return RunResult(output_dir, summary)
