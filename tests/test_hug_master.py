"""The HUG master device: eq. (8) dynamics, its integration, and the operator-fault dead-man."""

import dataclasses

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from teleop_drake.blocks.hug_master import HugMaster
from teleop_drake.common.errors import UserError
from teleop_drake.maths.master import (
    FAULT_NON_FINITE_FORCE,
    FAULT_NONE,
    FAULT_OPERATOR_TIMEOUT,
    FAULT_POSE_JUMP,
    MasterConfig,
    coupled_twists,
    handle_positions,
    handle_quaternions,
    handle_twists,
    initial_master_state,
    master_state,
    master_step,
    validate_master_config,
)

#: The loop's time step (s): every block steps with the plant.
DT = 0.001

POSES = {
    "right": RigidTransform(RollPitchYaw(0.3, -0.2, 0.1), [0.4, -0.25, 1.0]),
    "left": RigidTransform(RollPitchYaw(-0.1, 0.2, 0.5), [0.4, 0.25, 1.0]),
}


def arm_wrench(right=(0, 0, 0, 0, 0, 0), left=(0, 0, 0, 0, 0, 0)) -> np.ndarray:
    return np.concatenate([np.asarray(right, float), np.asarray(left, float)])


def run_steps(state, F, config, n):
    for _ in range(n):
        state = master_step(state, F, config, DT)
    return state


def fixed_device(config=None, operator_force=None, haptic_force=None, clutch=(0.0, 0.0), sample_time=0.0):
    """A device in a Simulator with its inputs fixed in its context."""
    device = HugMaster(config or MasterConfig(), POSES)
    simulator = Simulator(device)
    context = simulator.get_mutable_context()
    device.operator_force_input.FixValue(context, np.zeros(12) if operator_force is None else operator_force)
    device.haptic_force_input.FixValue(context, np.zeros(12) if haptic_force is None else haptic_force)
    device.clutch_input.FixValue(context, np.asarray(clutch, float))
    device.operator_sample_time_input.FixValue(context, [sample_time])
    simulator.Initialize()
    return device, simulator, context


def advance_with_fresh_samples(device, simulator, context, t_end):
    """Advances step by step, the operator sample time always the current time (no timeout)."""
    dt = DT
    while context.get_time() < t_end - 1e-12:
        device.operator_sample_time_input.FixValue(context, [context.get_time()])
        simulator.AdvanceTo(min(context.get_time() + dt, t_end))


def test_constant_force_gives_eq8_velocities():
    """A constant wrench on a free handle: one step is the semi-implicit formula
    v' = (M/dt + B)^-1 (M/dt v + F); the early acceleration is F / M; the terminal
    velocity is F / B_f (translation and rotation, each arm)."""
    config = MasterConfig()
    f = np.array([6.0, -3.0, 1.5])
    tau = np.array([0.02, 0.0, -0.01])
    F = arm_wrench(np.concatenate([tau, f]), np.concatenate([-tau, -f]))
    state0 = initial_master_state(POSES)
    dt, m, b = DT, config.translational_mass_kg, config.translational_friction_N_s_per_m
    one = master_step(state0, F, config, DT)
    np.testing.assert_allclose(handle_twists(one)[3:6], f / (m / dt + b), rtol=1e-12)

    early = run_steps(state0, F, config, 10)  # 10 ms, a hundredth of the time constant m / b
    a = handle_twists(early) / (10 * dt)
    np.testing.assert_allclose(a[3:6], f / m, rtol=1e-2)
    np.testing.assert_allclose(a[9:12], -f / m, rtol=1e-2)
    np.testing.assert_allclose(a[0:3], tau / config.rotational_inertia_kg_m2, rtol=2e-2)

    late = run_steps(state0, F, config, 12000)  # 12 s: 12 translational, 24 rotational time constants
    twists = handle_twists(late)
    np.testing.assert_allclose(twists[3:6], f / b, rtol=1e-4)
    np.testing.assert_allclose(twists[9:12], -f / b, rtol=1e-4)
    np.testing.assert_allclose(
        twists[0:3], tau / config.rotational_friction_N_m_s_per_rad, rtol=1e-4, atol=1e-9
    )


