"""Human-input sources: the scripted compliant arm, the Meshcat operator and log replay."""

import dataclasses

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from teleop_drake.blocks.hug_master import HugMaster
from teleop_drake.blocks.operator import HumanOperator, MeshcatOperator, ReplayOperator, ScriptedOperator
from teleop_drake.common.errors import UserError
from teleop_drake.common.meshcat_lifetime import new_meshcat
from teleop_drake.common.operator_log import load_operator_log, save_operator_log
from teleop_drake.maths.human_arm import (
    ArmScriptSegment,
    HumanOperatorConfig,
    MeshcatOperatorConfig,
    ScriptedOperatorConfig,
    advance_human_goals,
    gamepad_goal_velocities,
    hands_held,
    human_arm_force,
    reference_human_arm_force,
    validate_human_operator_config,
    validate_scripted_operator_config,
)
from teleop_drake.maths.master import FAULT_NONE, FAULT_OPERATOR_TIMEOUT, MasterConfig

POSES = {
    "right": RigidTransform(RollPitchYaw(0.0, 0.1, 0.0), [0.4, -0.25, 1.0]),
    "left": RigidTransform(RollPitchYaw(0.0, -0.1, 0.2), [0.4, 0.25, 1.0]),
}
P0 = np.concatenate([POSES["right"].translation(), POSES["left"].translation()])


def _hold_handles(operator, context, positions=P0):
    """Fixes a human source's handle inputs: the handles still at ``positions`` in the initial
    orientations, and no haptic force."""
    operator.handle_positions_input.FixValue(context, positions)
    operator.handle_quaternions_input.FixValue(
        context, np.concatenate([POSES[a].rotation().ToQuaternion().wxyz() for a in ("right", "left")])
    )
    operator.handle_twists_input.FixValue(context, np.zeros(12))
    operator.haptic_force_input.FixValue(context, np.zeros(12))


def closed_loop(operator_config, haptic_force=None, master_config=None):
    """Master + scripted operator wired together, a constant haptic force on the master
    (and fed to the operator as its cue)."""
    builder = DiagramBuilder()
    master = builder.AddSystem(HugMaster(master_config or MasterConfig(), POSES))
    operator = builder.AddSystem(ScriptedOperator(operator_config, POSES))
    haptic = builder.AddSystem(
        ConstantVectorSource(np.zeros(12) if haptic_force is None else np.asarray(haptic_force, float))
    )
    builder.Connect(haptic.get_output_port(), master.haptic_force_input)
    builder.Connect(haptic.get_output_port(), operator.haptic_force_input)
    builder.Connect(operator.operator_force_output, master.operator_force_input)
    builder.Connect(operator.clutch_output, master.clutch_input)
    builder.Connect(operator.operator_sample_time_output, master.operator_sample_time_input)
    builder.Connect(master.handle_positions_output, operator.handle_positions_input)
    builder.Connect(master.handle_quaternions_output, operator.handle_quaternions_input)
    builder.Connect(master.handle_twists_output, operator.handle_twists_input)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    return simulator, master, master.GetMyContextFromRoot(root), operator, operator.GetMyContextFromRoot(root)


def fixed_operator(config, haptic_force=None):
    """A scripted operator alone, the handles held at the initial poses and a fixed cue."""
    operator = ScriptedOperator(config, POSES)
    simulator = Simulator(operator)
    context = simulator.get_mutable_context()
    operator.handle_positions_input.FixValue(context, P0)
    operator.handle_quaternions_input.FixValue(
        context, np.concatenate([POSES[a].rotation().ToQuaternion().wxyz() for a in ("right", "left")])
    )
    operator.handle_twists_input.FixValue(context, np.zeros(12))
    operator.haptic_force_input.FixValue(
        context, np.zeros(12) if haptic_force is None else np.asarray(haptic_force, float)
    )
    return operator, simulator, context


