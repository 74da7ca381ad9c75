"""Operator disturbances for the robustness checks: band-limited random handle forces and pulses, as an operator log (teleop_drake.common.operator_log)."""

import math
from dataclasses import dataclass, field

import numpy as np

from teleop_drake.common.errors import UserError
from teleop_drake.common.operator_log import OperatorLog
from teleop_drake.common.validation import is_number
from teleop_drake.maths.human_arm import TIME_EPSILON_S


@dataclass
class ForcePulse:
    """A wrench on the handles, held from ``start_s`` for ``duration_s`` (s).

    wrench: 12, [tau; f] per arm, right then left, world (N m, N). Non-finite entries
    (YAML ``.nan``, ``.inf``) stand for a faulty force sensor.
    """

    start_s: float = 1.0
    duration_s: float = 0.1
    wrench: list[float] = field(default_factory=lambda: [0.0] * 12)


@dataclass
class OperatorDisturbanceConfig:
    """A disturbance in place of a human (``teleop.operator: disturbance``): forces straight on
    the handles, with no grip model, for testing what the loop withstands.

    Fields:
        random_force_rms_N, random_torque_rms_N_m: band-limited random forces and torques,
            rms per axis, on both handles (0: none).
        random_bandwidth_hz: the random signal is white noise through two first-order
            low-passes at this frequency (Hz).
        random_start_s: when the random signal starts (s).
        seed: of the random signal.
        pulses: wrenches held for a while (constant pushes, spikes, non-finite readings),
            added to the random signal.
    """

    random_force_rms_N: float = 0.0
    random_torque_rms_N_m: float = 0.0
    random_bandwidth_hz: float = 3.0
    random_start_s: float = 0.5
    seed: int = 0
    pulses: list[ForcePulse] = field(default_factory=list)


def validate_operator_disturbance_config(
    config: OperatorDisturbanceConfig, prefix: str = "disturbance"
) -> None:
    """Raises UserError naming ``{prefix}.{field}`` and its value when a field is out of range."""
    for name in ("random_force_rms_N", "random_torque_rms_N_m", "random_start_s"):
        value = getattr(config, name)
        if not (is_number(value) and math.isfinite(value) and value >= 0):
            raise UserError(f"{prefix}.{name} must be a finite number >= 0, got {value!r}")
    if not (is_number(config.random_bandwidth_hz) and 0 < config.random_bandwidth_hz < math.inf):
        raise UserError(
            f"{prefix}.random_bandwidth_hz must be a positive number, got {config.random_bandwidth_hz!r}"
        )
    for i, pulse in enumerate(config.pulses):
        if len(pulse.wrench) != 12:
            raise UserError(f"{prefix}.pulses[{i}].wrench must have 12 entries, got {len(pulse.wrench)}")
        for name in ("start_s", "duration_s"):
            value = getattr(pulse, name)
            if not (is_number(value) and math.isfinite(value) and value >= 0):
                raise UserError(f"{prefix}.pulses[{i}].{name} must be a finite number >= 0, got {value!r}")


def band_limited_force(
    steps: int,
    dt: float,
    *,
    seed: int = 7,
    bandwidth_hz: float = 2.0,
    force_rms_N: float = 3.0,
    torque_rms_N_m: float = 0.03,
) -> np.ndarray:
    """(steps, 12) white noise through two first-order low-passes at bandwidth_hz, scaled to
    torque_rms_N_m and force_rms_N per axis ([tau; f] per arm). Behind the grip the defaults move
    the handles at about 0.09 m/s and 0.04 rad/s rms. (With 0.1 N m, 0.14 rad/s rms, the robot
    fell after 2.7 s: the balancer does not hold random hand turns and moves together.)"""
    rng = np.random.default_rng(seed)
    a = dt / (dt + 1.0 / (2 * np.pi * bandwidth_hz))
    white = rng.normal(size=(steps, 12))
    out = np.zeros((steps, 12))
    y1 = y2 = np.zeros(12)
    for k in range(steps):
        y1 = y1 + a * (white[k] - y1)
        y2 = y2 + a * (y1 - y2)
        out[k] = y2
    spread = out.std(axis=0)
    if steps < 2 or not np.all(spread > 0):
        raise UserError(f"band_limited_force: need at least 2 steps, got {steps}")
    out /= spread
    return out * np.array(([torque_rms_N_m] * 3 + [force_rms_N] * 3) * 2)


def operator_disturbance_log(config: OperatorDisturbanceConfig, duration_s: float, dt: float) -> OperatorLog:
    """The disturbance as an operator log (one sample per step of dt over duration_s, no clutch),
    replayed by :class:`ReplayOperator`."""
    steps = int(math.ceil(duration_s / dt)) + 1
    time_s = dt * np.arange(steps)
    force = np.zeros((steps, 12))
    if config.random_force_rms_N > 0 or config.random_torque_rms_N_m > 0:
        start = int(round(config.random_start_s / dt))
        if steps - start >= 2:
            force[start:] = band_limited_force(
                steps - start,
                dt,
                seed=config.seed,
                bandwidth_hz=config.random_bandwidth_hz,
                force_rms_N=config.random_force_rms_N,
                torque_rms_N_m=config.random_torque_rms_N_m,
            )
    for pulse in config.pulses:
        on = (time_s >= pulse.start_s - TIME_EPSILON_S) & (
            time_s < pulse.start_s + pulse.duration_s - TIME_EPSILON_S
        )
        force[on] += np.asarray(pulse.wrench, float)
    return OperatorLog(time_s, force, np.zeros((steps, 2)))
