"""The frequency-response maths of a discrete-time linear model: G(e^{j w dt}), bandwidths, sinusoid fits, the least-damped and unstable modes (teleop_drake.analysis.frequency uses them on the loop)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from pydrake.multibody.plant import MultibodyPlant

from teleop_drake.analysis.linearize import (
    DiscreteLinearModel,
)
from teleop_drake.common.errors import UserError


def check_frequencies(
    frequencies_hz: ArrayLike, time_step_s: float, field_name: str = "frequencies_hz"
) -> np.ndarray:
    """The frequencies as an array; UserError naming ``field_name`` when the range is empty, not
    finite, not positive or not below the Nyquist frequency 1 / (2 time_step_s)."""
    f = np.atleast_1d(np.asarray(frequencies_hz, float)).ravel()
    nyquist = 0.5 / time_step_s
    if f.size == 0:
        raise UserError(f"{field_name}: the frequency range is empty")
    if not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise UserError(f"{field_name}: frequencies must be positive and finite, got {f.tolist()}")
    if np.any(f >= nyquist):
        raise UserError(
            f"{field_name}: {float(f.max()):g} Hz is at or above the Nyquist frequency {nyquist:g} Hz "
            f"of the {time_step_s * 1e3:g} ms loop"
        )
    return f


def frequency_grid(min_hz: float, max_hz: float, points: int, time_step_s: float) -> np.ndarray:
    """``points`` log-spaced frequencies from min_hz to max_hz, checked (check_frequencies)."""
    if not (isinstance(points, int) and points >= 1):
        raise UserError(f"points must be a positive integer, got {points!r}")
    if not (math.isfinite(min_hz) and math.isfinite(max_hz) and 0 < min_hz <= max_hz):
        raise UserError(
            f"frequency range: need 0 < min <= max, got {min_hz!r} to {max_hz!r} Hz (empty range)"
        )
    return check_frequencies(np.geomspace(min_hz, max_hz, points), time_step_s, "frequency range")


def frequency_response(
    model: DiscreteLinearModel,
    frequencies_hz: ArrayLike,
    input_indices: Sequence[int] | None = None,
    output_indices: Sequence[int] | None = None,
    *,
    pairing: str = "sampled",
) -> np.ndarray:
    """G(e^{j w dt}) at each frequency: (F, p, m) complex, p outputs by m inputs.

    pairing "sampled": y_k against u_k (G = C (zI - A)^-1 B + D, what a logger sees);
    "held": y_k+1 against u_k (z G), the pairing of a zero-order-held force with the velocity
    it moves the port with during the step (its work is exactly dt F_k . v_k+1), the one a
    passivity test of the 1 ms loop needs (passivity.py, energy_audit's rectangle rule).
    """
    if pairing not in ("sampled", "held"):
        raise UserError(f"pairing must be sampled or held, got {pairing!r}")
    f = check_frequencies(frequencies_hz, model.time_step_s)
    rows = np.arange(model.C.shape[0]) if output_indices is None else np.asarray(output_indices)
    cols = np.arange(model.B.shape[1]) if input_indices is None else np.asarray(input_indices)
    A, B, C, D = model.A, model.B[:, cols], model.C[rows], model.D[np.ix_(rows, cols)]
    n = A.shape[0]
    out = np.empty((f.size, rows.size, cols.size), complex)
    identity = np.eye(n)
    for k, frequency in enumerate(f):
        z = np.exp(1j * 2 * math.pi * frequency * model.time_step_s)
        G = C @ np.linalg.solve(z * identity - A, B) + D
        out[k] = z * G if pairing == "held" else G
    return out


def hermitian_min_eigenvalues(G: np.ndarray) -> np.ndarray:
    """(F,) the smallest eigenvalue of (G + G^H) / 2 at each frequency of G (F, n, n): >= 0 at
    every frequency means the square map is positive real (passive, for a stable map)."""
    G = np.asarray(G, complex)
    if G.ndim != 3 or G.shape[1] != G.shape[2]:
        raise ValueError(f"need a (F, n, n) frequency response, got {G.shape}")
    return np.array([np.linalg.eigvalsh(0.5 * (g + g.conj().T))[0] for g in G])


def bandwidth_hz(frequencies_hz: np.ndarray, magnitude: np.ndarray) -> float | None:
    """The first frequency where ``magnitude`` falls below 1/sqrt(2) of its value at the lowest
    frequency (the -3 dB bandwidth), linearly interpolated in log frequency; None when it never does.
    For a resonant response (pelvis_push) this is past the peak: read it with the Bode plot."""
    f = np.asarray(frequencies_hz, float)
    m = np.asarray(magnitude, float)
    level = m[0] / math.sqrt(2.0)
    below = np.nonzero(m < level)[0]
    if below.size == 0:
        return None
    i = int(below[0])
    if i == 0:
        return float(f[0])
    t = (m[i - 1] - level) / (m[i - 1] - m[i])
    return float(np.exp(np.log(f[i - 1]) + t * (np.log(f[i]) - np.log(f[i - 1]))))


def fit_sinusoid(time_s: np.ndarray, signal: np.ndarray, frequency_hz: float) -> complex:
    """The phasor P of ``signal`` at ``frequency_hz`` (signal ~ Re(P e^{j w t}) + c0 + c1 t), by least
    squares with a constant and a linear drift, which absorb what the transient leaves."""
    t = np.asarray(time_s, float)
    w = 2 * math.pi * frequency_hz
    basis = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t), t - t.mean()])
    coefficients, *_ = np.linalg.lstsq(basis, np.asarray(signal, float), rcond=None)
    return complex(coefficients[0], -coefficients[1])


def compare_gain(measured: complex, predicted: complex) -> tuple[float, float]:
    """(relative magnitude error |measured| / |predicted| - 1, phase error in degrees wrapped to
    (-180, 180]) of a measured gain against a predicted one."""
    magnitude_error = abs(measured) / abs(predicted) - 1.0
    phase_error = math.degrees(np.angle(measured / predicted))
    return float(magnitude_error), float(phase_error)


def state_labels(model: DiscreteLinearModel, plant: MultibodyPlant | None = None) -> list[str]:
    """A name per state of the model: the plant's position and velocity names (with ``plant``), else
    ``<subsystem>[i]``."""
    labels = []
    for name, sl in model.state_blocks:
        size = sl.stop - sl.start
        if (
            plant is not None
            and name == plant.get_name()
            and size == plant.num_positions() + plant.num_velocities()
        ):
            labels += [f"q {n}" for n in plant.GetPositionNames(add_model_instance_prefix=False)]
            labels += [f"v {n}" for n in plant.GetVelocityNames(add_model_instance_prefix=False)]
        else:
            labels += [f"{name}[{i}]" for i in range(size)]
    return labels


def mode_shape(vector: np.ndarray, labels: list[str], entries: int = 4) -> dict[str, float]:
    """The ``entries`` largest entries of an eigenvector, {label: |entry| / max |entry|}."""
    shape = np.abs(vector) / np.abs(vector).max()
    return {labels[i]: round(float(shape[i]), 3) for i in np.argsort(-shape)[:entries]}


def least_damped_modes(
    model: DiscreteLinearModel,
    count: int = 5,
    min_frequency_hz: float = 0.05,
    labels: list[str] | None = None,
    shape_entries: int = 4,
) -> list[dict]:
    """The ``count`` oscillatory modes of A (frequency above min_frequency_hz) with the smallest
    damping ratio: each {frequency_hz (the undamped natural frequency |s| / 2 pi), damping_ratio,
    magnitude} from lambda = exp(s dt), and with
    ``labels`` the mode shape's largest entries {label: |entry| / max} (which states move)."""
    eigenvalues, vectors = np.linalg.eig(model.A)
    modes = []
    for k, lam in enumerate(eigenvalues):
        if abs(lam) < 1e-12 or lam.imag <= 0:
            continue
        s = np.log(lam) / model.time_step_s
        frequency = abs(s) / (2 * math.pi)
        if frequency < min_frequency_hz:
            continue
        mode = {
            "frequency_hz": float(frequency),
            "damping_ratio": float(-s.real / abs(s)),
            "magnitude": float(abs(lam)),
        }
        if labels is not None:
            mode["shape"] = mode_shape(vectors[:, k], labels, shape_entries)
        modes.append(mode)
    modes.sort(key=lambda mode: mode["damping_ratio"])
    return modes[:count]


def unstable_modes(
    model: DiscreteLinearModel,
    labels: list[str],
    tolerance: float = 1e-6,
    shape_entries: int = 4,
    exclude: tuple[str, ...] = ("passivity_observer",),
) -> list[dict]:
    """The eigenvalues of A outside the unit circle by more than ``tolerance``: each {magnitude,
    growth_rate_per_s, shape} (the largest entries of its eigenvector); modes that live only in the
    ``exclude``d blocks' states (watchers that feed nothing back) are left out."""
    eigenvalues, vectors = np.linalg.eig(model.A)
    watcher = np.zeros(model.A.shape[0], bool)
    for name, sl in model.state_blocks:
        if name in exclude:
            watcher[sl] = True
    out = []
    for k in np.nonzero(np.abs(eigenvalues) > 1 + tolerance)[0]:
        if np.abs(vectors[~watcher, k]).max() < 1e-9 * np.abs(vectors[:, k]).max():
            continue
        out.append(
            {
                "magnitude": float(abs(eigenvalues[k])),
                "growth_rate_per_s": float(math.log(abs(eigenvalues[k])) / model.time_step_s),
                "shape": mode_shape(vectors[:, k], labels, shape_entries),
            }
        )
    return out


def loop_spectral_radius(
    model: DiscreteLinearModel, exclude: tuple[str, ...] = ("passivity_observer",)
) -> float:
    """The spectral radius of A without the states of the ``exclude``d blocks (watchers that feed
    nothing back: their integrator and min() kink would show as spurious modes at 1)."""
    keep = np.ones(model.A.shape[0], bool)
    for name, sl in model.state_blocks:
        if name in exclude:
            keep[sl] = False
    return float(np.abs(np.linalg.eigvals(model.A[np.ix_(keep, keep)])).max())