def test_scripted_human_moves_free_master_at_goal_velocity():
    """A scripted human whose goal advances at 5 cm/s pushes a free master forward at
    about 5 cm/s (within 10 %) once the transient is over; the idle left hand stays put."""
    config = ScriptedOperatorConfig(right=[ArmScriptSegment(goal_velocity_m_s=[0.05, 0.0, 0.0])])
    simulator, master, master_context, operator, _ = closed_loop(config)
    simulator.AdvanceTo(2.0)
    p1 = master.handle_positions_output.Eval(master_context).copy()
    simulator.AdvanceTo(3.0)
    p2 = master.handle_positions_output.Eval(master_context).copy()
    speed = (p2 - p1)[0] / 1.0
    assert speed == pytest.approx(0.05, rel=0.1)
    assert abs((p2 - p1)[1]) < 1e-3 and abs((p2 - p1)[2]) < 1e-3
    np.testing.assert_allclose(p2[3:], P0[3:], atol=1e-6)
    assert master.operator_fault_output.Eval(master_context)[0] == FAULT_NONE
    twists = master.coupled_handle_twists_output.Eval(master_context)
    assert twists[3] == pytest.approx(0.05, rel=0.1)


@pytest.mark.parametrize("threshold_N, stops", [(10.0, True), (30.0, False), (0.0, False)])
def test_goal_stops_when_cue_exceeds_threshold(threshold_N, stops):
    """A constant opposing haptic force of 20 N stops the goal when the segment's
    stop_when_cue_force_above_N is below 20 N, not when it is above (or <= 0: never)."""
    segment = ArmScriptSegment(goal_velocity_m_s=[0.05, 0.0, 0.0], stop_when_cue_force_above_N=threshold_N)
    haptic = np.zeros(12)
    haptic[3] = -20.0
    operator, simulator, context = fixed_operator(ScriptedOperatorConfig(right=[segment]), haptic)
    simulator.AdvanceTo(1.0)
    goal = operator.goal_positions(context)
    if stops:
        np.testing.assert_allclose(goal, P0, atol=1e-12)
        assert operator.stopped(context)[0] == 1.0
    else:
        assert goal[0] - P0[0] == pytest.approx(0.05, rel=1e-6)
        assert operator.stopped(context)[0] == 0.0


def test_stop_ends_with_the_segment():
    """A stop lasts for its segment only: the next segment advances the goal again."""
    right = [
        ArmScriptSegment(
            start_s=0.0, duration_s=0.5, goal_velocity_m_s=[0.05, 0, 0], stop_when_cue_force_above_N=10.0
        ),
        ArmScriptSegment(start_s=0.5, duration_s=0.0, goal_velocity_m_s=[0, 0.1, 0]),
    ]
    haptic = np.zeros(12)
    haptic[3] = -20.0
    operator, simulator, context = fixed_operator(ScriptedOperatorConfig(right=right), haptic)
    simulator.AdvanceTo(1.0)
    goal = operator.goal_positions(context)
    assert goal[0] == pytest.approx(P0[0], abs=1e-12)
    assert goal[1] - P0[1] == pytest.approx(0.05, rel=1e-6)


def test_goal_follows_the_cue():
    """With follow_cue_gain > 0 the goal moves along the haptic force at gain * f (m/s)."""
    segment = ArmScriptSegment(follow_cue_gain_m_per_N_s=0.002)
    haptic = np.zeros(12)
    haptic[6 + 4] = 10.0  # left arm, +y
    haptic[6 + 0] = 3.0  # a torque: not followed
    operator, simulator, context = fixed_operator(ScriptedOperatorConfig(left=[segment]), haptic)
    simulator.AdvanceTo(1.0)
    goal = operator.goal_positions(context)
    np.testing.assert_allclose(goal[3:] - P0[3:], [0.0, 0.02, 0.0], atol=1e-9)
    np.testing.assert_allclose(goal[:3], P0[:3])


