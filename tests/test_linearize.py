"""Finite-difference linearisation of one step of the closed loop (teleop_drake.analysis.linearize)."""

from __future__ import annotations

import numpy as np
import pytest

from teleop_drake.analysis.linearize import (
    check_equilibrium,
    get_discrete_state,
    linearize_one_step,
    set_discrete_state,
    state_blocks,
)
from teleop_drake.analysis.operating_points import STATE_EPS, make_analysis_loop, standing_point
from teleop_drake.builders.scenario import load_scenario
from teleop_drake.builders.teleop import build_teleop_diagram
from teleop_drake.common.errors import UserError


@pytest.fixture(scope="module")
def loop():
    standing = standing_point()
    model = linearize_one_step(
        standing.diagram,
        standing.context,
        "operator_force",
        "master_twist",
        state_eps=STATE_EPS,
        input_eps=1e-3,
    )
    return standing.diagram, standing.context, model


def _nonlinear_step(diagram, context, x, u):
    set_discrete_state(context, x)
    diagram.GetInputPort("operator_force").FixValue(context, u)
    update = diagram.EvalUniquePeriodicDiscreteUpdate(context)
    out = np.concatenate([update.get_vector(i).CopyToVector() for i in range(update.num_groups())])
    set_discrete_state(context, x)
    return out


def test_every_state_is_discrete_and_counted(loop):
    """The loop has no continuous state; the model's size is that of the discrete state, and the state
    blocks name each stateful subsystem's share of it, the plant's 32 + 31 first."""
    diagram, context, model = loop
    assert context.num_continuous_states() == 0
    assert model.A.shape == (len(get_discrete_state(context)),) * 2
    assert model.B.shape == (model.A.shape[0], 12) and model.C.shape == (12, model.A.shape[0])
    blocks = dict(state_blocks(diagram, context))
    assert blocks["plant"] == slice(0, 63)
    assert {"compliance_balancer", "hug_master", "null_space_integrator", "passivity_observer"} <= set(blocks)


def test_one_step_moves_the_robot(loop):
    """The one-step map advances the plant (not only the controllers): the plant's rows of A differ
    from the identity, and A's q rows carry dt on the velocity columns (q+ = q + dt v for joints)."""
    diagram, context, model = loop
    plant_rows = slice(0, 63)
    assert np.abs(model.A[plant_rows, plant_rows] - np.eye(63)).max() > 1e-3
    joint_q, joint_v = 7 + 10, 32 + 6 + 10  # a joint's angle and its rate
    assert model.A[joint_q, joint_v] == pytest.approx(0.001, rel=0.05)


def test_linear_model_reproduces_one_step_for_an_input_perturbation(loop):
    """A small operator-force perturbation: the linear model's next state matches the nonlinear step
    to a relative error below 1e-4 of the state change."""
    diagram, context, model = loop
    du = np.random.default_rng(0).normal(size=12) * 0.05
    nonlinear = _nonlinear_step(diagram, context, model.x0, model.u0 + du)
    linear = model.x0_next + model.B @ du
    change = np.linalg.norm(nonlinear - model.x0_next)
    assert change > 0
    assert np.linalg.norm(nonlinear - linear) < 1e-4 * change
    diagram.GetInputPort("operator_force").FixValue(context, model.u0)


def test_linear_model_reproduces_one_step_for_a_master_state_perturbation(loop):
    """A small perturbation of the master handles' twists (the admittance's own states): the linear
    model's step matches the nonlinear one to below 1e-4 of the state change."""
    diagram, context, model = loop
    blocks = dict(model.state_blocks)
    master = blocks["hug_master"]
    dx = np.zeros_like(model.x0)
    # The master's state: the handle positions (6), quaternions (8), twists (12), then its faults.
    twist_entries = [master.start + 6 + 8 + i for i in range(12)]
    dx[twist_entries] = np.random.default_rng(1).normal(size=12) * 1e-3
    nonlinear = _nonlinear_step(diagram, context, model.x0 + dx, model.u0)
    linear = model.x0_next + model.A @ dx
    change = np.linalg.norm(nonlinear - model.x0_next)
    assert change > 0
    assert np.linalg.norm(nonlinear - linear) < 1e-4 * change


@pytest.mark.parametrize("velocity_index", [3, 6 + 10, 6 + 20])
def test_linear_model_reproduces_one_step_for_a_robot_velocity_perturbation(loop, velocity_index):
    """A 1e-3 (m/s or rad/s) perturbation of a robot velocity (the pelvis's, a leg joint's, an arm
    joint's): the step goes through the contact solver and the balancer's QP, and the linear model
    still matches it to below 1e-4 of the state change."""
    diagram, context, model = loop
    dx = np.zeros_like(model.x0)
    dx[32 + velocity_index] = 1e-3
    nonlinear = _nonlinear_step(diagram, context, model.x0 + dx, model.u0)
    linear = model.x0_next + model.A @ dx
    change = np.linalg.norm(nonlinear - model.x0_next)
    assert change > 1e-4
    assert np.linalg.norm(nonlinear - linear) < 1e-4 * change


def test_operator_force_moves_the_master_handle(loop):
    """The admittance's direct path: a force on a handle changes that handle's twist in the next step
    by dt / (m + dt b) (implicit friction, m = 3 kg, b = 3 N s/m)."""
    diagram, context, model = loop
    next_twist = model.C @ model.B  # the output one step after an input step
    assert next_twist[3, 3] == pytest.approx(0.001 / (3.0 + 0.001 * 3.0), rel=1e-3)


def test_unknown_port_is_named(loop):
    """An unknown port name is an error that names it and lists the known ones."""
    diagram, context, _ = loop
    with pytest.raises(UserError, match="no_such_port.*operator_force"):
        linearize_one_step(diagram, context, "no_such_port", "master_twist")
    with pytest.raises(UserError, match="output port 'no_such_output'"):
        linearize_one_step(diagram, context, "operator_force", "no_such_output")


def test_a_plant_with_sampled_outputs_is_refused():
    """Drake's default plant (sampled output ports) steps by an unrestricted update, which the
    one-step map would skip: linearising it is an error that says what to set, not a model with
    a frozen robot."""
    scenario = load_scenario("teleop_reach")
    scenario.teleop.operator = "external"
    scenario.plant.use_sampled_output_ports = True
    diagram, _ = build_teleop_diagram(scenario)
    context = diagram.CreateDefaultContext()
    diagram.GetInputPort("operator_force").FixValue(context, np.zeros(12))
    with pytest.raises(UserError, match="use_sampled_output_ports: false"):
        linearize_one_step(diagram, context, "operator_force", "master_twist")


def test_a_falling_robot_is_not_an_equilibrium():
    """An operating point where the robot moves (here: pushed hard at the pelvis for 0.3 s) is refused
    with an error that says it is not an equilibrium and how fast it moves."""
    loop = make_analysis_loop()
    loop.set_inputs(pelvis_force=[400.0, 0.0, 0.0])
    loop.simulator.AdvanceTo(0.3)
    with pytest.raises(UserError, match="not an equilibrium: the robot moves at up to"):
        check_equilibrium(loop.diagram, loop.context, loop.systems.balancing.plant)