def test_energy_balance():
    """Over a run with time-varying wrenches, the work done (sum of F . xd' dt) equals the
    kinetic energy change plus the viscous dissipation (sum of B xd'^2 dt) within 1 %."""
    config = MasterConfig()
    dt = DT
    m, inertia = config.translational_mass_kg, config.rotational_inertia_kg_m2
    b, b_r = config.translational_friction_N_s_per_m, config.rotational_friction_N_m_s_per_rad

    def kinetic(state):
        tw = handle_twists(state).reshape(2, 6)
        return 0.5 * inertia * np.sum(tw[:, :3] ** 2) + 0.5 * m * np.sum(tw[:, 3:] ** 2)

    state = initial_master_state(POSES)
    e0 = kinetic(state)
    work = dissipated = 0.0
    for n in range(3000):
        t = n * dt
        F = arm_wrench(
            [0.05 * np.sin(3 * t), 0.02, -0.03 * np.cos(2 * t), 8 * np.sin(2 * t), 4.0, -6 * np.cos(5 * t)],
            [0.01, -0.04 * np.sin(t), 0.03, -5.0 + 10 * t, 3 * np.sin(7 * t), 2.0],
        )
        state = master_step(state, F, config, DT)
        tw = handle_twists(state).reshape(2, 6)
        work += float(F @ handle_twists(state)) * dt
        dissipated += (b_r * np.sum(tw[:, :3] ** 2) + b * np.sum(tw[:, 3:] ** 2)) * dt
    delta_e = kinetic(state) - e0
    assert work > 1.0  # a real exchange of energy
    assert abs(work - (delta_e + dissipated)) <= 0.01 * abs(work)


def test_quaternions_stay_unit_and_follow_exact_exponential():
    """Quaternions stay unit over a long run with varying torques, and a free spin
    (no torque, no friction) turns the handle by exactly exp(T w) applied in the world frame."""
    config = MasterConfig()
    state = initial_master_state(POSES)
    for n in range(5000):
        t = n * DT
        F = arm_wrench(
            [0.3 * np.sin(t), 0.2 * np.cos(3 * t), 0.1, 0, 0, 0], [0.2, -0.3 * np.sin(2 * t), 0.1, 0, 0, 0]
        )
        state = master_step(state, F, config, DT)
        assert abs(np.linalg.norm(state[3:7]) - 1) < 1e-12
        assert abs(np.linalg.norm(state[16:20]) - 1) < 1e-12
    assert np.linalg.norm(handle_twists(state)[0:3]) > 0.5  # it did spin

    free = dataclasses.replace(config, rotational_friction_N_m_s_per_rad=0.0)
    state0 = initial_master_state(POSES)
    w = np.array([0.3, -1.2, 2.0])
    state0[7:10] = w
    state = run_steps(state0, np.zeros(12), free, 1500)
    # A free spin turns the handle by exp(1.5 s [w]x), whatever the step (Drake's AngleAxis).
    R0 = RotationMatrix(Quaternion(state0[3:7]))
    expected = RotationMatrix(AngleAxis(1.5 * np.linalg.norm(w), w / np.linalg.norm(w))) @ R0
    np.testing.assert_allclose(RotationMatrix(Quaternion(state[3:7])).matrix(), expected.matrix(), atol=1e-9)