def test_human_force_is_limited():
    """However far the goal runs away (1 m/s against a 200 N cue) the human's force per hand
    never exceeds max_force_N, and the limit is actually reached."""
    config = ScriptedOperatorConfig(
        right=[ArmScriptSegment(goal_velocity_m_s=[1.0, 0.0, 0.0])],
        left=[ArmScriptSegment(goal_velocity_m_s=[0.0, -0.5, 0.5])],
    )
    haptic = np.zeros(12)
    haptic[3] = -200.0
    simulator, _, _, operator, operator_context = closed_loop(config, haptic_force=haptic)
    peak = 0.0
    for t in np.arange(0.01, 1.0, 0.01):
        simulator.AdvanceTo(t)
        F = operator.operator_force_output.Eval(operator_context)
        peak = max(peak, np.linalg.norm(F[3:6]), np.linalg.norm(F[9:12]))
        assert np.linalg.norm(F[3:6]) <= config.max_force_N + 1e-9
        assert np.linalg.norm(F[9:12]) <= config.max_force_N + 1e-9
    assert peak == pytest.approx(config.max_force_N)


def test_clutch_follows_the_script():
    """The clutch output is the active segment's clutch, per arm."""
    config = ScriptedOperatorConfig(
        right=[ArmScriptSegment(start_s=0.2, duration_s=0.3, clutch=True)],
        left=[ArmScriptSegment(start_s=0.0, clutch=True)],
    )
    operator, simulator, context = fixed_operator(config)
    for t, expected in [(0.1, [0, 1]), (0.3, [1, 1]), (0.6, [0, 1])]:
        simulator.AdvanceTo(t)
        np.testing.assert_array_equal(operator.clutch_output.Eval(context), expected)
        assert operator.operator_sample_time_output.Eval(context)[0] == pytest.approx(t)


def test_replay_is_zero_order_hold_and_times_out(tmp_path):
    """A saved log replays by zero-order hold; after its last sample the outputs stay and the
    sample time stops advancing, so the master's timeout fires."""
    rng = np.random.default_rng(1)
    time_s = np.arange(0.0, 0.1 + 1e-9, 0.01)
    force = rng.normal(size=(len(time_s), 12))
    clutch = (rng.random((len(time_s), 2)) > 0.5).astype(float)
    path = tmp_path / "operator.npz"
    save_operator_log(path, time_s, force, clutch)
    log = load_operator_log(path)
    np.testing.assert_array_equal(log.operator_force, force)

    replay = ReplayOperator(path)
    context = replay.CreateDefaultContext()
    for t in np.arange(0.0, 0.2, 0.001):
        context.SetTime(t)
        k = min(int(np.floor(t / 0.01 + 1e-6)), len(time_s) - 1)
        np.testing.assert_array_equal(replay.operator_force_output.Eval(context), force[k])
        np.testing.assert_array_equal(replay.clutch_output.Eval(context), clutch[k])
        assert replay.operator_sample_time_output.Eval(context)[0] == time_s[k]
    context.SetTime(5.0)
    assert replay.operator_sample_time_output.Eval(context)[0] == time_s[-1]

    builder = DiagramBuilder()
    master = builder.AddSystem(HugMaster(MasterConfig(), POSES))
    replay = builder.AddSystem(ReplayOperator(path))
    builder.Connect(replay.operator_force_output, master.operator_force_input)
    builder.Connect(replay.clutch_output, master.clutch_input)
    builder.Connect(replay.operator_sample_time_output, master.operator_sample_time_input)
    builder.Connect(
        builder.AddSystem(ConstantVectorSource(np.zeros(12))).get_output_port(), master.haptic_force_input
    )
    simulator = Simulator(builder.Build())
    master_context = master.GetMyContextFromRoot(simulator.get_mutable_context())
    simulator.AdvanceTo(0.1 + 0.15)
    assert master.operator_fault_output.Eval(master_context)[0] == FAULT_NONE
    simulator.AdvanceTo(0.1 + 0.25)
    assert master.operator_fault_output.Eval(master_context)[0] == FAULT_OPERATOR_TIMEOUT


