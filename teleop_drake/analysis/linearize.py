"""Linearisation of the closed loop's one-step discrete map by central finite differences.

Every state of the teleoperation Diagram is discrete with the plant's period,
so one step is x+ = f(x, u), y = g(x, u). Drake's AutoDiff ``Linearize`` cannot
pass through Python systems or a QP solve (``shared/reference/drake-notes.md``),
so A, B, C, D come from central differences of
``EvalUniquePeriodicDiscreteUpdate`` and of the output port. The model holds
while the QP's active set does not change.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context, Diagram, InputPort, OutputPort

from teleop_drake.common.errors import UserError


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
    input_slices: dict[str, slice] = field(default_factory=dict)
    output_slices: dict[str, slice] = field(default_factory=dict)
    state_blocks: list[tuple[str, slice]] = field(default_factory=list)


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


def state_blocks(diagram: Diagram, context: Context) -> list[tuple[str, slice]]:
    """(subsystem name, slice of get_discrete_state(context)) for every subsystem with discrete state,
    in the order the Diagram concatenates its groups (subsystem order)."""
    blocks, start = [], 0
    for system in diagram.GetSystems():
        groups = system.num_discrete_state_groups()
        if not groups:
            continue
        sub = diagram.GetSubsystemContext(system, context)
        size = sum(sub.get_discrete_state(i).size() for i in range(groups))
        blocks.append((system.get_name(), slice(start, start + size)))
        start += size
    if start != len(get_discrete_state(context)):
        raise RuntimeError("state_blocks: the subsystems' discrete states do not add up to the Diagram's")
    return blocks


def unique_period(diagram: Diagram) -> float:
    """The period (s) of the Diagram's periodic discrete updates; UserError when they do not share one."""
    attribute = diagram.GetUniquePeriodicDiscreteUpdateAttribute()
    if attribute is None:
        raise UserError(
            "the diagram's periodic discrete updates do not share one period and offset: one step is not defined"
        )
    return float(attribute.period_sec())


def check_discrete_update_covers_state(diagram: Diagram) -> None:
    """UserError when a MultibodyPlant in ``diagram`` advances its state by an unrestricted update
    (sampled output ports, Drake's default): EvalUniquePeriodicDiscreteUpdate would leave the robot's
    state unchanged and the linear model would be wrong without any error."""
    for system in diagram.GetSystems():
        if isinstance(system, MultibodyPlant) and system.has_sampled_output_ports():
            raise UserError(
                f"{system.get_name()!r} steps by an unrestricted update (sampled output ports): set the "
                "scenario's plant.use_sampled_output_ports: false to linearise it"
            )


def _ports(diagram: Diagram, names: str | list[str], kind: str) -> list[InputPort | OutputPort]:
    names = [names] if isinstance(names, str) else list(names)
    if not names:
        raise UserError(f"linearize: no {kind} port named")
    has = diagram.HasInputPort if kind == "input" else diagram.HasOutputPort
    get = diagram.GetInputPort if kind == "input" else diagram.GetOutputPort
    count = diagram.num_input_ports() if kind == "input" else diagram.num_output_ports()
    port_at = diagram.get_input_port if kind == "input" else diagram.get_output_port
    for name in names:
        if not has(name):
            known = [port_at(i).get_name() for i in range(count)]
            raise UserError(f"unknown {kind} port {name!r} (known: {known})")
    return [get(name) for name in names]