def test_coupled_twists_latch_the_clutch_at_the_update():
    """The coupled twists are the state the update latched: a clutch pressed between two updates
    zeroes its arm's coupled twist from the next update on, not before; released, that arm follows
    its twist again after one more update."""
    F = arm_wrench([0, 0, 0, 5.0, 0, 0], [0, 0, 0, 0, 5.0, 0])
    device, simulator, context = fixed_device(operator_force=F)
    advance_with_fresh_samples(device, simulator, context, 0.02)
    before = device.coupled_handle_twists_output.Eval(context).copy()
    assert before[3] > 0.0
    device.clutch_input.FixValue(context, [1.0, 0.0])
    np.testing.assert_array_equal(device.coupled_handle_twists_output.Eval(context), before)
    advance_with_fresh_samples(device, simulator, context, 0.021)
    coupled = device.coupled_handle_twists_output.Eval(context)
    np.testing.assert_array_equal(coupled[:6], 0.0)
    np.testing.assert_array_equal(coupled[6:], device.handle_twists_output.Eval(context)[6:])
    device.clutch_input.FixValue(context, [0.0, 0.0])
    advance_with_fresh_samples(device, simulator, context, 0.022)
    np.testing.assert_array_equal(
        device.coupled_handle_twists_output.Eval(context), device.handle_twists_output.Eval(context)
    )


def test_clutched_arm_is_not_coupled_but_moves():
    """A clutched arm's coupled twist is zero while its handle still moves; the unclutched
    arm's coupled twist is its twist."""
    F = arm_wrench([0, 0, 0, 5.0, 0, 0], [0, 0, 0, 0, 5.0, 0])
    device, simulator, context = fixed_device(operator_force=F, clutch=(1.0, 0.0))
    advance_with_fresh_samples(device, simulator, context, 0.1)
    twists = device.handle_twists_output.Eval(context)
    coupled = device.coupled_handle_twists_output.Eval(context)
    assert twists[3] > 0.1 and twists[10] > 0.1
    np.testing.assert_array_equal(coupled[:6], 0.0)
    np.testing.assert_array_equal(coupled[6:], twists[6:])
    positions = device.handle_positions_output.Eval(context)
    assert positions[0] - POSES["right"].translation()[0] > 0.005
    assert device.operator_fault_output.Eval(context)[0] == FAULT_NONE


def test_non_finite_operator_force_is_fault_1_and_state_stays_finite():
    """A NaN operator force: fault 1, the state stays finite (zero operator force is used,
    the haptic force still acts), both coupled twists are zero; with "hold" the coupling
    resumes fault_recovery_s after the force is finite again (the handles then move at about
    0.07 m/s, slower than the re-arming speed)."""
    F = arm_wrench([0, 0, 0, 0.2, 0, 0], [0, 0, 0, 0, 0.2, 0])
    device, simulator, context = fixed_device(operator_force=F)
    advance_with_fresh_samples(device, simulator, context, 0.05)
    assert np.all(device.coupled_handle_twists_output.Eval(context)[[3, 10]] > 0)
    bad = F.copy()
    bad[3] = np.nan
    device.operator_force_input.FixValue(context, bad)
    device.haptic_force_input.FixValue(context, arm_wrench([0, 0, 0, 0, 0, 1.0]))
    before = device.device_state(context).copy()
    advance_with_fresh_samples(device, simulator, context, 0.1)
    state = device.device_state(context)
    assert np.all(np.isfinite(state))
    assert device.operator_fault_output.Eval(context)[0] == FAULT_NON_FINITE_FORCE
    np.testing.assert_array_equal(device.coupled_handle_twists_output.Eval(context), 0.0)
    # Only the haptic force (+z on the right arm) and friction acted: the left arm slows down.
    assert state[12] > before[12] and abs(state[24]) < abs(before[24])
    device.operator_force_input.FixValue(context, F)
    advance_with_fresh_samples(
        device, simulator, context, 0.1 + 0.5 * device.model_config(context).fault_recovery_s
    )
    assert device.operator_fault_output.Eval(context)[0] == FAULT_NON_FINITE_FORCE
    advance_with_fresh_samples(
        device, simulator, context, 0.1 + 1.5 * device.model_config(context).fault_recovery_s
    )
    assert device.operator_fault_output.Eval(context)[0] == FAULT_NONE
    assert np.all(device.coupled_handle_twists_output.Eval(context)[[3, 10]] > 0)


