"""The paper's experiments I-III (Sec. IV): figures, figures of merit, the comparison table.

``teleop-drake run experiment3`` (the README's main job) runs one; ``teleop-drake
experiments`` runs all three and writes ``results.md`` beside the paper's numbers.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from teleop_drake.blocks.haptic_feedback import HapticConfig

EXPERIMENTS = ("experiment1", "experiment2", "experiment3")

#: The paper's results (Sec. IV): hand reach along x (m), whether balance was lost.
PAPER_RESULTS = {
    "experiment1": {
        "guidance": "off",
        "null_space": "off",
        "reach_right_m": 0.527,
        "reach_left_m": None,
        "lost_balance": True,
        "com": "crossed the polygon's front edge; the right foot lost contact",
    },
    "experiment2": {
        "guidance": "on",
        "null_space": "off",
        "reach_right_m": 0.527 + 0.349,
        "reach_left_m": None,
        "lost_balance": False,
        "com": "stayed inside; the left hand went back following the cue",
    },
    "experiment3": {
        "guidance": "on",
        "null_space": "on",
        "reach_right_m": 0.914,
        "reach_left_m": 0.914,
        "lost_balance": False,
        "com": "stayed near the centre until the hands were near 60 cm",
    },
}


def polygon_x_extent(log: dict) -> tuple[np.ndarray, np.ndarray]:
    """The support polygon's back and front edges along x (m) at each sample."""
    v = log["support_polygon_vertices_W_m"]
    xs = v[:, 0::2]
    return np.nanmin(xs, axis=1), np.nanmax(xs, axis=1)


def min_edge_distances(log: dict) -> np.ndarray:
    """At each sample, the CoM's ground projection's distance to the nearest polygon edge (m, < 0 outside)."""
    from teleop_drake.maths.polygon import signed_distance_to_edges

    out = np.empty(len(log["time_s"]))
    for i, row in enumerate(log["support_polygon_vertices_W_m"]):
        vertices = row[np.isfinite(row)].reshape(-1, 2)
        out[i] = (
            signed_distance_to_edges(vertices, log["com_position_W_m"][i, :2]).min()
            if len(vertices) >= 3
            else np.nan
        )
    return out


def experiment_metrics(log: dict, lost_balance_time_s: float | None = None) -> dict:
    """The figures of merit of a teleoperation run.

    max_reach_right_m, max_reach_left_m: the hands' largest x (world, m) while the robot kept its
    balance (up to ``lost_balance_time_s`` when given: the paper's reach "before hitting the
    support polygon's edge"); max_reach_time_s: when the right hand was there.
    at_max_reach: what held the right hand there: alpha, the CoM's distance to the nearest
    edge, each hand's distance to the CoM (m), and the command limits that acted (the
    desired CoM, right hand, left hand poses; the hands' speed or acceleration).
    min_edge_distance_m: the CoM's smallest distance to a polygon edge (m; < 0: it left).
    peak_cue_force_N: the largest cue force on either handle (N).
    com_x_range_m: the CoM's smallest and largest x. com_stays_near_centre_until_hand_x_m: the
    hands' (mean) x when the CoM first strayed more than 1 cm from the polygon's centroid.
    cue_force_below_10pct_until_hand_x_m: the hands' x when a cue first exceeded 10 % of F_max.
    """
    from teleop_drake.maths.polygon import polygon_centroid

    hands = log["end_effector_positions_W_m"]
    com = log["com_position_W_m"]
    edges = min_edge_distances(log)
    balanced = (
        np.ones(len(log["time_s"]), bool)
        if lost_balance_time_s is None
        else log["time_s"] <= lost_balance_time_s + 1e-9
    )
    i_max = int(np.argmax(np.where(balanced, hands[:, 6], -np.inf)))
    flags = log.get("command_limited")
    hand_to_com = [float(np.linalg.norm(hands[i_max, 3 * k : 3 * k + 3] - com[i_max])) for k in (2, 3)]
    force = log["feedback_force"]
    cue = np.maximum(np.linalg.norm(force[:, 3:6], axis=1), np.linalg.norm(force[:, 9:12], axis=1))
    row = log["support_polygon_vertices_W_m"][0]
    centroid = polygon_centroid(row[np.isfinite(row)].reshape(-1, 2))
    mean_hand_x = 0.5 * (hands[:, 6] + hands[:, 9])
    strayed = np.nonzero(np.linalg.norm(com[:, :2] - centroid, axis=1) > 0.01)[0]
    return {
        "max_reach_right_m": float(hands[balanced, 6].max()),
        "max_reach_left_m": float(hands[balanced, 9].max()),
        "max_reach_time_s": float(log["time_s"][i_max]),
        "at_max_reach": {
            "alpha": float(log["alpha"][i_max, 0]) if "alpha" in log else None,
            "edge_distance_m": float(edges[i_max]),
            "hand_to_com_m": hand_to_com,
            "command_limited": [bool(x > 0.5) for x in flags[i_max]] if flags is not None else None,
        },
        "initial_hand_x_m": float(hands[0, 6]),
        "min_edge_distance_m": float(np.nanmin(edges)),
        "peak_cue_force_N": float(cue.max()),
        "com_x_range_m": [float(com[:, 0].min()), float(com[:, 0].max())],
        "polygon_centroid_m": [float(centroid[0]), float(centroid[1])],
        "com_stays_near_centre_until_hand_x_m": float(mean_hand_x[strayed[0]]) if len(strayed) else None,
        "cue_force_peak_by_hand_x": [
            [float(x), float(f)] for x, f in zip(mean_hand_x[::50], cue[::50], strict=True)
        ],
    }


