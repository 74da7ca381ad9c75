"""``teleop-drake analyze passivity``: is the operator port of the closed loop passive?

Three checks on the port (F_h, v_m) of the whole teleoperation Diagram (scenario ``analysis``),
each for the corrected cue damping (- B v_m) and the paper's printed one (+ B v_m, eq. 23):

1. time domain, an energy audit: the operator (a relaxed grip: an intent force behind the
   hand's own damping, F_h = F_intent - D_h v_m) drives the loop with a scripted and a
   band-limited random intent; the energy put in, sum dt F_h,k . v_m,k+1, is balanced against
   the handles' kinetic energy and what the device's friction, the cue forces and the implicit
   integration took out (passivity.energy_audit);
2. time domain, the passivity observer (Hannaford and Ryu 2002) in the Diagram: E must stay
   >= 0 for the corrected sign and go negative for the printed one; with the passivity
   controller switched on, the printed variant's deficit is damped away;
3. frequency domain: the smallest eigenvalue of the Hermitian part of the linearised
   admittance Y(e^{j w dt}) (operator force to master twist, 12 x 12) over frequency, with the
   held pairing (force at step k, velocity during the step: frequency.frequency_response).
   A stable Y with a non-negative minimum is positive real: passive.
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from teleop_drake.analysis.frequency_response import (
    frequency_grid,
    hermitian_min_eigenvalues,
    loop_spectral_radius,
)
from teleop_drake.analysis.operating_points import (
    PATHS,
    AnalysisLoop,
    admittance_unstable_modes,
    linearize_loop,
    make_analysis_loop,
    path_response,
    standing_point,
)
from teleop_drake.builders.scenario import Scenario, load_scenario
from teleop_drake.common.errors import UserError
from teleop_drake.common.figures import default_colors, new_figure
from teleop_drake.common.files import prepare_output_dir
from teleop_drake.maths.master import MasterConfig
from teleop_drake.maths.operator_disturbance import band_limited_force
from teleop_drake.maths.passivity import energy_audit
from teleop_drake.simulation.run import FALL_PELVIS_HEIGHT_M

#: The relaxed grip's damping, per arm [rotational (N m s/rad) x 3, translational (N s/m) x 3].
GRIP_DAMPING = np.array(([0.3] * 3 + [15.0] * 3) * 2)
#: The relaxed grip's stiffness toward where the hand started, translational, N/m: it keeps the
#: random intent from walking the hands away (the operator's arm, not the device: it does not
#: change what the port's passivity means).
GRIP_STIFFNESS_N_PER_M = 100.0
OPERATOR_INPUTS = ("scripted", "random")
#: The shortest time-domain run (s): shorter ones hold too few steps to audit.
MIN_DURATION_S = 0.1


def scripted_force(steps: int, dt: float, peak_N: float = 1.5, period_s: float = 2.0) -> np.ndarray:
    """(steps, 12) the scripted intent: both hands pushed forward then pulled back (x), and a slower
    sideways sway (y, half the peak), smooth sinusoids of period_s and 2 period_s. The defaults move
    the hands by about 2 cm at up to 7 cm/s: the robot stays up (a 4 N push, 10 cm at 18 cm/s, is
    faster than the null-space balancer's 3 cm/s and the robot fell)."""
    t = dt * np.arange(steps)
    out = np.zeros((steps, 12))
    for arm in range(2):
        out[:, 6 * arm + 3] = peak_N * np.sin(2 * np.pi * t / period_s)
        out[:, 6 * arm + 4] = 0.5 * peak_N * np.sin(np.pi * t / period_s)
    return out


def master_energy_terms(
    operator_force: np.ndarray,
    rendered_force: np.ndarray,
    master_twist: np.ndarray,
    config: MasterConfig,
    time_step_s: float,
) -> dict:
    """The master's own energy terms over a log (rows k: F_h,k, the force rendered on the handle F_m,k
    and v_m,k, all (T, 12)): kinetic energy (T,), and over each step k (displacement dt v_k+1)
    the friction's loss (implicit, at v_k+1), the work the rendered force takes out
    (- dt F_m,k . v_k+1) and the implicit integration's loss 1/2 M |v_k+1 - v_k|^2 (J); dt is
    time_step_s, the loop's step."""
    dt = time_step_s
    mass = np.array(([config.rotational_inertia_kg_m2] * 3 + [config.translational_mass_kg] * 3) * 2)
    friction = np.array(
        ([config.rotational_friction_N_m_s_per_rad] * 3 + [config.translational_friction_N_s_per_m] * 3) * 2
    )
    v = np.asarray(master_twist, float)
    v_next = v[1:]
    kinetic = 0.5 * np.einsum("ij,j,ij->i", v, mass, v)
    return {
        "kinetic_energy_J": kinetic,
        "friction_J": float(dt * np.einsum("ij,j,ij->", v_next, friction, v_next)),
        "rendered_force_J": float(-dt * np.einsum("ij,ij->", np.asarray(rendered_force)[:-1], v_next)),
        "integration_J": float(0.5 * np.einsum("ij,j,ij->", v_next - v[:-1], mass, v_next - v[:-1])),
    }


#: The loop variants of the time-domain runs: label -> (damping sign, guidance cue on, passivity
#: controller on). The first three isolate the damping term of eq. (23), whose sign the paper
#: misprints; the last two add the guidance cue, F_max alpha v_tilde / |v_tilde|, a force the
#: controller generates from the robot's state, not from the handle's: an active element by design.
VARIANTS = {
    "corrected": ("corrected", False, False),
    "printed": ("printed", False, False),
    "printed+controller": ("printed", False, True),
}
#: With ``PassivityOptions.guidance``: the corrected loop with the guidance cue, without and with the
#: controller. Under the default (gentle) intents alpha stays 0 and they equal "corrected".
GUIDANCE_VARIANTS = {
    "corrected+guidance": ("corrected", True, False),
    "corrected+guidance+controller": ("corrected", True, True),
}


def _variant(scenario: Scenario, damping_sign: str, guidance: bool, controller: bool) -> Scenario:
    variant = copy.deepcopy(scenario)
    variant.teleop.haptics.damping_sign = damping_sign
    variant.teleop.haptics.guidance_enabled = guidance
    variant.teleop.passivity.controller_enabled = controller
    return variant


def run_operator_port(loop: AnalysisLoop, intent: np.ndarray) -> dict:
    """Drives ``loop`` from its current state with F_h,k = intent[k] - GRIP_DAMPING v_m,k
    - GRIP_STIFFNESS (p_m,k - p_m,0) on the translational entries, one 1 ms step at a time, and logs F_h, the force rendered on the handles, v_m and the observer's E (rows k at t_k,
    before the step's update; one more row at the end)."""
    diagram, context, systems = loop.diagram, loop.context, loop.systems
    master = systems.master
    master_context = master.GetMyContextFromRoot(context)
    twist_port = diagram.GetOutputPort("master_twist")
    energy_port = diagram.GetOutputPort("observed_energy")
    rendered_port = systems.rendered_force
    rendered_context = rendered_port.get_system().GetMyContextFromRoot(context)
    dt = loop.scenario.plant.time_step
    steps = intent.shape[0]
    rows = {
        name: []
        for name in ("time_s", "operator_force", "rendered_force", "master_twist", "observed_energy_J")
    }
    plant = systems.balancing.plant
    plant_context = plant.GetMyContextFromRoot(context)
    pelvis = plant.GetBodyByName("pelvis")
    min_pelvis_height = math.inf
    t0 = context.get_time()
    if abs(t0 / dt - round(t0 / dt)) > 1e-6:
        raise UserError(f"run_operator_port: start on a step boundary, got t = {t0!r} s")
    stopped = None
    positions_port = master.GetOutputPort("handle_positions")
    p0 = np.array(positions_port.Eval(master_context))
    translational = np.array([3, 4, 5, 9, 10, 11])
    for k in range(steps + 1):
        v = np.array(twist_port.Eval(context))
        F_h = -GRIP_DAMPING * v
        F_h[translational] -= GRIP_STIFFNESS_N_PER_M * (np.array(positions_port.Eval(master_context)) - p0)
        if k < steps:
            F_h += intent[k]
        loop.set_inputs(operator_force=F_h)
        rows["time_s"].append(k * dt)
        rows["operator_force"].append(F_h)
        rows["rendered_force"].append(np.array(rendered_port.Eval(rendered_context)))
        rows["master_twist"].append(v)
        rows["observed_energy_J"].append(float(energy_port.Eval(context)[0]))
        if not np.all(np.isfinite(v)):
            stopped = f"the master twist became non-finite at t = {rows['time_s'][-1]:.3f} s"
            break
        if k % 20 == 0:
            height = float(plant.EvalBodyPoseInWorld(plant_context, pelvis).translation()[2])
            min_pelvis_height = min(min_pelvis_height, height)
            if height < FALL_PELVIS_HEIGHT_M:
                stopped = f"the robot fell (pelvis at {height:.2f} m) at t = {rows['time_s'][-1]:.3f} s"
                break
        if k < steps:
            # To the middle of the next step: each call then handles exactly one update, whatever
            # the rounding of the event times.
            try:
                loop.simulator.AdvanceTo(t0 + (k + 0.5) * dt)
            except RuntimeError as e:  # e.g. a non-finite state or a failed contact solve
                stopped = (
                    f"the simulation stopped at t = {rows['time_s'][-1]:.3f} s: {str(e).splitlines()[0]}"
                )
                break
    out = {name: np.array(values) for name, values in rows.items()}
    out["time_step_s"] = dt
    out["stopped"] = stopped
    out["min_pelvis_height_m"] = min_pelvis_height
    return out


def audit_run(run: dict, config: MasterConfig, tolerance_J: float = 1e-6) -> dict:
    """energy_audit of a run_operator_port log, with the master's energy terms as the dissipation
    model; also the observer's least E (the port is active below -tolerance_J). Relative closures with
    and without the integration term."""
    terms = master_energy_terms(
        run["operator_force"], run["rendered_force"], run["master_twist"], config, run["time_step_s"]
    )
    physical = terms["friction_J"] + terms["rendered_force_J"]
    audit = energy_audit(
        run["time_s"],
        run["operator_force"],
        run["master_twist"],
        terms["kinetic_energy_J"],
        physical + terms["integration_J"],
    )
    without = energy_audit(
        run["time_s"], run["operator_force"], run["master_twist"], terms["kinetic_energy_J"], physical
    )
    energy = run["observed_energy_J"]
    return {
        "energy_in_J": audit["energy_in_rectangle_J"],
        "energy_in_sampled_J": audit["energy_in_sampled_J"],
        "energy_exchanged_J": audit["energy_exchanged_J"],
        "kinetic_energy_change_J": audit["stored_energy_change_J"],
        "friction_loss_J": terms["friction_J"],
        "rendered_force_loss_J": terms["rendered_force_J"],
        "integration_loss_J": terms["integration_J"],
        "relative_closure": audit["relative_closure"],
        "relative_closure_without_integration_loss": without["relative_closure"],
        "observer_min_energy_J": float(np.min(energy)),
        "observer_final_energy_J": float(energy[-1]),
        "port_active": bool(np.min(energy) < -tolerance_J),
        "stopped": run["stopped"],
        "min_pelvis_height_m": run["min_pelvis_height_m"],
    }


# ----------------------------------------------------------------------------------------------
# The command.


@dataclass
class PassivityOptions:
    """What ``teleop-drake analyze passivity`` computes.

    Fields (units in the names):
        output_dir: where the figures and passivity.json go.
        scenario: the analysis scenario (operator external).
        duration_s: simulated time of each time-domain run (about 2 s of wall time per second).
        settle_s: the standing settle before each run and the linearisation.
        inputs: which operator intents to run: "scripted", "random".
        controller: also run the variants with the passivity controller on (VARIANTS).
        guidance: also run the corrected loop with the guidance cue (GUIDANCE_VARIANTS).
        min_frequency_hz, max_frequency_hz, points: the frequency-domain test's grid.
        random_seed: the band-limited intent's seed.
    """

    output_dir: str = "output/analysis/passivity"
    scenario: str = "analysis"
    duration_s: float = 3.0
    settle_s: float = 0.5
    inputs: list[str] = field(default_factory=lambda: list(OPERATOR_INPUTS))
    controller: bool = True
    guidance: bool = False
    min_frequency_hz: float = 0.05
    max_frequency_hz: float = 400.0
    points: int = 150
    random_seed: int = 7


def check_passivity_options(options: PassivityOptions, time_step_s: float = 0.001) -> None:
    """UserError naming the field for a bad option (frequencies against the Nyquist frequency of
    ``time_step_s``)."""
    if not (math.isfinite(options.duration_s) and options.duration_s > 0):
        raise UserError(f"duration_s must be positive, got {options.duration_s!r}")
    if options.duration_s < MIN_DURATION_S:
        raise UserError(
            f"duration_s must be at least {MIN_DURATION_S:g} s for an energy audit, got {options.duration_s!r}"
        )
    if not options.inputs:
        raise UserError(f"inputs: name at least one of {', '.join(OPERATOR_INPUTS)}")
    if not (math.isfinite(options.settle_s) and options.settle_s >= 0):
        raise UserError(f"settle_s must be >= 0, got {options.settle_s!r}")
    if (
        isinstance(options.random_seed, bool)
        or not isinstance(options.random_seed, int)
        or options.random_seed < 0
    ):
        raise UserError(f"random_seed must be a non-negative integer, got {options.random_seed!r}")
    for name in options.inputs:
        if name not in OPERATOR_INPUTS:
            raise UserError(f"inputs: unknown operator input {name!r} (known: {', '.join(OPERATOR_INPUTS)})")
    frequency_grid(options.min_frequency_hz, options.max_frequency_hz, options.points, time_step_s)


def analyze_passivity(options: PassivityOptions, *, echo: bool = True) -> dict:
    """Runs the three checks of the module docstring and writes passivity.json and the figures."""
    base = load_scenario(options.scenario)
    check_passivity_options(options, base.plant.time_step)
    say = print if echo else (lambda *a, **k: None)
    output_dir = prepare_output_dir(options.output_dir, "output_dir")
    dt = base.plant.time_step
    steps = int(round(options.duration_s / dt))
    settle_s = round(options.settle_s / dt) * dt  # on a step boundary
    intents = {
        "scripted": scripted_force(steps, dt),
        "random": band_limited_force(steps, dt, seed=options.random_seed),
    }
    variants = {
        label: v
        for label, v in (VARIANTS | (GUIDANCE_VARIANTS if options.guidance else {})).items()
        if options.controller or not v[2]
    }
    summary: dict = {
        "scenario": options.scenario,
        "duration_s": options.duration_s,
        "runs": {},
        "frequency_domain": {},
    }
    logs = {}
    for input_name in options.inputs:
        for variant_name, (sign, guidance, controller) in variants.items():
            label = f"{input_name}/{variant_name}"
            wall = time.perf_counter()
            loop = make_analysis_loop(_variant(base, sign, guidance, controller), label)
            loop.simulator.AdvanceTo(settle_s)
            run = run_operator_port(loop, intents[input_name])
            record = audit_run(run, base.teleop.master, base.teleop.passivity.observer_tolerance_J)
            record["wall_s"] = time.perf_counter() - wall
            summary["runs"][label] = record
            logs[label] = run
            if record["stopped"]:
                say(f"{label}: stopped early: {record['stopped']}")
            say(
                f"{label}: energy in {record['energy_in_J']:+.3f} J, observer min {record['observer_min_energy_J']:+.3f} J, "
                f"closure {100 * record['relative_closure']:.2g} % ({record['wall_s']:.1f} s wall)"
            )
    frequencies = frequency_grid(options.min_frequency_hz, options.max_frequency_hz, options.points, dt)
    eigen_curves = {}
    for sign in ("corrected", "printed"):
        # The damping-only loop, as in the time-domain runs of the same label. Both variants stand
        # still until the operator moves: the same settle gives their operating point.
        loop = standing_point(_variant(base, sign, False, False), settle_s=settle_s)
        model, wall = linearize_loop(loop)
        Y = path_response(model, PATHS["admittance"], frequencies, pairing="held")
        Y_sampled = path_response(model, PATHS["admittance"], frequencies, pairing="sampled")
        curve = hermitian_min_eigenvalues(Y)
        eigen_curves[sign] = (curve, hermitian_min_eigenvalues(Y_sampled))
        i_min = int(np.argmin(curve))
        unstable = admittance_unstable_modes(model)
        summary["frequency_domain"][sign] = {
            "admittance_hermitian_min_eig": float(curve[i_min]),
            "at_frequency_hz": float(frequencies[i_min]),
            "sampled_pairing_min_eig": float(eigen_curves[sign][1].min()),
            "loop_spectral_radius": loop_spectral_radius(model),
            "admittance_unstable_modes": unstable,
            "linearization_wall_s": wall,
        }

    def runs_of(variant_name: str) -> list[dict]:
        return [r for label, r in summary["runs"].items() if label.split("/")[1] == variant_name]

    corrected_runs, printed_runs = runs_of("corrected"), runs_of("printed")
    summary["observer_min_energy_J"] = min(r["observer_min_energy_J"] for r in corrected_runs)
    summary["printed_observer_min_energy_J"] = min(r["observer_min_energy_J"] for r in printed_runs)
    for variant_name in variants:
        summary[f"observer_min_energy_J/{variant_name}"] = min(
            r["observer_min_energy_J"] for r in runs_of(variant_name)
        )
    corrected_fd, printed_fd = (
        summary["frequency_domain"]["corrected"],
        summary["frequency_domain"]["printed"],
    )
    summary["admittance_hermitian_min_eig"] = corrected_fd["admittance_hermitian_min_eig"]
    summary["printed_admittance_hermitian_min_eig"] = printed_fd["admittance_hermitian_min_eig"]
    summary["max_relative_closure"] = max(abs(r["relative_closure"]) for r in summary["runs"].values())
    # Passive: every corrected run ran to the end with E >= -tolerance, and the admittance is stable
    # (no mode it sees or drives outside the unit circle) and positive real.
    summary["corrected_passive"] = bool(
        all(not r["port_active"] and r["stopped"] is None for r in corrected_runs)
        and not corrected_fd["admittance_unstable_modes"]
        and corrected_fd["admittance_hermitian_min_eig"] >= 0
    )
    summary["printed_flagged"] = bool(
        all(r["port_active"] for r in printed_runs)
        and (printed_fd["admittance_hermitian_min_eig"] < 0 or printed_fd["admittance_unstable_modes"])
    )
    _plot_observer(logs, output_dir / "observer_energy.png")
    _plot_hermitian(frequencies, eigen_curves, output_dir / "admittance_hermitian_min_eig.png")
    (output_dir / "passivity.json").write_text(json.dumps(summary, indent=2))
    say(
        f"observer min E (corrected) {summary['observer_min_energy_J']:+.3g} J, printed "
        f"{summary['printed_observer_min_energy_J']:+.3g} J; admittance Hermitian min eig corrected "
        f"{summary['admittance_hermitian_min_eig']:+.3g}, printed {summary['printed_admittance_hermitian_min_eig']:+.3g}"
    )
    say(f"wrote {output_dir / 'passivity.json'}")
    return summary


def _plot_observer(logs: dict, filename: Path) -> None:
    """One panel per operator input, one curve per loop variant."""
    inputs = list(dict.fromkeys(label.split("/")[0] for label in logs))
    fig = new_figure(figsize=(8, 3.2 * len(inputs)))
    axes = fig.subplots(len(inputs), 1, sharex=True, squeeze=False)
    colors = default_colors()
    variants = list(dict.fromkeys(label.split("/")[1] for label in logs))
    for ax, input_name in zip(axes[:, 0], inputs, strict=True):
        for label, run in logs.items():
            name, variant = label.split("/")
            if name != input_name:
                continue
            k = variants.index(variant)
            style = ("-", "--", ":", "-.")[k % 4]
            ending = " (robot fell)" if run["stopped"] else ""
            ax.plot(
                run["time_s"],
                run["observed_energy_J"],
                style,
                color=colors[k % len(colors)],
                label=variant + ending,
            )
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_ylabel("observed energy E (J)")
        ax.set_title(f"{input_name} operator intent", fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle("Passivity observer on the operator port (E < 0: the port is active)", fontsize=10)
    fig.tight_layout()
    fig.savefig(filename, dpi=110)


def _plot_hermitian(frequencies: np.ndarray, curves: dict, filename: Path) -> None:
    fig = new_figure(figsize=(8, 4.5))
    ax = fig.subplots()
    for sign, (held, sampled) in curves.items():
        ax.semilogx(frequencies, held, label=f"{sign} damping sign, held pairing (F_k with v_k+1)")
        ax.semilogx(frequencies, sampled, ":", label=f"{sign}, sampled pairing (F_k with v_k)")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_yscale("symlog", linthresh=1e-4)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("min eig of (Y + Y^H) / 2 (m/s per N)")
    ax.set_title("Frequency-domain passivity of the admittance (>= 0: positive real)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(filename, dpi=110)
