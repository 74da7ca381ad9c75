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
from dataclasses import asdict, dataclass, field

import numpy as np

from teleop_drake.analysis.frequency_plots import plot_bode, plot_singular_values, plot_sweep_point
from teleop_drake.analysis.frequency_response import (
    bandwidth_hz,
    check_frequencies,
    frequency_grid,
    least_damped_modes,
    loop_spectral_radius,
    state_labels,
    unstable_modes,
)
from teleop_drake.analysis.operating_points import (
    DEFAULT_SWEEP_AXIS,
    PATHS,
    admittance_unstable_modes,
    check_reach,
    linearize_loop,
    path_response,
    reaching_point,
    standing_point,
)
from teleop_drake.analysis.sine_sweeps import sweep_point
from teleop_drake.builders.scenario import load_scenario
from teleop_drake.common.errors import UserError
from teleop_drake.common.files import prepare_output_dir

# ----------------------------------------------------------------------------------------------
# Pure functions.


# ----------------------------------------------------------------------------------------------
# The analysis loop and its operating points.


# ----------------------------------------------------------------------------------------------
# The empirical sine sweep.


# ----------------------------------------------------------------------------------------------
# Figures.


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
    dt = scenario.plant.time_step
    check_frequency_options(options, dt)
    output_dir = prepare_output_dir(options.output_dir, "output_dir")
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
