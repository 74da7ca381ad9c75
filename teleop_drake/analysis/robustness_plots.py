"""Figures of ``analyze robustness``: the push envelope as a polar plot, pass/fail maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.patches import Rectangle

from teleop_drake.common.figures import new_figure

PASS_COLOUR = "#4caf50"
FAIL_COLOUR = "#e53935"


def plot_push_envelope(
    envelope_N: dict[float, float], bound_N: dict[float, float], path: Path, scenario: str
) -> Path:
    """Survived push (N) per direction, beside the ankle strategy's bound, on polar axes (0 deg
    forward, +x; 90 deg to the robot's left)."""
    figure = new_figure(figsize=(6.0, 6.0))
    ax = figure.add_subplot(projection="polar")
    directions = sorted(envelope_N)
    angles = np.deg2rad(directions + directions[:1])
    survived = [envelope_N[d] for d in directions + directions[:1]]
    bounds = [bound_N[d] for d in directions + directions[:1]]
    ax.plot(angles, survived, "o-", color="C0", label="survived (0.1 s at the pelvis)")
    ax.fill(angles, survived, color="C0", alpha=0.15)
    ax.plot(angles, bounds, "--", color="C3", label="ankle strategy's bound m w d / 0.1 s")
    for a, f in zip(angles[:-1], survived[:-1], strict=True):
        ax.annotate(f"{f:.0f} N", (a, f), textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_theta_zero_location("N")  # forward up
    ax.set_title(f"push envelope of {scenario} (N); 0 deg forward, 90 deg left", fontsize=10)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, -0.18), fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    return path


def pass_fail_map(
    ok: np.ndarray,
    x_values,
    y_values,
    *,
    x_label: str,
    y_label: str,
    title: str,
    path: Path,
    labels: np.ndarray | None = None,
) -> Path:
    """A map of ``ok[i, j]`` (row i: y_values[i], column j: x_values[j]), green where it held and
    red where it did not, each cell with its optional label."""
    ny, nx = ok.shape
    figure = new_figure(figsize=(1.5 * nx + 2.0, 0.9 * ny + 1.6))
    ax = figure.add_subplot()
    for i in range(ny):
        for j in range(nx):
            colour = PASS_COLOUR if ok[i, j] else FAIL_COLOUR
            ax.add_patch(
                Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor=colour, edgecolor="white", linewidth=3)
            )
            text = "balanced" if ok[i, j] else "lost"
            if labels is not None:
                text += f"\n{labels[i, j]}"
            ax.text(j, i, text, ha="center", va="center", fontsize=8, color="white")
    ax.set_xlim(-0.5, nx - 0.5)
    ax.set_ylim(-0.5, ny - 0.5)
    ax.set_xticks(range(nx), [f"{v:g}" for v in x_values])
    ax.set_yticks(range(ny), [f"{v:g}" for v in y_values])
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    ax.set_title(title, fontsize=10)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    return path


def plot_disturbance_map(
    rms_N, seeds, ok: np.ndarray, path: Path, coupling_cut: np.ndarray | None = None
) -> Path:
    """Pass/fail of the random handle forces: one cell per (rms, seed); ``ok[i, j]`` is rms i,
    seed j. A run whose coupling was cut (``coupling_cut``) is labelled so."""
    labels = None
    if coupling_cut is not None and np.any(coupling_cut):
        labels = np.where(np.asarray(coupling_cut, bool).T, "coupling cut", "")
    return pass_fail_map(
        ok.T,
        rms_N,
        seeds,
        x_label="random handle force, rms per axis (N)",
        y_label="seed",
        title="operator disturbance (coupling never cut): balance kept?",
        path=path,
        labels=labels,
    )


def plot_experiment_map(
    angular_speeds, reach_speeds, ok: np.ndarray, reach_m: np.ndarray, path: Path
) -> Path:
    """Pass/fail of experiment III over its settings (row: angular saturation, column: reaching
    speed), each cell with the right hand's reach."""
    labels = np.vectorize(lambda r: "-" if not np.isfinite(r) else f"{100 * r:.1f} cm")(reach_m)
    return pass_fail_map(
        ok,
        reach_speeds,
        angular_speeds,
        x_label="operator's reaching speed (m/s)",
        y_label="null-space angular saturation (rad/s)",
        title="experiment III: balance kept? (right hand's reach)",
        path=path,
        labels=labels,
    )