def test_operator_log_errors_name_file_and_field(tmp_path):
    """Bad logs raise UserError naming the file and the field."""
    path = tmp_path / "bad.npz"
    with pytest.raises(UserError, match="operator_force"):
        save_operator_log(path, [0.0, 0.1], np.zeros((2, 11)), np.zeros((2, 2)))
    np.savez(path, time_s=np.array([0.0, 0.1]), operator_force=np.zeros((2, 12)))
    with pytest.raises(UserError, match=r"bad\.npz.*clutch"):
        load_operator_log(path)
    np.savez(path, time_s=np.array([0.0, 0.1]), operator_force=np.zeros((2, 12)), clutch=np.zeros((3, 2)))
    with pytest.raises(UserError, match=r"bad\.npz.*clutch"):
        load_operator_log(path)
    np.savez(path, time_s=np.array([0.1, 0.1]), operator_force=np.zeros((2, 12)), clutch=np.zeros((2, 2)))
    with pytest.raises(UserError, match=r"bad\.npz.*time_s"):
        load_operator_log(path)
    with pytest.raises(UserError, match="missing.npz"):
        load_operator_log(tmp_path / "missing.npz")


def test_meshcat_operator_sliders_move_the_goal():
    """Setting a Meshcat slider moves that hand's goal by the slider value after an update,
    and the clutch slider clutches that arm."""
    meshcat = new_meshcat()
    operator = MeshcatOperator(meshcat, POSES, MeshcatOperatorConfig())
    simulator = Simulator(operator)
    context = simulator.get_mutable_context()
    _hold_handles(operator, context)
    simulator.AdvanceTo(0.002)
    np.testing.assert_allclose(operator.goal_positions(context), P0)
    np.testing.assert_allclose(operator.operator_force_output.Eval(context), np.zeros(12), atol=1e-12)

    meshcat.SetSliderValue("HUG right x (m)", 0.1)
    meshcat.SetSliderValue("HUG left z (m)", -0.05)
    meshcat.SetSliderValue("HUG left clutch", 1.0)
    operator.ForcedPublish(context)
    simulator.AdvanceTo(0.004)
    expected = P0 + np.array([0.1, 0, 0, 0, 0, -0.05])
    np.testing.assert_allclose(operator.goal_positions(context), expected, atol=1e-9)
    np.testing.assert_array_equal(operator.clutch_output.Eval(context), [0.0, 1.0])
    F = operator.operator_force_output.Eval(context)
    assert F[3] == pytest.approx(30.0)  # 300 N/m * 0.1 m toward the goal
    assert F[11] == pytest.approx(-15.0)
    operator.delete_controls()


def test_gamepad_mapping():
    """Left stick up moves the right hand's goal forward (+x), right stick left moves the
    left hand's goal +y, LB/RT move z, A/B clutch; small deflections are ignored."""
    axes = [0.05, -1.0, -1.0, 0.0]
    buttons = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.5]
    velocities, clutch = gamepad_goal_velocities(axes, buttons, speed_m_s=0.1, deadzone=0.1)
    np.testing.assert_allclose(velocities, [0.1, 0.0, 0.1, 0.0, 0.1, -0.05])
    np.testing.assert_array_equal(clutch, [1.0, 0.0])


@pytest.mark.parametrize(
    "change, field",
    [
        ({"max_force_N": 0.0}, "max_force_N"),
        ({"arm_stiffness_N_per_m": -1.0}, "arm_stiffness_N_per_m"),
        ({"right": [ArmScriptSegment(start_s=-1.0)]}, r"right\[0\]\.start_s"),
        ({"left": [ArmScriptSegment(goal_velocity_m_s=[0.0, 1.0])]}, r"left\[0\]\.goal_velocity_m_s"),
        ({"left": [ArmScriptSegment(follow_cue_gain_m_per_N_s=-0.1)]}, "follow_cue_gain_m_per_N_s"),
    ],
)
def test_validate_names_the_field(change, field):
    """An invalid operator config raises UserError naming the field."""
    with pytest.raises(UserError, match=field):
        validate_scripted_operator_config(dataclasses.replace(ScriptedOperatorConfig(), **change))