def write_figures(log: dict, out_dir: Path, title: str, max_force_N: float | None = None) -> list[Path]:
    """Fig. 4-6 (x of hands, cue forces, CoM x with the polygon's edges, potentials) and
    Fig. 7 (right hand and CoM in the sagittal plane), as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = log["time_s"]
    hands = log["end_effector_positions_W_m"]
    com = log["com_position_W_m"]
    back, front = polygon_x_extent(log)
    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    axes[0].plot(t, hands[:, 6], label="right hand")
    axes[0].plot(t, hands[:, 9], label="left hand")
    axes[0].set_ylabel("hand x (m)")
    axes[0].legend(loc="upper left")
    axes[0].set_title(title)
    force = log["feedback_force"]
    axes[1].plot(t, force[:, 3], label="right handle")
    axes[1].plot(t, force[:, 9], label="left handle")
    if max_force_N:
        axes[1].axhline(-max_force_N, color="grey", lw=0.8, ls=":")
        axes[1].axhline(max_force_N, color="grey", lw=0.8, ls=":", label="±F_max")
    axes[1].set_ylabel("cue force x (N)")
    axes[1].legend(loc="upper left")
    axes[2].plot(t, com[:, 0], label="CoM x")
    axes[2].plot(t, back, "k--", lw=1, label="polygon edges")
    axes[2].plot(t, front, "k--", lw=1)
    axes[2].set_ylabel("x (m)")
    axes[2].legend(loc="upper left")
    axes[3].semilogy(t, np.maximum(log["balance_potential"][:, 0], 1e-6), label="H_b")
    axes[3].semilogy(t, np.maximum(log["workspace_potential"][:, 0], 1e-6), label="H_d")
    axes[3].set_ylabel("potential")
    axes[3].set_xlabel("time (s)")
    axes[3].legend(loc="upper left")
    fig.tight_layout()
    series = out_dir / "fig_timeseries.png"
    fig.savefig(series, dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(hands[:, 6], hands[:, 8], label="right hand")
    ax.plot(com[:, 0], com[:, 2], label="CoM")
    ax.plot(hands[0, 6], hands[0, 8], "ko", ms=4)
    ax.plot(com[0, 0], com[0, 2], "ko", ms=4, label="start")
    ax.axvline(back[0], color="k", ls="--", lw=1, label="polygon edges")
    ax.axvline(front[0], color="k", ls="--", lw=1)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal")
    ax.set_title(f"{title}: sagittal plane")
    ax.legend(loc="lower right")
    fig.tight_layout()
    sagittal = out_dir / "fig_sagittal.png"
    fig.savefig(sagittal, dpi=110)
    plt.close(fig)
    return [series, sagittal]


def _cm(x) -> str:
    return "—" if x is None else f"{100 * x:.1f} cm"


def balance_loss(summary: dict) -> tuple[bool, str, float | None]:
    """(balance lost, how: the first of "CoM left the polygon", "contact lost", "fell", when (s))."""
    words = {"lost_balance": "CoM left the polygon", "contact_lost": "contact lost", "fell": "fell"}
    seen = [(summary[f"{name}_time_s"], words[name]) for name in words if summary.get(name)]
    if not seen:
        return False, "", None
    when, how = min(seen)
    return True, how, when


def reach_limit(summary: dict, config: HapticConfig | None = None) -> str:
    """What held the right hand at its furthest reach, in words, from the summary's at_max_reach
    (the proximity alpha of eq. 20 and its parts, the command limits that acted); config: the
    run's haptics settings (default: HapticConfig())."""
    from teleop_drake.blocks.haptic_feedback import HapticConfig

    if summary.get("lost_balance"):
        return "the CoM crossed the polygon's edge"
    at = summary.get("at_max_reach") or {}
    config = config or HapticConfig()
    parts = []
    d = at.get("edge_distance_m")
    if d is not None and d <= config.polygon_activation_distance_m:
        parts.append(f"the balance constraint (CoM {100 * d:.1f} cm from the edge)")
    right = (at.get("hand_to_com_m") or [0.0])[0]
    if right >= config.hand_activation_distance_m:
        parts.append(f"the hand-CoM limit ({right:.2f} m)")
    flags = at.get("command_limited") or []
    if len(flags) >= 2 and flags[1]:
        parts.append("the right hand's pose limits")
    if not parts:
        return "none of the loop's constraints or limits"
    alpha = at.get("alpha")
    return " and ".join(parts) + (f", alpha = {alpha:.2f}" if alpha is not None else "")


