"""The robot under the compliance balancer, simulated (teleop_drake.builders.balancing, teleop_drake.simulation.run).

Each fixture runs one scenario once; the tests read its log.
"""

from __future__ import annotations

import numpy as np
import pytest

from teleop_drake.builders.scenario import PushConfig, Scenario, TargetMove, load_scenario
from teleop_drake.maths.polygon import signed_distance_to_edges
from teleop_drake.maths.wrench_distribution import constraint_violation
from teleop_drake.simulation.run import RunOptions, run_scenario


def _run(tmp_path_factory, scenario: Scenario, log_period_s: float = 0.01):
    out = tmp_path_factory.mktemp(scenario.name)
    result = run_scenario(
        scenario,
        RunOptions(output_dir=str(out), realtime_rate=0.0, meshcat=False, log_period_s=log_period_s),
        echo=False,
    )
    log = dict(np.load(out / "log.npz"))
    return result.summary, log


@pytest.fixture(scope="module")
def stand_20s(tmp_path_factory):
    scenario = load_scenario("stand")
    scenario.duration_s = 20.0
    return scenario, *_run(tmp_path_factory, scenario, log_period_s=0.001)


@pytest.fixture(scope="module")
def com_step(tmp_path_factory):
    return _run(tmp_path_factory, load_scenario("com_step"))


@pytest.fixture(scope="module")
def hand_reach(tmp_path_factory):
    return _run(tmp_path_factory, load_scenario("hand_reach"))


def _polygon(log, i):
    v = log["support_polygon_vertices_W_m"][i]
    v = v[np.isfinite(v)].reshape(-1, 2)
    return v


def test_standing_com_holds_its_desired_position(stand_20s):
    """Standing 20 s, the CoM stays within 5 mm of its desired position at every step."""
    _, summary, log = stand_20s
    error = np.linalg.norm(log["com_position_W_m"] - log["desired_positions_W_m"][:, :3], axis=1)
    assert len(error) >= 19_999
    assert error.max() < 0.005
    assert summary["fell"] is False and summary["simulated_s"] == pytest.approx(20.0)


def test_standing_feet_carry_the_weight(stand_20s):
    """At the end of 20 s the ground's normal forces sum to m g within 1 %."""
    _, summary, log = stand_20s
    weight = summary["weight_N"]
    assert log["contact_force_on_robot_W_N"][-1, 2] == pytest.approx(weight, rel=0.01)
    assert summary["normal_force_sum_error_rel"] < 0.01


def test_standing_foot_forces_sum_to_the_ground_force(stand_20s):
    """Only the feet touch the ground: at every logged instant the two feet's normal forces
    (contact_force_on_bodies_W, per body) sum to the ground's whole normal force on the robot
    (contact_force_on_robot_W), to round-off."""
    _, _, log = stand_20s
    per_foot = log["foot_normal_forces_N"].sum(axis=1)
    total = log["contact_force_on_robot_W_N"][:, 2]
    np.testing.assert_allclose(per_foot, total, rtol=1e-9, atol=1e-6)


def test_standing_each_foot_carries_f_min(stand_20s):
    """Each foot carries at least f_min, both in the QP's solution and in the simulated contact."""
    scenario, _, log = stand_20s
    f_min = scenario.balancer.f_min_N
    settled = log["time_s"] >= 0.05
    assert log["foot_wrenches_S"][:, [5, 11]].min() >= f_min * (1 - 1e-6)
    assert log["foot_normal_forces_N"][settled].min() >= f_min * 0.98


def test_every_qp_solution_satisfies_the_inequalities(stand_20s):
    """Every logged (every step's) QP solution satisfies friction, CoP and f_min to 1e-6 of m g."""
    scenario, summary, log = stand_20s
    from teleop_drake.builders.balancing import stance_cops

    cops = stance_cops(scenario.stance)
    cfg = scenario.balancer
    worst = max(
        constraint_violation(F, cops, cfg.f_min_N, cfg.friction_coefficient, cfg.torsional_friction_m)
        for F in log["foot_wrenches_S"]
    )
    assert worst <= 1e-6 * summary["weight_N"]
    assert np.all(log["qp_status"][:, 0] == 0)


