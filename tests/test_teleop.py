"""The teleoperation Diagram (teleop_drake.builders.teleop): structure, closed loop, determinism, dead-man."""

from __future__ import annotations

import numpy as np
import pytest

from teleop_drake.builders.scenario import Scenario, load_scenario, scenario_to_dict
from teleop_drake.builders.teleop import build_teleop_diagram
from teleop_drake.common.operator_log import save_operator_log
from teleop_drake.maths.human_arm import ArmScriptSegment
from teleop_drake.maths.polygon import signed_distance_to_edges
from teleop_drake.simulation.run import RunOptions, run_scenario


def _run(tmp_path_factory, scenario: Scenario, name: str):
    out = tmp_path_factory.mktemp(name)
    result = run_scenario(
        scenario, RunOptions(output_dir=str(out), realtime_rate=0.0, meshcat=False), echo=False
    )
    return result.summary, dict(np.load(out / "log.npz")), out


def _polygon(log, i):
    v = log["support_polygon_vertices_W_m"][i]
    return v[np.isfinite(v)].reshape(-1, 2)


def test_diagram_reads_like_fig_2():
    """The Diagram holds every block of the paper's Fig. 2 by name and exports the operator force and master twist."""
    diagram, systems = build_teleop_diagram(load_scenario("teleop_reach"))
    names = {
        diagram.GetSubsystemByName(n).get_name()
        for n in (
            "plant",
            "robot_kinematics",
            "compliance_balancer",
            "support_polygon",
            "hug_master",
            "operator",
            "haptic_feedback",
            "null_space_integrator",
        )
    }
    assert len(names) == 8
    assert diagram.HasOutputPort("operator_force") and diagram.HasOutputPort("master_twist")
    assert diagram.get_output_port(diagram.GetOutputPort("master_twist").get_index()).size() == 12


def test_external_operator_exports_an_input():
    """With operator: external the operator force is a diagram input port of size 12."""
    scenario = load_scenario("teleop_reach")
    scenario.teleop.operator = "external"
    diagram, _ = build_teleop_diagram(scenario)
    assert diagram.HasInputPort("operator_force")
    assert diagram.GetInputPort("operator_force").size() == 12


def test_desired_positions_selector_gives_the_integrators_port():
    """The haptics' desired positions come from a Drake Selector of the integrator's pose ports
    (no call into Python a step): on random desired poses in the integrator's state it gives,
    entry for entry, what the integrator's own desired_positions_W port gives, and the haptics read
    that selector."""
    diagram, systems = build_teleop_diagram(load_scenario("experiment3"))
    integrator = systems.integrator
    selector = diagram.GetSubsystemByName("desired_positions")
    haptics = diagram.GetSubsystemByName("haptic_feedback")
    rng = np.random.default_rng(5)
    context = diagram.CreateDefaultContext()
    integrator_context = integrator.GetMyMutableContextFromRoot(context)
    for _ in range(3):
        for group in integrator._pose_groups:
            x = rng.normal(size=7)
            integrator_context.SetDiscreteState(int(group), x)
        expected = integrator.desired_positions_output.Eval(integrator_context)
        got = selector.get_output_port(0).Eval(selector.GetMyContextFromRoot(context))
        np.testing.assert_array_equal(got, expected)
        read = haptics.GetInputPort("desired_positions_W").Eval(haptics.GetMyContextFromRoot(context))
        np.testing.assert_array_equal(read, expected)


def test_only_a_replayed_operator_connects_its_sample_time():
    """A live operator samples every step: the master reads no sample time and its
    operator_sample_time input is left unconnected (HugMaster's docstring); a replayed log's sample
    times are wired and read (its timeout guards the replay)."""
    diagram, systems = build_teleop_diagram(load_scenario("experiment3"))
    context = diagram.CreateDefaultContext()
    master_context = systems.master.GetMyContextFromRoot(context)
    assert systems.operator.SAMPLES_EVERY_STEP and systems.master._operator_samples_every_step
    assert not systems.master.operator_sample_time_input.HasValue(master_context)
    scenario = load_scenario("operator_disturbance")
    diagram, systems = build_teleop_diagram(scenario)
    context = diagram.CreateDefaultContext()
    assert not systems.operator.SAMPLES_EVERY_STEP and not systems.master._operator_samples_every_step
    assert systems.master.operator_sample_time_input.HasValue(systems.master.GetMyContextFromRoot(context))