def test_fault_does_not_rearm_while_a_handle_still_moves_fast():
    """After a fault, with "hold", the coupling stays off past fault_recovery_s while a handle moves
    faster than rearm_max_speed_m_s, and resumes once friction has slowed it below that speed."""
    F = arm_wrench([0, 0, 0, 3.0, 0, 0], [0, 0, 0, 0, 0, 0])  # 1 m/s at steady state (b = 3 N s/m)
    device, simulator, context = fixed_device(operator_force=F)
    advance_with_fresh_samples(device, simulator, context, 1.5)
    bad = F.copy()
    bad[3] = np.inf
    device.operator_force_input.FixValue(context, bad)
    advance_with_fresh_samples(device, simulator, context, 1.51)
    assert device.operator_fault_output.Eval(context)[0] == FAULT_NON_FINITE_FORCE
    device.operator_force_input.FixValue(context, np.zeros(12))
    config = device.model_config(context)
    advance_with_fresh_samples(device, simulator, context, 1.51 + 2 * config.fault_recovery_s)
    speed = np.linalg.norm(device.handle_twists_output.Eval(context)[3:6])
    assert speed > config.rearm_max_speed_m_s
    assert device.operator_fault_output.Eval(context)[0] == FAULT_NON_FINITE_FORCE
    # Friction alone: v(t) = v0 exp(-b t / m); below 0.1 m/s within about 2.5 s of the fault.
    advance_with_fresh_samples(device, simulator, context, 1.51 + 3.5)
    assert np.linalg.norm(device.handle_twists_output.Eval(context)[3:6]) <= config.rearm_max_speed_m_s
    assert device.operator_fault_output.Eval(context)[0] == FAULT_NONE


def test_stop_policy_latches():
    """With on_operator_fault "stop" a fault never clears, even after the cause is gone."""
    config = MasterConfig(on_operator_fault="stop")
    device, simulator, context = fixed_device(config=config, operator_force=np.full(12, np.nan))
    advance_with_fresh_samples(device, simulator, context, 0.01)
    device.operator_force_input.FixValue(context, np.zeros(12))
    advance_with_fresh_samples(device, simulator, context, 1.0)
    assert device.operator_fault_output.Eval(context)[0] == FAULT_NON_FINITE_FORCE


def test_stale_operator_sample_is_fault_3():
    """An operator sample older than operator_timeout_s: fault 3 (coupling off); a fresh-enough one: none."""
    config = MasterConfig()
    F = arm_wrench([0, 0, 0, 5.0, 0, 0])
    device, simulator, context = fixed_device(operator_force=F, sample_time=0.0)
    simulator.AdvanceTo(0.8 * config.operator_timeout_s)
    assert device.operator_fault_output.Eval(context)[0] == FAULT_NONE
    simulator.AdvanceTo(config.operator_timeout_s + 0.01)
    assert device.operator_fault_output.Eval(context)[0] == FAULT_OPERATOR_TIMEOUT
    np.testing.assert_array_equal(device.coupled_handle_twists_output.Eval(context), 0.0)
    assert device.handle_twists_output.Eval(context)[3] > 0  # the device itself still moves