def test_com_step_forward_reached_in_one_second(com_step):
    """A 3 cm forward step of the desired CoM is reached (90 %) within 1 s, with under 30 % overshoot,
    and settles on it (1 mm)."""
    summary, log = com_step
    t = log["time_s"]
    x = log["com_position_W_m"][:, 0] - log["com_position_W_m"][0, 0]
    step_time, step = 0.5, 0.03
    reached = t[np.argmax(x >= 0.9 * step)]
    assert x.max() >= 0.9 * step and reached - step_time < 1.0
    assert x.max() - step < 0.3 * step
    assert abs(x[-1] - step) < 0.001
    assert summary["fell"] is False


def test_hand_reach_tracked_and_balanced(hand_reach):
    """The right hand follows its desired pose 15 cm forward: within 1 cm 2 s after the start; the robot stays balanced."""
    summary, log = hand_reach
    t = log["time_s"]
    hand = log["end_effector_positions_W_m"][:, 6:9]
    desired = log["desired_positions_W_m"][:, 3:6]
    assert desired[-1, 0] - desired[0, 0] == pytest.approx(0.15, abs=1e-9)
    late = t >= 0.5 + 2.0
    assert np.linalg.norm(hand[late] - desired[late], axis=1).max() < 0.01
    assert summary["fell"] is False
    # Balanced: the CoM's ground projection stays inside the support polygon.
    for i in range(0, len(t), 10):
        assert signed_distance_to_edges(_polygon(log, i), log["com_position_W_m"][i, :2]).min() > 0


@pytest.mark.parametrize("direction", [(100.0, 0.0, 0.0), (0.0, 150.0, 0.0)], ids=["forward", "sideways"])
def test_push_recovery(tmp_path_factory, direction):
    """After a 0.1 s push at the pelvis below the ankle strategy's bound m w d (forward d = 5 cm:
    123 N; sideways d = 12.7 cm: 310 N; balance-bounds.md) the CoM is back within 1 cm within 3 s,
    and no foot lifts."""
    scenario = Scenario(
        name="push",
        duration_s=4.5,
        pushes=[PushConfig("pelvis", list(direction), start_s=1.0, duration_s=0.1)],
    )
    summary, log = _run(tmp_path_factory, scenario)
    t = log["time_s"]
    error = np.linalg.norm(log["com_position_W_m"] - log["desired_positions_W_m"][:, :3], axis=1)
    assert error[(t > 1.0) & (t < 1.5)].max() > 0.002, "the push did not move the CoM"
    assert error[t >= 1.1 + 3.0].max() < 0.01
    settled = t >= 0.05
    assert log["foot_normal_forces_N"][settled].min() > 20.0
    assert summary["fell"] is False


def test_desired_com_outside_polygon_stays_feasible(tmp_path_factory):
    """A desired CoM 5 cm beyond the polygon's front edge is limited, not obeyed: the desired CoM in
    use stays 2 cm inside the edge, the summary says the demand was limited, every inequality of the
    QP holds, and the robot stays balanced. (The QP's own best effort on a demand it cannot meet is
    tested in test_wrench_distribution.)"""
    scenario = Scenario(
        name="outside",
        duration_s=1.5,
        target_moves=[TargetMove("com", start_s=0.2, duration_s=0.0, offset_m=[0.12, 0.0, 0.0])],
    )
    summary, log = _run(tmp_path_factory, scenario)
    assert summary["qp_constraint_violation_max"] <= 1e-6
    assert summary["qp_failures"] == 0
    assert summary["wrench_residual_max"] == pytest.approx(np.abs(log["wrench_residual"]).max())
    assert summary["demand_limited"] is True and summary["balanced"] is True
    front_x = np.nanmax(log["support_polygon_vertices_W_m"][:, 0::2], axis=1)  # the feet settle by microns
    assert np.all(log["desired_positions_W_m"][:, 0] <= front_x - 0.02 + 1e-9)
