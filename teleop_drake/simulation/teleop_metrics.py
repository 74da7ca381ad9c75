"""A teleoperation run's figures of merit (reach, CoM-edge distance, cue force, ...) and its figures (Fig. 4-7 of the paper), written by every run of the loop (teleop_drake.simulation.run)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from teleop_drake.common.figures import new_figure


def polygon_x_extent(log: dict) -> tuple[np.ndarray, np.ndarray]:
    """The support polygon's back and front edges along x (m) at each sample."""
    v = log["support_polygon_vertices_W_m"]
    xs = v[:, 0::2]
    return np.nanmin(xs, axis=1), np.nanmax(xs, axis=1)


def min_edge_distances(log: dict) -> np.ndarray:
    """At each sample, the CoM's ground projection's distance to the nearest polygon edge (m, < 0 outside)."""
    from teleop_drake.maths.polygon import signed_distance_to_edges

    out = np.empty(len(log["time_s"]))
    for i, row in enumerate(log["support_polygon_vertices_W_m"]):
        vertices = row[np.isfinite(row)].reshape(-1, 2)
        out[i] = (
            signed_distance_to_edges(vertices, log["com_position_W_m"][i, :2]).min()
            if len(vertices) >= 3
            else np.nan
        )
    return out


def experiment_metrics(log: dict, lost_balance_time_s: float | None = None) -> dict:
    """The figures of merit of a teleoperation run.

    max_reach_right_m, max_reach_left_m: the hands' largest x (world, m) while the robot kept its
    balance (up to ``lost_balance_time_s`` when given: the paper's reach "before hitting the
    support polygon's edge"); max_reach_time_s: when the right hand was there.
    at_max_reach: what held the right hand there: alpha, the CoM's distance to the nearest
    edge, each hand's distance to the CoM (m), and the command limits that acted (the
    desired CoM, right hand, left hand poses; the hands' speed or acceleration).
    min_edge_distance_m: the CoM's smallest distance to a polygon edge (m; < 0: it left).
    peak_cue_force_N: the largest cue force on either handle (N).
    com_x_range_m: the CoM's smallest and largest x. com_stays_near_centre_until_hand_x_m: the
    hands' (mean) x when the CoM first strayed more than 1 cm from the polygon's centroid.
    cue_force_below_10pct_until_hand_x_m: the hands' x when a cue first exceeded 10 % of F_max.
    """
    from teleop_drake.maths.polygon import polygon_centroid

    hands = log["end_effector_positions_W_m"]
    com = log["com_position_W_m"]
    edges = min_edge_distances(log)
    balanced = (
        np.ones(len(log["time_s"]), bool)
        if lost_balance_time_s is None
        else log["time_s"] <= lost_balance_time_s + 1e-9
    )
    i_max = int(np.argmax(np.where(balanced, hands[:, 6], -np.inf)))
    flags = log.get("command_limited")
    hand_to_com = [float(np.linalg.norm(hands[i_max, 3 * k : 3 * k + 3] - com[i_max])) for k in (2, 3)]
    force = log["feedback_force"]
    cue = np.maximum(np.linalg.norm(force[:, 3:6], axis=1), np.linalg.norm(force[:, 9:12], axis=1))
    row = log["support_polygon_vertices_W_m"][0]
    centroid = polygon_centroid(row[np.isfinite(row)].reshape(-1, 2))
    mean_hand_x = 0.5 * (hands[:, 6] + hands[:, 9])
    strayed = np.nonzero(np.linalg.norm(com[:, :2] - centroid, axis=1) > 0.01)[0]
    return {
        "max_reach_right_m": float(hands[balanced, 6].max()),
        "max_reach_left_m": float(hands[balanced, 9].max()),
        "max_reach_time_s": float(log["time_s"][i_max]),
        "at_max_reach": {
            "alpha": float(log["alpha"][i_max, 0]) if "alpha" in log else None,
            "edge_distance_m": float(edges[i_max]),
            "hand_to_com_m": hand_to_com,
            "command_limited": [bool(x > 0.5) for x in flags[i_max]] if flags is not None else None,
        },
        "initial_hand_x_m": float(hands[0, 6]),
        "min_edge_distance_m": float(np.nanmin(edges)),
        "peak_cue_force_N": float(cue.max()),
        "com_x_range_m": [float(com[:, 0].min()), float(com[:, 0].max())],
        "polygon_centroid_m": [float(centroid[0]), float(centroid[1])],
        "com_stays_near_centre_until_hand_x_m": float(mean_hand_x[strayed[0]]) if len(strayed) else None,
        "cue_force_peak_by_hand_x": [
            [float(x), float(f)] for x, f in zip(mean_hand_x[::50], cue[::50], strict=True)
        ],
    }


def write_figures(log: dict, out_dir: Path, title: str, max_force_N: float | None = None) -> list[Path]:
    """Fig. 4-6 (x of hands, cue forces, CoM x with the polygon's edges, potentials) and
    Fig. 7 (right hand and CoM in the sagittal plane), as PNG."""
    t = log["time_s"]
    hands = log["end_effector_positions_W_m"]
    com = log["com_position_W_m"]
    back, front = polygon_x_extent(log)
    fig = new_figure(figsize=(8, 10))
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(t, hands[:, 6], label="right hand")
    axes[0].plot(t, hands[:, 9], label="left hand")
    axes[0].set_ylabel("hand x (m)")
    axes[0].legend(loc="upper left")
    axes[0].set_title(title)
    force = log["feedback_force"]
    axes[1].plot(t, force[:, 3], label="right handle")
    axes[1].plot(t, force[:, 9], label="left handle")
    if max_force_N:
        axes[1].axhline(-max_force_N, color="grey", lw=0.8, ls=":")
        axes[1].axhline(max_force_N, color="grey", lw=0.8, ls=":", label="±F_max")
    axes[1].set_ylabel("cue force x (N)")
    axes[1].legend(loc="upper left")
    axes[2].plot(t, com[:, 0], label="CoM x")
    axes[2].plot(t, back, "k--", lw=1, label="polygon edges")
    axes[2].plot(t, front, "k--", lw=1)
    axes[2].set_ylabel("x (m)")
    axes[2].legend(loc="upper left")
    axes[3].semilogy(t, np.maximum(log["balance_potential"][:, 0], 1e-6), label="H_b")
    axes[3].semilogy(t, np.maximum(log["workspace_potential"][:, 0], 1e-6), label="H_d")
    axes[3].set_ylabel("potential")
    axes[3].set_xlabel("time (s)")
    axes[3].legend(loc="upper left")
    fig.tight_layout()
    series = out_dir / "fig_timeseries.png"
    fig.savefig(series, dpi=110)

    fig = new_figure(figsize=(6, 6))
    ax = fig.subplots()
    ax.plot(hands[:, 6], hands[:, 8], label="right hand")
    ax.plot(com[:, 0], com[:, 2], label="CoM")
    ax.plot(hands[0, 6], hands[0, 8], "ko", ms=4)
    ax.plot(com[0, 0], com[0, 2], "ko", ms=4, label="start")
    ax.axvline(back[0], color="k", ls="--", lw=1, label="polygon edges")
    ax.axvline(front[0], color="k", ls="--", lw=1)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal")
    ax.set_title(f"{title}: sagittal plane")
    ax.legend(loc="lower right")
    fig.tight_layout()
    sagittal = out_dir / "fig_sagittal.png"
    fig.savefig(sagittal, dpi=110)
    return [series, sagittal]