def test_disturbance_log_has_the_asked_rms_and_pulses():
    """operator_disturbance_log: random forces of the asked rms per axis from random_start_s, zero
    before; a pulse adds its wrench over exactly its duration; no clutch."""
    from teleop_drake.maths.operator_disturbance import (
        ForcePulse,
        OperatorDisturbanceConfig,
        operator_disturbance_log,
    )

    config = OperatorDisturbanceConfig(
        random_force_rms_N=15.0,
        random_torque_rms_N_m=0.3,
        random_start_s=0.5,
        pulses=[ForcePulse(start_s=1.0, duration_s=0.05, wrench=[0, 0, 0, 1000.0] + [0.0] * 8)],
    )
    log = operator_disturbance_log(config, 10.0, 0.001)
    t, F = log.time_s, log.operator_force
    assert np.all(F[t < 0.5 - 1e-9] == 0.0)
    random_part = F[t >= 0.5].copy()
    pulse = (t >= 1.0 - 1e-9) & (t < 1.05 - 1e-9)
    assert pulse.sum() == 50
    random_part[pulse[t >= 0.5], 3] -= 1000.0
    np.testing.assert_allclose(
        random_part.std(axis=0), [0.3] * 3 + [15.0] * 3 + [0.3] * 3 + [15.0] * 3, rtol=1e-9
    )
    assert np.all(log.clutch == 0.0)


# ----------------------------------------------------------------------------------------------
# The human operator model (the experiments' operator).


_NOT_HELD = np.array([False, False])


def test_human_reaches_along_the_instruction_at_its_speed():
    """With nothing held, both goals advance along reach_direction at reach_speed_m_s (the handles
    following): after 1 s of 1 ms steps each goal is 3 cm further along x and nowhere else."""
    config = HumanOperatorConfig()
    goals, gave_up = P0.copy(), False
    for _ in range(1000):
        goals, gave_up = advance_human_goals(goals, gave_up, _NOT_HELD, goals, P0, np.zeros(12), config, 1e-3)
    np.testing.assert_allclose(goals - P0, [0.03, 0, 0, 0.03, 0, 0], atol=1e-9)
    assert not gave_up


def test_human_pushes_with_a_bounded_lead():
    """A handle that does not move (a wall): the goal stops max_lead_m ahead of it, so the human
    pushes with at most K max_lead_m, and that is more than the cue's F_max (15 N)."""
    config = HumanOperatorConfig()
    goals = P0.copy()
    for _ in range(5000):
        goals, _ = advance_human_goals(goals, False, _NOT_HELD, P0, P0, np.zeros(12), config, 1e-3)
    lead = np.linalg.norm((goals - P0).reshape(2, 3), axis=1)
    np.testing.assert_allclose(lead, config.max_lead_m, rtol=1e-9)
    assert config.arm_stiffness_N_per_m * config.max_lead_m > 15.0


def test_held_has_hysteresis():
    """A hand looks held above held_lag_m and stays held until its lag falls below half of it."""
    lag = lambda r: np.array([r, 0, 0, 0, 0, 0])  # noqa: E731
    assert not hands_held(lag(0.019), _NOT_HELD, 0.02)[0]
    assert hands_held(lag(0.021), _NOT_HELD, 0.02)[0]
    assert hands_held(lag(0.011), np.array([True, False]), 0.02)[0]
    assert not hands_held(lag(0.009), np.array([True, False]), 0.02)[0]
    assert not hands_held(np.full(6, np.nan), np.array([True, True]), 0.02).any()


def test_human_gives_up_the_other_hand_only_when_both_are_held():
    """The human keeps reaching with both hands while at most one looks held; once both do, it gives
    up the non-dominant one for good (the dominant one keeps reaching)."""
    config = HumanOperatorConfig(dominant_hand="right")
    for held in ([True, False], [False, True]):
        _, gave_up = advance_human_goals(P0, False, np.array(held), P0, P0, np.zeros(12), config, 1e-3)
        assert not gave_up
    goals, gave_up = advance_human_goals(
        P0, False, np.array([True, True]), P0, P0, np.zeros(12), config, 1e-3
    )
    assert gave_up
    assert goals[0] > P0[0]  # the right still reaches
    assert goals[3] == P0[3]  # the left (held itself) stays