def test_coupled_twists_zero_a_clutched_arm_and_both_under_a_fault():
    """coupled_twists: an arm whose clutch is >= 0.5 or not finite (NaN, +-inf) gets zero twists,
    the other keeps its own; a fault zeroes both; no clutch and no fault leaves the twists as they
    are."""
    twists = np.random.default_rng(8).normal(size=12)
    np.testing.assert_array_equal(coupled_twists(twists, np.zeros(2), FAULT_NONE), twists)
    np.testing.assert_array_equal(coupled_twists(twists, np.array([0.49, -3.0]), FAULT_NONE), twists)
    for held in (0.5, 1.0, np.nan, np.inf, -np.inf):
        for arm in range(2):
            clutch = np.zeros(2)
            clutch[arm] = held
            out = coupled_twists(twists, clutch, FAULT_NONE)
            np.testing.assert_array_equal(out[6 * arm : 6 * arm + 6], 0.0)
            np.testing.assert_array_equal(
                out[6 * (1 - arm) : 6 * (1 - arm) + 6], twists[6 * (1 - arm) : 6 * (1 - arm) + 6]
            )
    for code in (FAULT_NON_FINITE_FORCE, FAULT_POSE_JUMP, FAULT_OPERATOR_TIMEOUT):
        np.testing.assert_array_equal(coupled_twists(twists, np.zeros(2), code), 0.0)
    assert np.all(twists != 0.0)  # the input is not changed


def test_a_source_sampling_every_step_needs_no_sample_time():
    """With operator_samples_every_step the operator_sample_time input is not read (here left
    unconnected) and every step's sample is the current time's: past the timeout no fault, and the
    handles' states equal, bit for bit, those of a device whose input is set to the time at every
    step. Without the flag the input is required: left unconnected, the first update raises."""
    config = MasterConfig()
    F = arm_wrench([0, 0, 0, 5.0, 0, 0])
    t_end = 2.0 * config.operator_timeout_s
    fresh, fresh_simulator, fresh_context = fixed_device(operator_force=F)
    advance_with_fresh_samples(fresh, fresh_simulator, fresh_context, t_end)
    for every_step in (True, False):
        device = HugMaster(config, POSES, operator_samples_every_step=every_step)
        simulator = Simulator(device)
        context = simulator.get_mutable_context()
        device.operator_force_input.FixValue(context, F)
        device.haptic_force_input.FixValue(context, np.zeros(12))
        device.clutch_input.FixValue(context, np.zeros(2))
        if not every_step:
            with pytest.raises(RuntimeError, match="operator_sample_time"):
                simulator.AdvanceTo(t_end)
            continue
        simulator.AdvanceTo(t_end)
        assert device.operator_fault_output.Eval(context)[0] == FAULT_NONE
        np.testing.assert_array_equal(device.device_state(context), fresh.device_state(fresh_context))
        assert device.handle_twists_output.Eval(context)[3] > 0  # the force moved the handle


def test_pose_jump_is_fault_2():
    """A force that would move a handle faster than max_speed_m_s in one step: fault 2; a force
    just below that: no fault."""
    config = MasterConfig()
    dt, m, b = DT, config.translational_mass_kg, config.translational_friction_N_s_per_m
    f_limit = config.max_speed_m_s * (m / dt + b)  # the force that reaches max_speed in one step from rest
    device, simulator, context = fixed_device(operator_force=arm_wrench(left=[0, 0, 0, 0, 0.9 * f_limit, 0]))
    simulator.AdvanceTo(dt)  # one update, from rest
    assert device.operator_fault_output.Eval(context)[0] == FAULT_NONE
    device, simulator, context = fixed_device(operator_force=arm_wrench(left=[0, 0, 0, 0, 1.1 * f_limit, 0]))
    simulator.AdvanceTo(dt)  # one update, from rest
    assert device.operator_fault_output.Eval(context)[0] == FAULT_POSE_JUMP
    np.testing.assert_array_equal(device.coupled_handle_twists_output.Eval(context), 0.0)


