"""The passivity observer, controller and energy audit on the operator port (F_h, v_m)."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from teleop_drake.analysis import passivity_analysis
from teleop_drake.blocks.hug_master import HugMaster
from teleop_drake.blocks.passivity_controller import PassivityController
from teleop_drake.blocks.passivity_observer import PassivityObserver
from teleop_drake.common.errors import UserError
from teleop_drake.maths.haptics import HapticConfig, cue_forces
from teleop_drake.maths.master import MasterConfig, handle_twists, initial_master_state, master_step
from teleop_drake.maths.passivity import (
    energy_audit,
    passivity_controller_damping,
    passivity_observer_step,
    port_power,
)

#: The loop's time step (s): every block steps with the plant.
DT = 0.001

POSES = {
    "right": RigidTransform(RollPitchYaw(0.3, -0.2, 0.1), [0.4, -0.25, 1.0]),
    "left": RigidTransform(RollPitchYaw(-0.1, 0.2, 0.5), [0.4, 0.25, 1.0]),
}
TOLERANCE_J = 1e-6

# The operator: a band-limited random intent force behind the hand's own damping (a relaxed grip),
# F_h = F_intent - D_h v_m. The hand's damping keeps the coupled system stable even when the
# device is active (+ B v_m with B = 10 > friction 3 N s/m), so energy the device generates flows
# out through the port into the hand, and shows as E < 0, instead of only a runaway.
HAND_DAMPING_N_S_PER_M = 15.0
HAND_ROTATIONAL_DAMPING_N_M_S_PER_RAD = 0.3
HAND_DAMPING = np.array(([HAND_ROTATIONAL_DAMPING_N_M_S_PER_RAD] * 3 + [HAND_DAMPING_N_S_PER_M] * 3) * 2)


def band_limited_force(steps: int, dt: float, seed: int = 7) -> np.ndarray:
    """(steps, 12) white noise low-passed at 2 Hz, 10 N and 0.3 N m rms per axis (a firmer hand than
    the analysis command's default)."""
    return passivity_analysis.band_limited_force(steps, dt, seed=seed, force_rms_N=10.0, torque_rms_N_m=0.3)


def kinetic_energy(state: np.ndarray, config: MasterConfig) -> float:
    tw = handle_twists(state).reshape(2, 6)
    return 0.5 * config.rotational_inertia_kg_m2 * np.sum(
        tw[:, :3] ** 2
    ) + 0.5 * config.translational_mass_kg * np.sum(tw[:, 3:] ** 2)


def run_operator_port(damping_sign: str, duration_s: float = 5.0) -> dict:
    """The master under the operator and the pure damping cue (alpha = 0) for duration_s at 1 ms,
    as the diagram's loop runs it: at t_k the operator's force and the cue force are computed from
    v_k, the observer adds dt F_h,k . v_k, and master_step moves to v_k+1. Rows k of the logs
    hold F_h,k, v_k and the kinetic energy at t_k."""
    master = MasterConfig()
    haptic = HapticConfig(damping_translational_N_s_per_m=10.0, damping_sign=damping_sign)
    dt = DT
    steps = int(round(duration_s / dt))
    intent = band_limited_force(steps, dt)
    b_f = np.array(
        ([master.rotational_friction_N_m_s_per_rad] * 3 + [master.translational_friction_N_s_per_m] * 3) * 2
    )
    state = initial_master_state(POSES)
    E, energies = 0.0, []
    forces, twists, kinetic = [], [], []
    friction_J = damping_J = 0.0
    for k in range(steps):
        v = handle_twists(state)
        F_h = intent[k] - HAND_DAMPING * v
        F_m = cue_forces(np.zeros(12), 0.0, v, haptic)
        E = passivity_observer_step(E, F_h, v, dt)
        forces.append(F_h)
        twists.append(v)
        kinetic.append(kinetic_energy(state, master))
        energies.append(E)
        state = master_step(state, F_h + F_m, master, DT)
        v_next = handle_twists(state)
        # The work the device's friction (implicit: at v_k+1) and the cue force (held F_m,k)
        # take out over step k, whose displacement is dt v_k+1.
        friction_J += dt * float(b_f @ (v_next * v_next))
        damping_J -= dt * float(F_m @ v_next)
    v = handle_twists(state)
    forces.append(intent[-1] - HAND_DAMPING * v)
    twists.append(v)
    kinetic.append(kinetic_energy(state, master))
    return {
        "time_s": dt * np.arange(steps + 1),
        "operator_force": np.array(forces),
        "master_twist": np.array(twists),
        "kinetic_energy_J": np.array(kinetic),
        "observed_energy_J": np.array(energies),
        "friction_J": friction_J,
        "damping_J": damping_J,
        "dt": dt,
    }


@pytest.fixture(scope="module")
def runs():
    return {sign: run_operator_port(sign) for sign in ("corrected", "printed")}


# ---------------------------------------------------------------------------
# Pure functions


def test_port_power_is_the_dot_product():
    """port_power is F . v over all n entries and rejects vectors of different sizes."""
    F = np.array([1.0, -2.0, 0.5, 3.0])
    v = np.array([0.2, 0.1, -4.0, 1.0])
    assert port_power(F, v) == pytest.approx(0.2 - 0.2 - 2.0 + 3.0)
    with pytest.raises(ValueError):
        port_power(np.zeros(3), np.zeros(4))


def test_observer_step_accumulates_energy_into_the_network():
    """E_k = E_k-1 + dt F . v: a force along the motion puts energy in (E rises), against it takes
    energy out (E falls); a non-finite power adds nothing."""
    dt = 0.001
    E = passivity_observer_step(0.0, [2.0, 0.0], [3.0, 1.0], dt)
    assert E == pytest.approx(0.006)
    assert passivity_observer_step(E, [-2.0, 0.0], [3.0, 1.0], dt) == pytest.approx(0.0, abs=1e-15)
    assert passivity_observer_step(0.5, [np.nan, 0.0], [1.0, 1.0], dt) == 0.5


def test_observer_update_is_the_step_the_minimum_and_the_finite_force():
    """passivity_observer_update gives passivity_observer_step's E (it calls it; the check keeps it
    so) on 200 random forces, velocities and energies, the least of E and the old minimum,
    and holds the new force where it is finite and zeros where any entry is not (a NaN, an inf);
    a non-finite power leaves E and the minimum unchanged."""
    from teleop_drake.maths.passivity import passivity_observer_update

    rng = np.random.default_rng(3)
    dt = 0.001
    lowered = kept = 0
    for _ in range(200):
        E_prev, E_min = rng.normal(scale=0.1), rng.normal(scale=0.1) - 0.05
        F_prev, v, F = rng.normal(scale=20, size=12), rng.normal(scale=0.2, size=12), rng.normal(size=12)
        E, minimum, held = passivity_observer_update(E_prev, E_min, F_prev, v, F, dt)
        assert E == passivity_observer_step(E_prev, F_prev, v, dt)
        assert minimum == min(E, E_min)
        lowered += minimum == E < E_min
        kept += minimum == E_min <= E
        np.testing.assert_array_equal(held, F)
    assert lowered > 0 and kept > 0
    for bad in (np.nan, np.inf):
        F = np.ones(12)
        F[4] = bad
        E, minimum, held = passivity_observer_update(0.2, -0.1, np.ones(12), np.ones(12), F, dt)
        np.testing.assert_array_equal(held, np.zeros(12))
        F_prev = np.ones(12)
        F_prev[0] = bad
        E, minimum, _ = passivity_observer_update(0.2, -0.1, F_prev, np.ones(12), np.ones(12), dt)
        assert (E, minimum) == (0.2, -0.1)


def test_controller_damping_law():
    """alpha = -E / (dt |v|^2) when E < 0, so alpha |v|^2 dt = -E; 0 when E >= 0 or v = 0;
    saturated at the maximum."""
    v = np.array([0.1, -0.2, 0.05])
    dt = 0.001
    assert passivity_controller_damping(0.0, v, dt) == 0.0
    assert passivity_controller_damping(0.3, v, dt) == 0.0
    assert passivity_controller_damping(-0.01, np.zeros(3), dt) == 0.0
    alpha = passivity_controller_damping(-1e-4, v, dt)
    assert alpha * dt * (v @ v) == pytest.approx(1e-4)
    assert passivity_controller_damping(-1e-2, v, dt, max_damping_N_s_per_m=50.0) == 50.0  # 190 unsaturated


def test_energy_audit_rectangle_rule_is_exact_for_a_held_force_on_a_mass():
    """For a free mass m under a held force (v_k+1 = v_k + dt F_k / m), the rectangle rule
    sum dt F_k . v_k+1 equals the kinetic energy change plus the implicit step's numerical
    dissipation sum m |dv|^2 / 2 to round-off; the observer and trapezoid sums miss it by O(dt),
    and the audit's dissipated energy is in - stored change."""
    m, dt, steps = 2.0, 0.01, 300
    t = dt * np.arange(steps + 1)
    F = np.stack([np.sin(3 * t), np.cos(t)], axis=1)
    v = np.zeros((steps + 1, 2))
    for k in range(steps):
        v[k + 1] = v[k] + dt * F[k] / m
    kinetic = 0.5 * m * np.sum(v**2, axis=1)
    numerical = 0.5 * m * np.sum(np.diff(v, axis=0) ** 2)
    audit = energy_audit(t, F, v, kinetic, dissipated_model_J=numerical)
    assert audit["stored_energy_change_J"] == pytest.approx(kinetic[-1] - kinetic[0])
    assert audit["dissipated_J"] == pytest.approx(
        audit["energy_in_rectangle_J"] - audit["stored_energy_change_J"]
    )
    assert abs(audit["relative_closure"]) < 1e-12
    assert audit["energy_exchanged_J"] >= abs(audit["energy_in_rectangle_J"]) > 0.1
    for key in ("energy_in_sampled_J", "energy_in_trapezoid_J"):
        error = abs(audit[key] - audit["energy_in_rectangle_J"])
        assert 1e-6 < error < 0.05 * audit["energy_exchanged_J"]
    bare = energy_audit(t, F, v)
    assert bare["stored_energy_change_J"] is None and bare["dissipated_J"] is None
    assert bare["relative_closure"] is None
    with pytest.raises(ValueError):
        energy_audit(t[::-1], F, v)


# ---------------------------------------------------------------------------
# The operator port of the master with the pure damping cue


def test_observer_detects_the_printed_damping_sign(runs):
    """Seen from the operator, E = sum dt F_h . v_m (the energy the operator delivers into master +
    controller) never drops below -tolerance with the corrected cue - B v_m: the port stays
    passive. With the printed + B v_m (B = 10 N s/m beats the master's 3 N s/m friction) E goes
    negative: the device returns more energy than the operator put in, the port is active."""
    corrected, printed = runs["corrected"]["observed_energy_J"], runs["printed"]["observed_energy_J"]
    assert corrected.min() >= -TOLERANCE_J
    assert corrected[-1] > 1.0  # a real exchange of energy, not a quiet port
    assert printed.min() < -TOLERANCE_J
    assert printed[-1] < -1.0  # and it keeps generating, not a round-off blip


def test_energy_balance_on_the_operator_port(runs):
    """The operator's energy in (exact rectangle rule) equals the handles' kinetic energy change plus
    the energy the friction and the cue damping removed, within 1 % of the energy exchanged, for
    both signs (with the printed sign the damping term's share is negative: it generates); the
    observer's and trapezoid sums agree with it to 3 % (they miss the work dt F_k . (v_k+1 - v_k) of
    each step, O(dt (b + B + D_h) / M) of it: about 1 % here)."""
    for sign, run in runs.items():
        audit = energy_audit(
            run["time_s"],
            run["operator_force"],
            run["master_twist"],
            run["kinetic_energy_J"],
            dissipated_model_J=run["friction_J"] + run["damping_J"],
        )
        assert audit["energy_exchanged_J"] > 1.0, sign
        assert abs(audit["relative_closure"]) <= 0.01, sign
        for key in ("energy_in_sampled_J", "energy_in_trapezoid_J"):
            assert abs(audit[key] - audit["energy_in_rectangle_J"]) <= 0.03 * audit["energy_exchanged_J"], (
                sign
            )
        # The observer's final value is its sum over the same samples.
        assert run["observed_energy_J"][-1] == pytest.approx(
            audit["energy_in_sampled_J"], rel=1e-9, abs=1e-12
        )
        if sign == "corrected":
            assert run["damping_J"] > 0.0 and audit["dissipated_J"] > 0.0
        else:
            assert run["damping_J"] < 0.0 and audit["dissipated_J"] < 0.0


# ---------------------------------------------------------------------------
# The systems


def test_observer_system_matches_the_step_function():
    """Over a sequence of fixed inputs, the PassivityObserver's state follows passivity_observer_step
    with the held pairing (the previous step's force against this step's velocity), its minimum is
    the least E so far, and port_active is 1 exactly when E < -tolerance."""
    rng = np.random.default_rng(3)
    n, dt = 4, 0.001
    system = PassivityObserver(size=n, time_step_s=dt, tolerance_J=1e-6)
    context = system.CreateDefaultContext()
    assert system.observed_energy_output.Eval(context)[0] == 0.0
    E, E_min, F_previous = 0.0, 0.0, np.zeros(n)
    saw_active = saw_passive = False
    for k in range(60):
        F = 50.0 + 5.0 * rng.normal(size=n)  # a force that keeps its direction
        v = 0.2 * rng.normal(size=n) + (0.6 if k < 20 else -0.6)  # along it first (in), then against it (out)
        system.port_force_input.FixValue(context, F)
        system.port_velocity_input.FixValue(context, v)
        context.get_mutable_discrete_state().SetFrom(system.EvalUniquePeriodicDiscreteUpdate(context))
        E = passivity_observer_step(E, F_previous, v, dt)  # the held pairing: last step's force
        F_previous = F
        E_min = min(E_min, E)
        assert system.observed_energy_output.Eval(context)[0] == pytest.approx(E, abs=1e-14)
        assert system.min_observed_energy_output.Eval(context)[0] == pytest.approx(E_min, abs=1e-14)
        active = system.port_active_output.Eval(context)[0]
        assert active == (1.0 if E < -1e-6 else 0.0)
        saw_active |= active == 1.0
        saw_passive |= active == 0.0
    assert saw_active and saw_passive


def test_observer_has_no_direct_feedthrough_and_checks_arguments():
    """The observer's outputs depend on its state only, and bad constructor arguments are UserErrors."""
    system = PassivityObserver()
    assert not system.HasAnyDirectFeedthrough()
    for kwargs in ({"size": 0}, {"time_step_s": 0.0}, {"tolerance_J": -1.0}):
        with pytest.raises(UserError):
            PassivityObserver(**kwargs)
    with pytest.raises(UserError):
        PassivityController(max_damping_N_s_per_m=-1.0)


def _controller_force(controller, v, E):
    context = controller.CreateDefaultContext()
    controller.port_velocity_input.FixValue(context, v)
    controller.observed_energy_input.FixValue(context, [E])
    return controller.damping_force_output.Eval(context)


def test_controller_removes_the_energy_deficit_in_one_step():
    """PassivityController: zero force while E >= 0; with E < 0 the force -alpha v dissipates exactly
    -E over one step (-F . v dt = -E) unless alpha saturates at max_damping_N_s_per_m; zero when
    disabled."""
    dt = 0.001
    v = np.array([0.0, 0.1, 0.0, 0.2, -0.1, 0.05])
    controller = PassivityController(size=6, time_step_s=dt, max_damping_N_s_per_m=200.0)
    np.testing.assert_array_equal(_controller_force(controller, v, 0.0), np.zeros(6))
    np.testing.assert_array_equal(_controller_force(controller, v, 0.4), np.zeros(6))
    E = -1e-3  # alpha = 1e-3 / (1e-3 * 0.0625) = 16 N s/m, below the limit
    F = _controller_force(controller, v, E)
    assert -float(F @ v) * dt == pytest.approx(-E, rel=1e-12)
    np.testing.assert_allclose(F, -16.0 * v)
    F_sat = _controller_force(controller, v, -1.0)  # alpha would be 16000 N s/m
    np.testing.assert_allclose(F_sat, -200.0 * v)
    assert -float(F_sat @ v) * dt < 1.0
    disabled = PassivityController(size=6, time_step_s=dt, enabled=False)
    np.testing.assert_array_equal(_controller_force(disabled, v, -1.0), np.zeros(6))


def test_observer_in_a_diagram_sees_the_loop_samples():
    """Wired to a HugMaster in a Diagram (operator force F_h in, handle twists out), the observer
    reports sum dt F_h,k-1 . v_k over the device's own steps (the held force's work): the same
    number as the plain loop over master_step, with the 1 ms periods of both systems aligned."""
    master_config = MasterConfig()
    F_h = np.array([0.1, 0.0, -0.05, 6.0, -3.0, 2.0, 0.0, 0.08, 0.0, -4.0, 1.0, 5.0])
    builder = DiagramBuilder()
    device = builder.AddSystem(HugMaster(master_config, POSES))
    observer = builder.AddSystem(PassivityObserver())
    operator = builder.AddSystem(ConstantVectorSource(F_h))
    builder.Connect(operator.get_output_port(), device.operator_force_input)
    builder.Connect(operator.get_output_port(), observer.port_force_input)
    builder.Connect(device.GetOutputPort("handle_twists"), observer.port_velocity_input)
    builder.Connect(
        builder.AddSystem(ConstantVectorSource(np.zeros(12))).get_output_port(), device.haptic_force_input
    )
    builder.Connect(
        builder.AddSystem(ConstantVectorSource(np.zeros(2))).get_output_port(), device.clutch_input
    )
    builder.Connect(
        builder.AddSystem(ConstantVectorSource([0.0])).get_output_port(), device.operator_sample_time_input
    )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.1)
    context = simulator.get_context()
    device_state = device.device_state(device.GetMyContextFromRoot(context))

    state, E, F_previous = initial_master_state(POSES), 0.0, np.zeros(12)
    for _ in range(200):
        if np.allclose(state, device_state, rtol=0.0, atol=1e-12):
            break
        E = passivity_observer_step(E, F_previous, handle_twists(state), DT)
        F_previous = F_h
        state = master_step(state, F_h, master_config, DT)
    np.testing.assert_allclose(state, device_state, rtol=0.0, atol=1e-12)
    assert E > 0.01
    assert observer.observed_energy_output.Eval(observer.GetMyContextFromRoot(context))[0] == pytest.approx(
        E, rel=1e-12
    )


