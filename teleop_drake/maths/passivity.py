"""Energy accounting on a power port: an energy audit, and Hannaford & Ryu's passivity observer
and controller (Hannaford, Ryu, "Time-domain passivity control of haptic interfaces", IEEE
Trans. Robotics and Automation 18(1), 2002).

A port is a pair of n-vectors, a force F (N, N m) and the velocity v (m/s, rad/s) of the point it
acts on, in the same frame and order (for the master: the operator's wrench F_h, [tau; f] per arm,
and the handle twists v_m, [w; v] per arm, world frame). Its power F . v (W) is the energy per
second flowing INTO the network the force acts on. For the operator port that network is the
master device plus the controller that renders F_m on it, and the observed energy

    E_k = sum_{i < k} dt F_h,i . v_m,i+1                    (the passivity observer, PO)

is what the operator has put in. A network that starts at rest is passive when E_k >= 0 at
all times: it never gives back more than it received. E_k < 0 means the port is active, the
network has delivered energy of its own: the paper's printed cue force, eq. (23) with + B v_m,
does that as soon as B exceeds the device's friction (paper-notes.md); the corrected - B v_m
does not.

The passivity controller (PC) adds a variable damper -alpha v on the port while E < 0, with
alpha = -E / (dt |v|^2): over one step at that velocity it dissipates alpha |v|^2 dt = -E, the
energy deficit. In Hannaford & Ryu's series PC the observer then counts that dissipation; here
the observer measures only its port force, so a PassivityController whose force is rendered by
the device is seen through the dynamics it changes (the operator's next forces and velocities).

Discretisation. In the 1 ms loop the force F_k sampled at t_k is held over [t_k, t_k+1) (zero
order hold) and the master (teleop_drake.blocks.hug_master.master_step) moves its handle by dt v_k+1 in that
step (position from the new velocity). The work the held force does is therefore exactly
dt F_k . v_k+1: energy_audit's rectangle rule, and what PassivityObserver sums (the "held
pairing": at t_k+1 it adds dt F_k . v_k+1 from the force it stored at t_k). Hannaford and Ryu's
sum of dt F_k . v_k (both samples at t_k) and the trapezoid rule of F . v differ from it by O(dt)
of the energy exchanged; the sampled sum is not even sign-safe: on the corrected master alone, a
1 N sine at 20 Hz drove it to -1.6e-4 J while the held work was +3.4e-4 J (a one-step delay is
not passive above a few Hz).
"""

import math
from dataclasses import dataclass

import numpy as np

from teleop_drake.common.errors import UserError
from teleop_drake.common.validation import all_finite, require_non_negative


@dataclass
class PassivityConfig:
    """The passivity observer and controller on the teleoperation loop's operator port (F_h, v_m).

    Fields (units in the names):
        observer_tolerance_J: the observer reports the port active when E < -observer_tolerance_J.
        controller_enabled: add the passivity controller's variable damping to the haptic force
            the master renders (off by default: the loop with the corrected damping sign is
            passive without it).
        controller_max_damping_N_s_per_m: the controller's damping saturates here (N s/m, and
            N m s/rad on the angular entries), and each entry also at M / dt of the master (the
            explicit damper's stability limit is 2 M / dt): on the handle rotation, 0.05 kg m^2 at
            1 ms, that is 50 N m s/rad.

    The observer is always in the loop (it only watches); its energy is logged as
    ``observed_energy_J``.
    """

    observer_tolerance_J: float = 1e-6
    controller_enabled: bool = False
    controller_max_damping_N_s_per_m: float = 200.0


def validate_passivity_config(config: PassivityConfig, prefix: str = "passivity") -> None:
    """Raises UserError naming the field when a value is out of range."""
    for name in ("observer_tolerance_J", "controller_max_damping_N_s_per_m"):
        require_non_negative(getattr(config, name), f"{prefix}.{name}")
    if not isinstance(config.controller_enabled, bool):
        raise UserError(
            f"{prefix}.controller_enabled must be true or false, got {config.controller_enabled!r}"
        )


def port_power(force: np.ndarray, velocity: np.ndarray) -> float:
    """F . v (W): the power flowing into the network that ``force`` (n,) acts on, moving at
    ``velocity`` (n,) (same frame and order, [tau; f] with [w; v])."""
    force = np.asarray(force, float).ravel()
    velocity = np.asarray(velocity, float).ravel()
    if force.shape != velocity.shape:
        raise ValueError(f"force and velocity must have the same size, got {force.size} and {velocity.size}")
    return float(force @ velocity)


