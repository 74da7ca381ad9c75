"""Robustness of the closed loop, on Dask (teleop_drake.analysis.sweep).

:func:`push_envelope` finds, for each horizontal direction, the largest force of a 0.1 s push
at the pelvis that the robot survives (balanced: no CoM outside the polygon, no foot losing
contact, no fall), by bisection: each round runs one push per direction still open, at the
middle of its bracket, as one batch of variants. :func:`capture_point_bound_N` is the physical
bound for the ankle strategy alone (``shared/reference/balance-bounds.md``): the CoM's velocity
jump I / m must leave the capture point inside the polygon, I_max = m w d.

:func:`analyze_robustness` (``teleop-drake analyze robustness``) adds the operator-disturbance
threshold (band-limited random handle forces of rising rms, several seeds, the coupling never
cut by the dead-man: the largest rms at which every run up to it kept its balance) and experiment III's tolerance of its settings (a
grid of the null-space angular saturation and the operator's reaching speed), and writes
``robustness.json``, the figures ``push_envelope.png``, ``operator_disturbance.png`` and
``experiment3_settings.png``, and each sweep's ``results.csv``.

``python -m teleop_drake.analysis.robustness`` prints the push envelope's table for ``stand``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from teleop_drake.analysis.sweep import (
    dask_client,
    print_row,
    run_variants,
    scenario_variant,
    write_results_csv,
)
from teleop_drake.common.errors import UserError

#: The eight directions of the push envelope (deg, counter-clockwise from +x, forward).
PUSH_DIRECTIONS_DEG = (0, 45, 90, 135, 180, 225, 270, 315)


@dataclass
class PushResult:
    """One push: direction (deg), force (N), whether the robot stayed balanced, and the ending."""

    direction_deg: float
    force_N: float
    balanced: bool
    ending: str


def run_push(scenario_name: str, direction_deg: float, force_N: float, duration_s: float = 0.1) -> PushResult:
    """Runs ``scenario_name`` (a standing scenario) with a push of ``force_N`` along
    ``direction_deg`` at the pelvis from t = 1 s for ``duration_s``; 3 s in all."""
    from teleop_drake.builders.scenario import load_scenario
    from teleop_drake.simulation.run import RunOptions, run_scenario

    scenario = scenario_variant(
        load_scenario(scenario_name), push_variant(direction_deg, force_N, duration_s)
    )
    out = f"/tmp/teleop_drake_push/{scenario_name}_{direction_deg:g}_{force_N:g}_{os.getpid()}"
    result = run_scenario(scenario, RunOptions(output_dir=out, realtime_rate=0.0, meshcat=False), echo=False)
    return PushResult(direction_deg, force_N, bool(result.summary["balanced"]), result.summary["ending"])


#: The disturbance runs' master speed limit, m/s: far above any handle's speed, so that no pose
#: jump (fault 2) cuts the coupling and the robot-side limits alone must hold the robot (as in
#: the robust-loop issue's runs "with the coupling never cut"). With the dead-man on, a strong
#: random force trips it at once and the hands are held: the run then tests the dead-man.
COUPLING_NEVER_CUT_MAX_SPEED_M_S = 1000.0


def push_variant(direction_deg: float, force_N: float, duration_s: float = 0.1) -> dict[str, object]:
    """The assignments of a push variant: ``force_N`` along ``direction_deg`` at the pelvis from
    t = 1 s for ``duration_s``, 3 s in all, stopping on a loss of balance (run_push's and the
    push envelope's)."""
    angle = math.radians(direction_deg)
    force = [force_N * math.cos(angle), force_N * math.sin(angle), 0.0]
    return {
        "pushes": [{"body": "pelvis", "force_N": force, "start_s": 1.0, "duration_s": duration_s}],
        "duration_s": 3.0,
        "stop_on_lost_balance": True,
    }


def push_envelope_on(
    client,
    base,
    directions_deg: tuple[float, ...],
    low_N: float,
    high_N: float,
    tolerance_N: float,
    output_dir: Path,
    echo: bool = False,
) -> tuple[dict[float, float], list[dict]]:
    """The bisection of :func:`push_envelope` on ``client``'s cluster: the first round runs
    every direction's ``low_N`` and ``high_N``, each later round the middle of every open
    bracket. A variant that fails to run counts as not survived. Returns the envelope and
    every push's row (with ``direction_deg`` and ``force_N``)."""
    rows: list[dict] = []
    brackets = {d: [low_N, high_N] for d in directions_deg}
    envelope: dict[float, float] = {}

    def batch(pushes: list[tuple[float, float]]) -> list[bool]:
        first = len(rows)

        def say(row, done, total):
            d, f = pushes[row["variant"] - first]
            outcome = row["ending"] if row["status"] == "ok" else f"{row['status']}: {row['error']}"
            balanced = row["status"] == "ok" and row["balanced"]
            print(
                f"[{done}/{total}] push {d:g} deg, {f:.1f} N: {outcome}, {'balanced' if balanced else 'not balanced'}",
                flush=True,
            )

        got = run_variants(
            client,
            base,
            [push_variant(d, f) for d, f in pushes],
            output_dir=output_dir,
            first_index=first,
            on_result=say if echo else None,
        )
        for (d, f), row in zip(pushes, got, strict=True):
            row.update(direction_deg=d, force_N=f)
        rows.extend(got)
        return [r["status"] == "ok" and bool(r["balanced"]) for r in got]

    first = batch([(d, f) for d in directions_deg for f in (low_N, high_N)])
    for k, d in enumerate(directions_deg):
        low_ok, high_ok = first[2 * k], first[2 * k + 1]
        if not low_ok:
            envelope[d] = 0.0
        elif high_ok:
            envelope[d] = high_N
    while True:
        open_brackets = [
            d for d in directions_deg if d not in envelope and np.diff(brackets[d])[0] > tolerance_N
        ]
        if not open_brackets:
            break
        middles = [(d, 0.5 * sum(brackets[d])) for d in open_brackets]
        for (d, f), ok in zip(middles, batch(middles), strict=True):
            brackets[d][0 if ok else 1] = f
    for d in directions_deg:
        envelope.setdefault(d, brackets[d][0])
    return {d: envelope[d] for d in directions_deg}, rows


def push_envelope(
    scenario_name: str = "stand",
    directions_deg: tuple[float, ...] = PUSH_DIRECTIONS_DEG,
    low_N: float = 40.0,
    high_N: float = 400.0,
    tolerance_N: float = 10.0,
    workers: int = 2,
    scheduler: str | None = None,
    output_dir: str | Path = "/tmp/teleop_drake_push",
) -> dict[float, float]:
    """The largest survived 0.1 s pelvis push per direction (N), to within tolerance_N: the
    bisection's last survived force (0 when even low_N is not survived, high_N when it is), on a
    local Dask cluster of ``workers`` processes or on ``scheduler``."""
    from teleop_drake.builders.scenario import load_scenario

    base = load_scenario(scenario_name)
    out = Path(output_dir) / f"{Path(scenario_name).stem}_{os.getpid()}"
    with dask_client(scheduler, workers) as client:
        envelope, _ = push_envelope_on(client, base, tuple(directions_deg), low_N, high_N, tolerance_N, out)
    return envelope


def capture_point_bound_N(
    margin_m: float, duration_s: float = 0.1, mass_kg: float = 76.4, com_height_m: float = 0.94
) -> float:
    """The ankle-strategy bound on a push of duration_s at about CoM height: m w d / duration (N)."""
    omega = math.sqrt(9.81 / com_height_m)
    return mass_kg * omega * margin_m / duration_s


def polygon_margin_m(direction_deg: float, polygon_W: np.ndarray, p_WCm_xy: np.ndarray) -> float:
    """The distance (m) from the CoM's ground projection to the polygon's boundary along a direction."""
    from teleop_drake.maths.polygon import polygon_edges

    u = np.array([math.cos(math.radians(direction_deg)), math.sin(math.radians(direction_deg))])
    normals, offsets = polygon_edges(polygon_W)
    rates = normals @ u
    slack = offsets - normals @ p_WCm_xy
    return float(min(s / r for s, r in zip(slack, rates, strict=True) if r > 1e-12))


@dataclass
class RobustnessOptions:
    """``teleop-drake analyze robustness``'s settings (each has a flag of its name, dashes for
    underscores: ``--push-tolerance-N``; ``--output`` for output_dir).

    Fields:
        output_dir: where robustness.json, the figures and the sweeps' results go.
        push_scenario: the standing scenario pushed. directions_deg: the pushes' directions
            (deg, counter-clockwise from forward). push_low_N, push_high_N: the bisection's
            bracket, N. push_tolerance_N: it stops when the bracket is this narrow, N.
        disturbance_scenario: the loop with random handle forces (operator "disturbance").
        disturbance_rms_N: the random forces' rms per axis, rising, N. disturbance_seeds: the
            random forces' seeds at each level. disturbance_duration_s: simulated s per run.
        experiment_scenario: experiment III. angular_speeds_rad_s: its null-space angular
            saturation (teleop.nullspace.max_com_angular_speed_rad_s), rad/s. reach_speeds_m_s:
            the operator's reaching speed (teleop.human.reach_speed_m_s), m/s.
            experiment_duration_s: simulated s per run (the paper's experiment runs 50 s).
    """

    output_dir: str = "output/analysis/robustness"
    push_scenario: str = "stand"
    directions_deg: tuple[float, ...] = PUSH_DIRECTIONS_DEG
    push_low_N: float = 40.0
    push_high_N: float = 400.0
    push_tolerance_N: float = 10.0
    disturbance_scenario: str = "operator_disturbance"
    disturbance_rms_N: tuple[float, ...] = (15.0, 30.0, 60.0, 120.0, 240.0)
    disturbance_seeds: tuple[int, ...] = (0, 1)
    disturbance_duration_s: float = 10.0
    experiment_scenario: str = "experiment3"
    angular_speeds_rad_s: tuple[float, ...] = (0.02, 0.06, 0.2)
    reach_speeds_m_s: tuple[float, ...] = (0.02, 0.03, 0.05)
    experiment_duration_s: float = 30.0


def _number_list(kind):
    def parse(text: str):
        try:
            values = tuple(kind(v) for v in text.split(",") if v.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be a comma-separated list of numbers, got {text!r}"
            ) from None
        if not values:
            raise argparse.ArgumentTypeError(f"must name at least one value, got {text!r}")
        return values

    return parse


#: What each ``analyze robustness`` flag sets (RobustnessOptions' fields).
_FLAG_HELP = {
    "output_dir": "folder for robustness.json, the figures and each part's results.csv",
    "push_scenario": "the standing scenario pushed",
    "directions_deg": "push directions, deg counter-clockwise from forward",
    "push_low_N": "the bisection's lower end, N",
    "push_high_N": "the bisection's upper end, N",
    "push_tolerance_N": "the bisection stops at a bracket this narrow, N",
    "disturbance_scenario": "the loop with random handle forces (operator: disturbance)",
    "disturbance_rms_N": "random handle force rms per axis, rising, N",
    "disturbance_seeds": "seeds of the random forces at each level",
    "disturbance_duration_s": "simulated s per disturbance run",
    "experiment_scenario": "experiment III",
    "angular_speeds_rad_s": "null-space angular saturation, rad/s (teleop.nullspace.max_com_angular_speed_rad_s)",
    "reach_speeds_m_s": "the operator's reaching speed, m/s (teleop.human.reach_speed_m_s)",
    "experiment_duration_s": "simulated s per experiment III run (the paper's: 50)",
}


def add_robustness_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``analyze robustness``: one per RobustnessOptions field, dashes for underscores."""
    defaults = RobustnessOptions()
    lists = {
        "directions_deg": float,
        "disturbance_rms_N": float,
        "disturbance_seeds": int,
        "angular_speeds_rad_s": float,
        "reach_speeds_m_s": float,
    }
    for name, value in asdict(defaults).items():
        flag = "--output" if name == "output_dir" else "--" + name.replace("_", "-")
        if name in lists:
            text = ",".join(f"{v:g}" for v in value)
            parser.add_argument(
                flag,
                type=_number_list(lists[name]),
                default=value,
                help=f"{_FLAG_HELP[name]}; comma list (default {text})",
            )
        elif isinstance(value, float):
            parser.add_argument(
                flag, type=float, default=value, help=f"{_FLAG_HELP[name]} (default {value:g})"
            )
        else:
            parser.add_argument(flag, default=value, dest=name, help=f"{_FLAG_HELP[name]} (default {value})")


def robustness_options(args: argparse.Namespace) -> RobustnessOptions:
    """The options from parsed ``analyze robustness`` flags, checked: a bad one names its flag."""
    values = {name: getattr(args, name) for name in asdict(RobustnessOptions())}
    options = RobustnessOptions(**values)
    checks = {
        "--push-tolerance-N": options.push_tolerance_N > 0,
        "--push-low-N": 0 <= options.push_low_N,
        "--push-high-N": options.push_high_N > options.push_low_N,
        "--disturbance-duration-s": options.disturbance_duration_s > 0,
        "--experiment-duration-s": options.experiment_duration_s > 0,
        "--disturbance-rms-N": all(v >= 0 for v in options.disturbance_rms_N),
    }
    for flag, ok in checks.items():
        if not ok:
            raise UserError(f"{flag} = {getattr(options, flag[2:].replace('-', '_'))!r} is out of range")
    return options


def disturbance_threshold(
    levels: tuple[float, ...], balanced: np.ndarray
) -> tuple[float | None, float | None]:
    """From ``balanced[i, j]`` (level i, seed j): the largest level at which every run at it and
    at every lower level kept its balance (None when the lowest did not), and the lowest level
    at which a run did not (None when none failed)."""
    order = np.argsort(levels)
    held, first_failure = None, None
    for i in order:
        if np.all(balanced[i]):
            if first_failure is None:
                held = float(levels[i])
        elif first_failure is None:
            first_failure = float(levels[i])
    return held, first_failure


def push_bounds_N(scenario_name: str, directions_deg) -> dict[float, float]:
    """The ankle strategy's bound per direction for the scenario's first state."""
    from teleop_drake.blocks.support_polygon import foot_contacts_from_kinematics
    from teleop_drake.builders.balancing import build_balancing_diagram
    from teleop_drake.builders.scenario import load_scenario
    from teleop_drake.maths.compliance import GRAVITY_M_S2
    from teleop_drake.maths.polygon import support_polygon

    scenario = load_scenario(scenario_name)
    _, systems = build_balancing_diagram(scenario)
    kin = systems.initial_kinematics
    polygon = support_polygon(
        foot_contacts_from_kinematics(kin, systems.cops),
        scenario.balancer.f_min_N,
        kin.mass_kg * GRAVITY_M_S2,
    )
    return {
        d: capture_point_bound_N(
            polygon_margin_m(d, polygon, kin.p_WCm[:2]), mass_kg=kin.mass_kg, com_height_m=kin.p_WCm[2]
        )
        for d in directions_deg
    }


def analyze_robustness(
    options: RobustnessOptions, *, scheduler: str | None = None, workers: int = 2, echo: bool = True
) -> dict:
    """Runs the three robustness sweeps on one Dask cluster and writes their results, figures and
    robustness.json (returned)."""
    from teleop_drake.builders.scenario import load_scenario

    out = Path(options.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    say = (lambda text: print(text, flush=True)) if echo else (lambda text: None)
    bounds = push_bounds_N(options.push_scenario, options.directions_deg)
    pushes = load_scenario(options.push_scenario)
    disturbance = load_scenario(options.disturbance_scenario)
    experiment = load_scenario(options.experiment_scenario)
    with dask_client(scheduler, workers) as client:
        say(f"push envelope: {options.push_scenario}, {len(options.directions_deg)} directions")
        envelope, push_rows = push_envelope_on(
            client,
            pushes,
            tuple(options.directions_deg),
            options.push_low_N,
            options.push_high_N,
            options.push_tolerance_N,
            out / "push_envelope",
            echo=echo,
        )
        write_results_csv(push_rows, ["direction_deg", "force_N"], out / "push_envelope" / "results.csv")

        def grid_part(scenario, fields: list[str], grid, constants: dict, name: str, duration_s: float):
            """One grid of variants (each ``fields`` set to a grid point, plus ``constants``),
            its results.csv written as soon as it ends."""
            rows = run_variants(
                client,
                scenario,
                [dict(zip(fields, point, strict=True)) | constants for point in grid],
                output_dir=out / name,
                duration_s=duration_s,
                on_result=print_row if echo else None,
            )
            write_results_csv(rows, fields, out / name / "results.csv")
            return rows

        say(f"operator disturbance: {options.disturbance_scenario}, rms {options.disturbance_rms_N} N")
        disturbance_rows = grid_part(
            disturbance,
            ["teleop.disturbance.random_force_rms_N", "teleop.disturbance.seed"],
            [(r, s) for r in options.disturbance_rms_N for s in options.disturbance_seeds],
            {"teleop.master.max_speed_m_s": COUPLING_NEVER_CUT_MAX_SPEED_M_S},
            "operator_disturbance",
            options.disturbance_duration_s,
        )
        say(f"experiment III's settings: {options.experiment_scenario}")
        experiment_rows = grid_part(
            experiment,
            ["teleop.nullspace.max_com_angular_speed_rad_s", "teleop.human.reach_speed_m_s"],
            [(a, v) for a in options.angular_speeds_rad_s for v in options.reach_speeds_m_s],
            {},
            "experiment3_settings",
            options.experiment_duration_s,
        )

    def ok(row) -> bool:
        return row["status"] == "ok" and bool(row["balanced"])

    def coupled(row) -> bool:
        return row["status"] == "ok" and not row.get("operator_faults")

    shape = (len(options.disturbance_rms_N), len(options.disturbance_seeds))
    disturbance_coupled = np.array([coupled(r) for r in disturbance_rows]).reshape(shape)
    # A run whose coupling was cut (an operator fault held the hands) did not test the loop: it
    # counts as not held.
    disturbance_ok = np.array([ok(r) for r in disturbance_rows]).reshape(shape) & disturbance_coupled
    held, failed_at = disturbance_threshold(tuple(options.disturbance_rms_N), disturbance_ok)
    shape = (len(options.angular_speeds_rad_s), len(options.reach_speeds_m_s))
    experiment_ok = np.array([ok(r) for r in experiment_rows]).reshape(shape)
    reach = np.array(
        [np.nan if r.get("max_reach_right_m") is None else r["max_reach_right_m"] for r in experiment_rows],
        float,
    ).reshape(shape)
    every = [*push_rows, *disturbance_rows, *experiment_rows]
    summary = {
        "push_envelope": {
            "scenario": options.push_scenario,
            "push": "0.1 s at the pelvis from t = 1 s",
            "survived_N": {f"{d:g}": f for d, f in envelope.items()},
            "ankle_strategy_bound_N": {f"{d:g}": b for d, b in bounds.items()},
            "tolerance_N": options.push_tolerance_N,
            "bracket_N": [options.push_low_N, options.push_high_N],
            "runs": len(push_rows),
        },
        "operator_disturbance": {
            "scenario": options.disturbance_scenario,
            "duration_s": options.disturbance_duration_s,
            "rms_N": list(options.disturbance_rms_N),
            "seeds": list(options.disturbance_seeds),
            "coupling": "never cut (teleop.master.max_speed_m_s 1000: no pose-jump fault)",
            "balanced": disturbance_ok.tolist(),
            "coupling_cut": (~disturbance_coupled).tolist(),
            "held_up_to_rms_N": held,
            "first_failure_rms_N": failed_at,
        },
        "experiment3_settings": {
            "scenario": options.experiment_scenario,
            "duration_s": options.experiment_duration_s,
            "max_com_angular_speed_rad_s": list(options.angular_speeds_rad_s),
            "reach_speed_m_s": list(options.reach_speeds_m_s),
            "balanced": experiment_ok.tolist(),
            "max_reach_right_m": [[None if not np.isfinite(x) else float(x) for x in row] for row in reach],
            "all_balanced": bool(experiment_ok.all()),
        },
        "runs": len(every),
        "failed_to_run": [
            {"variant_dir": r["output_dir"], "status": r["status"], "error": r["error"]}
            for r in every
            if r["status"] != "ok"
        ],
        "wall_s": time.perf_counter() - started,
    }
    (out / "robustness.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_robustness_figures(summary, out)
    say(
        f"wrote {out}/ (robustness.json, push_envelope.png, operator_disturbance.png, experiment3_settings.png)"
    )
    return summary


def write_robustness_figures(summary: dict, output_dir: str | Path) -> list[Path]:
    """Draws push_envelope.png, operator_disturbance.png and experiment3_settings.png from a
    robustness summary (what analyze_robustness returns and writes as robustness.json)."""
    from teleop_drake.analysis.robustness_plots import (
        plot_disturbance_map,
        plot_experiment_map,
        plot_push_envelope,
    )

    out = Path(output_dir)
    pushes = summary["push_envelope"]
    disturbance = summary["operator_disturbance"]
    settings = summary["experiment3_settings"]
    reach = np.array(
        [[np.nan if x is None else x for x in row] for row in settings["max_reach_right_m"]], dtype=float
    )
    return [
        plot_push_envelope(
            {float(d): f for d, f in pushes["survived_N"].items()},
            {float(d): b for d, b in pushes["ankle_strategy_bound_N"].items()},
            out / "push_envelope.png",
            pushes["scenario"],
        ),
        plot_disturbance_map(
            disturbance["rms_N"],
            disturbance["seeds"],
            np.array(disturbance["balanced"]),
            out / "operator_disturbance.png",
        ),
        plot_experiment_map(
            settings["max_com_angular_speed_rad_s"],
            settings["reach_speed_m_s"],
            np.array(settings["balanced"]),
            reach,
            out / "experiment3_settings.png",
        ),
    ]


def main(argv: list[str] | None = None) -> int:
    """``python -m teleop_drake.analysis.robustness``: prints the push envelope's table."""
    parser = argparse.ArgumentParser(
        prog="python -m teleop_drake.analysis.robustness",
        description="The push envelope of a standing scenario: per direction, the largest 0.1 s push "
        "at the pelvis the robot survives (bisection to --tolerance), beside the ankle strategy's bound. "
        "It runs on a local Dask cluster; teleop-drake analyze robustness does more.",
    )
    parser.add_argument("--scenario", default="stand", help="a standing scenario (default stand)")
    parser.add_argument(
        "--directions",
        default=",".join(f"{d:g}" for d in PUSH_DIRECTIONS_DEG),
        help="directions in degrees, counter-clockwise from forward, comma-separated (default all eight)",
    )
    parser.add_argument("--tolerance", type=float, default=10.0, help="bisection tolerance, N (default 10)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    args = parser.parse_args(argv)
    directions = tuple(float(d) for d in args.directions.split(",") if d.strip())
    bounds = push_bounds_N(args.scenario, directions)
    envelope = push_envelope(args.scenario, directions, tolerance_N=args.tolerance, workers=args.workers)
    print("| direction | survived (N, 0.1 s at the pelvis) | ankle-strategy bound (N) |")
    print("|---|---|---|")
    for d, f in envelope.items():
        print(f"| {d:g} deg | {f:.0f} | {bounds[d]:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
