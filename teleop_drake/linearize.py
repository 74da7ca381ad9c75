"""Linearisation of the closed loop's one-step discrete map by central finite differences.

Every state of the teleoperation Diagram is discrete with the plant's period,
so one step is x+ = f(x, u), y = g(x, u). Drake's AutoDiff ``Linearize`` cannot
pass through Python systems or a QP solve (``shared/reference/drake-notes.md``),
so A, B, C, D come from central differences of
``EvalUniquePeriodicDiscreteUpdate`` and of the output port. The model holds
while the QP's active set does not change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import Context, Diagram

from teleop_drake.errors import UserError


@dataclass
class DiscreteLinearModel:
    """x+ - x0+ = A (x - x0) + B (u - u0); y - y0 = C (x - x0) + D (u - u0). Period time_step_s."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    x0_next: np.ndarray
    y0: np.ndarray
    time_step_s: float


def get_discrete_state(context: Context) -> np.ndarray:
    """All discrete state groups of a context, concatenated."""
    values = context.get_discrete_state()
    return np.concatenate([values.get_vector(i).CopyToVector() for i in range(values.num_groups())])


def set_discrete_state(context: Context, x: np.ndarray) -> None:
    """Writes a concatenated vector back into the context's discrete state groups."""
    values = context.get_mutable_discrete_state()
    start = 0
    for i in range(values.num_groups()):
        vector = values.get_mutable_vector(i)
        vector.SetFromVector(x[start : start + vector.size()])
        start += vector.size()


def _step(diagram: Diagram, context: Context, x: np.ndarray) -> np.ndarray:
    set_discrete_state(context, x)
    update = diagram.EvalUniquePeriodicDiscreteUpdate(context)
    return np.concatenate([update.get_vector(i).CopyToVector() for i in range(update.num_groups())])


def linearize_one_step(
    diagram: Diagram,
    context: Context,
    input_port_name: str,
    output_port_name: str,
    *,
    state_eps: float = 1e-7,
    input_eps: float = 1e-4,
    time_step_s: float = 0.001,
) -> DiscreteLinearModel:
    """A, B, C, D of one step of ``diagram`` at ``context`` (which is left as it was).

    The input port (an exported vector input) must hold a fixed value in ``context``.
    Quaternion entries are perturbed like any other; the resulting model is valid
    for small perturbations of the operating point.
    """
    if not diagram.HasInputPort(input_port_name):
        raise UserError(f"unknown input port {input_port_name!r} (known: "
                        f"{[diagram.get_input_port(i).get_name() for i in range(diagram.num_input_ports())]})")
    if not diagram.HasOutputPort(output_port_name):
        raise UserError(f"unknown output port {output_port_name!r} (known: "
                        f"{[diagram.get_output_port(i).get_name() for i in range(diagram.num_output_ports())]})")
    if context.num_continuous_states():
        raise UserError("the diagram has continuous states: linearize_one_step needs every state discrete")
    input_port = diagram.GetInputPort(input_port_name)
    output_port = diagram.GetOutputPort(output_port_name)
    x0 = get_discrete_state(context)
    u0 = input_port.Eval(context).copy()
    x0_next = _step(diagram, context, x0)
    y0 = output_port.Eval(context).copy()
    n, m, p = len(x0), len(u0), len(y0)
    A, B = np.zeros((n, n)), np.zeros((n, m))
    C, D = np.zeros((p, n)), np.zeros((p, m))
    for i in range(n):
        x = x0.copy()
        x[i] += state_eps
        plus = _step(diagram, context, x)
        y_plus = output_port.Eval(context).copy()
        x[i] -= 2 * state_eps
        minus = _step(diagram, context, x)
        y_minus = output_port.Eval(context).copy()
        A[:, i] = (plus - minus) / (2 * state_eps)
        C[:, i] = (y_plus - y_minus) / (2 * state_eps)
    set_discrete_state(context, x0)
    for j in range(m):
        u = u0.copy()
        u[j] += input_eps
        input_port.FixValue(context, u)
        plus = _step(diagram, context, x0)
        y_plus = output_port.Eval(context).copy()
        u[j] -= 2 * input_eps
        input_port.FixValue(context, u)
        minus = _step(diagram, context, x0)
        y_minus = output_port.Eval(context).copy()
        B[:, j] = (plus - minus) / (2 * input_eps)
        D[:, j] = (y_plus - y_minus) / (2 * input_eps)
    input_port.FixValue(context, u0)
    set_discrete_state(context, x0)
    return DiscreteLinearModel(A, B, C, D, x0, u0, x0_next, y0, time_step_s)
