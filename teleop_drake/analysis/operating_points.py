"""The loop's analysis Diagram, its transfer paths and its operating points (standing, reaching), linearised by one step of the whole Diagram."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram

from teleop_drake.analysis.frequency_response import (
    frequency_response,
)
from teleop_drake.analysis.linearize import (
    DiscreteLinearModel,
    EquilibriumReport,
    check_equilibrium,
    linearize_one_step,
)
from teleop_drake.builders.scenario import Scenario, load_scenario
from teleop_drake.builders.teleop import TeleopSystems, build_teleop_diagram
from teleop_drake.common.errors import UserError

#: The analysis Diagram's inputs, with their sizes.
ANALYSIS_INPUTS = {"operator_force": 12, "hand_position_offset": 6, "pelvis_force": 3}


#: Finite-difference steps: states (m, rad, m/s, ...) and each input (its units). Smaller steps
#: differentiate the contact solver's convergence noise (1e-7 on the states gave spurious unstable
#: modes and a hand-tracking gain three times the sweep's; 1e-5 and 1e-4 agree within 2 %).
STATE_EPS = 1e-5


INPUT_EPS = {"operator_force": 1e-3, "hand_position_offset": 1e-4, "pelvis_force": 1.0}


@dataclass(frozen=True)
class TransferPath:
    """One input-to-output map of the loop: rows ``output_rows`` of ``output_port`` against entries
    ``input_entries`` of ``input_port``, with the labels of the axes (pairs: input i to output i)."""

    name: str
    input_port: str
    input_entries: tuple[int, ...]
    output_port: str
    output_rows: tuple[int, ...]
    axis_labels: tuple[str, ...]
    input_unit: str
    output_unit: str
    #: The sweep's default amplitude per axis, in input units (small: the loop stays linear).
    sweep_amplitude: float


_ARM_AXES = ("wx", "wy", "wz", "vx", "vy", "vz")


PATHS = {
    "admittance": TransferPath(
        "admittance",
        "operator_force",
        tuple(range(12)),
        "master_twist",
        tuple(range(12)),
        tuple(f"{arm} {axis}" for arm in ("right", "left") for axis in _ARM_AXES),
        "N m, N",
        "rad/s, m/s",
        0.5,
    ),
    "hand_tracking": TransferPath(
        "hand_tracking",
        "hand_position_offset",
        tuple(range(6)),
        "end_effector_positions_W",
        tuple(range(6, 12)),
        tuple(f"{hand} {axis}" for hand in ("right", "left") for axis in "xyz"),
        "m",
        "m",
        0.005,
    ),
    "pelvis_push": TransferPath(
        "pelvis_push",
        "pelvis_force",
        (0, 1, 2),
        "com_position_W",
        (0, 1, 2),
        ("x", "y", "z"),
        "N",
        "m",
        10.0,
    ),
}


#: Which axis of a path the sweep excites by default (translational x: forward).
DEFAULT_SWEEP_AXIS = {"admittance": 3, "hand_tracking": 0, "pelvis_push": 0}


@dataclass
class AnalysisLoop:
    """The analysis Diagram at an operating point, with a Simulator on its context."""

    name: str
    scenario: Scenario
    diagram: Diagram
    systems: TeleopSystems
    simulator: Simulator
    equilibrium: EquilibriumReport | None = None

    @property
    def context(self) -> Context:
        return self.simulator.get_mutable_context()

    def set_inputs(self, **values: ArrayLike) -> None:
        """Fixes the named inputs (the others keep their values)."""
        for name, value in values.items():
            if name not in ANALYSIS_INPUTS:
                raise UserError(f"unknown input port {name!r} (known: {list(ANALYSIS_INPUTS)})")
            self.diagram.GetInputPort(name).FixValue(self.context, np.asarray(value, float))


def make_analysis_loop(scenario: Scenario | str = "analysis", name: str = "loop") -> AnalysisLoop:
    """The analysis Diagram (operator force, hand command offset and pelvis force as inputs, all zero)."""
    scenario = load_scenario(scenario) if isinstance(scenario, str) else scenario
    if scenario.teleop.operator != "external":
        raise UserError(
            f"analysis: the scenario's teleop.operator must be external, got {scenario.teleop.operator!r}"
        )
    if scenario.plant.use_sampled_output_ports:
        raise UserError(
            "analysis: the scenario's plant.use_sampled_output_ports must be false (the plant's step must be a "
            "discrete update to be linearised)"
        )
    diagram, systems = build_teleop_diagram(scenario, analysis_ports=True)
    simulator = Simulator(diagram)
    loop = AnalysisLoop(name, scenario, diagram, systems, simulator)
    loop.set_inputs(**{port: np.zeros(size) for port, size in ANALYSIS_INPUTS.items()})
    simulator.Initialize()
    return loop


def standing_point(scenario: Scenario | str = "analysis", settle_s: float = 0.5) -> AnalysisLoop:
    """The loop standing at its keyframe after ``settle_s`` of settling, checked to be an equilibrium."""
    loop = make_analysis_loop(scenario, "standing")
    loop.simulator.AdvanceTo(settle_s)
    loop.equilibrium = check_equilibrium(
        loop.diagram, loop.context, loop.systems.balancing.plant, time_step_s=loop.scenario.plant.time_step
    )
    return loop


def check_reach(reach_m: float) -> None:
    """UserError unless reach_m is in (0, 0.4] m."""
    if not (isinstance(reach_m, int | float) and math.isfinite(reach_m) and 0 < reach_m <= 0.4):
        raise UserError(f"reach_m must be in (0, 0.4] m, got {reach_m!r}")


def reaching_point(
    scenario: Scenario | str = "analysis",
    reach_m: float = 0.12,
    move_s: float = 3.0,
    settle_s: float = 7.0,
    arm_stiffness_N_per_m: float = 300.0,
    arm_damping_N_s_per_m: float = 40.0,
) -> AnalysisLoop:
    """Both hands moved forward by ``reach_m`` through the master: an operator's spring-damper pulls
    each handle along a smooth-step path for move_s, lets go, and the loop settles for settle_s.
    Checked to be an equilibrium."""
    check_reach(reach_m)
    loop = make_analysis_loop(scenario, "reaching")
    master = loop.systems.master
    positions_port, twists_port = (
        master.GetOutputPort("handle_positions"),
        master.GetOutputPort("handle_twists"),
    )
    master_context = master.GetMyContextFromRoot(loop.context)
    loop.simulator.AdvanceTo(0.3)
    start = np.array(positions_port.Eval(master_context))
    dt = loop.scenario.plant.time_step
    t0 = loop.context.get_time()
    chunk_steps = 5
    chunks = int(math.ceil((move_s + 0.5) / (chunk_steps * dt)))
    for i in range(chunks):
        s = min(i * chunk_steps * dt / move_s, 1.0)
        goal = start + reach_m * s * s * (3 - 2 * s) * np.array([1.0, 0, 0, 1.0, 0, 0])
        p = np.array(positions_port.Eval(master_context))
        v = np.array(twists_port.Eval(master_context)).reshape(2, 6)[:, 3:].ravel()
        f = arm_stiffness_N_per_m * (goal - p) - arm_damping_N_s_per_m * v
        force = np.zeros(12)
        force[3:6], force[9:12] = f[:3], f[3:]
        loop.set_inputs(operator_force=force)
        loop.simulator.AdvanceTo(t0 + (i + 1) * chunk_steps * dt)  # step boundaries, no drift
    t_release = t0 + chunks * chunk_steps * dt
    loop.set_inputs(operator_force=np.zeros(12))
    loop.simulator.AdvanceTo(t_release + round(settle_s / dt) * dt)
    loop.equilibrium = check_equilibrium(
        loop.diagram, loop.context, loop.systems.balancing.plant, time_step_s=dt
    )
    return loop


def linearize_loop(loop: AnalysisLoop) -> tuple[DiscreteLinearModel, float]:
    """(the loop's linear model from all analysis inputs to the outputs of every path, wall time s)."""
    outputs = list(dict.fromkeys(path.output_port for path in PATHS.values()))
    start = time.perf_counter()
    model = linearize_one_step(
        loop.diagram,
        loop.context,
        list(ANALYSIS_INPUTS),
        outputs,
        state_eps=STATE_EPS,
        input_eps=INPUT_EPS,
        time_step_s=loop.scenario.plant.time_step,
    )
    return model, time.perf_counter() - start


def path_response(
    model: DiscreteLinearModel, path: TransferPath, frequencies_hz: ArrayLike, *, pairing: str = "sampled"
) -> np.ndarray:
    """G of one path, (F, len(output_rows), len(input_entries))."""
    if path.input_port not in model.input_slices or path.output_port not in model.output_slices:
        raise UserError(
            f"path {path.name!r}: the model lacks port {path.input_port!r} or {path.output_port!r}"
        )
    u0 = model.input_slices[path.input_port].start
    y0 = model.output_slices[path.output_port].start
    return frequency_response(
        model,
        frequencies_hz,
        [u0 + i for i in path.input_entries],
        [y0 + i for i in path.output_rows],
        pairing=pairing,
    )


def admittance_unstable_modes(
    model: DiscreteLinearModel,
    path: TransferPath | None = None,
    tolerance: float = 1e-6,
    visible: float = 1e-6,
) -> list[dict]:
    """The modes of A outside the unit circle (|lambda| > 1 + tolerance) that the path's input drives
    AND its output sees (relative |w^H B| and |C v| above ``visible``): the ones that make the path's
    map unstable. A positive-real test of a map with such a mode says nothing about passivity."""
    path = PATHS["admittance"] if path is None else path
    u0, y0 = model.input_slices[path.input_port].start, model.output_slices[path.output_port].start
    B = model.B[:, [u0 + i for i in path.input_entries]]
    C = model.C[[y0 + i for i in path.output_rows]]
    eigenvalues, right = np.linalg.eig(model.A)
    left = np.linalg.inv(right)  # rows: left eigenvectors, scaled so that left @ right = I
    out = []
    for k in np.nonzero(np.abs(eigenvalues) > 1 + tolerance)[0]:
        v, w = right[:, k], left[k]
        seen = np.linalg.norm(C @ v) / (np.linalg.norm(v) * max(np.linalg.norm(C), 1e-300))
        driven = np.linalg.norm(w @ B) / (np.linalg.norm(w) * max(np.linalg.norm(B), 1e-300))
        if seen > visible and driven > visible:
            out.append(
                {"magnitude": float(abs(eigenvalues[k])), "seen": float(seen), "driven": float(driven)}
            )
    return out