def energy_audit(
    time_s: np.ndarray,
    operator_force: np.ndarray,
    master_twist: np.ndarray,
    stored_energy_J: np.ndarray | None = None,
    dissipated_model_J: float | None = None,
) -> dict:
    """The energy balance of a logged run on the operator port.

    Args:
        time_s: (T,) the sample times, strictly increasing, T >= 2 (s).
        operator_force: (T, n) F_h, [tau; f] per arm (N m, N); row k the force the update at
            time_s[k] used, held until time_s[k + 1].
        master_twist: (T, n) v_m, [w; v] per arm (rad/s, m/s); row k the twist at time_s[k]
            (the device's state then), so row k + 1 is the velocity the handle moved with during
            step k. This is how 1 ms loggers on the device's ports record it.
        stored_energy_J: (T,) the energy the network stores (e.g. the handles' kinetic energy),
            or None when it is not known.
        dissipated_model_J: the energy the network's dissipative elements removed by its own
            model over the run (e.g. friction + damping), or None.

    Returns:
        A dict:
            energy_in_rectangle_J: sum_k dt_k F_k . v_k+1, the work of the zero-order-held force
                over each step's displacement: exact for the discrete master (master_step
                moves the handle by dt v_k+1), the number to balance against.
            energy_in_sampled_J: sum_k dt_k F_k . v_k, Hannaford and Ryu's original count (both
                samples at t_k); off by O(dt) and not a lower bound (PassivityObserver uses the
                held pairing, F_k-1 . v_k, instead).
            energy_in_trapezoid_J: the trapezoid rule of the sampled power F_k . v_k; exact
                for neither (it treats F as piecewise linear, not held).
            energy_exchanged_J: sum_k dt_k |F_k . v_k+1|, the energy that crossed the port in
                either direction (the scale for relative errors; >= |energy in|).
            stored_energy_change_J: stored_energy_J[-1] - stored_energy_J[0], or None.
            dissipated_J: energy_in_rectangle_J - stored_energy_change_J, what the network
                dissipated (>= 0 for a passive network), or None.
            relative_closure: (dissipated_J - dissipated_model_J) / energy_exchanged_J, how far
                the balance misses closing (0 when the model accounts for all the energy), or
                None without stored energy or a dissipation model (or with nothing exchanged).
    """
    t = np.asarray(time_s, float).ravel()
    F = np.asarray(operator_force, float)
    v = np.asarray(master_twist, float)
    T = t.size
    if T < 2 or F.ndim != 2 or F.shape[0] != T or v.shape != F.shape:
        raise ValueError(
            f"need T >= 2 times and (T, n) forces and twists, got {t.shape}, {F.shape}, {v.shape}"
        )
    dt = np.diff(t)
    if not np.all(dt > 0):
        raise ValueError("time_s must be strictly increasing")
    power_sampled = np.einsum("ij,ij->i", F, v)
    power_held = np.einsum("ij,ij->i", F[:-1], v[1:])
    result = {
        "energy_in_rectangle_J": float(dt @ power_held),
        "energy_in_sampled_J": float(dt @ power_sampled[:-1]),
        "energy_in_trapezoid_J": float(dt @ (0.5 * (power_sampled[:-1] + power_sampled[1:]))),
        "energy_exchanged_J": float(dt @ np.abs(power_held)),
        "stored_energy_change_J": None,
        "dissipated_J": None,
        "relative_closure": None,
    }
    if stored_energy_J is not None:
        stored = np.asarray(stored_energy_J, float).ravel()
        if stored.shape != (T,):
            raise ValueError(f"stored_energy_J must have shape ({T},), got {stored.shape}")
        change = float(stored[-1] - stored[0])
        result["stored_energy_change_J"] = change
        result["dissipated_J"] = result["energy_in_rectangle_J"] - change
        if dissipated_model_J is not None and result["energy_exchanged_J"] > 0.0:
            result["relative_closure"] = (result["dissipated_J"] - float(dissipated_model_J)) / result[
                "energy_exchanged_J"
            ]
    return result


def passivity_observer_step(E_prev: float, force: np.ndarray, velocity: np.ndarray, dt: float) -> float:
    """One step of the passivity observer: E_k = E_k-1 + dt F_k . v_k (J).

    E counts the energy flowing INTO the network from the port (positive in); the port is active
    (the network has given back more than it received) when E_k < 0. A step whose power is not
    finite adds nothing (the master uses zero operator force for a non-finite sample).
    """
    power = port_power(force, velocity)
    if not math.isfinite(power):
        return float(E_prev)
    return float(E_prev) + dt * power


def passivity_observer_update(
    E_prev: float,
    E_min: float,
    previous_force: np.ndarray,
    velocity: np.ndarray,
    force: np.ndarray,
    dt: float,
) -> tuple[float, float, np.ndarray]:
    """PassivityObserver's whole update, on its state and inputs: (E_k, the least E so far, the force
    to hold for the next step). E_k is passivity_observer_step(E_prev, previous_force, velocity, dt)
    (the held pairing); the force held is ``force``, or zeros where an entry is not finite (what the
    master applies). Its compiled twin is passivity_observer_kernel; the block runs that on its state
    vector [E, min E, F] (passivity_observer_state_kernel)."""
    E = passivity_observer_step(E_prev, previous_force, velocity, dt)
    if not all_finite(force):
        force = np.zeros(force.shape[0])
    return E, min(E, float(E_min)), force


def passivity_controller_damping(
    E: float, velocity: np.ndarray, dt: float, max_damping_N_s_per_m: float = math.inf
) -> float:
    """alpha (N s/m, or N m s/rad on angular entries): the passivity controller's variable damping.

    alpha = -E / (dt |v|^2) when E < 0, so that the damper -alpha v dissipates alpha |v|^2 dt = -E
    over one step; 0 when E >= 0, and 0 at v = 0 (no damper can dissipate there). Saturated at
    max_damping_N_s_per_m.
    """
    v = np.asarray(velocity, float).ravel()
    speed_squared = float(v @ v)
    if not (E < 0.0) or not (speed_squared > 0.0) or not math.isfinite(speed_squared):
        return 0.0
    return min(-E / (dt * speed_squared), max_damping_N_s_per_m)


def check_port_arguments(size: int, time_step_s: float) -> None:
    if isinstance(size, bool) or not isinstance(size, int) or size < 1:
        raise UserError(f"passivity: size must be a positive integer, got {size!r}")
    if not (isinstance(time_step_s, int | float) and math.isfinite(time_step_s) and time_step_s > 0):
        raise UserError(f"passivity: time_step_s must be positive, got {time_step_s!r}")