@pytest.fixture(scope="module")
def reach_20s(tmp_path_factory):
    return _run(tmp_path_factory, load_scenario("teleop_reach"), "reach")


def test_closed_loop_reach_keeps_balance(reach_20s):
    """Guidance and the null-space balancer on, the operator reaching forward slowly with both hands for
    20 s: the CoM stays inside the support polygon at every sample and the robot stays standing."""
    summary, log, _ = reach_20s
    assert summary["ending"] == "finished" and summary["simulated_s"] == pytest.approx(20.0)
    t = log["time_s"]
    for i in range(0, len(t), 5):
        assert signed_distance_to_edges(_polygon(log, i), log["com_position_W_m"][i, :2]).min() > 0.0, t[i]
    # The operator really moved the hands forward through the master.
    hands = log["end_effector_positions_W_m"]
    assert hands[-1, 6] - hands[0, 6] > 0.1 and hands[-1, 9] - hands[0, 9] > 0.1


def test_cue_force_bounded(reach_20s):
    """The cue force on each handle never exceeds F_max plus the damping term |B v_m|."""
    summary, log, _ = reach_20s
    cfg = load_scenario("teleop_reach").teleop.haptics
    B = np.r_[[cfg.damping_rotational_N_m_s_per_rad] * 3, [cfg.damping_translational_N_s_per_m] * 3]
    for k in range(2):
        F = log["feedback_force"][:, 6 * k : 6 * k + 6]
        damping = np.linalg.norm(B * log["master_twist"][:, 6 * k : 6 * k + 6], axis=1)
        assert np.all(np.linalg.norm(F, axis=1) <= cfg.max_force_N + damping + 1e-9)


def test_two_runs_give_identical_logs(tmp_path_factory):
    """Two runs of the same scenario give identical logs, array by array (the QP's wall-clock solve
    time, qp_status[:, 2], aside: it measures the machine, not the run)."""
    scenario = load_scenario("teleop_reach")
    scenario.duration_s = 1.0
    _, first, _ = _run(tmp_path_factory, scenario, "first")
    scenario = load_scenario("teleop_reach")
    scenario.duration_s = 1.0
    _, second, _ = _run(tmp_path_factory, scenario, "second")
    assert first.keys() == second.keys()
    first["qp_status"], second["qp_status"] = first["qp_status"][:, :2], second["qp_status"][:, :2]
    for key in first:
        np.testing.assert_array_equal(first[key], second[key], err_msg=key)


def test_clutched_arm_leaves_its_hand_still(tmp_path_factory):
    """While the right arm is clutched, its master handle moves but the robot's right-hand target does not."""
    scenario = load_scenario("teleop_reach")
    scenario.duration_s = 1.5
    scenario.teleop.scripted.right = [
        ArmScriptSegment(start_s=0.2, goal_velocity_m_s=[0.05, 0.0, 0.0], clutch=True)
    ]
    _, log, _ = _run(tmp_path_factory, scenario, "clutch")
    master_right = log["master_positions_m"][:, 0]
    desired_right = log["desired_positions_W_m"][:, 3]
    desired_left = log["desired_positions_W_m"][:, 6]
    assert master_right[-1] - master_right[0] > 0.02
    assert np.ptp(desired_right) < 1e-9
    assert desired_left[-1] - desired_left[0] > 0.005


def _replay_scenario(log_path, duration_s):
    scenario = load_scenario("teleop_reach")
    scenario.duration_s = duration_s
    scenario.teleop.operator = "replay"
    scenario.teleop.replay_file = str(log_path)
    return scenario