def linearize_one_step(
    diagram: Diagram,
    context: Context,
    input_port_names: str | list[str],
    output_port_names: str | list[str],
    *,
    state_eps: float = 1e-7,
    input_eps: float | dict[str, float] = 1e-4,
    time_step_s: float | None = None,
) -> DiscreteLinearModel:
    """A, B, C, D of one step of ``diagram`` at ``context`` (which is left as it was).

    Several input ports (exported vector inputs, each holding a fixed value in ``context``)
    and output ports may be named: u and y are their values concatenated in the order
    given (``DiscreteLinearModel.input_slices`` / ``output_slices`` say where each is).
    Quaternion entries are perturbed like any other; the resulting model is valid for
    small perturbations of the operating point.

    ``time_step_s`` defaults to the Diagram's update period (unique_period).
    ``input_eps`` is one step for every input or a {port name: step} dict (in the port's
    units). The steps trade truncation error against the noise of the plant's iterative
    contact solver: a step that moves the robot by less than about 1e-8 gives derivatives of
    that noise (teleop_drake.analysis.frequency uses state_eps = 1e-5 and a 1 N push for that reason).
    """
    input_ports = _ports(diagram, input_port_names, "input")
    output_ports = _ports(diagram, output_port_names, "output")
    if context.num_continuous_states():
        raise UserError("the diagram has continuous states: linearize_one_step needs every state discrete")
    check_discrete_update_covers_state(diagram)
    if time_step_s is None:
        time_step_s = unique_period(diagram)
    for port in input_ports:
        if not port.HasValue(context):
            raise UserError(
                f"input port {port.get_name()!r} has no value: FixValue it at the operating point"
            )
    sizes_u = [port.size() for port in input_ports]
    if isinstance(input_eps, dict):
        unknown = set(input_eps) - {port.get_name() for port in input_ports}
        if unknown:
            raise UserError(f"input_eps names ports that are not linearised: {sorted(unknown)}")
        eps_u = np.concatenate(
            [
                np.full(size, float(input_eps.get(port.get_name(), 1e-4)))
                for port, size in zip(input_ports, sizes_u, strict=True)
            ]
        )
    else:
        eps_u = np.full(sum(sizes_u), float(input_eps))
    sizes_y = [port.size() for port in output_ports]

    def read_outputs() -> np.ndarray:
        return np.concatenate([np.array(port.Eval(context), float).ravel() for port in output_ports])

    def fix_inputs(u: np.ndarray) -> None:
        start = 0
        for port, size in zip(input_ports, sizes_u, strict=True):
            port.FixValue(context, u[start : start + size])
            start += size

    x0 = get_discrete_state(context)
    u0 = np.concatenate([np.array(port.Eval(context), float).ravel() for port in input_ports])
    x0_next = _step(diagram, context, x0)
    y0 = read_outputs()
    n, m, p = len(x0), len(u0), len(y0)
    A, B = np.zeros((n, n)), np.zeros((n, m))
    C, D = np.zeros((p, n)), np.zeros((p, m))
    try:
        for i in range(n):
            x = x0.copy()
            x[i] += state_eps
            plus = _step(diagram, context, x)
            y_plus = read_outputs()
            x[i] -= 2 * state_eps
            minus = _step(diagram, context, x)
            y_minus = read_outputs()
            A[:, i] = (plus - minus) / (2 * state_eps)
            C[:, i] = (y_plus - y_minus) / (2 * state_eps)
        set_discrete_state(context, x0)
        for j in range(m):
            u = u0.copy()
            u[j] += eps_u[j]
            fix_inputs(u)
            plus = _step(diagram, context, x0)
            y_plus = read_outputs()
            u[j] -= 2 * eps_u[j]
            fix_inputs(u)
            minus = _step(diagram, context, x0)
            y_minus = read_outputs()
            B[:, j] = (plus - minus) / (2 * eps_u[j])
            D[:, j] = (y_plus - y_minus) / (2 * eps_u[j])
    finally:
        fix_inputs(u0)
        set_discrete_state(context, x0)
    return DiscreteLinearModel(
        A,
        B,
        C,
        D,
        x0,
        u0,
        x0_next,
        y0,
        time_step_s,
        input_slices=_slices([port.get_name() for port in input_ports], sizes_u),
        output_slices=_slices([port.get_name() for port in output_ports], sizes_y),
        state_blocks=state_blocks(diagram, context),
    )


def _slices(names: list[str], sizes: list[int]) -> dict[str, slice]:
    out, start = {}, 0
    for name, size in zip(names, sizes, strict=True):
        out[name] = slice(start, start + size)
        start += size
    return out


@dataclass
class EquilibriumReport:
    """How far an operating point is from a fixed point of the one-step map.

    Fields:
        max_rate: max over states of |x+ - x| / dt (state units per s).
        worst_block: the subsystem whose state moves fastest.
        block_rates: {subsystem: max |x+ - x| / dt of its states}.
        max_robot_speed: max |v| of the plant's generalized velocities (rad/s, m/s).
    """

    max_rate: float
    worst_block: str
    block_rates: dict[str, float]
    max_robot_speed: float


def equilibrium_report(
    diagram: Diagram, context: Context, plant=None, time_step_s: float = 0.001
) -> EquilibriumReport:
    """Measures how far ``context`` is from an equilibrium of the one-step map (context unchanged)."""
    x0 = get_discrete_state(context)
    rates = np.abs(_step(diagram, context, x0) - x0) / time_step_s
    set_discrete_state(context, x0)
    block_rates = {
        name: float(rates[sl].max()) if sl.stop > sl.start else 0.0
        for name, sl in state_blocks(diagram, context)
    }
    worst = max(block_rates, key=block_rates.get)
    speed = 0.0
    if plant is not None:
        speed = float(np.abs(plant.GetVelocities(plant.GetMyContextFromRoot(context))).max())
    return EquilibriumReport(float(rates.max()), worst, block_rates, speed)


def check_equilibrium(
    diagram: Diagram,
    context: Context,
    plant: MultibodyPlant | None = None,
    *,
    max_rate: float = 0.05,
    max_robot_speed: float = 0.02,
    time_step_s: float = 0.001,
) -> EquilibriumReport:
    """Raises UserError when ``context`` is not an equilibrium: some state moves faster than
    max_rate (units per s) or the robot moves faster than max_robot_speed (rad/s, m/s).
    A linearisation there would describe a moving (or falling) robot, not a steady loop.

    The defaults admit the loop's residual vibration at rest (joint speeds of 0.005 to 0.01 rad/s
    standing, and after a reach has settled for 5 s) and refuse a robot that is still moving
    or falling (0.1 rad/s and more)."""
    report = equilibrium_report(diagram, context, plant, time_step_s)
    if report.max_robot_speed > max_robot_speed:
        raise UserError(
            f"operating point is not an equilibrium: the robot moves at up to {report.max_robot_speed:.3g} "
            f"(rad/s or m/s; allowed {max_robot_speed:g}); let it settle or check that it is not falling"
        )
    if report.max_rate > max_rate:
        raise UserError(
            f"operating point is not an equilibrium: the state of {report.worst_block!r} changes at "
            f"{report.max_rate:.3g} per s (allowed {max_rate:g})"
        )
    return report
