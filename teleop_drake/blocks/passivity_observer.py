"""PassivityObserver: the energy a port has taken in, for the passivity controller (the maths in teleop_drake.maths.passivity)."""

import math

from pydrake.systems.framework import BasicVector, LeafSystem

from teleop_drake.common.errors import UserError
from teleop_drake.maths.kernels import passivity_observer_state_kernel
from teleop_drake.maths.passivity import check_port_arguments

# ----------------------------------------------------------------------------------------------
# Configuration.


# ----------------------------------------------------------------------------------------------
# Pure functions.


# ----------------------------------------------------------------------------------------------
# Systems.


class PassivityObserver(LeafSystem):
    """Hannaford & Ryu's passivity observer on a port of n-vectors.

    .. pydrake_system::

        name: PassivityObserver
        input_ports:
        - port_force
        - port_velocity
        output_ports:
        - observed_energy
        - min_observed_energy
        - port_active

    Ports (force and velocity in the same frame and order, e.g. the master's operator port):
        port_force: n, F, the force applied to the network at the port, e.g. F_h [tau; f] per
            arm (N m, N), world frame.
        port_velocity: n, v, the port's velocity, e.g. the handle twists v_m [w; v] per arm
            (rad/s, m/s), world frame.
        observed_energy: 1, E (J), the energy that has flowed INTO the network from the port
            (for F_h and v_m: what the operator has delivered into device + controller).
        min_observed_energy: 1, the least E reached so far (J; starts at 0).
        port_active: 1, 1.0 when E < -tolerance_J (the network has returned more energy than
            it received: not passive), else 0.0.

    Outputs depend on the state only (no direct feedthrough), so the observer can watch any
    port of a loop without making an algebraic loop.

    State (discrete, period time_step_s, the first update at t = 0; one group, n + 2): E, min E,
    both 0 at the start, and the previous force F_k-1 (n, zero at the start). The update at t_k adds
    dt F_k-1 . v_k (passivity_observer_step with the held pairing: the work the zero-order-held
    force did over the last step, exact for a device that moves by dt v_k+1 in step k, as the
    master does), lowers the minimum and stores F_k (zeros when not finite, as the master
    applies). Hannaford and Ryu's sampled sum dt F_k . v_k reads a passive 1 ms device as
    active above a few Hz (a one-step delay; teleop_drake.analysis.frequency_response.frequency_response).
    """

    def __init__(self, size: int = 12, time_step_s: float = 0.001, tolerance_J: float = 1e-6):
        super().__init__()
        check_port_arguments(size, time_step_s)
        if not (isinstance(tolerance_J, int | float) and math.isfinite(tolerance_J) and tolerance_J >= 0):
            raise UserError(f"passivity: tolerance_J must be >= 0, got {tolerance_J!r}")
        self._size = size
        self._time_step_s = float(time_step_s)
        self._tolerance_J = float(tolerance_J)
        self.port_force_input = self.DeclareVectorInputPort("port_force", size)
        self.port_velocity_input = self.DeclareVectorInputPort("port_velocity", size)
        # One group: [E, min E, F_k-1 (size)], read and written in one call each a step.
        self.observer_state_index = self.DeclareDiscreteState(size + 2)
        self.DeclarePeriodicDiscreteUpdateEvent(self._time_step_s, 0.0, self._update)
        state = {self.discrete_state_ticket(self.observer_state_index)}
        self.observed_energy_output = self.DeclareVectorOutputPort(
            "observed_energy",
            1,
            lambda context, out: out.SetAtIndex(0, self.observed_energy(context)),
            prerequisites_of_calc=state,
        )
        self.min_observed_energy_output = self.DeclareVectorOutputPort(
            "min_observed_energy",
            1,
            lambda context, out: out.SetAtIndex(0, self.min_observed_energy(context)),
            prerequisites_of_calc=state,
        )
        self.port_active_output = self.DeclareVectorOutputPort(
            "port_active",
            BasicVector(1),
            self._calc_port_active,
            prerequisites_of_calc=state,
        )

    @property
    def time_step_s(self) -> float:
        return self._time_step_s

    @property
    def tolerance_J(self) -> float:
        return self._tolerance_J

    def observed_energy(self, context) -> float:
        """E (J) in ``context``."""
        return context.get_discrete_state(self.observer_state_index).GetAtIndex(0)

    def min_observed_energy(self, context) -> float:
        """The least E (J) so far in ``context``."""
        return context.get_discrete_state(self.observer_state_index).GetAtIndex(1)

    def _update(self, context, discrete_state):
        # passivity_observer_update's compiled twin on the state vector (tests/test_kernels.py),
        # one call a step.
        # The held pairing: the force sampled at t_k-1 acted over [t_k-1, t_k), during which the
        # port moved with the velocity sampled at t_k (the master's position update uses the new
        # velocity), so its work is dt F_k-1 . v_k.
        discrete_state.set_value(
            self.observer_state_index,
            passivity_observer_state_kernel(
                context.get_discrete_state(self.observer_state_index).get_value(),
                self.port_velocity_input.EvalBasicVector(context).value(),
                self.port_force_input.EvalBasicVector(context).value(),
                self._time_step_s,
            ),
        )

    def _calc_port_active(self, context, out):
        out.SetAtIndex(0, 1.0 if self.observed_energy(context) < -self._tolerance_J else 0.0)