def results_table(results: dict[str, dict]) -> str:
    """A Markdown table of this project's figures beside the paper's."""
    from teleop_drake.builders.scenario import load_scenario

    lines = [
        "| experiment | guidance | null-space | reach right (paper / here) | reach left (paper / here) "
        "| lost balance (paper / here) | closest CoM-edge distance | peak cue force | right hand held by "
        "| CoM (paper) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in EXPERIMENTS:
        if name not in results:
            continue
        paper, here = PAPER_RESULTS[name], results[name]
        lost, how, when = balance_loss(here)
        lines.append(
            f"| {name[-1]} | {paper['guidance']} | {paper['null_space']} "
            f"| {_cm(paper['reach_right_m'])} / {_cm(here['max_reach_right_m'])} "
            f"| {_cm(paper['reach_left_m'])} / {_cm(here['max_reach_left_m'])} "
            f"| {'yes' if paper['lost_balance'] else 'no'} / {'yes' if lost else 'no'}"
            f"{f' ({how}, t = {when:.1f} s)' if lost else ''} "
            f"| {_cm(here['min_edge_distance_m'])} | {here['peak_cue_force_N']:.1f} N "
            f"| {reach_limit(here, load_scenario(name).teleop.haptics)} "
            f"| {paper['com']} |"
        )
    return "\n".join(lines) + "\n"


def _run_one(
    name: str, output_dir: str, progress: bool, duration_s: float | None, first_term: str | None = None
) -> dict:
    from teleop_drake.builders.scenario import load_scenario
    from teleop_drake.simulation.run import RunOptions, run_scenario

    scenario = load_scenario(name)
    if first_term is not None:
        scenario.teleop.nullspace.first_term = first_term
    options = RunOptions(
        output_dir=output_dir, realtime_rate=0.0, meshcat=False, progress=progress, duration_s=duration_s
    )
    return run_scenario(scenario, options, echo=False).summary


def _run_many(runs: list[tuple], jobs: int) -> list[dict]:
    """The summaries of _run_one(*run) for each run, in order: here when jobs is 1, else in a pool
    of that many processes (spawned: each builds its own Drake objects)."""
    if jobs <= 1:
        return [_run_one(*run) for run in runs]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(
        max_workers=min(jobs, len(runs)), mp_context=multiprocessing.get_context("spawn")
    ) as pool:
        futures = [pool.submit(_run_one, *run) for run in runs]
        return [future.result() for future in futures]


def compare_first_terms(
    output_dir: Path | str = "output/first_terms", *, jobs: int = 1, duration_s: float | None = None
) -> dict:
    """Runs experiments I-III with each reading of eq. (19)'s first term (nullspace.FIRST_TERMS),
    into output_dir/<first_term>/<experiment>/, and writes output_dir/first_terms.md: each one's
    figures beside the paper's claims."""
    from teleop_drake.blocks.null_space_integrator import FIRST_TERMS
    from teleop_drake.simulation.run import prepare_output_dir

    output_dir = prepare_output_dir(output_dir)
    cases = [(term, name) for term in FIRST_TERMS for name in EXPERIMENTS]
    summaries = _run_many(
        [(name, str(output_dir / term / name), False, duration_s, term) for term, name in cases], jobs
    )
    results = dict(zip(cases, summaries, strict=True))
    lines = [
        "| first term | I: reach (52.7 cm), tipped | II: reach (87.6 cm) | II - I (34.9 cm) "
        "| III: reach right, left (91.4 cm) | III: CoM within 1 cm of the centre until (about 60 cm) |",
        "|---|---|---|---|---|---|",
    ]
    for term in FIRST_TERMS:
        one, two, three = (results[(term, name)] for name in EXPERIMENTS)
        centred = three["com_stays_near_centre_until_hand_x_m"]
        lines.append(
            f"| `{term}` | {_cm(one['max_reach_right_m'])}, {'yes' if one['contact_lost'] else 'no'} "
            f"| {_cm(two['max_reach_right_m'])} "
            f"| {_cm(two['max_reach_right_m'] - one['max_reach_right_m'])} "
            f"| {_cm(three['max_reach_right_m'])}, {_cm(three['max_reach_left_m'])} "
            f"| {_cm(centred) if centred is not None else 'the end'} |"
        )
    table = "\n".join(lines) + "\n"
    (output_dir / "first_terms.md").write_text("# Eq. (19)'s first term on experiments I-III\n\n" + table)
    return {f"{term}/{name}": summary for (term, name), summary in results.items()}


def run_experiments(
    output_dir: Path | str = "output/experiments",
    *,
    progress: bool = True,
    duration_s: float | None = None,
    jobs: int = 1,
) -> dict[str, dict]:
    """Runs experiments I-III, each into output_dir/<name>/, and writes output_dir/results.md.

    jobs: how many run at once, each in its own process (> 1: no progress bars)."""
    from teleop_drake.builders.scenario import load_scenario
    from teleop_drake.simulation.run import prepare_output_dir

    for name in EXPERIMENTS:
        load_scenario(name)  # all validated before anything is written
    output_dir = prepare_output_dir(output_dir)
    runs = [(name, str(output_dir / name), progress and jobs == 1, duration_s, None) for name in EXPERIMENTS]
    results = dict(zip(EXPERIMENTS, _run_many(runs, jobs), strict=True))
    table = results_table(results)
    (output_dir / "results.md").write_text(
        "# Experiments I-III: this project beside the paper\n\n"
        + table
        + "\nFigures: `<experiment>/fig_timeseries.png` (Fig. 4-6 of the paper) and "
        "`<experiment>/fig_sagittal.png` (Fig. 7).\n"
    )
    (output_dir / "results.json").write_text(
        json.dumps(
            {
                k: {
                    m: v[m]
                    for m in (
                        "max_reach_right_m",
                        "max_reach_left_m",
                        "balanced",
                        "lost_balance",
                        "lost_balance_time_s",
                        "contact_lost",
                        "contact_lost_time_s",
                        "fell",
                        "fell_time_s",
                        "min_edge_distance_m",
                        "peak_cue_force_N",
                    )
                }
                for k, v in results.items()
            },
            indent=2,
        )
        + "\n"
    )
    return results
