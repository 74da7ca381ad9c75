"""The paper's experiments I-III (Sec. IV): figures, figures of merit, the comparison table.

``teleop-drake run experiment3`` (the README's main job) runs one; ``teleop-drake
experiments`` runs all three and writes ``results.md`` beside the paper's numbers.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from teleop_drake.maths.haptics import HapticConfig

from teleop_drake.common.files import prepare_output_dir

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
    from teleop_drake.maths.haptics import HapticConfig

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
    from teleop_drake.maths.null_space import FIRST_TERMS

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
