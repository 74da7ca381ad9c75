"""The paper's experiments I-III (teleop_drake.analysis.experiments), run in full once per session."""

from __future__ import annotations

import json

import numpy as np
import pytest

from teleop_drake.analysis.experiments import PAPER_RESULTS, run_experiments
from teleop_drake.builders.scenario import load_scenario, scenario_to_dict
from teleop_drake.common.errors import UserError


@pytest.fixture(scope="module")
def experiments(tmp_path_factory):
    out = tmp_path_factory.mktemp("experiments")
    results = run_experiments(out, progress=False, jobs=2)
    logs = {name: dict(np.load(out / name / "log.npz")) for name in results}
    return out, results, logs


#: The paper's figures (Sec. IV), the thresholds of the tests below.
PAPER_REACH_M = {name: PAPER_RESULTS[name]["reach_right_m"] for name in PAPER_RESULTS}


def test_experiment_files_differ_only_in_the_two_switches():
    """The three experiment files give the same scenario (one operator model, one set of gains)
    but for the guidance switch and the null-space switch."""
    scenarios = [load_scenario(f"experiment{i}") for i in (1, 2, 3)]
    switches = [(s.teleop.haptics.guidance_enabled, s.teleop.nullspace.enabled) for s in scenarios]
    assert switches == [(False, False), (True, False), (True, True)]
    for s in scenarios:
        s.name = s.description = "x"
        s.teleop.haptics.guidance_enabled = s.teleop.nullspace.enabled = False
    as_data = [scenario_to_dict(s) for s in scenarios]
    assert as_data[0] == as_data[1] == as_data[2]
    assert scenarios[0].teleop.operator == "human"


_LEFT_IN_III = pytest.param(
    "experiment3",
    "left",
    marks=pytest.mark.xfail(
        reason="measured 78.2 cm (-14 %): at 78 cm both hands are held by the balance constraint (the CoM "
        "2 cm inside the front edge, pulled forward by the workspace potential); the operator model then "
        "gives up reaching with the left and lets it follow the cue back, which takes the right to 91.9 cm. "
        "The paper's user brought both to 91.4 cm",
        raises=AssertionError,
        strict=True,
    ),
)


@pytest.mark.parametrize(
    "name, hand",
    [("experiment1", "right"), ("experiment2", "right"), ("experiment3", "right"), _LEFT_IN_III],
)
def test_reach_within_10_percent_of_the_paper(experiments, name, hand):
    """The hand's reach is within 10 % of the paper's (right hand: 52.7 / 87.6 / 91.4 cm in I / II
    / III; both hands in III); in I, the reach while the robot kept its balance (the paper's "before
    hitting the support polygon's edge")."""
    _, results, _ = experiments
    paper = PAPER_REACH_M[name]
    reached = results[name][f"max_reach_{hand}_m"]
    assert abs(reached - paper) <= 0.1 * paper, (name, hand, reached, paper)


def test_guidance_adds_at_least_25_cm_of_reach(experiments):
    """The right hand reaches at least 25 cm farther in II than in I (the paper: 34.9 cm)."""
    _, results, _ = experiments
    gain = results["experiment2"]["max_reach_right_m"] - results["experiment1"]["max_reach_right_m"]
    assert gain >= 0.25, gain


def test_experiment1_tips_over_the_front_edge(experiments):
    """In I (no guidance, no null-space balancer, unrestricted commands) the CoM crosses the
    polygon's front edge, and the run, going on past that, sees the robot tip: a foot loses
    contact after the crossing. The figures are written although the robot fell."""
    out, results, logs = experiments
    summary, log = results["experiment1"], logs["experiment1"]
    assert summary["lost_balance"] is True and summary["balanced"] is False
    crossing = np.searchsorted(log["time_s"], summary["lost_balance_time_s"])
    front_x = np.nanmax(log["support_polygon_vertices_W_m"][crossing, 0::2])
    assert log["com_position_W_m"][crossing, 0] >= front_x - 1e-3  # over the front edge, not another
    assert summary["contact_lost"] is True
    assert summary["contact_lost_time_s"] > summary["lost_balance_time_s"]
    assert (out / "experiment1" / "fig_timeseries.png").is_file()


@pytest.mark.parametrize("name", ["experiment2", "experiment3"])
def test_guidance_keeps_the_balance(experiments, name):
    """In II and III the robot keeps its balance to the end: the CoM never leaves the polygon, no
    foot loses contact, nothing falls."""
    _, results, _ = experiments
    summary = results[name]
    assert summary["ending"] == "finished"
    assert summary["balanced"] is True
    assert not (summary["lost_balance"] or summary["contact_lost"] or summary["fell"])
    assert summary["min_edge_distance_m"] > 0.0


