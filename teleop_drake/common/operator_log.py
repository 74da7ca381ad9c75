"""The operator log (operator_log.npz): the operator's handle forces and clutch over time, as a run writes it and the replay operator reads it."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from teleop_drake.common.errors import UserError


@dataclass
class OperatorLog:
    """A recorded operator: time_s (T,) strictly increasing, s; operator_force (T, 12),
    [tau; f] per arm (N m, N); clutch (T, 2)."""

    time_s: np.ndarray
    operator_force: np.ndarray
    clutch: np.ndarray


def _check_log(source: str, time_s, operator_force, clutch) -> OperatorLog:
    time_s = np.asarray(time_s, float)
    operator_force = np.asarray(operator_force, float)
    clutch = np.asarray(clutch, float)
    if time_s.ndim != 1 or len(time_s) < 1:
        raise UserError(f"{source}: time_s must be a non-empty 1-D array, got shape {time_s.shape}")
    if not np.all(np.isfinite(time_s)) or np.any(np.diff(time_s) <= 0):
        raise UserError(f"{source}: time_s must be finite and strictly increasing")
    T = len(time_s)
    if operator_force.shape != (T, 12):
        raise UserError(f"{source}: operator_force must have shape ({T}, 12), got {operator_force.shape}")
    if clutch.shape != (T, 2):
        raise UserError(f"{source}: clutch must have shape ({T}, 2), got {clutch.shape}")
    return OperatorLog(time_s, operator_force, clutch)


def save_operator_log(path, time_s, operator_force, clutch) -> None:
    """Writes an operator log (.npz with arrays time_s, operator_force, clutch).

    Non-finite forces are kept (replaying a fault reproduces it)."""
    log = _check_log(f"operator log {path}", time_s, operator_force, clutch)
    with open(Path(path), "wb") as f:
        np.savez(f, time_s=log.time_s, operator_force=log.operator_force, clutch=log.clutch)


def load_operator_log(path) -> OperatorLog:
    """Reads and checks an operator log written by save_operator_log; errors name the file and field."""
    source = f"operator log {path}"
    try:
        data = np.load(Path(path), allow_pickle=False)
    except FileNotFoundError:
        raise UserError(f"{source}: file not found") from None
    except Exception as e:
        raise UserError(f"{source}: not a readable .npz file ({type(e).__name__}: {e})") from None
    with data:
        arrays = {}
        for name in ("time_s", "operator_force", "clutch"):
            if name not in data.files:
                raise UserError(f"{source}: missing array {name} (has {', '.join(data.files) or 'none'})")
            arrays[name] = data[name]
    return _check_log(source, **arrays)
