"""The frequency analysis's figures: Bode plots, singular values, sweeps against the model."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from teleop_drake.analysis.frequency_response import (
    fit_sinusoid,
)
from teleop_drake.analysis.operating_points import (
    TransferPath,
)
from teleop_drake.analysis.sine_sweeps import SweepPoint
from teleop_drake.common.figures import default_colors, new_figure


def plot_bode(
    frequencies_hz: np.ndarray,
    G: np.ndarray,
    path: TransferPath,
    title: str,
    filename: Path,
    sweep: list[SweepPoint] | None = None,
) -> None:
    """Magnitude and phase of each axis's diagonal entry G[i, i]; sweep points as markers."""
    fig = new_figure(figsize=(8, 6.5))
    (ax_mag, ax_phase) = fig.subplots(2, 1, sharex=True)
    colors = default_colors()
    for i, label in enumerate(path.axis_labels):
        g = G[:, i, i]
        style = "-" if i < 6 or len(path.axis_labels) <= 6 else "--"
        color = colors[i % 6 % len(colors)]
        ax_mag.loglog(frequencies_hz, np.abs(g), style, color=color, label=label)
        ax_phase.semilogx(frequencies_hz, np.degrees(np.unwrap(np.angle(g))), style, color=color)
    for point in sweep or []:
        color = colors[point.axis % 6 % len(colors)]
        ax_mag.loglog(point.frequency_hz, point.measured_magnitude, "o", mfc="none", color=color, ms=9)
        unwrapped = np.degrees(np.unwrap(np.angle(G[:, point.axis, point.axis])))
        predicted = np.interp(point.frequency_hz, frequencies_hz, unwrapped)
        ax_phase.semilogx(
            point.frequency_hz, predicted + point.phase_error_deg, "o", mfc="none", color=color, ms=9
        )
    ax_mag.set_ylabel(f"|G| ({path.output_unit} per {path.input_unit})")
    ax_phase.set_ylabel("phase (deg)")
    ax_phase.set_xlabel("frequency (Hz)")
    ax_mag.set_title(title + ("  (circles: sine sweep of the nonlinear loop)" if sweep else ""), fontsize=10)
    ax_mag.legend(fontsize=7, ncol=2)
    for ax in (ax_mag, ax_phase):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(filename, dpi=110)


def plot_singular_values(frequencies_hz: np.ndarray, G: np.ndarray, title: str, filename: Path) -> None:
    """The largest and smallest singular values of the MIMO map over frequency."""
    sigma = np.array([np.linalg.svd(g, compute_uv=False) for g in G])
    fig = new_figure(figsize=(8, 4))
    ax = fig.subplots()
    ax.loglog(frequencies_hz, sigma[:, 0], label="largest singular value")
    ax.loglog(frequencies_hz, sigma[:, -1], label="smallest singular value")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("gain (m/s per N, rad/s per N m)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(filename, dpi=110)


def plot_sweep_point(point: SweepPoint, path: TransferPath, filename: Path) -> None:
    """The sweep's logged input and output over the fit window, with the linear model's steady-state
    prediction of the output (fitted offset and drift removed from the measurement)."""
    t = np.asarray(point.time_s)
    u, y = np.asarray(point.input), np.asarray(point.output)
    w = 2 * math.pi * point.frequency_hz
    basis = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t), t - t.mean()])
    coefficients, *_ = np.linalg.lstsq(basis, y, rcond=None)
    drift = basis[:, 2:] @ coefficients[2:]
    u_phasor = fit_sinusoid(t, u, point.frequency_hz)
    predicted = point.predicted_magnitude * np.exp(1j * math.radians(point.predicted_phase_deg)) * u_phasor
    y_pred = np.real(predicted * np.exp(1j * w * t))
    fig = new_figure(figsize=(8, 5))
    (ax_u, ax_y) = fig.subplots(2, 1, sharex=True)
    ax_u.plot(t, u)
    ax_u.set_ylabel(f"input ({path.input_unit})")
    ax_y.plot(t, y - drift, label="nonlinear simulation (offset and drift removed)")
    ax_y.plot(t, y_pred, "--", label="linear model, steady state")
    ax_y.set_ylabel(f"output ({path.output_unit})")
    ax_y.set_xlabel("time since the sweep began (s)")
    ax_y.legend(fontsize=8)
    ax_u.set_title(
        f"{path.name} {path.axis_labels[point.axis]} at {point.frequency_hz:g} Hz: magnitude error "
        f"{100 * point.magnitude_error:+.1f} %, phase error {point.phase_error_deg:+.1f} deg",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(filename, dpi=110)