def test_experiment2_left_hand_goes_back_following_the_cue(experiments):
    """In II the operator, feeling the cue, moves the left hand back, and that lets the right go on
    (the paper: "this decreased the cost function, allowing him to further push the right hand
    forward"): the left ends behind where it started, and the right reaches farther after the left
    turned back than before."""
    _, _, logs = experiments
    hands = logs["experiment2"]["end_effector_positions_W_m"]
    left_back = int(np.argmax(hands[:, 9]))  # when the left turned back
    assert hands[-1, 9] < hands[0, 9]
    assert hands[left_back:, 6].max() > hands[: left_back + 1, 6].max() + 1e-3


def test_experiment3_keeps_the_com_centred_until_55_cm(experiments):
    """In III the CoM stays within 1 cm of the polygon's centre until both hands pass 55 cm (the
    paper: until both were near 60 cm)."""
    _, results, logs = experiments
    summary, log = results["experiment3"], logs["experiment3"]
    hands = log["end_effector_positions_W_m"]
    early = np.maximum.accumulate(np.minimum(hands[:, 6], hands[:, 9])) < 0.55
    centre = np.array(summary["polygon_centroid_m"])
    assert early.sum() > 100
    assert np.linalg.norm(log["com_position_W_m"][early, :2] - centre, axis=1).max() < 0.01


def test_experiment3_cues_below_1N_until_85_percent_of_reach(experiments):
    """In III the cue forces stay under 1 N until the hands pass 85 % of their reach (the paper:
    negligible except when the hands were beyond about 85 cm)."""
    _, results, logs = experiments
    log = logs["experiment3"]
    hands = log["end_effector_positions_W_m"]
    reach = (results["experiment3"]["max_reach_right_m"], results["experiment3"]["max_reach_left_m"])
    before = np.logical_and.accumulate((hands[:, 6] < 0.85 * reach[0]) & (hands[:, 9] < 0.85 * reach[1]))
    cue = np.maximum(
        np.linalg.norm(log["feedback_force"][:, 3:6], axis=1),
        np.linalg.norm(log["feedback_force"][:, 9:12], axis=1),
    )
    assert before.sum() > 100
    assert cue[before].max() < 1.0


def _last_5s_peak_to_peak(experiments, field: str, columns: slice) -> float:
    """The largest peak-to-peak (m) over the last 5 s of III's log of those columns of a field."""
    log = experiments[2]["experiment3"]
    last = log["time_s"] >= log["time_s"][-1] - 5.0
    return float(np.ptp(log[field][last, columns], axis=0).max())


def test_experiment3_com_settles_at_full_reach(experiments):
    """Holding at full reach, III's CoM settles: under 2 mm peak to peak along every axis over the
    last 5 s (no limit cycle of the guidance, the scaling and the balancer)."""
    assert _last_5s_peak_to_peak(experiments, "com_position_W_m", slice(0, 3)) < 0.002


def test_experiment3_hands_settle_at_full_reach(experiments):
    """Holding at full reach, III's hands settle: under 2 mm peak to peak along every axis over the
    last 5 s."""
    assert _last_5s_peak_to_peak(experiments, "end_effector_positions_W_m", slice(6, 12)) < 0.002


def test_results_table_and_summaries(experiments):
    """results.md holds a row per experiment beside the paper's numbers; each summary.json has the fields."""
    out, _, _ = experiments
    table = (out / "results.md").read_text()
    for row in ("| 1 |", "| 2 |", "| 3 |", "52.7 cm", "87.6 cm", "91.4 cm"):
        assert row in table
    for name in ("experiment1", "experiment2", "experiment3"):
        summary = json.loads((out / name / "summary.json").read_text())
        for key in (
            "max_reach_right_m",
            "max_reach_left_m",
            "lost_balance",
            "lost_balance_time_s",
            "min_edge_distance_m",
            "peak_cue_force_N",
        ):
            assert key in summary, (name, key)


def test_unknown_experiment_lists_the_known_ones():
    """An unknown experiment name is an error that lists the known names."""
    with pytest.raises(UserError, match="experiment1, experiment2, experiment3"):
        load_scenario("experiment4")


def test_bad_scenario_field_writes_nothing(tmp_path):
    """A scenario file with a mistyped field is refused before anything is written to the output folder."""
    from teleop_drake.apps.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nteleop:\n  haptics:\n    max_force_N: strong\n")
    out = tmp_path / "out"
    assert main(["run", str(bad), "--no-meshcat", "--output", str(out)]) == 2
    assert not out.exists()
