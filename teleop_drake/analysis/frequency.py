"""Frequency response of the closed teleoperation loop: linearised Bode plots, checked by sine sweeps.

The loop (scenario ``analysis``: experiment III's settings, the operator's force an input) is
linearised at an operating point by finite differences of one 1 ms step of the whole Diagram
(teleop_drake.analysis.linearize), giving the discrete-time model

    x_k+1 = A x_k + B u_k,   y_k = C x_k + D u_k,   G(z) = C (zI - A)^-1 B + D,

and its frequency response G(e^{j w dt}) is compared with an empirical sine sweep of the
nonlinear simulation. Three transfer paths (world frame; right arm then left arm):

- ``admittance``: operator force F_h (12, [tau; f] per arm, N m and N) to master handle twist
  v_m (12, [w; v], rad/s and m/s): what the operator feels, per axis and as the 12 x 12 map;
- ``hand_tracking``: hand command offset (6, m, added to the desired hand positions) to the
  robot's hand positions (6, m): the balancer's tracking bandwidth;
- ``pelvis_push``: a force at the pelvis (3, N) to the CoM position p_WCm (3, m).

Operating points: ``standing`` (the keyframe, settled) and ``reaching`` (both hands moved
forward through the master by an operator, released, settled). A point that is not an
equilibrium (the robot moving or falling) is refused (linearize.check_equilibrium).
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram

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


# ----------------------------------------------------------------------------------------------
# Pure functions.


def check_frequencies(
    frequencies_hz: ArrayLike, time_step_s: float, field_name: str = "frequencies_hz"
) -> np.ndarray:
    """The frequencies as an array; UserError naming ``field_name`` when the range is empty, not
    finite, not positive or not below the Nyquist frequency 1 / (2 time_step_s)."""
    f = np.atleast_1d(np.asarray(frequencies_hz, float)).ravel()
    nyquist = 0.5 / time_step_s
    if f.size == 0:
        raise UserError(f"{field_name}: the frequency range is empty")
    if not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise UserError(f"{field_name}: frequencies must be positive and finite, got {f.tolist()}")
    if np.any(f >= nyquist):
        raise UserError(
            f"{field_name}: {float(f.max()):g} Hz is at or above the Nyquist frequency {nyquist:g} Hz "
            f"of the {time_step_s * 1e3:g} ms loop"
        )
    return f


def frequency_grid(min_hz: float, max_hz: float, points: int, time_step_s: float) -> np.ndarray:
    """``points`` log-spaced frequencies from min_hz to max_hz, checked (check_frequencies)."""
    if not (isinstance(points, int) and points >= 1):
        raise UserError(f"points must be a positive integer, got {points!r}")
    if not (math.isfinite(min_hz) and math.isfinite(max_hz) and 0 < min_hz <= max_hz):
        raise UserError(
            f"frequency range: need 0 < min <= max, got {min_hz!r} to {max_hz!r} Hz (empty range)"
        )
    return check_frequencies(np.geomspace(min_hz, max_hz, points), time_step_s, "frequency range")


def frequency_response(
    model: DiscreteLinearModel,
    frequencies_hz: ArrayLike,
    input_indices: Sequence[int] | None = None,
    output_indices: Sequence[int] | None = None,
    *,
    pairing: str = "sampled",
) -> np.ndarray:
    """G(e^{j w dt}) at each frequency: (F, p, m) complex, p outputs by m inputs.

    pairing "sampled": y_k against u_k (G = C (zI - A)^-1 B + D, what a logger sees);
    "held": y_k+1 against u_k (z G), the pairing of a zero-order-held force with the velocity
    it moves the port with during the step (its work is exactly dt F_k . v_k+1), the one a
    passivity test of the 1 ms loop needs (passivity.py, energy_audit's rectangle rule).
    """
    if pairing not in ("sampled", "held"):
        raise UserError(f"pairing must be sampled or held, got {pairing!r}")
    f = check_frequencies(frequencies_hz, model.time_step_s)
    rows = np.arange(model.C.shape[0]) if output_indices is None else np.asarray(output_indices)
    cols = np.arange(model.B.shape[1]) if input_indices is None else np.asarray(input_indices)
    A, B, C, D = model.A, model.B[:, cols], model.C[rows], model.D[np.ix_(rows, cols)]
    n = A.shape[0]
    out = np.empty((f.size, rows.size, cols.size), complex)
    identity = np.eye(n)
    for k, frequency in enumerate(f):
        z = np.exp(1j * 2 * math.pi * frequency * model.time_step_s)
        G = C @ np.linalg.solve(z * identity - A, B) + D
        out[k] = z * G if pairing == "held" else G
    return out


def hermitian_min_eigenvalues(G: np.ndarray) -> np.ndarray:
    """(F,) the smallest eigenvalue of (G + G^H) / 2 at each frequency of G (F, n, n): >= 0 at
    every frequency means the square map is positive real (passive, for a stable map)."""
    G = np.asarray(G, complex)
    if G.ndim != 3 or G.shape[1] != G.shape[2]:
        raise ValueError(f"need a (F, n, n) frequency response, got {G.shape}")
    return np.array([np.linalg.eigvalsh(0.5 * (g + g.conj().T))[0] for g in G])


def bandwidth_hz(frequencies_hz: np.ndarray, magnitude: np.ndarray) -> float | None:
    """The first frequency where ``magnitude`` falls below 1/sqrt(2) of its value at the lowest
    frequency (the -3 dB bandwidth), linearly interpolated in log frequency; None when it never does.
    For a resonant response (pelvis_push) this is past the peak: read it with the Bode plot."""
    f = np.asarray(frequencies_hz, float)
    m = np.asarray(magnitude, float)
    level = m[0] / math.sqrt(2.0)
    below = np.nonzero(m < level)[0]
    if below.size == 0:
        return None
    i = int(below[0])
    if i == 0:
        return float(f[0])
    t = (m[i - 1] - level) / (m[i - 1] - m[i])
    return float(np.exp(np.log(f[i - 1]) + t * (np.log(f[i]) - np.log(f[i - 1]))))


def fit_sinusoid(time_s: np.ndarray, signal: np.ndarray, frequency_hz: float) -> complex:
    """The phasor P of ``signal`` at ``frequency_hz`` (signal ~ Re(P e^{j w t}) + c0 + c1 t), by least
    squares with a constant and a linear drift, which absorb what the transient leaves."""
    t = np.asarray(time_s, float)
    w = 2 * math.pi * frequency_hz
    basis = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t), t - t.mean()])
    coefficients, *_ = np.linalg.lstsq(basis, np.asarray(signal, float), rcond=None)
    return complex(coefficients[0], -coefficients[1])


def compare_gain(measured: complex, predicted: complex) -> tuple[float, float]:
    """(relative magnitude error |measured| / |predicted| - 1, phase error in degrees wrapped to
    (-180, 180]) of a measured gain against a predicted one."""
    magnitude_error = abs(measured) / abs(predicted) - 1.0
    phase_error = math.degrees(np.angle(measured / predicted))
    return float(magnitude_error), float(phase_error)


def state_labels(model: DiscreteLinearModel, plant: MultibodyPlant | None = None) -> list[str]:
    """A name per state of the model: the plant's position and velocity names (with ``plant``), else
    ``<subsystem>[i]``."""
    labels = []
    for name, sl in model.state_blocks:
        size = sl.stop - sl.start
        if (
            plant is not None
            and name == plant.get_name()
            and size == plant.num_positions() + plant.num_velocities()
        ):
            labels += [f"q {n}" for n in plant.GetPositionNames(add_model_instance_prefix=False)]
            labels += [f"v {n}" for n in plant.GetVelocityNames(add_model_instance_prefix=False)]
        else:
            labels += [f"{name}[{i}]" for i in range(size)]
    return labels


def mode_shape(vector: np.ndarray, labels: list[str], entries: int = 4) -> dict[str, float]:
    """The ``entries`` largest entries of an eigenvector, {label: |entry| / max |entry|}."""
    shape = np.abs(vector) / np.abs(vector).max()
    return {labels[i]: round(float(shape[i]), 3) for i in np.argsort(-shape)[:entries]}


def least_damped_modes(
    model: DiscreteLinearModel,
    count: int = 5,
    min_frequency_hz: float = 0.05,
    labels: list[str] | None = None,
    shape_entries: int = 4,
) -> list[dict]:
    """The ``count`` oscillatory modes of A (frequency above min_frequency_hz) with the smallest
    damping ratio: each {frequency_hz (the undamped natural frequency |s| / 2 pi), damping_ratio,
    magnitude} from lambda = exp(s dt), and with
    ``labels`` the mode shape's largest entries {label: |entry| / max} (which states move)."""
    eigenvalues, vectors = np.linalg.eig(model.A)
    modes = []
    for k, lam in enumerate(eigenvalues):
        if abs(lam) < 1e-12 or lam.imag <= 0:
            continue
        s = np.log(lam) / model.time_step_s
        frequency = abs(s) / (2 * math.pi)
        if frequency < min_frequency_hz:
            continue
        mode = {
            "frequency_hz": float(frequency),
            "damping_ratio": float(-s.real / abs(s)),
            "magnitude": float(abs(lam)),
        }
        if labels is not None:
            mode["shape"] = mode_shape(vectors[:, k], labels, shape_entries)
        modes.append(mode)
    modes.sort(key=lambda mode: mode["damping_ratio"])
    return modes[:count]


def unstable_modes(
    model: DiscreteLinearModel,
    labels: list[str],
    tolerance: float = 1e-6,
    shape_entries: int = 4,
    exclude: tuple[str, ...] = ("passivity_observer",),
) -> list[dict]:
    """The eigenvalues of A outside the unit circle by more than ``tolerance``: each {magnitude,
    growth_rate_per_s, shape} (the largest entries of its eigenvector); modes that live only in the
    ``exclude``d blocks' states (watchers that feed nothing back) are left out."""
    eigenvalues, vectors = np.linalg.eig(model.A)
    watcher = np.zeros(model.A.shape[0], bool)
    for name, sl in model.state_blocks:
        if name in exclude:
            watcher[sl] = True
    out = []
    for k in np.nonzero(np.abs(eigenvalues) > 1 + tolerance)[0]:
        if np.abs(vectors[~watcher, k]).max() < 1e-9 * np.abs(vectors[:, k]).max():
            continue
        out.append(
            {
                "magnitude": float(abs(eigenvalues[k])),
                "growth_rate_per_s": float(math.log(abs(eigenvalues[k])) / model.time_step_s),
                "shape": mode_shape(vectors[:, k], labels, shape_entries),
            }
        )
    return out


def loop_spectral_radius(
    model: DiscreteLinearModel, exclude: tuple[str, ...] = ("passivity_observer",)
) -> float:
    """The spectral radius of A without the states of the ``exclude``d blocks (watchers that feed
    nothing back: their integrator and min() kink would show as spurious modes at 1)."""
    keep = np.ones(model.A.shape[0], bool)
    for name, sl in model.state_blocks:
        if name in exclude:
            keep[sl] = False
    return float(np.abs(np.linalg.eigvals(model.A[np.ix_(keep, keep)])).max())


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


# ----------------------------------------------------------------------------------------------
# The analysis loop and its operating points.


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
        loop.diagram, loop.context, loop.systems.balancing.plant, time_step_s=loop.scenario.plant.time_step_s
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
    dt = loop.scenario.plant.time_step_s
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
        time_step_s=loop.scenario.plant.time_step_s,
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


# ----------------------------------------------------------------------------------------------
# The empirical sine sweep.


@dataclass
class SweepPoint:
    """One sine-sweep point: the nonlinear loop driven by a sinusoid on one input axis.

    Fields: path, axis (index into the path's axes), frequency_hz, amplitude (input units),
    measured / predicted gain (magnitude in output units per input unit, phase in degrees), their
    errors, wall_s (the sweep point's wall time), simulated_s, and the logged samples of the fit
    window for the figures: time_s (s since the sweep began), input and output (the excited entry
    and the measured row, in the path's input_unit and output_unit).
    """

    path: str
    axis: int
    frequency_hz: float
    amplitude: float
    measured_magnitude: float
    measured_phase_deg: float
    predicted_magnitude: float
    predicted_phase_deg: float
    magnitude_error: float
    phase_error_deg: float
    wall_s: float
    simulated_s: float
    time_s: list = field(default_factory=list, repr=False)
    input: list = field(default_factory=list, repr=False)
    output: list = field(default_factory=list, repr=False)

    def within(self, magnitude_tolerance: float = 0.1, phase_tolerance_deg: float = 10.0) -> bool:
        return (
            abs(self.magnitude_error) <= magnitude_tolerance
            and abs(self.phase_error_deg) <= phase_tolerance_deg
        )

    def summary(self) -> dict:
        out = asdict(self)
        for key in ("time_s", "input", "output"):
            out.pop(key)
        out["within_tolerance"] = self.within()
        return out


def sweep_point(
    loop: AnalysisLoop,
    model: DiscreteLinearModel,
    path: TransferPath,
    axis: int,
    frequency_hz: float,
    *,
    amplitude: float | None = None,
    settle_s: float = 2.0,
    min_fit_s: float = 1.0,
    min_fit_cycles: int = 2,
) -> SweepPoint:
    """Drives the nonlinear loop from its operating point with u = u0 + amplitude sin(w t) on one
    axis of ``path`` and measures the gain from the logged input to the logged output (both sampled
    at the same instants, before each step's update), fitted after ``settle_s`` over at least
    min_fit_cycles periods and min_fit_s. The loop's context is restored afterwards."""
    if not 0 <= axis < len(path.input_entries):
        raise UserError(f"path {path.name!r}: axis must be in [0, {len(path.input_entries)}), got {axis!r}")
    check_frequencies([frequency_hz], model.time_step_s, "sweep frequency")
    amplitude = path.sweep_amplitude if amplitude is None else float(amplitude)
    if not (math.isfinite(amplitude) and amplitude > 0):
        raise UserError(f"sweep amplitude must be positive, got {amplitude!r}")
    dt = model.time_step_s
    fit_s = max(min_fit_s, min_fit_cycles / frequency_hz)
    steps = int(round((settle_s + fit_s) / dt))
    first_fit = int(round(settle_s / dt))
    diagram, saved = loop.diagram, loop.context.Clone()
    input_port, output_port = diagram.GetInputPort(path.input_port), diagram.GetOutputPort(path.output_port)
    u0 = np.array(input_port.Eval(loop.context), float)
    entry, row = path.input_entries[axis], path.output_rows[axis]
    w = 2 * math.pi * frequency_hz
    t_start = loop.context.get_time()
    times, inputs, outputs = np.empty(steps), np.empty(steps), np.empty(steps)
    wall = time.perf_counter()
    try:
        for k in range(steps):
            u = u0.copy()
            u[entry] += amplitude * math.sin(w * k * dt)
            input_port.FixValue(loop.context, u)
            times[k], inputs[k] = k * dt, u[entry]
            outputs[k] = output_port.Eval(loop.context)[row]
            if not math.isfinite(outputs[k]):
                raise UserError(
                    f"sweep {path.name} at {frequency_hz:g} Hz: the output became non-finite at step {k}"
                )
            # To the middle of the next step: exactly one update per call, whatever the rounding.
            loop.simulator.AdvanceTo(t_start + (k + 0.5) * dt)
    finally:
        wall = time.perf_counter() - wall
        loop.context.SetTimeStateAndParametersFrom(saved)
        input_port.FixValue(loop.context, u0)
        loop.simulator.Initialize()
    window = slice(first_fit, steps)
    measured = fit_sinusoid(times[window], outputs[window], frequency_hz) / fit_sinusoid(
        times[window], inputs[window], frequency_hz
    )
    predicted = path_response(model, path, [frequency_hz])[0, axis, axis]
    magnitude_error, phase_error = compare_gain(measured, predicted)
    return SweepPoint(
        path.name,
        axis,
        float(frequency_hz),
        amplitude,
        float(abs(measured)),
        float(math.degrees(np.angle(measured))),
        float(abs(predicted)),
        float(math.degrees(np.angle(predicted))),
        magnitude_error,
        phase_error,
        wall,
        steps * dt,
        times[window].tolist(),
        inputs[window].tolist(),
        outputs[window].tolist(),
    )


# ----------------------------------------------------------------------------------------------
# Figures.


def _figure(**kwargs):
    """A matplotlib Figure not attached to pyplot: drawing files this way changes no backend (a
    notebook's inline plots keep working)."""
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def _colors() -> list[str]:
    import matplotlib

    return matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]


