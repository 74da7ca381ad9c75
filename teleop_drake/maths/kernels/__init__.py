"""Compiled twins of the per-step maths (numba, nopython mode, compiled once and cached on disk).

Each kernel here computes what a reference function of ``teleop_drake.maths`` computes, on plain
arrays, so that a block's step is one call instead of dozens of numpy and pydrake calls on 3- to
6-vectors (each of which costs more than its flops). The reference functions stay the
definition: every kernel is tested against its reference at 1e-9 on random inputs
(``tests/test_kernels.py``), and the docstrings name the reference.

Errors: every kernel is compiled with numba's ``error_model="numpy"``: a division by zero gives
inf or NaN as numpy does, never an exception (an exception raised inside one of Drake's callbacks
would end a run past its ``RuntimeError`` handling, without its log); a non-finite result then
meets the blocks' and the run's finiteness checks.

Conventions: a pose is a 4 x 4 homogeneous matrix (``RigidTransform.GetAsMatrix4()``), a stack of
poses an (n, 4, 4) array; a quaternion is (w, x, y, z).

The cache. numba checks a cached kernel against the file that defines it, not against the files
of the functions it calls, so after an edit of a helper module a kernel elsewhere could load
stale machine code. The cache therefore lives in a folder named by a digest of every source file
of this package (``__pycache__/numba-<digest>`` here, or under ``$NUMBA_CACHE_DIR`` when that is
set): a change anywhere in the package starts a fresh cache, and the folders of other digests unused for ten minutes are
removed. This package sets numba's ``config.CACHE_DIR`` for the process, before its kernels are
defined.

First use compiles (about a second per kernel, some 20 s in all; later processes load them from
the cache in well under a second); ``warm_up()`` compiles or loads them all at once.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba
import numpy as np


def _cache_dir() -> str:
    """$NUMBA_CACHE_DIR, else this package's __pycache__ where it can be written (a checkout, a
    virtualenv), else the user's cache folder ($TELEOP_DRAKE_CACHE or ~/.cache/teleop-drake): in
    each, a folder named by the digest of the package's sources. (Left to itself, numba would fall
    back to a user-wide folder without the digest, and could load stale code there.)"""
    here = Path(__file__).parent
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sorted(here.glob("*.py")))).hexdigest()[:16]
    base = os.environ.get("NUMBA_CACHE_DIR")
    if not base:
        local = here / "__pycache__"
        writable = os.access(local if local.exists() else here, os.W_OK)
        user = os.environ.get("TELEOP_DRAKE_CACHE") or os.path.join(
            os.path.expanduser("~"), ".cache", "teleop-drake"
        )
        base = str(local) if writable else user
    return os.path.join(base, f"numba-{digest}")


#: A cache folder of another digest unused for this long (s) is removed (see _remove_stale_caches).
STALE_CACHE_AGE_S = 600.0


def _remove_stale_caches(current: str, own: Path | None = None) -> None:
    """Removes the other ``numba-<digest>`` folders beside ``current`` (when that is in this
    package's own __pycache__, or ``own``) that no process has written for STALE_CACHE_AGE_S: each is the cache of sources that are no longer these (some 8 MB each,
    and an edit makes a new one). A process still running older sources has its kernels loaded
    already; one that starts later compiles them again, so removing is never wrong, only slower."""
    import shutil
    import time

    base = Path(current).resolve().parent
    # Only in this package's own __pycache__, which holds this checkout's caches alone (a shared
    # $NUMBA_CACHE_DIR or ~/.cache/teleop-drake may hold other checkouts' live ones).
    own = (Path(__file__).parent / "__pycache__") if own is None else own
    if base != own.resolve():
        return
    now = time.time()
    for folder in base.glob("numba-*"):
        if folder.resolve() == Path(current).resolve() or len(folder.name) != len("numba-") + 16:
            continue
        try:
            newest = max((p.stat().st_mtime for p in folder.rglob("*")), default=folder.stat().st_mtime)
        except OSError:
            continue
        if now - newest > STALE_CACHE_AGE_S:
            shutil.rmtree(folder, ignore_errors=True)


numba.config.CACHE_DIR = _cache_dir()
_remove_stale_caches(numba.config.CACHE_DIR)

from teleop_drake.maths.kernels.balancer import (  # noqa: E402
    balancer_after_qp_kernel,
    balancer_before_qp_from_vectors_kernel,
    balancer_before_qp_kernel,
    balancer_demand_kernel,
    balancer_torques_kernel,
    command_layout,
    wrench_qp_cost_kernel,
)
from teleop_drake.maths.kernels.kinematics import (  # noqa: E402
    com_jacobian_from_mass_matrix_kernel,
    kinematic_tree_kernel,
    kinematics_stack_kernel,
)
from teleop_drake.maths.kernels.limits import (  # noqa: E402
    LIMIT_FIELDS,
    POLYGON_CENTROID,
    POLYGON_NONE,
    POLYGON_PROJECT,
    edge_margin_kernel,
    hand_share_kernel,
    limit_desired_poses_kernel,
    polygon_limit_arguments_kernel,
)
from teleop_drake.maths.kernels.linear_algebra import (  # noqa: E402
    cholesky_factor_kernel,
    cholesky_solve_factored_kernel,
    cholesky_solve_kernel,
    lu_solve_kernel,
    lu_solve_vector_kernel,
)
from teleop_drake.maths.kernels.null_space import (  # noqa: E402
    FIRST_TERM_ADJOINT,
    FIRST_TERM_PSEUDO_INVERSE,
    com_velocity_command_kernel,
    integrate_desired_poses_in_polygon_kernel,
    integrate_desired_poses_kernel,
    integrator_command_kernel,
    integrator_update_kernel,
    limit_hand_velocity_kernel,
)
from teleop_drake.maths.kernels.polygon import (  # noqa: E402
    polygon_centroid_kernel,
    polygon_geometry_kernel,
    shrink_polygon_kernel,
    support_polygon_kernel,
)
from teleop_drake.maths.kernels.rotations import (  # noqa: E402
    pose_matrices_kernel,
    pose_matrix_kernel,
    pose_vectors_kernel,
    quaternion_error_kernel,
    quaternion_matrix_kernel,
    rotation_error_kernel,
    three_pose_matrices_kernel,
    turn_quaternion_kernel,
)
from teleop_drake.maths.kernels.teleop import (  # noqa: E402
    HAPTIC_SETTINGS,
    haptics_kernel,
    haptics_layout,
    haptics_step_kernel,
    human_arm_force_kernel,
    master_update_kernel,
    master_update_parts_kernel,
    passivity_observer_kernel,
    passivity_observer_state_kernel,
    scripted_operator_kernel,
)

__all__ = [
    "FIRST_TERM_ADJOINT",
    "FIRST_TERM_PSEUDO_INVERSE",
    "HAPTIC_SETTINGS",
    "LIMIT_FIELDS",
    "POLYGON_CENTROID",
    "POLYGON_NONE",
    "POLYGON_PROJECT",
    "balancer_after_qp_kernel",
    "balancer_before_qp_from_vectors_kernel",
    "balancer_before_qp_kernel",
    "balancer_demand_kernel",
    "balancer_torques_kernel",
    "command_layout",
    "cholesky_factor_kernel",
    "cholesky_solve_factored_kernel",
    "cholesky_solve_kernel",
    "com_jacobian_from_mass_matrix_kernel",
    "com_velocity_command_kernel",
    "edge_margin_kernel",
    "hand_share_kernel",
    "haptics_kernel",
    "haptics_layout",
    "haptics_step_kernel",
    "human_arm_force_kernel",
    "integrate_desired_poses_in_polygon_kernel",
    "integrate_desired_poses_kernel",
    "integrator_command_kernel",
    "integrator_update_kernel",
    "kinematic_tree_kernel",
    "kinematics_stack_kernel",
    "limit_desired_poses_kernel",
    "limit_hand_velocity_kernel",
    "lu_solve_kernel",
    "lu_solve_vector_kernel",
    "master_update_kernel",
    "master_update_parts_kernel",
    "polygon_centroid_kernel",
    "polygon_geometry_kernel",
    "polygon_limit_arguments_kernel",
    "passivity_observer_kernel",
    "passivity_observer_state_kernel",
    "pose_matrices_kernel",
    "three_pose_matrices_kernel",
    "pose_matrix_kernel",
    "pose_vectors_kernel",
    "quaternion_error_kernel",
    "quaternion_matrix_kernel",
    "rotation_error_kernel",
    "scripted_operator_kernel",
    "shrink_polygon_kernel",
    "support_polygon_kernel",
    "turn_quaternion_kernel",
    "warm_up",
    "wrench_qp_cost_kernel",
]


def warm_up() -> None:
    """Compiles (or loads from the cache) every public kernel for writable C-ordered arrays. numba
    compiles a kernel once per kind of array: the blocks also pass read-only and strided ones,
    which a first step compiles (teleop_drake.simulation.run takes a warm-up step on a copy of the
    context for them, before its clock starts)."""
    eye = np.eye(4)
    stack3, stack2, stack5 = np.stack([eye] * 3), np.stack([eye] * 2), np.stack([eye] * 5)
    bounds = np.ones(len(LIMIT_FIELDS))
    no_polygon, zeros = np.zeros((0, 2)), np.zeros
    limit_desired_poses_kernel(stack3, eye, zeros(3), stack2, 0, no_polygon, zeros(2), eye, stack2, bounds)
    pose_vectors_kernel(stack3)
    pose_matrices_kernel(np.array([[0.0, 0, 0, 1, 0, 0, 0]]))
    three_pose_matrices_kernel(*np.array([[0.0, 0, 0, 1, 0, 0, 0]] * 3))
    pose_matrix_kernel(np.array([0.0, 0, 0, 1, 0, 0, 0]))
    rotation_error_kernel(eye, eye)
    quaternion_matrix_kernel(np.array([1.0, 0, 0, 0]), np.eye(4))
    quaternion_error_kernel(np.array([1.0, 0, 0, 0]), np.array([1.0, 0, 0, 0]))
    turn_quaternion_kernel(np.array([1.0, 0, 0, 0]), 0.0, 0.0, 0.0)
    lu_solve_kernel(np.eye(2), np.ones(2))
    cholesky_solve_kernel(np.eye(2), np.ones(2))
    cholesky_solve_factored_kernel(cholesky_factor_kernel(np.eye(2))[0], np.ones(2))
    lu_solve_vector_kernel(np.eye(2), np.ones(2))
    A = np.hstack([np.eye(6), np.eye(6)])
    H, g = zeros((13, 13)), zeros(13)
    wrench_qp_cost_kernel(A, zeros(6), zeros(6), zeros(12), np.ones(12), 1.0, 1.0, 0.01, 1.0, H, g)
    W, A, b, h = balancer_demand_kernel(
        stack3, stack5, zeros(3), zeros(18), 1.0, 9.81, np.ones(18), np.ones(18)
    )
    J = zeros((24, 31))
    J[:, 7:] = np.eye(24)
    joints = (zeros(25), zeros(25), zeros(25), np.arange(25), zeros(25), np.ones(25))
    balancer_torques_kernel(zeros(12), 1.0, W, stack5, J, 1.0, 1.0, *joints)
    weights = (np.ones(12), 1.0, 1.0, 0.01, 1.0)
    bounds_and_mass = (eye, stack2, bounds, 1.0, 9.81, np.ones(18), np.ones(18))
    after_poses = (
        stack5, zeros(3), zeros(6), zeros(24), no_polygon, True, 0.02, *bounds_and_mass, *weights, H, g,
    )  # fmt: skip
    _, _, work, _ = balancer_before_qp_kernel(stack3, *after_poses)
    pose = np.array([0.0, 0, 0, 1, 0, 0, 0])
    balancer_before_qp_from_vectors_kernel(pose, pose, pose, *after_poses)
    state = (zeros(25), zeros(32), zeros(31), np.arange(25), zeros(25), np.ones(25))
    balancer_after_qp_kernel(zeros(13), True, 1.0, work, stack5, J, 1.0, 1.0, *state)
    limit_hand_velocity_kernel(zeros(12), zeros(12), np.ones(4), 0.001)
    J = zeros((24, 31))
    J[:, :24] = np.eye(24)
    com_velocity_command_kernel(J, zeros(24), zeros(31), FIRST_TERM_ADJOINT, 1.0, np.ones(4))
    x = zeros(37)
    x[3] = x[10] = x[17] = 1.0
    polygon = (0, no_polygon, zeros(2), eye, stack2, bounds)
    integrate_desired_poses_kernel(
        x, zeros(6), zeros(6), zeros(12), False, True, 0.001, stack5, zeros(3), *polygon
    )
    polygon = (no_polygon, True, 0.02, eye, stack2, bounds)
    integrate_desired_poses_in_polygon_kernel(
        x, zeros(6), zeros(6), zeros(12), False, True, 0.001, stack5, zeros(3), *polygon
    )
    J = zeros((24, 31))
    J[:, :24] = np.eye(24)
    integrator_command_kernel(
        zeros(12), zeros(12), np.ones(4), 0.001, zeros(31), J, FIRST_TERM_ADJOINT, 1.0, np.ones(4)
    )
    integrator_update_kernel(
        x[:7], x[7:14], x[14:21], x[21:], zeros(12), zeros(31), J, np.ones(4), FIRST_TERM_ADJOINT, 1.0, np.ones(4), True, 0.001,
        stack5, zeros(3), *polygon,
    )  # fmt: skip
    geometry = (np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]]), np.ones(3), np.ones(3))
    settings = np.array([1.0, 0.01, 0.5, 1.0, 1.0, 0.02, 0.7, 0.0, 0.0, 15.0, 1.0])  # HAPTIC_SETTINGS
    twists = (zeros(12), zeros(12), settings, True, np.ones(2))
    haptics_kernel(zeros(3), zeros((2, 3)) + 1.0, J, *geometry, zeros(9), False, *twists)
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    haptics_step_kernel(zeros(3), stack5, J, square, zeros(9), False, *twists)
    state = zeros(26)
    state[3] = state[16] = 1.0
    master_update_kernel(state, zeros(12), zeros(12), np.ones(4), 0.001, 0.0, 0.0, 0, 0.0, np.ones(5), True)
    parts = (zeros(6), np.array([1.0, 0, 0, 0, 1.0, 0, 0, 0]), zeros(12))
    master_update_parts_kernel(
        *parts, zeros(12), zeros(12), np.ones(4), 0.001, 0.0, 0.0, 0, 0.0, np.ones(5), True, zeros(2)
    )
    passivity_observer_kernel(0.0, 0.0, zeros(12), zeros(12), zeros(12), 0.001)
    passivity_observer_state_kernel(zeros(14), zeros(12), zeros(12), 0.001)
    quaternions = np.array([1.0, 0, 0, 0, 1.0, 0, 0, 0])
    human_arm_force_kernel(zeros(6), quaternions, zeros(6), quaternions, zeros(12), np.ones(6))
    settings = np.array([0.5, 1.0, 0.02, 0.01, 5.0, 0.03, 0.005, 0.4, 0.07, 0.0, 1e-9, 1.0, 0.0, 0.0])
    scripted_operator_kernel(
        zeros(25), zeros(6), zeros(6), zeros(6), zeros(12), 1.0, zeros(6), settings, 0.001
    )
    hand_share_kernel(0.0, 0.0, geometry[0] + 0.0, 0.02)
    edge_margin_kernel(0.0, 0.0, geometry[0] + 0.0)
    J = zeros((6, 31))
    kinematics_stack_kernel(zeros((3, 31)), J, J, J, J, zeros(31))
    com_jacobian_from_mass_matrix_kernel(np.asfortranarray(np.eye(31)), 1.0)
    # A floating base and one revolute joint, one end effector on each (the arrays'
    # layout: teleop_drake.robot.kinematic_tree).
    parameters = zeros((2, 16))
    parameters[:, 2] = parameters[:, 3] = 1.0
    parameters[:, 7::4] = 1.0
    kinematic_tree_kernel(
        np.array([1.0, 0, 0, 0, 0, 0, 0, 0]), zeros(7), np.array([[-1, 0, 0], [0, 7, 6]]),
        np.stack([np.stack([eye, eye])] * 2), parameters, np.array([0, 1]), stack2, zeros(7), True,
    )  # fmt: skip
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    support_polygon_kernel(stack2, np.array([[-0.1, 0.1, -0.05, 0.05]] * 2), 0.01)
    polygon_geometry_kernel(square)
    shrink_polygon_kernel(square, 0.1)
    polygon_limit_arguments_kernel(square, True, 0.1)
    polygon_centroid_kernel(square)