def test_given_up_hand_follows_the_cue_but_not_past_the_body():
    """Given up, the other hand's goal moves along the felt cue while the dominant hand is held and it
    is not, at yield_gain_m_per_N_s per N; it never goes more than max_retreat_m behind its start;
    it stays put when the dominant hand is free again, and with no cue nothing moves it."""
    config = HumanOperatorConfig(dominant_hand="right")
    cue = np.zeros(12)
    cue[9:12] = [-10.0, 2.0, 0.0]  # the left arm's force, N
    start = P0.copy()
    ahead = P0 + np.array([0, 0, 0, 0.05, 0, 0])
    held = np.array([True, False])
    goals, _ = advance_human_goals(ahead, True, held, ahead, start, cue, config, 1e-3)
    np.testing.assert_allclose(goals[3:6] - ahead[3:6], 1e-3 * config.yield_gain_m_per_N_s * cue[9:12])
    goals = ahead.copy()
    for _ in range(10000):  # 10 s at 5 cm/s back: would end 45 cm behind where it started
        goals, _ = advance_human_goals(goals, True, held, goals, start, cue, config, 1e-3)
    assert goals[3] == pytest.approx(start[3] - config.max_retreat_m, abs=1e-12)
    assert goals[4] > start[4]  # the sideways part of the cue is followed
    free, _ = advance_human_goals(ahead, True, _NOT_HELD, ahead, start, cue, config, 1e-3)
    np.testing.assert_array_equal(free[3:6], ahead[3:6])
    no_cue, _ = advance_human_goals(ahead, True, held, ahead, start, np.zeros(12), config, 1e-3)
    np.testing.assert_array_equal(no_cue[3:6], ahead[3:6])


def test_human_operator_pushes_a_blocked_handle():
    """The system: handles and robot hands held fixed, the human's force on each handle grows along
    +x to K max_lead_m and no further; no hand lags its (still) handle, so nothing looks held."""
    config = HumanOperatorConfig(start_s=0.0)
    operator = HumanOperator(config, POSES)
    context = operator.CreateDefaultContext()
    _hold_handles(operator, context)
    feet_and_hands = np.concatenate([np.zeros(6), P0])
    operator.end_effector_positions_input.FixValue(context, feet_and_hands)
    simulator = Simulator(operator, context)
    simulator.AdvanceTo(3.0)
    force = operator.operator_force_output.Eval(context)
    push = config.arm_stiffness_N_per_m * config.max_lead_m
    np.testing.assert_allclose(force[[3, 9]], push, rtol=1e-6)
    np.testing.assert_allclose(force[[4, 5, 10, 11]], 0.0, atol=1e-9)
    # The handles do not move here, so the robot hands cannot lag them: nothing looks held.
    held_flags = context.get_discrete_state(operator.behaviour_index).get_value()[20:22]
    np.testing.assert_array_equal(held_flags, 0.0)
    assert not operator.gave_up(context)


def test_human_operator_waits_out_non_finite_samples():
    """NaN hand and handle positions for a while change nothing the human keeps (goals, references,
    lags); after them it goes on as if they had not come: the same goals as a run without them, and
    its hands, held still while the handles advance, still look held and end the task."""

    def run(glitch: bool):
        config = HumanOperatorConfig(start_s=0.0, done_after_s=2.0)
        operator = HumanOperator(config, POSES)
        context = operator.CreateDefaultContext()
        _hold_handles(operator, context)
        hands = np.concatenate([np.zeros(6), P0])
        simulator = Simulator(operator, context)
        t = 0.0
        while t < 3.0:
            in_glitch = glitch and 0.5 <= t < 0.6
            handles = operator.goal_positions(context).copy()
            operator.handle_positions_input.FixValue(context, np.full(6, np.nan) if in_glitch else handles)
            operator.end_effector_positions_input.FixValue(
                context, np.full(12, np.nan) if in_glitch else hands
            )
            t += 0.01
            simulator.AdvanceTo(t)
        return operator, context

    clean_operator, clean = run(False)
    glitch_operator, glitched = run(True)
    assert np.all(np.isfinite(glitch_operator.goal_positions(glitched)))
    assert np.all(np.isfinite(glitched.get_discrete_state(glitch_operator.behaviour_index).get_value()))
    assert glitch_operator.gave_up(glitched) and glitch_operator.done(glitched)
    # The glitch cost the human 0.1 s of advancing, no more.
    lost = clean_operator.goal_positions(clean)[0] - glitch_operator.goal_positions(glitched)[0]
    assert 0.0 <= lost <= 0.1 * HumanOperatorConfig().reach_speed_m_s + 1e-9