def test_nan_operator_input_holds_the_hands(tmp_path_factory, tmp_path):
    """An operator source that sends NaN: the fault is logged, the robot's hand targets hold, the run goes on."""
    t = np.arange(0.0, 2.0, 0.001)
    force = np.zeros((len(t), 12))
    force[:, 3] = 0.1  # a light push on the right handle: 3 cm/s against the device friction
    force[(t >= 0.8) & (t < 1.2)] = np.nan
    save_operator_log(tmp_path / "nan.npz", t, force, np.zeros((len(t), 2)))
    summary, log, out = _run(tmp_path_factory, _replay_scenario(tmp_path / "nan.npz", 1.6), "nan")
    assert summary["ending"] == "finished"
    assert summary["operator_faults"] >= 1
    assert "operator fault 1" in (out / "run.log").read_text()
    time = log["time_s"]
    faulted = log["operator_fault"][:, 0] == 1
    assert faulted.any()
    held = log["desired_positions_W_m"][faulted, 3:9]
    assert np.ptp(held, axis=0).max() < 1e-9
    assert np.all(np.isfinite(log["q"]))
    assert time[-1] == pytest.approx(1.6, abs=0.011)


def test_operator_timeout_holds_the_hands(tmp_path_factory, tmp_path):
    """An operator log that ends early: after the timeout the fault is logged and the hand targets hold."""
    t = np.arange(0.0, 0.5, 0.001)
    force = np.zeros((len(t), 12))
    force[:, 3] = 0.1
    save_operator_log(tmp_path / "short.npz", t, force, np.zeros((len(t), 2)))
    summary, log, out = _run(tmp_path_factory, _replay_scenario(tmp_path / "short.npz", 1.5), "timeout")
    assert summary["ending"] == "finished"
    assert "operator fault 3" in (out / "run.log").read_text()
    late = log["time_s"] > 0.5 + 0.2 + 0.05
    assert np.all(log["operator_fault"][late, 0] == 3)
    assert np.ptp(log["desired_positions_W_m"][late, 3:9], axis=0).max() < 1e-9


def test_replaying_a_runs_operator_log_reproduces_the_run(tmp_path_factory):
    """operator_log.npz holds the operator's force at every 1 ms step (whatever the log period), so
    replaying it through the same loop reproduces the run's hands and CoM exactly."""
    scenario = load_scenario("teleop_reach")
    scenario.duration_s = 1.2
    _, original, out = _run(tmp_path_factory, scenario, "to_replay")
    operator_log = np.load(out / "operator_log.npz")
    assert np.allclose(np.diff(operator_log["time_s"]), 0.001)
    _, replayed, _ = _run(tmp_path_factory, _replay_scenario(out / "operator_log.npz", 1.2), "replayed")
    moved = np.abs(
        original["end_effector_positions_W_m"][-1] - original["end_effector_positions_W_m"][0]
    ).max()
    assert moved > 0.005
    np.testing.assert_allclose(
        replayed["end_effector_positions_W_m"], original["end_effector_positions_W_m"], atol=1e-12
    )
    np.testing.assert_allclose(replayed["com_position_W_m"], original["com_position_W_m"], atol=1e-12)


def test_builders_leave_their_scenario_unchanged(tmp_path):
    """build_teleop_diagram (which implies teleop.enabled) and run_scenario with a duration option
    build from copies: the scenario the caller passed is equal to its untouched twin afterwards, and
    the run still used the option's duration."""
    import copy

    scenario = load_scenario("stand")
    twin = copy.deepcopy(scenario)
    build_teleop_diagram(scenario)
    assert scenario_to_dict(scenario) == scenario_to_dict(twin) and scenario.teleop.enabled is False
    result = run_scenario(
        scenario,
        RunOptions(output_dir=str(tmp_path / "out"), realtime_rate=0.0, meshcat=False, duration_s=0.01),
        echo=False,
    )
    assert scenario_to_dict(scenario) == scenario_to_dict(twin)
    assert result.summary["duration_s"] == pytest.approx(0.01)
