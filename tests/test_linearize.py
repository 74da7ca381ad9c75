"""Finite-difference linearisation of one step of the closed loop (teleop_drake.linearize)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from teleop_drake.errors import UserError
from teleop_drake.linearize import get_discrete_state, linearize_one_step, set_discrete_state
from teleop_drake.scenario import load_scenario
from teleop_drake.teleop import build_teleop_diagram


@pytest.fixture(scope="module")
def loop():
    scenario = load_scenario("teleop_reach")
    scenario.teleop.operator = "external"
    diagram, systems = build_teleop_diagram(scenario)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.GetInputPort("operator_force").FixValue(context, np.zeros(12))
    simulator.AdvanceTo(0.3)  # standing still: the operating point
    model = linearize_one_step(diagram, context, "operator_force", "master_twist")
    return diagram, context, model


def _nonlinear_step(diagram, context, x, u):
    set_discrete_state(context, x)
    diagram.GetInputPort("operator_force").FixValue(context, u)
    update = diagram.EvalUniquePeriodicDiscreteUpdate(context)
    return np.concatenate([update.get_vector(i).CopyToVector() for i in range(update.num_groups())])


def test_every_state_is_discrete_and_counted(loop):
    """The loop has no continuous state; the model's size is the sum of the discrete groups."""
    diagram, context, model = loop
    assert context.num_continuous_states() == 0
    assert model.A.shape == (len(get_discrete_state(context)),) * 2
    assert model.B.shape == (model.A.shape[0], 12) and model.C.shape == (12, model.A.shape[0])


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
    set_discrete_state(context, model.x0)
    diagram.GetInputPort("operator_force").FixValue(context, model.u0)


def test_operator_force_moves_the_master_handle(loop):
    """The admittance's direct path: a force on a handle changes that handle's twist in the next step
    (B has the device's dt / M on the force-to-velocity entries, about 1 ms / 3 kg)."""
    diagram, context, model = loop
    next_twist = model.C @ model.B  # the output one step after an input step
    assert next_twist[3, 3] == pytest.approx(0.001 / (3.0 + 0.001 * 3.0), rel=0.2)


def test_unknown_port_is_named(loop):
    """An unknown port name is an error that names it and lists the known ones."""
    diagram, context, _ = loop
    with pytest.raises(UserError, match="no_such_port.*operator_force"):
        linearize_one_step(diagram, context, "no_such_port", "master_twist")
