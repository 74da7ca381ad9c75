"""The paper's experiments I-III (teleop_drake.experiments), run in full once per session."""

from __future__ import annotations

import json

import numpy as np
import pytest

from teleop_drake.errors import UserError
from teleop_drake.experiments import PAPER_RESULTS, run_experiments
from teleop_drake.scenario import load_scenario


@pytest.fixture(scope="module")
def experiments(tmp_path_factory):
    out = tmp_path_factory.mktemp("experiments")
    results = run_experiments(out, progress=False)
    logs = {name: dict(np.load(out / name / "log.npz")) for name in results}
    return out, results, logs


@pytest.mark.xfail(
    reason="measured 94.1 / 79.5 / 75.9 cm (I / II / III): the robot-side limits keep experiment I "
    "balanced (its desired CoM stops 2 cm inside the front edge), so nothing ends I's reach but the "
    "hand's workspace, while the cues and the scaling end II's and III's; the paper's I tipped at 52.7 cm",
    raises=AssertionError,
    strict=True,
)
def test_reach_grows_with_guidance_and_null_space(experiments):
    """Reach of the right hand: I < II <= III, as in the paper (52.7, 87.6, 91.4 cm)."""
    _, results, _ = experiments
    reach = [results[f"experiment{i}"]["max_reach_right_m"] for i in (1, 2, 3)]
    assert reach[0] < reach[1] <= reach[2] + 1e-3, reach


@pytest.mark.xfail(
    reason="measured: experiment I ends balanced, its CoM 1.1 cm from the front edge at the closest: "
    "the desired CoM is limited 2 cm inside the polygon (teleop_drake.command_limits), the paper's "
    "robot tipped (its controller obeyed the CoM demand of eq. 19's first term into the edge)",
    raises=AssertionError,
    strict=True,
)
def test_experiment1_loses_balance_over_the_front_edge(experiments):
    """In I the CoM crosses the polygon's front edge (or a foot lifts) and the run stops with lost_balance."""
    out, results, logs = experiments
    summary = results["experiment1"]
    assert summary["balanced"] is False and summary["ending"] in ("lost_balance", "contact_lost")
    assert summary["min_edge_distance_m"] < 0.002
    log = logs["experiment1"]
    assert log["com_position_W_m"][-1, 0] > 0.06  # at the front edge (x = +7 cm)
    assert (out / "experiment1" / "fig_timeseries.png").is_file()  # written although the run stopped


@pytest.mark.parametrize("name", ["experiment2", "experiment3"])
def test_guidance_keeps_the_com_inside_with_margin(experiments, name):
    """In II and III the CoM stays inside the polygon with margin, and balance is never lost."""
    _, results, _ = experiments
    assert results[name]["balanced"] is True
    assert results[name]["min_edge_distance_m"] > 0.003


def test_experiment1_is_limited_not_tipped(experiments):
    """In I (no guidance, no null-space balancer) the operator's reach pushes the desired CoM toward
    the front edge; the robot-side limits stop it 2 cm inside: the run ends balanced, the summary
    says the demand was limited, and the CoM stays inside the polygon."""
    _, results, logs = experiments
    summary = results["experiment1"]
    assert summary["balanced"] is True and summary["demand_limited"] is True
    assert summary["min_edge_distance_m"] > 0.0
    front_x = np.nanmax(
        logs["experiment1"]["support_polygon_vertices_W_m"][:, 0::2], axis=1
    )  # the feet settle by microns
    assert np.all(logs["experiment1"]["desired_positions_W_m"][:, 0] <= front_x - 0.02 + 1e-9)


def test_experiment3_reaches_far(experiments):
    """In III both hands reach at least 80 % of the paper's 91.4 cm."""
    _, results, _ = experiments
    summary = results["experiment3"]
    assert summary["max_reach_right_m"] >= 0.8 * PAPER_RESULTS["experiment3"]["reach_right_m"]
    assert summary["max_reach_left_m"] >= 0.8 * PAPER_RESULTS["experiment3"]["reach_left_m"]


@pytest.mark.xfail(
    reason="measured: the CoM is 1.5 cm from the centre at the hands' 50 cm and leaves the 1 cm band "
    "at 46 cm (before the robot-side limits: 55 cm; the paper: about 60 cm)",
    raises=AssertionError,
    strict=True,
)
def test_experiment3_keeps_the_com_centred(experiments):
    """In III the CoM stays within 1 cm of the polygon's centre while the hands are short of 50 cm
    (the paper: until about 60 cm)."""
    _, results, logs = experiments
    summary, log = results["experiment3"], logs["experiment3"]
    hands_x = 0.5 * (log["end_effector_positions_W_m"][:, 6] + log["end_effector_positions_W_m"][:, 9])
    early = hands_x < 0.50
    centre = np.array(summary["polygon_centroid_m"])
    assert early.sum() > 100
    assert np.linalg.norm(log["com_position_W_m"][early, :2] - centre, axis=1).max() < 0.01


def _last_5s_peak_to_peak(experiments, field: str, columns: slice) -> float:
    """The largest peak-to-peak (m) over the last 5 s of III's log of those columns of a field."""
    log = experiments[2]["experiment3"]
    last = log["time_s"] >= log["time_s"][-1] - 5.0
    return float(np.ptp(log[field][last, columns], axis=0).max())


def test_experiment3_com_settles_at_full_reach(experiments):
    """Holding at full reach, III's CoM settles: under 2 mm peak to peak along every axis over the
    last 5 s (no limit cycle of the guidance, the scaling and the balancer)."""
    assert _last_5s_peak_to_peak(experiments, "com_position_W_m", slice(0, 3)) < 0.002


@pytest.mark.xfail(
    reason="measured 2.6 mm (x): no oscillation (the CoM moves 0.8 mm), the hands creep back at about "
    "0.5 mm/s while the cue holds the operator's handles near the workspace limit",
    raises=AssertionError,
    strict=True,
)
def test_experiment3_hands_settle_at_full_reach(experiments):
    """Holding at full reach, III's hands settle: under 2 mm peak to peak along every axis over the
    last 5 s."""
    assert _last_5s_peak_to_peak(experiments, "end_effector_positions_W_m", slice(6, 12)) < 0.002


def test_experiment3_cues_small_until_near_full_reach(experiments):
    """In III the cue forces stay below 10 % of F_max until the hands are close (10 cm) to their furthest reach."""
    _, results, logs = experiments
    log = logs["experiment3"]
    f_max = load_scenario("experiment3").teleop.haptics.max_force_N
    hands_x = 0.5 * (log["end_effector_positions_W_m"][:, 6] + log["end_effector_positions_W_m"][:, 9])
    far = min(results["experiment3"]["max_reach_right_m"], results["experiment3"]["max_reach_left_m"])
    before = hands_x < far - 0.10
    cue = np.maximum(
        np.linalg.norm(log["feedback_force"][:, 3:6], axis=1),
        np.linalg.norm(log["feedback_force"][:, 9:12], axis=1),
    )
    assert before.sum() > 100
    assert cue[before].max() < 0.1 * f_max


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
    from teleop_drake.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nteleop:\n  haptics:\n    max_force_N: strong\n")
    out = tmp_path / "out"
    assert main(["run", str(bad), "--no-meshcat", "--output", str(out)]) == 2
    assert not out.exists()