def test_observer_passes_a_passive_device_at_high_frequency():
    """On the corrected master alone (mass 3 kg on friction plus cue damping, 7 N s/m) driven by a
    1 N sine at 20 Hz, the observer's held pairing never goes below zero (it is the device's exact
    work), while the sampled sum dt F_k . v_k does: a one-step delay reads a passive device as active."""
    dt, m, b = 0.001, 3.0, 7.0
    t = dt * np.arange(2000)
    F = np.sin(2 * np.pi * 20.0 * t)
    v = np.zeros_like(t)
    for k in range(len(t) - 1):
        v[k + 1] = (m / dt * v[k] + F[k]) / (m / dt + b)
    held = np.cumsum(dt * F[:-1] * v[1:])
    sampled = np.cumsum(dt * F * v)
    assert held.min() >= -1e-15
    assert sampled.min() < -1e-5
    system = PassivityObserver(size=1, time_step_s=dt)
    context = system.CreateDefaultContext()
    for k in range(len(t)):
        system.port_force_input.FixValue(context, [F[k]])
        system.port_velocity_input.FixValue(context, [v[k]])
        context.get_mutable_discrete_state().SetFrom(system.EvalUniquePeriodicDiscreteUpdate(context))
    assert system.min_observed_energy_output.Eval(context)[0] >= -1e-15
    assert system.observed_energy_output.Eval(context)[0] == pytest.approx(held[-1], rel=1e-9)
