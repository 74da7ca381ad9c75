"""Robustness checks of the closed loop: the push envelope of a standing scenario.

:func:`push_envelope` finds, for each horizontal direction, the largest force of a 0.1 s push
at the pelvis that the robot survives (balanced: no CoM outside the polygon, no foot losing
contact, no fall), by bisection. :func:`capture_point_bound_N` is the physical bound for the
ankle strategy alone (``shared/reference/balance-bounds.md``): the CoM's velocity jump I / m
must leave the capture point inside the polygon, I_max = m w d.

``python -m teleop_drake.analysis.robustness`` prints the table for ``stand``.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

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
    from teleop_drake.builders.scenario import PushConfig, load_scenario
    from teleop_drake.simulation.run import RunOptions, run_scenario

    scenario = load_scenario(scenario_name)
    angle = math.radians(direction_deg)
    scenario.pushes = [
        PushConfig("pelvis", [force_N * math.cos(angle), force_N * math.sin(angle), 0.0], 1.0, duration_s)
    ]
    scenario.duration_s = 3.0
    scenario.stop_on_lost_balance = True
    out = f"/tmp/teleop_drake_push/{scenario_name}_{direction_deg:g}_{force_N:g}_{os.getpid()}"
    result = run_scenario(scenario, RunOptions(output_dir=out, realtime_rate=0.0, meshcat=False), echo=False)
    return PushResult(direction_deg, force_N, bool(result.summary["balanced"]), result.summary["ending"])


def _bisect(args) -> tuple[float, float]:
    scenario_name, direction_deg, low_N, high_N, tolerance_N = args
    # Invariant: low survives (checked), high does not (or is the search's ceiling).
    if not run_push(scenario_name, direction_deg, low_N).balanced:
        return direction_deg, 0.0
    if run_push(scenario_name, direction_deg, high_N).balanced:
        return direction_deg, high_N
    while high_N - low_N > tolerance_N:
        mid = 0.5 * (low_N + high_N)
        if run_push(scenario_name, direction_deg, mid).balanced:
            low_N = mid
        else:
            high_N = mid
    return direction_deg, low_N


def push_envelope(
    scenario_name: str = "stand",
    directions_deg: tuple[float, ...] = PUSH_DIRECTIONS_DEG,
    low_N: float = 40.0,
    high_N: float = 400.0,
    tolerance_N: float = 10.0,
    workers: int = 2,
) -> dict[float, float]:
    """The largest survived 0.1 s pelvis push per direction (N), to within tolerance_N: the
    bisection's last survived force (0 when even low_N is not survived, high_N when it is)."""
    jobs = [(scenario_name, d, low_N, high_N, tolerance_N) for d in directions_deg]
    with ProcessPoolExecutor(workers) as pool:
        return dict(pool.map(_bisect, jobs))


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


def main(argv: list[str] | None = None) -> int:
    """``python -m teleop_drake.analysis.robustness``: prints the push envelope's table."""
    import argparse

    from teleop_drake.blocks.support_polygon import foot_contacts_from_kinematics
    from teleop_drake.builders.balancing import build_balancing_diagram
    from teleop_drake.builders.scenario import load_scenario
    from teleop_drake.maths.compliance import GRAVITY_M_S2
    from teleop_drake.maths.polygon import support_polygon

    parser = argparse.ArgumentParser(
        prog="python -m teleop_drake.analysis.robustness",
        description="The push envelope of a standing scenario: per direction, the largest 0.1 s push "
        "at the pelvis the robot survives (bisection to --tolerance), beside the ankle strategy's bound.",
    )
    parser.add_argument("--scenario", default="stand", help="a standing scenario (default stand)")
    parser.add_argument(
        "--directions",
        default=",".join(f"{d:g}" for d in PUSH_DIRECTIONS_DEG),
        help="directions in degrees, counter-clockwise from forward, comma-separated (default all eight)",
    )
    parser.add_argument("--tolerance", type=float, default=10.0, help="bisection tolerance, N (default 10)")
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    args = parser.parse_args(argv)
    directions = tuple(float(d) for d in args.directions.split(",") if d.strip())
    scenario = load_scenario(args.scenario)
    _, systems = build_balancing_diagram(scenario)
    kin = systems.initial_kinematics
    polygon = support_polygon(
        foot_contacts_from_kinematics(kin, systems.cops),
        scenario.balancer.f_min_N,
        kin.mass_kg * GRAVITY_M_S2,
    )
    envelope = push_envelope(args.scenario, directions, tolerance_N=args.tolerance, workers=args.workers)
    print("| direction | survived (N, 0.1 s at the pelvis) | ankle-strategy bound (N) |")
    print("|---|---|---|")
    for d, f in envelope.items():
        bound = capture_point_bound_N(
            polygon_margin_m(d, polygon, kin.p_WCm[:2]), mass_kg=kin.mass_kg, com_height_m=kin.p_WCm[2]
        )
        print(f"| {d:g} deg | {f:.0f} | {bound:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