def plot_bode(
    frequencies_hz: np.ndarray,
    G: np.ndarray,
    path: TransferPath,
    title: str,
    filename: Path,
    sweep: list[SweepPoint] | None = None,
) -> None:
    """Magnitude and phase of each axis's diagonal entry G[i, i]; sweep points as markers."""
    fig = _figure(figsize=(8, 6.5))
    (ax_mag, ax_phase) = fig.subplots(2, 1, sharex=True)
    colors = _colors()
    for i, label in enumerate(path.axis_labels):
        g = G[:, i, i]
        style = "-" if i < 6 or len(path.axis_labels) <= 6 else "--"
        color = colors[i % 6 % len(colors)]
        ax_mag.loglog(frequencies_hz, np.abs(g), style, color=color, label=label)
        ax_phase.semilogx(frequencies_hz, np.degrees(np.unwrap(np.angle(g))), style, color=color)
    for point in sweep or []:
        color = colors[point.axis % 6 % len(colors)]
        ax_mag.loglog(point.frequency_hz, point.measured_magnitude, "o", mfc="none", color=color, ms=9)
        unwrapped = np.degrees(np.unwrap(np.angle(G[:, point.axis, point.axis])))
        predicted = np.interp(point.frequency_hz, frequencies_hz, unwrapped)
        ax_phase.semilogx(
            point.frequency_hz, predicted + point.phase_error_deg, "o", mfc="none", color=color, ms=9
        )
    ax_mag.set_ylabel(f"|G| ({path.output_unit} per {path.input_unit})")
    ax_phase.set_ylabel("phase (deg)")
    ax_phase.set_xlabel("frequency (Hz)")
    ax_mag.set_title(title + ("  (circles: sine sweep of the nonlinear loop)" if sweep else ""), fontsize=10)
    ax_mag.legend(fontsize=7, ncol=2)
    for ax in (ax_mag, ax_phase):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(filename, dpi=110)


