"""Human-input sources: the scripted compliant arm, the Meshcat operator and log replay."""

import dataclasses

import numpy as np
import pytest
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from teleop_drake.errors import UserError
from teleop_drake.master import FAULT_NONE, FAULT_OPERATOR_TIMEOUT, HugMasterDevice, MasterConfig
from teleop_drake.operator import (
    ArmScriptSegment,
    MeshcatOperator,
    MeshcatOperatorConfig,
    ReplayOperator,
    ScriptedOperator,
    ScriptedOperatorConfig,
    gamepad_goal_velocities,
    load_operator_log,
    save_operator_log,
    validate_scripted_operator_config,
)

POSES = {
    "right": RigidTransform(RollPitchYaw(0.0, 0.1, 0.0), [0.4, -0.25, 1.0]),
    "left": RigidTransform(RollPitchYaw(0.0, -0.1, 0.2), [0.4, 0.25, 1.0]),
}
P0 = np.concatenate([POSES["right"].translation(), POSES["left"].translation()])


def closed_loop(operator_config, haptic_force=None, master_config=None):
    """Master + scripted operator wired together, a constant haptic force on the master
    (and fed to the operator as its cue)."""
    builder = DiagramBuilder()
    master = builder.AddSystem(HugMasterDevice(master_config or MasterConfig(), POSES))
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
    master = builder.AddSystem(HugMasterDevice(MasterConfig(), POSES))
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
    meshcat = Meshcat()
    operator = MeshcatOperator(meshcat, POSES, MeshcatOperatorConfig())
    simulator = Simulator(operator)
    context = simulator.get_mutable_context()
    operator.handle_positions_input.FixValue(context, P0)
    operator.handle_quaternions_input.FixValue(
        context, np.concatenate([POSES[a].rotation().ToQuaternion().wxyz() for a in ("right", "left")])
    )
    operator.handle_twists_input.FixValue(context, np.zeros(12))
    operator.haptic_force_input.FixValue(context, np.zeros(12))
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
    from teleop_drake.operator import ForcePulse, OperatorDisturbanceConfig, operator_disturbance_log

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