@pytest.mark.parametrize(
    "change, field",
    [
        ({"reach_speed_m_s": 0.0}, "reach_speed_m_s"),
        ({"reach_direction": [0.0, 0.0, 0.0]}, "reach_direction"),
        ({"dominant_hand": "middle"}, "dominant_hand"),
        ({"yield_gain_m_per_N_s": -1.0}, "yield_gain_m_per_N_s"),
        ({"held_lag_m": float("nan")}, "held_lag_m"),
        ({"lag_time_constant_s": 0.0}, "lag_time_constant_s"),
    ],
)
def test_validate_human_names_the_field(change, field):
    """A bad human operator setting is a UserError naming the field and the value."""
    config = dataclasses.replace(HumanOperatorConfig(), **change)
    with pytest.raises(UserError, match=field):
        validate_human_operator_config(config)


def test_human_lag_shorter_than_the_step_is_refused():
    """A held-lag time constant shorter than the loop's step (which the low-pass could not resolve)
    is a UserError naming the field, when the block is built with that step."""
    config = dataclasses.replace(HumanOperatorConfig(), lag_time_constant_s=1e-4)
    with pytest.raises(UserError, match="lag_time_constant_s"):
        HumanOperator(config, POSES, 1e-3)


def test_done_human_holds_its_goals():
    """Once the human has ended the task, no goal moves, whatever it feels or sees."""
    config = HumanOperatorConfig()
    cue = np.full(12, 5.0)
    for gave_up, held in ((False, _NOT_HELD), (True, np.array([True, False]))):
        goals, _ = advance_human_goals(P0, gave_up, held, P0, P0, cue, config, 1e-3, done=True)
        np.testing.assert_array_equal(goals, P0)


def test_human_ends_the_task_once_its_hand_gains_no_ground():
    """The system: the robot's hands stay still while the handles advance (the hands held); after
    done_after_s without progress the human is done and the goals stop, and it gave up the other
    hand on the way (both looked held)."""
    config = HumanOperatorConfig(start_s=0.0, done_after_s=2.0)
    operator = HumanOperator(config, POSES)
    context = operator.CreateDefaultContext()
    _hold_handles(operator, context)
    operator.end_effector_positions_input.FixValue(context, np.concatenate([np.zeros(6), P0]))
    simulator = Simulator(operator, context)
    t = 0.0
    while t < 4.0 and not operator.done(context):
        # The handles follow the goals; the robot hands do not move.
        operator.handle_positions_input.FixValue(context, operator.goal_positions(context).copy())
        t += 0.01
        simulator.AdvanceTo(t)
    assert operator.done(context) and operator.gave_up(context)
    assert 2.0 <= t < 2.1
    goals = operator.goal_positions(context).copy()
    simulator.AdvanceTo(t + 1.0)
    np.testing.assert_array_equal(operator.goal_positions(context), goals)


def test_fast_human_arm_force_equals_its_numpy_reference():
    """human_arm_force (floats, the loop's fast path) gives reference_human_arm_force (numpy) to
    1e-9 of size on random goals, poses, twists and gains, saturated or not."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        gains = np.abs(rng.normal(size=6)) * [300.0, 20.0, 5.0, 0.5, 40.0, 3.0]
        args = (
            rng.normal(size=6),
            rng.normal(size=8),
            rng.normal(size=6),
            rng.normal(size=8),
            rng.normal(size=12),
            gains,
        )
        expected = reference_human_arm_force(*args)
        np.testing.assert_allclose(
            human_arm_force(*args), expected, rtol=0, atol=1e-9 * max(1.0, np.abs(expected).max())
        )
