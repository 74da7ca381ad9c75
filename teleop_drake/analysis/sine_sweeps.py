"""Sine sweeps of the nonlinear loop at an operating point, for checking the linear model."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from teleop_drake.analysis.frequency_response import (
    check_frequencies,
    compare_gain,
    fit_sinusoid,
)
from teleop_drake.analysis.linearize import (
    DiscreteLinearModel,
)
from teleop_drake.analysis.operating_points import (
    AnalysisLoop,
    TransferPath,
    path_response,
)
from teleop_drake.common.errors import UserError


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