def test_system_in_simulator_matches_master_step():
    """Wired to ConstantVectorSources, the system advances, its state after N periods is
    master_step applied N times, and its outputs are read from that state."""
    config = MasterConfig()
    builder = DiagramBuilder()
    device = builder.AddSystem(HugMaster(config, POSES))
    F_m = arm_wrench([0.01, 0, 0, 1.0, 0, -2.0], [0, 0.02, 0, 0, -1.0, 0])
    F_h = arm_wrench([0, 0.01, 0, 3.0, 1.0, 0], [0.01, 0, 0, 0, 2.0, 1.0])
    sources = {
        device.haptic_force_input: F_m,
        device.operator_force_input: F_h,
        device.clutch_input: np.zeros(2),
        device.operator_sample_time_input: np.zeros(1),
    }
    for port, value in sources.items():
        builder.Connect(builder.AddSystem(ConstantVectorSource(value)).get_output_port(), port)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    N = 150
    simulator.AdvanceTo(N * DT)
    context = device.GetMyContextFromRoot(root)
    expected = run_steps(initial_master_state(POSES), F_m + F_h, config, N)
    np.testing.assert_allclose(device.device_state(context), expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(device.handle_positions_output.Eval(context), expected[[0, 1, 2, 13, 14, 15]])
    np.testing.assert_allclose(
        device.handle_quaternions_output.Eval(context), expected[[3, 4, 5, 6, 16, 17, 18, 19]]
    )
    np.testing.assert_allclose(device.coupled_handle_twists_output.Eval(context), handle_twists(expected))
    assert np.linalg.norm(expected[:3] - POSES["right"].translation()) > 1e-3


def test_no_direct_feedthrough_from_forces():
    """The outputs depend on the state only: no algebraic loop through the forces or the clutch
    (the coupled twists are latched at the update)."""
    device = HugMaster(MasterConfig(), POSES)
    inputs = (device.haptic_force_input, device.operator_force_input, device.operator_sample_time_input)
    for port in (*inputs, device.clutch_input):
        for out in range(device.num_output_ports()):
            assert not device.HasDirectFeedthrough(port.get_index(), out)


@pytest.mark.parametrize(
    "field, value",
    [
        ("translational_mass_kg", 0.0),
        ("rotational_inertia_kg_m2", -1.0),
        ("translational_friction_N_s_per_m", -0.1),
        ("max_speed_m_s", float("nan")),
        ("operator_timeout_s", 0.0),
        ("on_operator_fault", "ignore"),
    ],
)
def test_validate_names_the_field(field, value):
    """An out-of-range config value raises UserError naming the field."""
    with pytest.raises(UserError, match=field):
        validate_master_config(dataclasses.replace(MasterConfig(), **{field: value}))


def test_master_state_is_the_inverse_of_its_parts():
    """master_state(handle_positions(x), handle_quaternions(x), handle_twists(x)) is x for a random
    26-vector, and the block's device_state and its three state outputs are that vector and its parts
    after a step."""
    x = np.random.default_rng(5).normal(size=26)
    np.testing.assert_array_equal(
        master_state(handle_positions(x), handle_quaternions(x), handle_twists(x)), x
    )
    poses = {arm: RigidTransform([0.4, 0.2 if arm == "right" else -0.2, 1.0]) for arm in ("right", "left")}
    device = HugMaster(MasterConfig(), poses, time_step_s=DT)
    simulator = Simulator(device)
    context = simulator.get_mutable_context()
    for port, value in (
        (device.haptic_force_input, np.linspace(-1.0, 1.0, 12)),
        (device.operator_force_input, np.zeros(12)),
        (device.clutch_input, np.zeros(2)),
        (device.operator_sample_time_input, [0.0]),
    ):
        port.FixValue(context, value)
    simulator.AdvanceTo(5 * DT)
    x = device.device_state(context)
    np.testing.assert_array_equal(device.handle_positions_output.Eval(context), handle_positions(x))
    np.testing.assert_array_equal(device.handle_quaternions_output.Eval(context), handle_quaternions(x))
    np.testing.assert_array_equal(device.handle_twists_output.Eval(context), handle_twists(x))
    assert np.abs(handle_twists(x)).max() > 0.0  # the step moved the handles
