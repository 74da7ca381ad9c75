"""PassivityController: the damping that keeps a port passive when its observed energy turns negative (the maths in teleop_drake.maths.passivity)."""

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from teleop_drake.common.errors import UserError
from teleop_drake.maths.passivity import (
    check_port_arguments,
    passivity_controller_damping,
)


class PassivityController(LeafSystem):
    """Hannaford & Ryu's passivity controller: a variable damper on the port while E < 0.

    .. pydrake_system::

        name: PassivityController
        input_ports:
        - port_velocity
        - observed_energy
        output_ports:
        - damping_force

    Ports:
        port_velocity: n, v, the port's velocity, e.g. the handle twists v_m [w; v] per arm
            (rad/s, m/s), world frame.
        observed_energy: 1, E (J), from a PassivityObserver on the same port.
        damping_force: n, -alpha v, in v's frame and order ([tau; f] per arm, N m and N, for
            the master: add it to the haptic force), alpha = passivity_controller_damping(E, v,
            time_step_s) saturated at max_damping_N_s_per_m: zero while E >= 0, and always zero
            when the controller is disabled. Direct feedthrough from both inputs.

    No state. The damping is one scalar alpha for all n entries (N s/m on linear entries,
    N m s/rad on angular ones), each entry's capped at ``entry_max_damping`` (default: no cap).
    The damper is explicit (from v_k): on a mass M sampled at dt it is stable only below 2 M / dt,
    so a device with light entries (the master's 0.05 kg m^2 handle rotation: 100 N m s/rad)
    needs the cap; teleop.add_teleop_systems sets it to M / dt.
    """

    def __init__(
        self,
        size: int = 12,
        time_step_s: float = 0.001,
        max_damping_N_s_per_m: float = 200.0,
        enabled: bool = True,
        entry_max_damping: np.ndarray | None = None,
    ):
        super().__init__()
        check_port_arguments(size, time_step_s)
        if entry_max_damping is None:
            entry_max_damping = np.full(size, math.inf)
        entry_max_damping = np.asarray(entry_max_damping, float).ravel()
        if entry_max_damping.shape != (size,) or np.any(~(entry_max_damping >= 0)):
            raise UserError(
                f"passivity: entry_max_damping must be {size} values >= 0, got {entry_max_damping!r}"
            )
        self._entry_max_damping = entry_max_damping
        if not (
            isinstance(max_damping_N_s_per_m, int | float)
            and math.isfinite(max_damping_N_s_per_m)
            and max_damping_N_s_per_m >= 0
        ):
            raise UserError(f"passivity: max_damping_N_s_per_m must be >= 0, got {max_damping_N_s_per_m!r}")
        if not isinstance(enabled, bool):
            raise UserError(f"passivity: enabled must be true or false, got {enabled!r}")
        self._size = size
        self._time_step_s = float(time_step_s)
        self._max_damping = float(max_damping_N_s_per_m)
        self._enabled = enabled
        self.port_velocity_input = self.DeclareVectorInputPort("port_velocity", size)
        self.observed_energy_input = self.DeclareVectorInputPort("observed_energy", 1)
        self.damping_force_output = self.DeclareVectorOutputPort(
            "damping_force", BasicVector(size), self._calc_damping_force
        )

    @property
    def enabled(self) -> bool:
        return self._enabled

    def damping(self, context) -> float:
        """alpha (N s/m) for the inputs in ``context`` (0 when disabled)."""
        if not self._enabled:
            return 0.0
        E = float(self.observed_energy_input.Eval(context)[0])
        v = self.port_velocity_input.Eval(context)
        return passivity_controller_damping(E, v, self._time_step_s, self._max_damping)

    def _calc_damping_force(self, context, out):
        alpha = self.damping(context)
        if alpha == 0.0:
            out.SetFromVector(np.zeros(self._size))
            return
        damping = np.minimum(alpha, self._entry_max_damping)
        out.SetFromVector(-damping * np.asarray(self.port_velocity_input.Eval(context), float))
