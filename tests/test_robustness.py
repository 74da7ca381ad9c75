"""Robustness of the closed loop (issue: balance no operator can break).

Operator disturbances straight on the handles of experiment III's loop (teleop.operator:
disturbance, no grip model), demands the robot cannot meet, and round-off in the initial state.
Each check has a short case in the default suite; the long runs (many seeds, every axis, the
settings of experiment III, the 8-direction push envelope) carry the ``acceptance`` marker
(``pytest -m acceptance``), which the default run and CI skip. The thresholds are the issue's and
physics' (balance-bounds.md), fixed before the runs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from teleop_drake.apps.keyframe import PAPER_KEYFRAME, write_keyframe
from teleop_drake.builders.scenario import TargetMove, load_scenario
from teleop_drake.maths.operator_disturbance import ForcePulse
from teleop_drake.robot.model import load_keyframe
from teleop_drake.simulation.run import RunOptions, run_scenario


def _run(tmp_path_factory, scenario, name: str | None = None) -> tuple[dict, dict]:
    out = tmp_path_factory.mktemp(name or scenario.name)
    result = run_scenario(
        scenario, RunOptions(output_dir=str(out), realtime_rate=0.0, meshcat=False), echo=False
    )
    return result.summary, dict(np.load(out / "log.npz"))


def _disturbance(
    duration_s: float, *, seed: int = 0, rms_N: float = 0.0, rms_N_m: float = 0.0, pulses=(), deadman=True
):
    scenario = load_scenario("operator_disturbance")
    scenario.duration_s = duration_s
    d = scenario.teleop.disturbance
    d.seed, d.random_force_rms_N, d.random_torque_rms_N_m, d.pulses = seed, rms_N, rms_N_m, list(pulses)
    if not deadman:
        # No pose-jump fault: the coupling stays on however fast the handles fly, so that the
        # robot-side limits alone must hold.
        scenario.teleop.master.max_speed_m_s = 1e3
    return scenario


def _wrench(arm: int, axis: int, value: float) -> list[float]:
    w = [0.0] * 12
    w[6 * arm + 3 + axis] = value
    return w


def _assert_balanced(summary: dict) -> None:
    assert summary["balanced"] is True, {
        k: summary[k] for k in ("ending", "lost_balance_time_s", "contact_lost_time_s", "fell_time_s")
    }
    assert summary["ending"] == "finished"


# ---------------------------------------------------------------------------------------------
# Operator disturbances (experiment III's loop).


def test_random_operator_forces_keep_the_balance_short(tmp_path_factory):
    """5 s of band-limited (3 Hz) random forces of 15 N rms and torques of 0.3 N m rms per axis on
    both handles, the coupling never cut by the dead-man: the robot keeps its balance, its hand
    commands within the speed limit, and every rendered force within F_max."""
    summary, log = _run(tmp_path_factory, _disturbance(5.0, rms_N=15.0, rms_N_m=0.3, deadman=False), "random")
    _assert_balanced(summary)
    assert np.linalg.norm(log["feedback_force"][:, 3:6], axis=1).max() <= 15.0 + 1e-9
    assert np.abs(log["operator_fault"]).max() == 0  # the coupling was on throughout


@pytest.mark.parametrize(
    "name, pulse",
    [
        ("constant_60N_forward", ForcePulse(0.5, 10.0, _wrench(0, 0, 60.0))),
        ("spike_1000N_50ms", ForcePulse(1.0, 0.05, _wrench(0, 0, 1000.0))),
        ("nan_0.1s", ForcePulse(1.0, 0.1, [math.nan] * 12)),
    ],
)
def test_operator_extremes_keep_the_balance_short(tmp_path_factory, name, pulse):
    """A constant 60 N on one handle, a 1000 N spike of 50 ms, or a NaN force for 0.1 s: the
    robot keeps its balance for 3 s, and the desired hand never jumps (it moves at most at the
    hand speed limit, 0.3 m/s, as the 10 ms log samples show)."""
    summary, log = _run(tmp_path_factory, _disturbance(3.0, pulses=[pulse]), name)
    _assert_balanced(summary)
    desired_hand = log["desired_positions_W_m"][:, 3:6]
    step = np.linalg.norm(np.diff(desired_hand, axis=0), axis=1)
    assert step.max() <= 0.3 * 0.01 + 0.03 * 0.01 + 1e-6  # speed limit plus the leash's pull-in


@pytest.mark.acceptance
@pytest.mark.parametrize("deadman", [True, False], ids=["deadman", "no_deadman"])
@pytest.mark.parametrize("seed", range(5))
def test_random_operator_forces_keep_the_balance(tmp_path_factory, seed, deadman):
    """20 s of 15 N rms and 0.3 N m rms band-limited random forces on both handles, 5 seeds, with
    the dead-man and without it (the coupling then never cut): the robot keeps its balance."""
    scenario = _disturbance(20.0, seed=seed, rms_N=15.0, rms_N_m=0.3, deadman=deadman)
    summary, _ = _run(tmp_path_factory, scenario, f"random_{seed}")
    _assert_balanced(summary)


_AXES = [(arm, axis, sign) for arm in (0,) for axis in range(3) for sign in (1.0, -1.0)]


@pytest.mark.acceptance
@pytest.mark.parametrize(
    "pulse",
    [ForcePulse(0.5, 100.0, _wrench(arm, axis, 60.0 * sign)) for arm, axis, sign in _AXES]
    + [
        ForcePulse(0.5, 100.0, [0, 0, 0, 0, 0, -60.0, 0, 0, 0, 0, 0, -60.0]),
        ForcePulse(1.0, 0.05, _wrench(0, 0, 1000.0)),
        ForcePulse(1.0, 0.1, [math.nan] * 12),
        ForcePulse(1.0, 0.1, [math.inf] * 12),
    ],
    ids=[f"60N_{'xyz'[axis]}{'+' if sign > 0 else '-'}" for _, axis, sign in _AXES]
    + ["60N_down_both", "spike_1000N", "nan", "inf"],
)
def test_operator_extremes_keep_the_balance(tmp_path_factory, pulse):
    """10 s of a constant 60 N on one handle along each axis direction, 60 N down on both, a
    1000 N spike of 50 ms, NaN or inf for 0.1 s: the robot keeps its balance."""
    summary, _ = _run(tmp_path_factory, _disturbance(10.0, pulses=[pulse]), "extreme")
    _assert_balanced(summary)


# ---------------------------------------------------------------------------------------------
# Demands the robot cannot meet.


@pytest.mark.parametrize(
    "move",
    [TargetMove("com", 1.0, 0.0, [0.2, 0.0, 0.0]), TargetMove("right_hand", 1.0, 0.0, [1.5, 0.0, 0.0])],
    ids=["com_20cm_forward", "hand_1.5m_forward"],
)
def test_impossible_demands_are_limited_not_obeyed(tmp_path_factory, move):
    """The desired CoM stepped 20 cm forward (the polygon ends 5 cm ahead) or a hand target 1.5 m
    forward: no fall, the summary says the demand was limited, and the desired CoM in use stays
    2 cm inside the polygon."""
    scenario = load_scenario("stand")
    scenario.duration_s, scenario.target_moves = 4.0, [move]
    summary, log = _run(tmp_path_factory, scenario, "demand")
    _assert_balanced(summary)
    assert summary["demand_limited"] is True and summary["demand_limited_time_s"] == pytest.approx(
        1.0, abs=0.02
    )
    front_x = np.nanmax(log["support_polygon_vertices_W_m"][:, 0::2], axis=1)  # the feet settle by microns
    assert np.all(log["desired_positions_W_m"][:, 0] <= front_x - 0.02 + 1e-9)


@pytest.mark.acceptance
@pytest.mark.parametrize("step_m", [0.1, 0.2])
def test_com_steps_forward_are_limited(tmp_path_factory, step_m):
    """The desired CoM stepped 10 or 20 cm forward: no fall in 10 s, and the demand is limited."""
    scenario = load_scenario("stand")
    scenario.duration_s, scenario.target_moves = 10.0, [TargetMove("com", 1.0, 0.0, [step_m, 0.0, 0.0])]
    summary, _ = _run(tmp_path_factory, scenario, "com_step")
    _assert_balanced(summary)
    assert summary["demand_limited"] is True


# ---------------------------------------------------------------------------------------------
# Experiment III's settings, and round-off.


@pytest.mark.acceptance
@pytest.mark.parametrize(
    "field, value",
    [
        ("teleop.nullspace.max_com_angular_speed_rad_s", 0.02),
        ("teleop.nullspace.max_com_angular_speed_rad_s", 0.2),
        ("operator_speed", 0.02),
        ("operator_speed", 0.05),
    ],
)
def test_experiment3_holds_across_its_settings(tmp_path_factory, field, value):
    """Experiment III keeps its balance with the null-space angular saturation anywhere in
    0.02-0.2 rad/s and with the operator reaching at 2-5 cm/s."""
    scenario = load_scenario("experiment3")
    if field == "operator_speed":
        scenario.teleop.human.reach_speed_m_s = value
    else:
        scenario.teleop.nullspace.max_com_angular_speed_rad_s = value
    summary, _ = _run(tmp_path_factory, scenario, "experiment3")
    _assert_balanced(summary)


def _perturbed_keyframe(tmp_path_factory, delta_rad: float) -> str:
    keyframe = load_keyframe(PAPER_KEYFRAME)
    keyframe.joint_positions_rad = {k: v + delta_rad for k, v in keyframe.joint_positions_rad.items()}
    path = tmp_path_factory.mktemp("keyframe") / "perturbed.yaml"
    write_keyframe(keyframe, path, "perturbed by round-off")
    return str(path)


def _reach_and_outcome(tmp_path_factory, name: str, keyframe: str | None, duration_s: float | None):
    scenario = load_scenario(name)
    if keyframe is not None:
        scenario.keyframe = keyframe
    if duration_s is not None:
        scenario.duration_s = duration_s
    summary, _ = _run(tmp_path_factory, scenario, name)
    return summary["max_reach_right_m"], summary["max_reach_left_m"], summary["balanced"], summary["ending"]


def test_round_off_changes_no_outcome_short(tmp_path_factory):
    """Perturbing every initial joint angle by 1e-9 rad changes experiment III's outcome in its
    first 8 s in nothing, and its reach by less than 1 mm."""
    keyframe = _perturbed_keyframe(tmp_path_factory, 1e-9)
    base = _reach_and_outcome(tmp_path_factory, "experiment3", None, 8.0)
    perturbed = _reach_and_outcome(tmp_path_factory, "experiment3", keyframe, 8.0)
    assert base[2:] == perturbed[2:]
    assert abs(base[0] - perturbed[0]) < 1e-3 and abs(base[1] - perturbed[1]) < 1e-3


@pytest.mark.acceptance
@pytest.mark.parametrize("name", ["experiment1", "experiment2", "experiment3"])
def test_round_off_changes_no_experiment(tmp_path_factory, name):
    """Perturbing every initial joint angle by 1e-9 rad changes no experiment's outcome and moves
    its reach by less than 1 mm."""
    keyframe = _perturbed_keyframe(tmp_path_factory, 1e-9)
    base = _reach_and_outcome(tmp_path_factory, name, None, None)
    perturbed = _reach_and_outcome(tmp_path_factory, name, keyframe, None)
    assert base[2:] == perturbed[2:]
    assert abs(base[0] - perturbed[0]) < 1e-3 and abs(base[1] - perturbed[1]) < 1e-3


# ---------------------------------------------------------------------------------------------
# Pushes on stand (0.1 s at the pelvis).

#: The pushes the loop survived before this issue (the issue's figures; 135 deg measured on that
#: code with teleop_drake.analysis.robustness), N. Left and right are mirror images.
PUSHES_BEFORE_N = {0: 160.0, 45: 150.0, 90: 240.0, 135: 79.0, 180: 90.0, 225: 79.0, 270: 240.0, 315: 150.0}


def test_push_envelope_bound_is_the_capture_point():
    """The ankle strategy's bound m w d: with the CoM over the centroid (5 cm from the front and
    back edges) about 12 N s, 120-125 N for 0.1 s (balance-bounds.md)."""
    from teleop_drake.analysis.robustness import capture_point_bound_N

    assert capture_point_bound_N(0.05) == pytest.approx(76.4 * math.sqrt(9.81 / 0.94) * 0.05 / 0.1)
    assert 115.0 < capture_point_bound_N(0.05) < 130.0


def test_forward_push_is_survived_short():
    """The default suite's case of the push envelope: the forward push of 160 N for 0.1 s at the
    pelvis, which the ankle strategy alone cannot survive (its bound m w d is 123 N with the CoM
    over the centroid), is survived: the balancer leaves the pitch moment, not the force, unmet."""
    from teleop_drake.analysis.robustness import capture_point_bound_N, run_push

    assert capture_point_bound_N(0.05) < PUSHES_BEFORE_N[0]
    assert run_push("stand", 0, PUSHES_BEFORE_N[0]).balanced


@pytest.mark.acceptance
@pytest.mark.parametrize("direction_deg", sorted(PUSHES_BEFORE_N))
def test_pushes_no_worse_than_before(direction_deg):
    """A 0.1 s pelvis push of the force the loop survived before this issue, in each of 8
    directions, is survived."""
    from teleop_drake.analysis.robustness import run_push

    assert run_push("stand", direction_deg, PUSHES_BEFORE_N[direction_deg]).balanced


# ---------------------------------------------------------------------------------------------
# At rest.


def test_standing_joints_come_to_rest(tmp_path_factory):
    """Standing under the balancer, every joint moves slower than 1e-3 rad/s after 3 s."""
    scenario = load_scenario("stand")
    scenario.duration_s = 4.0
    _, log = _run(tmp_path_factory, scenario, "rest")
    assert np.abs(log["v"][log["time_s"] >= 3.0, 6:]).max() < 1e-3


def test_teleop_loop_joints_come_to_rest(tmp_path_factory):
    """Experiment III's loop with no operator force: every joint moves slower than 1e-3 rad/s after 3 s
    (the potentials are zero at the keyframe: the null-space law has nothing to descend)."""
    scenario = load_scenario("analysis")
    scenario.duration_s = 4.0
    _, log = _run(tmp_path_factory, scenario, "rest_teleop")
    assert np.abs(log["v"][log["time_s"] >= 3.0, 6:]).max() < 1e-3


def test_push_envelope_command_help_is_help(capsys):
    """``python -m teleop_drake.analysis.robustness --help`` prints its options and exits 0
    without running a single push."""
    from teleop_drake.analysis.robustness import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    assert "--directions" in capsys.readouterr().out


# ---------------------------------------------------------------------------------------------
# analyze robustness (on the loopback Dask cluster).


def test_analyze_robustness_short(loopback_dask_scheduler, tmp_path):
    """The default suite's case of ``analyze robustness``, small: two push directions bisected
    coarsely, one disturbance level, one setting of experiment III, run briefly. Each direction's
    envelope is the largest force it survived, below the smallest it did not (the bisection's
    invariant, checked against its own rows); the disturbance ran with the coupling never cut;
    both pass/fail maps (and the reach) are the runs' outcomes; the figures and robustness.json
    are written."""
    import json

    from teleop_drake.analysis.robustness import RobustnessOptions, analyze_robustness
    from teleop_drake.analysis.sweep import read_results_csv

    options = RobustnessOptions(
        output_dir=str(tmp_path),
        directions_deg=(0.0, 180.0),
        push_tolerance_N=200.0,
        disturbance_rms_N=(10.0,),
        disturbance_seeds=(0,),
        disturbance_duration_s=1.0,
        angular_speeds_rad_s=(0.2,),
        reach_speeds_m_s=(0.03,),
        experiment_duration_s=1.0,
    )
    summary = analyze_robustness(options, scheduler=loopback_dask_scheduler, echo=False)
    for name in (
        "robustness.json",
        "push_envelope.png",
        "operator_disturbance.png",
        "experiment3_settings.png",
    ):
        assert (tmp_path / name).is_file(), name
    assert json.loads((tmp_path / "robustness.json").read_text()) == json.loads(json.dumps(summary))
    rows = read_results_csv(tmp_path / "push_envelope" / "results.csv")
    for direction in ("0.0", "180.0"):
        survived = [
            float(r["force_N"]) for r in rows if r["direction_deg"] == direction and r["balanced"] == "True"
        ]
        failed = [
            float(r["force_N"]) for r in rows if r["direction_deg"] == direction and r["balanced"] != "True"
        ]
        envelope = summary["push_envelope"]["survived_N"][f"{float(direction):g}"]
        assert envelope == (max(survived) if survived else 0.0)
        assert all(f > envelope for f in failed)
    disturbance = read_results_csv(tmp_path / "operator_disturbance" / "results.csv")
    # The coupling was never cut: the disturbance reached the loop.
    assert disturbance[0]["operator_faults"] == "0"
    assert summary["operator_disturbance"]["coupling_cut"] == [[False]]
    assert summary["operator_disturbance"]["balanced"] == [[disturbance[0]["balanced"] == "True"]]
    experiment = read_results_csv(tmp_path / "experiment3_settings" / "results.csv")
    assert summary["experiment3_settings"]["balanced"] == [[experiment[0]["balanced"] == "True"]]
    assert summary["experiment3_settings"]["max_reach_right_m"] == [
        [float(experiment[0]["max_reach_right_m"])]
    ]
    assert summary["runs"] == len(rows) + 2
    assert summary["failed_to_run"] == []


def assert_full_robustness(summary: dict) -> None:
    """What the full analysis must show, from physics and the robust-loop issue: forward and
    backward pushes beyond the ankle strategy's bound m w d (the hip strategy); random handle
    forces of 15 N rms held (that issue's threshold, the analysis's first level); experiment III balanced across its settings (0.02-0.2 rad/s, 2-5 cm/s)."""
    envelope = summary["push_envelope"]["survived_N"]
    bound = summary["push_envelope"]["ankle_strategy_bound_N"]
    for direction in ("0", "180"):
        assert envelope[direction] > bound[direction], (direction, envelope, bound)
    disturbance = summary["operator_disturbance"]
    assert disturbance["held_up_to_rms_N"] is not None and disturbance["held_up_to_rms_N"] >= 15.0
    assert summary["experiment3_settings"]["all_balanced"], summary["experiment3_settings"]
    assert summary["failed_to_run"] == []


@pytest.mark.acceptance
def test_analyze_robustness_full(tmp_path):
    """``teleop-drake analyze robustness`` with its defaults (about 20 minutes on 2 workers)
    shows what assert_full_robustness asks."""
    from teleop_drake.analysis.robustness import RobustnessOptions, analyze_robustness

    assert_full_robustness(analyze_robustness(RobustnessOptions(output_dir=str(tmp_path)), echo=False))


@pytest.mark.parametrize(
    "balanced, expected",
    [
        ([[True, True], [True, True], [True, True]], (40.0, None)),
        ([[True, True], [True, False], [True, True]], (10.0, 20.0)),
        ([[False, True], [True, True], [True, True]], (None, 10.0)),
        ([[True, True], [True, True], [False, False]], (20.0, 40.0)),
    ],
)
def test_disturbance_threshold_is_the_last_level_held_from_below(balanced, expected):
    """The threshold is the largest level with every run at it and below balanced (a level held
    above a failure does not count), and the first failure is the lowest level with a loss."""
    from teleop_drake.analysis.robustness import disturbance_threshold

    assert disturbance_threshold((10.0, 20.0, 40.0), np.array(balanced)) == expected