def plot_singular_values(frequencies_hz: np.ndarray, G: np.ndarray, title: str, filename: Path) -> None:
    """The largest and smallest singular values of the MIMO map over frequency."""
    sigma = np.array([np.linalg.svd(g, compute_uv=False) for g in G])
    fig = _figure(figsize=(8, 4))
    ax = fig.subplots()
    ax.loglog(frequencies_hz, sigma[:, 0], label="largest singular value")
    ax.loglog(frequencies_hz, sigma[:, -1], label="smallest singular value")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("gain (m/s per N, rad/s per N m)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(filename, dpi=110)


def plot_sweep_point(point: SweepPoint, path: TransferPath, filename: Path) -> None:
    """The sweep's logged input and output over the fit window, with the linear model's steady-state
    prediction of the output (fitted offset and drift removed from the measurement)."""
    t = np.asarray(point.time_s)
    u, y = np.asarray(point.input), np.asarray(point.output)
    w = 2 * math.pi * point.frequency_hz
    basis = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t), t - t.mean()])
    coefficients, *_ = np.linalg.lstsq(basis, y, rcond=None)
    drift = basis[:, 2:] @ coefficients[2:]
    u_phasor = fit_sinusoid(t, u, point.frequency_hz)
    predicted = point.predicted_magnitude * np.exp(1j * math.radians(point.predicted_phase_deg)) * u_phasor
    y_pred = np.real(predicted * np.exp(1j * w * t))
    fig = _figure(figsize=(8, 5))
    (ax_u, ax_y) = fig.subplots(2, 1, sharex=True)
    ax_u.plot(t, u)
    ax_u.set_ylabel(f"input ({path.input_unit})")
    ax_y.plot(t, y - drift, label="nonlinear simulation (offset and drift removed)")
    ax_y.plot(t, y_pred, "--", label="linear model, steady state")
    ax_y.set_ylabel(f"output ({path.output_unit})")
    ax_y.set_xlabel("time since the sweep began (s)")
    ax_y.legend(fontsize=8)
    ax_u.set_title(
        f"{path.name} {path.axis_labels[point.axis]} at {point.frequency_hz:g} Hz: magnitude error "
        f"{100 * point.magnitude_error:+.1f} %, phase error {point.phase_error_deg:+.1f} deg",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(filename, dpi=110)


# ----------------------------------------------------------------------------------------------
# The command.


@dataclass
class FrequencyOptions:
    """What ``teleop-drake analyze frequency`` computes.

    Fields (units in the names):
        output_dir: where the figures and frequency.json go.
        scenario: the analysis scenario (operator external, plant without sampled outputs).
        operating_points: any of "standing", "reaching".
        min_frequency_hz, max_frequency_hz, points: the Bode plots' log-spaced grid (below the
            Nyquist frequency, 500 Hz at 1 ms).
        sweep_frequencies_hz: the sine sweep's frequencies per path (at least three each for a
            validation; empty: no sweep of that path).
        sweep_operating_points: where to sweep (sweeps are slow: about 2 s of wall time per
            simulated second).
        sweep_settle_s: simulated time before the sweep's fit window.
        reach_m: how far the reaching point's hands move forward.
    """

    output_dir: str = "output/analysis/frequency"
    scenario: str = "analysis"
    operating_points: list[str] = field(default_factory=lambda: ["standing", "reaching"])
    min_frequency_hz: float = 0.05
    max_frequency_hz: float = 200.0
    points: int = 120
    sweep_frequencies_hz: dict[str, list[float]] = field(
        default_factory=lambda: {
            "admittance": [0.5, 2.0, 8.0],
            "hand_tracking": [0.5, 2.0, 5.0],
            "pelvis_push": [2.0, 5.0, 10.0],
        }
    )
    sweep_operating_points: list[str] = field(default_factory=lambda: ["standing"])
    sweep_settle_s: float = 2.0
    reach_m: float = 0.12


def check_frequency_options(options: FrequencyOptions, time_step_s: float = 0.001) -> None:
    """UserError naming the field for a bad option (frequencies against the Nyquist frequency of
    ``time_step_s``, the loop's period)."""
    if "reaching" in options.operating_points:
        check_reach(options.reach_m)
    for name in ("operating_points", "sweep_operating_points"):
        for point in getattr(options, name):
            if point not in ("standing", "reaching"):
                raise UserError(f"{name}: unknown operating point {point!r} (known: standing, reaching)")
    missing = [p for p in options.sweep_operating_points if p not in options.operating_points]
    if missing and any(options.sweep_frequencies_hz.values()):
        raise UserError(
            f"sweep_operating_points: {missing} not among operating_points {options.operating_points}"
        )
    frequency_grid(options.min_frequency_hz, options.max_frequency_hz, options.points, time_step_s)
    for path, frequencies in options.sweep_frequencies_hz.items():
        if path not in PATHS:
            raise UserError(f"sweep_frequencies_hz: unknown path {path!r} (known: {list(PATHS)})")
        if frequencies:
            check_frequencies(frequencies, time_step_s, f"sweep_frequencies_hz.{path}")
    if not (math.isfinite(options.sweep_settle_s) and options.sweep_settle_s >= 0):
        raise UserError(f"sweep_settle_s must be >= 0, got {options.sweep_settle_s!r}")


def analyze_frequency(options: FrequencyOptions, *, echo: bool = True) -> dict:
    """Linearises the loop at each operating point, writes Bode plots of the three paths, the
    admittance's singular values, the sine sweeps and their figures, and frequency.json."""
    scenario = load_scenario(options.scenario)
    dt = scenario.plant.time_step_s
    check_frequency_options(options, dt)
    output_dir = Path(options.output_dir)
    try:
        output_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"output_dir {str(output_dir)!r}: cannot create it ({e.strerror})") from None
    say = print if echo else (lambda *a, **k: None)
    summary: dict = {"scenario": options.scenario, "operating_points": {}}
    frequencies = frequency_grid(options.min_frequency_hz, options.max_frequency_hz, options.points, dt)
    for point_name in options.operating_points:
        wall = time.perf_counter()
        if point_name == "standing":
            loop = standing_point(copy.deepcopy(scenario))
        else:
            loop = reaching_point(copy.deepcopy(scenario), reach_m=options.reach_m)
        setup_wall = time.perf_counter() - wall
        model, linearize_wall = linearize_loop(loop)
        labels = state_labels(model, loop.systems.balancing.plant)
        record = {
            "time_s": loop.context.get_time(),
            "setup_wall_s": setup_wall,
            "linearization_wall_s": linearize_wall,
            "states": int(model.A.shape[0]),
            "equilibrium": asdict(loop.equilibrium),
            "spectral_radius": loop_spectral_radius(model),
            "eigenvalues_outside_unit_circle": len(
                unstable_modes(model, labels, exclude=("passivity_observer",))
            ),
            "admittance_unstable_modes": admittance_unstable_modes(model),
            "least_damped_modes": least_damped_modes(model, labels=labels),
            "unstable_modes": unstable_modes(model, labels),
            "hand_positions_W_m": np.asarray(
                loop.diagram.GetOutputPort("end_effector_positions_W").Eval(loop.context)
            )[6:].tolist(),
            "com_position_W_m": np.asarray(
                loop.diagram.GetOutputPort("com_position_W").Eval(loop.context)
            ).tolist(),
            "paths": {},
        }
        say(f"{point_name}: linearised {model.A.shape[0]} states in {linearize_wall:.2f} s")
        for path in PATHS.values():
            G = path_response(model, path, frequencies)
            diagonal = np.abs(np.einsum("fii->fi", G))
            sweep = []
            if point_name in options.sweep_operating_points:
                for frequency in options.sweep_frequencies_hz.get(path.name, []):
                    sweep_result = sweep_point(
                        loop,
                        model,
                        path,
                        DEFAULT_SWEEP_AXIS[path.name],
                        frequency,
                        settle_s=options.sweep_settle_s,
                    )
                    sweep.append(sweep_result)
                    plot_sweep_point(
                        sweep_result, path, output_dir / f"sweep_{point_name}_{path.name}_{frequency:g}Hz.png"
                    )
                    say(
                        f"  sweep {path.name} {frequency:g} Hz: magnitude {100 * sweep_result.magnitude_error:+.1f} %, "
                        f"phase {sweep_result.phase_error_deg:+.1f} deg ({sweep_result.wall_s:.1f} s wall)"
                    )
            plot_bode(
                frequencies,
                G,
                path,
                f"{path.name}, {point_name}: {path.input_port} to {path.output_port}",
                output_dir / f"bode_{point_name}_{path.name}.png",
                sweep,
            )
            path_record = {
                "low_frequency_gain": {
                    label: float(diagonal[0, i]) for i, label in enumerate(path.axis_labels)
                },
                "bandwidth_hz": {
                    label: bandwidth_hz(frequencies, diagonal[:, i])
                    for i, label in enumerate(path.axis_labels)
                },
                "sweep": [s.summary() for s in sweep],
                "sweep_within_tolerance": all(s.within() for s in sweep) if sweep else None,
            }
            record["paths"][path.name] = path_record
        G_admittance = path_response(model, PATHS["admittance"], frequencies)
        plot_singular_values(
            frequencies,
            G_admittance,
            f"admittance (operator force to master twist, 12 x 12), {point_name}",
            output_dir / f"singular_values_{point_name}_admittance.png",
        )
        summary["operating_points"][point_name] = record
    summary["frequencies_hz"] = [float(frequencies[0]), float(frequencies[-1]), len(frequencies)]
    (output_dir / "frequency.json").write_text(json.dumps(summary, indent=2))
    say(f"wrote {output_dir / 'frequency.json'}")
    return summary
