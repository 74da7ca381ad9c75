"""The compiled kernels (teleop_drake.maths.kernels) against their reference functions, on random
inputs: equal to 1e-9 of the values' size."""

import dataclasses

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from teleop_drake.maths import kernels
from teleop_drake.maths.command_limits import (
    CommandLimitsConfig,
    DesiredPoseLimits,
    initial_pose_references,
    limit_desired_poses,
)
from teleop_drake.maths.compliance import rotation_error_W
from teleop_drake.maths.rotations import pose_to_vector, turn_quaternion, vector_to_pose
from teleop_drake.maths.wrench_distribution import (
    _HAND_SCALE_REGULARIZATION,
    HAND_YIELD_WEIGHT,
    foot_wrench_map,
    wrench_qp_cost,
)


def _random_rotation(rng, scale=np.pi):
    return RotationMatrix(RollPitchYaw(*rng.uniform(-scale, scale, 3)))


def _random_pose(rng, scale=np.pi, spread=0.5):
    return RigidTransform(_random_rotation(rng, scale), rng.uniform(-spread, spread, 3))


def test_rotation_error_equals_drakes():
    """rotation_error_kernel(D, B) is log(R_WD R_WB^T) as rotation_error_W, on 200 random pairs
    (angles up to pi)."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        D, B = _random_rotation(rng), _random_rotation(rng)
        expected = rotation_error_W(D, B)
        got = kernels.rotation_error_kernel(D.matrix(), B.matrix())
        np.testing.assert_allclose(got, expected, atol=1e-9)


def test_turn_quaternion_equals_the_reference():
    """turn_quaternion_kernel is turn_quaternion, for unnormalised quaternions and rotation vectors
    from 0 to 3 rad (and exactly 0)."""
    rng = np.random.default_rng(2)
    for k in range(200):
        q = rng.normal(size=4) * rng.uniform(0.5, 2.0)
        r = np.zeros(3) if k % 20 == 0 else rng.normal(size=3) * rng.uniform(0.0, 1.0)
        np.testing.assert_allclose(kernels.turn_quaternion_kernel(q, *r), turn_quaternion(q, r), atol=1e-12)


def test_pose_vectors_and_matrices_equal_drakes():
    """pose_vectors_kernel is pose_to_vector (w >= 0); pose_matrices_kernel, pose_matrix_kernel and
    vector_to_pose (made with it) are Drake's RigidTransform(Quaternion(q / |q|), p) (unnormalised
    quaternions normalised), on 100 random poses."""
    rng = np.random.default_rng(3)
    poses = [_random_pose(rng) for _ in range(100)]
    M = np.stack([X.GetAsMatrix4() for X in poses])
    np.testing.assert_allclose(kernels.pose_vectors_kernel(M), [pose_to_vector(X) for X in poses], atol=1e-12)
    x = np.array([pose_to_vector(X) for X in poses])
    x[:, 3:] *= rng.uniform(0.5, 2.0, (100, 1))
    drakes = [RigidTransform(Quaternion(v[3:] / np.linalg.norm(v[3:])), v[:3]).GetAsMatrix4() for v in x]
    np.testing.assert_allclose(kernels.pose_matrices_kernel(x), drakes, atol=1e-12)
    np.testing.assert_allclose([kernels.pose_matrix_kernel(v) for v in x], drakes, atol=1e-12)
    np.testing.assert_allclose([vector_to_pose(v).GetAsMatrix4() for v in x], drakes, atol=1e-12)
    # Three at a time (the balancer's desired poses), with whether every entry is finite.
    for k in range(0, 99, 3):
        D, finite = kernels.three_pose_matrices_kernel(x[k], x[k + 1], x[k + 2])
        np.testing.assert_array_equal(D, kernels.pose_matrices_kernel(x[k : k + 3]))
        assert finite
    for bad in (np.nan, np.inf):
        y = x[:3].copy()
        y[1, k % 7] = bad
        D, finite = kernels.three_pose_matrices_kernel(*y)
        assert not finite and not np.isfinite(D[1]).all() and np.isfinite(D[[0, 2]]).all()


def test_lu_solve_equals_numpy():
    """lu_solve_kernel is np.linalg.solve (vector and matrix right-hand sides, up to 24 x 24), and so
    is lu_solve_vector_kernel (its one right-hand side twin); both report an exactly singular matrix."""
    rng = np.random.default_rng(4)
    for n in (1, 3, 6, 24):
        A = rng.normal(size=(n, n))
        b, B = rng.normal(size=n), rng.normal(size=(n, 5))
        x, ok = kernels.lu_solve_kernel(A, b)
        assert ok
        np.testing.assert_allclose(x[:, 0], np.linalg.solve(A, b), rtol=1e-9, atol=1e-9)
        X, ok = kernels.lu_solve_kernel(A, B)
        np.testing.assert_allclose(X, np.linalg.solve(A, B), rtol=1e-9, atol=1e-9)
        x, ok = kernels.lu_solve_vector_kernel(A, b)
        assert ok
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-9, atol=1e-9)
    A = rng.normal(size=(4, 4))
    A[2] = A[0]
    assert not kernels.lu_solve_kernel(A, np.ones(4))[1]
    assert not kernels.lu_solve_vector_kernel(A, np.ones(4))[1]


def _random_wrench_map(rng):
    return np.hstack(
        [
            foot_wrench_map(_random_rotation(rng, 0.3).matrix(), rng.uniform(-0.3, 0.3, 3) + (0, 0, -0.9))
            for _ in range(2)
        ]
    )


def test_cholesky_solve_equals_numpy():
    """cholesky_solve_kernel is np.linalg.solve on random symmetric positive definite systems (J J^T
    of random 24 x 31 J, as the null-space term solves, to 1e-9 of the solution's size), and reports
    a matrix that is not positive definite (a zero, a negative and a NaN pivot)."""
    rng = np.random.default_rng(24)
    for _ in range(100):
        J = rng.normal(size=(24, 31))
        A, b = J @ J.T, rng.normal(size=24)
        x, ok = kernels.cholesky_solve_kernel(A, b)
        expected = np.linalg.solve(A, b)
        assert ok
        np.testing.assert_allclose(x, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    for A in (np.zeros((3, 3)), -np.eye(3), np.full((3, 3), np.nan)):
        assert not kernels.cholesky_solve_kernel(A, np.ones(3))[1]


def test_one_cholesky_factor_serves_two_solves():
    """One cholesky_factor_kernel of J J^T (random 24 x 31 J with zero entries, as Jacobians have)
    serves two right-hand sides with cholesky_solve_factored_kernel, each np.linalg.solve's to 1e-9
    of its size (and cholesky_solve_kernel's, which is the pair since this change: the comparison
    guards that it stays so); a matrix that is not positive definite is reported."""
    rng = np.random.default_rng(25)
    for _ in range(4):
        A = rng.normal(size=(24, 31)) * (rng.random((24, 31)) < 0.7)
        G = A @ A.T
        L, ok = kernels.cholesky_factor_kernel(G)
        assert ok
        for b in (rng.normal(size=24), rng.normal(size=24)):
            x = kernels.cholesky_solve_factored_kernel(L, b)
            expected = np.linalg.solve(G, b)
            np.testing.assert_allclose(x, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
            np.testing.assert_array_equal(x, kernels.cholesky_solve_kernel(G, b)[0])
    assert not kernels.cholesky_factor_kernel(-np.eye(3))[1]


def test_wrench_qp_cost_equals_the_reference():
    """wrench_qp_cost_kernel writes the H and g of wrench_qp_cost (two feet), on 50 random feet
    poses, demands, hand wrenches and weights."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        A = _random_wrench_map(rng)
        b, h = rng.normal(scale=100, size=6), rng.normal(scale=20, size=6)
        F_def, q = rng.normal(scale=300, size=12), rng.uniform(1e-6, 1e-3, 12)
        roll, pitch = rng.uniform(0.01, 100, 2)
        H_ref, g_ref = wrench_qp_cost(A, b, h, F_def, q, roll, pitch)
        H, g = np.zeros((13, 13)), np.zeros(13)
        assert kernels.wrench_qp_cost_kernel(
            A, b, h, F_def, q, roll, pitch, HAND_YIELD_WEIGHT, _HAND_SCALE_REGULARIZATION, H, g
        )
        np.testing.assert_allclose(H, H_ref, rtol=0, atol=1e-9 * np.abs(H_ref).max())
        np.testing.assert_allclose(g, g_ref, rtol=0, atol=1e-9 * np.abs(g_ref).max())


@pytest.mark.parametrize("polygon", ["none", "inside", "small", "tiny"])
def test_desired_pose_limits_equal_limit_desired_poses(polygon):
    """DesiredPoseLimits.apply (limit_desired_poses_kernel) gives limit_desired_poses's poses and
    flags, on 300 random states with desired poses near and beyond every bound, with no polygon, a
    polygon, one small enough that the CoM is projected, and one too small for the margin (the
    centroid); an unlimited pose comes back bit for bit."""
    rng = np.random.default_rng({"none": 6, "inside": 7, "small": 8, "tiny": 9}[polygon])
    config = CommandLimitsConfig()
    polygons = {
        "none": None,
        "inside": np.array([[-0.3, -0.3], [0.3, -0.3], [0.3, 0.3], [-0.3, 0.3]]),
        "small": np.array([[-0.03, -0.05], [0.04, -0.05], [0.05, 0.04], [-0.03, 0.05]]),
        "tiny": np.array([[0.0, 0.0], [0.01, 0.0], [0.0, 0.01]]),
    }
    polygon_W = polygons[polygon]
    acted = np.zeros(3)
    for k in range(300):
        # Every third state small offsets (within the bounds), the others about the bounds' sizes.
        s = 0.1 if k % 3 == 0 else 1.0
        X_WC0 = RigidTransform(_random_rotation(rng, 0.2), [0.0, 0.0, 0.9] + rng.uniform(-0.02, 0.02, 3))
        initial = {
            "com": X_WC0,
            "right_hand": RigidTransform(_random_rotation(rng, 0.5), [0.4, -0.3, 1.0]),
            "left_hand": RigidTransform(_random_rotation(rng, 0.5), [0.4, 0.3, 1.0]),
        }
        X_C0 = initial_pose_references(initial)
        X_WC = RigidTransform(
            _random_rotation(rng, 0.2 * s), X_WC0.translation() + s * rng.uniform(-0.03, 0.03, 3)
        )
        p_WCm = X_WC.translation() + s * rng.uniform(-0.01, 0.01, 3)
        X_WH = {
            n: RigidTransform(
                _random_rotation(rng, 0.3 * s) @ X.rotation(), X.translation() + s * rng.uniform(-0.5, 0.5, 3)
            )
            for n, X in initial.items()
            if n != "com"
        }
        # Desired poses off the current ones by about the bounds' sizes (some within, some beyond).
        X_WCd = RigidTransform(
            _random_rotation(rng, 1.0 * s) @ X_WC.rotation(), p_WCm + rng.normal(scale=0.03 * s, size=3)
        )
        X_WHd = {
            n: RigidTransform(
                _random_rotation(rng, 0.4 * s) @ X.rotation(),
                X.translation() + rng.normal(scale=0.04 * s, size=3),
            )
            for n, X in X_WH.items()
        }
        com, hands, flags = limit_desired_poses(X_WCd, X_WHd, X_WC, p_WCm, X_WH, polygon_W, X_C0, config)
        D = np.stack([X.GetAsMatrix4() for X in (X_WCd, X_WHd["right_hand"], X_WHd["left_hand"])])
        E = np.stack(
            [
                X_WC.GetAsMatrix4(),
                np.eye(4),
                np.eye(4),
                X_WH["right_hand"].GetAsMatrix4(),
                X_WH["left_hand"].GetAsMatrix4(),
            ]
        )
        out, got_flags = DesiredPoseLimits(X_C0, config).apply(D, E, p_WCm, polygon_W)
        np.testing.assert_array_equal(got_flags, flags)
        for i, X in enumerate((com, hands["right_hand"], hands["left_hand"])):
            np.testing.assert_allclose(out[i], X.GetAsMatrix4(), rtol=0, atol=1e-9)
            if not flags[i]:
                np.testing.assert_array_equal(out[i], D[i])
        acted += flags
    # Both paths were exercised: each pose limited in some states, not in others; but with no room
    # for the margin, the desired CoM is always taken to the polygon's centroid.
    assert np.all(acted > 0) and np.all(acted[1:] < 300)
    assert acted[0] == 300 if polygon == "tiny" else acted[0] < 300


def test_warm_up_compiles_every_kernel():
    """warm_up() leaves every public kernel of the package compiled at least once (the kinds of
    arrays a run passes: tests/test_warm_up.py)."""
    kernels.warm_up()
    compiled = [f for f in vars(kernels).values() if hasattr(f, "signatures")]
    assert len(compiled) > 10
    assert all(f.signatures for f in compiled if not f.__name__.startswith("_"))


# ----------------------------------------------------------------------------- the null-space integrator


@pytest.fixture(scope="module")
def random_kinematics():
    """Kinematics of TORO at 12 random postures near the keyframe (joints within 0.3 rad of it,
    the pelvis turned a little) with random velocities."""
    from pydrake.multibody.plant import MultibodyPlant
    from random_states import set_random_posture

    from teleop_drake.robot.kinematics import compute_robot_kinematics
    from teleop_drake.robot.model import add_toro

    plant = MultibodyPlant(0.001)
    add_toro(plant)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(10)
    out = []
    for _ in range(12):
        set_random_posture(plant, context, rng)
        out.append(compute_robot_kinematics(plant, context))
    return out


def test_limit_hand_velocity_equals_the_reference():
    """limit_hand_velocity_kernel is limit_hand_velocity (values and flag) on 300 random commands
    around the speed and acceleration limits."""
    from teleop_drake.maths.null_space import NullSpaceConfig, limit_hand_velocity, null_space_kernel_settings

    config = NullSpaceConfig()
    speeds = null_space_kernel_settings(config).hand_speeds
    rng = np.random.default_rng(11)
    flags = []
    for _ in range(300):
        last = rng.normal(scale=0.2, size=12)
        v_h = last + rng.normal(scale=rng.choice([0.0005, 0.005, 0.5]), size=12)
        expected, limited = limit_hand_velocity(v_h, last, config, 0.001)
        got, got_limited = kernels.limit_hand_velocity_kernel(v_h, last, speeds, 0.001)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
        assert got_limited == limited
        flags.append(limited)
    assert any(flags) and not all(flags)


@pytest.mark.parametrize("first_term", ["pseudo_inverse", "adjoint"])
@pytest.mark.parametrize("enabled", [True, False])
def test_com_velocity_command_equals_the_reference(random_kinematics, first_term, enabled):
    """com_velocity_command_kernel gives com_velocity_command's v_c, first and null-space terms, on
    random postures, hand commands and potential gradients (some large enough to saturate)."""
    from teleop_drake.maths.null_space import (
        NullSpaceConfig,
        com_velocity_command,
        null_space_kernel_settings,
        task_jacobian_and_velocities,
    )

    config = NullSpaceConfig(first_term=first_term, enabled=enabled)
    settings = null_space_kernel_settings(config)
    rng = np.random.default_rng(12)
    for kin in random_kinematics:
        for scale in (0.001, 0.1, 10.0):
            v_h, nu_des = rng.normal(scale=0.05, size=12), rng.normal(scale=scale, size=31)
            v_c, first, null = com_velocity_command(kin, v_h, nu_des, config)
            J, y = task_jacobian_and_velocities(kin, v_h)
            got_v_c, got_share, got_first, got_null, ok = kernels.com_velocity_command_kernel(
                J, y, nu_des, settings.first_term, settings.gain, settings.com_speeds
            )
            assert ok
            for a, b in ((got_v_c, v_c), (got_first, first), (got_null, null)):
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * max(1.0, np.abs(b).max()))
            total = first + null
            share = float(v_c @ total) / float(total @ total) if float(total @ total) > 0 else 0.0
            np.testing.assert_allclose(got_share, share * null, rtol=0, atol=1e-12)


def test_singular_solves_hand_over_where_the_references_fail(random_kinematics, monkeypatch):
    """Where a solve is singular (a stacked Jacobian or a wrench map with a zero row: no pivot, in
    exact arithmetic), the compiled CoM command and QP cost report it rather than return a result,
    exactly where their references raise numpy's LinAlgError: the CoM command's pseudo-inverse LU;
    with the adjoint first term, the null-space term's Cholesky and then its LU (the same
    kernel without the null-space term still equals the reference); and the QP cost's A A^T."""
    from teleop_drake.maths import null_space
    from teleop_drake.maths.null_space import (
        NullSpaceConfig,
        com_velocity_command,
        null_space_kernel_settings,
    )

    kin = random_kinematics[0]
    rng = np.random.default_rng(13)
    v_h, nu_des = rng.normal(scale=0.05, size=12), rng.normal(scale=0.1, size=31)
    J, y = null_space.task_jacobian_and_velocities(kin, v_h)
    J, y = J.copy(), y.copy()
    J[23], y[23] = 0.0, 0.0
    monkeypatch.setattr(null_space, "task_jacobian_and_velocities", lambda kin, v: (J, y))
    outcomes = {}
    for first_term, enabled in (("pseudo_inverse", True), ("adjoint", True), ("adjoint", False)):
        config = NullSpaceConfig(first_term=first_term, enabled=enabled)
        settings = null_space_kernel_settings(config)
        got = kernels.com_velocity_command_kernel(
            J, y, nu_des, settings.first_term, settings.gain, settings.com_speeds
        )
        try:
            v_c, _, _ = com_velocity_command(kin, v_h, nu_des, config)
        except np.linalg.LinAlgError:
            v_c = None
        outcomes[first_term, enabled] = (got[-1], v_c is not None)
        if v_c is not None and got[-1]:
            np.testing.assert_allclose(got[0], v_c, rtol=0, atol=1e-9 * max(1.0, np.abs(v_c).max()))
    assert outcomes == {
        ("pseudo_inverse", True): (False, False),
        ("adjoint", True): (False, False),
        ("adjoint", False): (True, True),
    }
    A = _random_wrench_map(rng)
    A[2] = 0.0
    b, h, F_def, q = rng.normal(size=6), rng.normal(size=6), rng.normal(size=12), np.full(12, 1e-4)
    H, g = np.zeros((13, 13)), np.zeros(13)
    assert not kernels.wrench_qp_cost_kernel(
        A, b, h, F_def, q, 1.0, 1.0, HAND_YIELD_WEIGHT, _HAND_SCALE_REGULARIZATION, H, g
    )
    with pytest.raises(np.linalg.LinAlgError):
        wrench_qp_cost(A, b, h, F_def, q, 1.0, 1.0)


def test_integrate_desired_poses_equals_the_reference(random_kinematics):
    """integrate_desired_poses_kernel gives integrate_desired_poses's next state (poses, hand command,
    flags), on random postures and commands fast enough that every limit acts in some steps,
    with and without the CoM's orientation integrated and a polygon."""
    from teleop_drake.maths.null_space import integrate_desired_poses

    rng = np.random.default_rng(13)
    config = CommandLimitsConfig()
    polygon_W = np.array([[-0.05, -0.12], [0.08, -0.12], [0.08, 0.12], [-0.05, 0.12]])
    acted = np.zeros(4)
    count = 0
    for kin in random_kinematics:
        X_WH = {n: kin.end_effectors[n].X_WE for n in ("right_hand", "left_hand")}
        for _ in range(10):
            initial = {
                "com": RigidTransform(
                    _random_rotation(rng, 0.3) @ kin.X_WC.rotation(), kin.X_WC.translation()
                ),
                **{
                    n: RigidTransform(_random_rotation(rng, 0.3) @ X.rotation(), X.translation())
                    for n, X in X_WH.items()
                },
            }
            X_C0 = initial_pose_references(initial)
            # The desired poses near the current ones (within a few bounds).
            x = np.zeros(37)
            for i, X in enumerate((kin.X_WC, X_WH["right_hand"], X_WH["left_hand"])):
                X_d = RigidTransform(
                    _random_rotation(rng, 0.3) @ X.rotation(),
                    X.translation() + rng.normal(scale=0.02, size=3),
                )
                x[7 * i : 7 * i + 7] = pose_to_vector(X_d)
                x[7 * i + 3 : 7 * i + 7] *= rng.uniform(0.9, 1.1)  # not quite unit, as after many steps
            x[21:33] = rng.normal(scale=0.1, size=12)
            v_c, v_null = rng.normal(scale=20.0, size=6), rng.normal(scale=20.0, size=6)
            v_h = rng.normal(scale=5.0, size=12)
            hands_limited = bool(rng.random() < 0.5)
            orientation = bool(rng.random() < 0.7)
            polygon = polygon_W if rng.random() < 0.7 else None
            expected = integrate_desired_poses(
                x, v_c, v_null, v_h, hands_limited, kin, polygon, X_C0, config, orientation, 0.001
            )
            limits = DesiredPoseLimits(X_C0, config)
            mode, inner, centroid = limits.polygon_arguments(polygon)
            got = kernels.integrate_desired_poses_kernel(
                x, v_c, v_null, v_h, hands_limited, orientation, 0.001, kin.pose_stack, kin.p_WCm,
                mode, inner, centroid, limits.M_C0, limits.M_C0H, limits.bounds,
            )  # fmt: skip
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
            # The fused call, which takes the polygon itself, is the same bit for bit.
            fused, ok = kernels.integrate_desired_poses_in_polygon_kernel(
                x, v_c, v_null, v_h, hands_limited, orientation, 0.001, kin.pose_stack, kin.p_WCm,
                np.zeros((0, 2)) if polygon is None else polygon, config.keep_com_in_polygon,
                config.com_margin_m, limits.M_C0, limits.M_C0H, limits.bounds,
            )  # fmt: skip
            assert ok
            np.testing.assert_array_equal(fused, got)
            acted += expected[33:37]
            count += 1
    assert np.all(acted > 0) and np.all(acted < count)


@pytest.mark.parametrize(
    "polygon",
    [None, [[-0.3, -0.3], [0.3, -0.3], [0.3, 0.3], [-0.3, 0.3]], [[0.0, 0.0], [0.01, 0.0], [0.0, 0.01]]],
    ids=["none", "square", "tiny"],
)
def test_polygon_limit_arguments_equal_the_reference(polygon):
    """polygon_limit_arguments_kernel gives DesiredPoseLimits.polygon_arguments's mode, inner
    polygon and centroid, bit for bit: none, a polygon the margin shrinks, one with no room for it
    (the centroid); and no polygon limit with keep_com_in_polygon off. (The shrink and the
    centroid are the same kernels in both: what this checks is the choice among them.)"""
    config = CommandLimitsConfig()
    V = np.zeros((0, 2)) if polygon is None else np.array(polygon, float)
    for keep in (True, False):
        limits = DesiredPoseLimits(
            initial_pose_references({n: RigidTransform() for n in ("com", "right_hand", "left_hand")}),
            dataclasses.replace(config, keep_com_in_polygon=keep),
        )
        mode, inner, centroid = limits.polygon_arguments(None if polygon is None else V)
        got_mode, got_inner, got_centroid, ok = kernels.polygon_limit_arguments_kernel(
            V, keep, config.com_margin_m
        )
        assert ok and got_mode == mode
        np.testing.assert_array_equal(got_inner, inner)
        np.testing.assert_array_equal(got_centroid, centroid)
        # Each case reaches the mode it stands for.
        expected = {None: kernels.POLYGON_NONE, 4: kernels.POLYGON_PROJECT, 3: kernels.POLYGON_CENTROID}
        assert mode == (expected[None if polygon is None else len(polygon)] if keep else kernels.POLYGON_NONE)


def test_polygon_limit_arguments_refuse_a_polygon_without_area():
    """A collinear polygon neither shrinks nor has a centroid: polygon_limit_arguments_kernel says
    so (ok False), and the callers then take the references."""
    collinear = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]])
    assert not kernels.polygon_limit_arguments_kernel(collinear, True, 0.02)[3]


@pytest.mark.parametrize("first_term", ["pseudo_inverse", "adjoint"])
def test_integrator_command_equals_its_parts(random_kinematics, first_term):
    """integrator_command_kernel gives what NullSpaceIntegrator's parts give: limit_hand_velocity
    of the command (0 where it is not finite), and com_velocity_command's v_c (0 where the command
    or nu_des is not finite) with the null-space term's part of it, on random postures and
    commands, some not finite."""
    from teleop_drake.maths.null_space import (
        NullSpaceConfig,
        com_velocity_command,
        limit_hand_velocity,
        null_space_kernel_settings,
    )

    config = NullSpaceConfig(first_term=first_term)
    settings = null_space_kernel_settings(config)
    rng = np.random.default_rng(14)
    for kin in random_kinematics:
        for case in ("finite", "command", "nu_des"):
            last = rng.normal(scale=0.05, size=12)
            v_h = last + rng.normal(scale=0.01, size=12)
            nu_des = rng.normal(scale=0.1, size=31)
            if case == "command":
                v_h[rng.integers(12)] = np.nan
            elif case == "nu_des":
                nu_des[rng.integers(31)] = np.inf
            finite = case == "finite"
            expected_v_h, limited = limit_hand_velocity(
                v_h if case != "command" else np.zeros(12), last, config, 0.001
            )
            got_v_h, got_limited, v_c, v_null, ok = kernels.integrator_command_kernel(
                v_h, last, settings.hand_speeds, 0.001, nu_des, kin.stack.J_nu, settings.first_term,
                settings.gain, settings.com_speeds,
            )  # fmt: skip
            assert ok and got_limited == limited
            np.testing.assert_allclose(got_v_h, expected_v_h, rtol=0, atol=1e-12)
            if not finite:
                assert not v_c.any() and not v_null.any()
                continue
            expected, first, null = com_velocity_command(kin, expected_v_h, nu_des, config)
            np.testing.assert_allclose(v_c, expected, rtol=0, atol=1e-9 * max(1.0, np.abs(expected).max()))
            total = first + null
            share = float(expected @ total) / float(total @ total) if float(total @ total) > 0 else 0.0
            np.testing.assert_allclose(v_null, share * null, rtol=0, atol=1e-9)
    # No kernel for the mass-weighted first term: the caller takes the reference.
    assert not kernels.integrator_command_kernel(
        v_h, last, settings.hand_speeds, 0.001, np.zeros(31), kin.stack.J_nu, -1, settings.gain,
        settings.com_speeds,
    )[4]  # fmt: skip


# ----------------------------------------------------------------------------- the haptic shared control


@pytest.mark.parametrize("guidance_enabled", [True, False])
def test_haptics_law_equals_compute_haptics(random_kinematics, guidance_enabled):
    """HapticsLaw.compute (haptics_kernel) gives compute_haptics's every field, on random postures,
    polygons around the CoM (near and past an edge), hand twists and desired positions (given or
    not, finite or not), with the damping printed and corrected; and compute_from_polygon (the
    geometry in the same call, haptics_step_kernel) gives compute's, bit for bit, without calling
    the geometry function it is handed."""
    from teleop_drake.maths.haptics import HapticConfig, HapticResult, compute_haptics, polygon_geometry
    from teleop_drake.maths.haptics_law import HapticsLaw

    rng = np.random.default_rng(14)
    alphas = []
    for kin in random_kinematics:
        for k in range(6):
            config = HapticConfig(
                guidance_enabled=guidance_enabled,
                damping_sign="corrected" if k % 2 else "printed",
                master_to_robot_yaw_rad=float(rng.uniform(-1, 1)),
            )
            c = kin.p_WCm[:2] + rng.normal(scale=0.05, size=2)
            half = rng.uniform(0.03, 0.15, 2)
            vertices = c + np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
            geometry = tuple(np.array(part, float) for part in polygon_geometry(vertices))
            twists, coupled = rng.normal(scale=0.1, size=12), rng.normal(scale=0.1, size=12)
            desired = None
            if k % 3 == 1:
                desired = np.concatenate([kin.p_WCm, kin.pose_stack[3, :3, 3], kin.pose_stack[4, :3, 3]])
                desired = desired + rng.normal(scale=0.02, size=9)
            elif k % 3 == 2:
                desired = np.full(9, np.nan)
            expected = compute_haptics(kin, vertices, twists, coupled, config, desired, geometry)
            got = HapticsLaw(config).compute(kin, vertices, twists, coupled, desired, geometry)
            for name in HapticResult.FIELDS:
                a, b = getattr(got, name), getattr(expected, name)
                assert np.shape(a) == np.shape(b), name
                scale = max(1.0, float(np.abs(b).max()))
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * scale, err_msg=name)
            fused = HapticsLaw(config).compute_from_polygon(kin, vertices, twists, coupled, desired, None)
            for name in HapticResult.FIELDS:
                np.testing.assert_array_equal(getattr(fused, name), getattr(got, name), name)
            alphas.append(expected.alpha)
    assert min(alphas) == 0.0 and max(alphas) > 0.5


def test_haptics_fused_call_hands_a_polygon_it_cannot_take_to_the_references(random_kinematics):
    """Where haptics_step_kernel cannot take the polygon (a vertex not finite, no area, two
    vertices), compute_from_polygon calls the geometry function it is handed and then compute:
    the reference's geometry then raises its ValueError, as it did before the fused call."""
    from teleop_drake.maths.haptics import HapticConfig, polygon_geometry
    from teleop_drake.maths.haptics_law import HapticsLaw

    kin = random_kinematics[0]
    c = kin.p_WCm[:2]
    called = []

    def geometry(vertices):
        called.append(len(vertices))
        return polygon_geometry(vertices)

    law = HapticsLaw(HapticConfig())
    square = c + np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]])
    for vertices in (np.where(np.eye(4, 2, dtype=bool), np.nan, square), square[::-1], square[:2]):
        with pytest.raises(ValueError, match="support polygon"):
            law.compute_from_polygon(kin, vertices, np.zeros(12), np.zeros(12), None, geometry)
    assert called == [4, 4, 2]


# ----------------------------------------------------------------------------- the HUG master


def test_master_update_equals_the_reference():
    """MasterLaw.update (master_update_kernel) gives master_update's next state, fault code and
    event time (and update_packed, on the state's three parts, the same bit for bit in its packed
    layout, with coupled_twists of the next twists, a random clutch and the next fault code), on random states
    and forces with every fault (non-finite forces, a pose jump, a timeout), a fault held, cleared
    at rest, kept while a handle moves, and latched with "stop"."""
    from teleop_drake.maths.kernels.teleop import MASTER_PACKED_SIZE
    from teleop_drake.maths.master import (
        PACKED,
        MasterConfig,
        MasterLaw,
        coupled_twists,
        handle_positions,
        handle_quaternions,
        handle_twists,
        master_state,
        master_update,
    )

    rng = np.random.default_rng(15)
    codes = set()
    for k in range(400):
        config = MasterConfig(on_operator_fault="stop" if k % 5 == 0 else "hold")
        state = np.zeros(26)
        for i in (0, 13):
            state[i : i + 3] = rng.normal(scale=0.3, size=3)
            state[i + 3 : i + 7] = rng.normal(size=4) * rng.uniform(0.8, 1.2)
            state[i + 7 : i + 13] = rng.normal(scale=rng.choice([0.01, 0.5]), size=6)
        F_h = rng.normal(scale=rng.choice([1.0, 30.0, 3e4]), size=12)  # 3e4 N: a pose jump
        F_m = rng.normal(scale=10.0, size=12)
        if k % 7 == 0:
            F_h[rng.integers(12)] = np.nan
        if k % 11 == 0:
            F_m[rng.integers(12)] = np.inf
        t = float(rng.uniform(0.0, 10.0))
        sample_time = t - float(rng.choice([0.0, 0.001, 0.5]))
        code, last_event = int(rng.integers(0, 4)), t - float(rng.uniform(0.0, 0.5))
        expected = master_update(state, F_h, F_m, config, 0.001, t, sample_time, code, last_event)
        got = MasterLaw(config).update(state, F_h, F_m, 0.001, t, sample_time, code, last_event)
        np.testing.assert_allclose(got[0], expected[0], rtol=1e-12, atol=1e-12)
        assert (got[1], got[2]) == (expected[1], expected[2])
        parts = (handle_positions(state), handle_quaternions(state), handle_twists(state))
        clutch = rng.choice([0.0, 0.4, 0.5, 1.0, np.nan], size=2)
        packed = MasterLaw(config).update_packed(
            *parts, F_h, F_m, 0.001, t, sample_time, code, last_event, clutch
        )
        assert packed.shape == (MASTER_PACKED_SIZE,)
        p, q, w, coupled = (
            packed[PACKED[name]] for name in ("positions", "quaternions", "twists", "coupled_twists")
        )
        fault = packed[PACKED["fault"]]
        np.testing.assert_array_equal(master_state(p, q, w), got[0])
        assert (int(fault[0]), float(fault[1])) == (got[1], got[2])
        np.testing.assert_array_equal(coupled, coupled_twists(w, clutch, got[1]))
        codes.add((code, expected[1]))
    # Each fault detected, and a held fault both cleared and kept.
    assert {1, 2, 3} <= {new for _, new in codes}
    assert any(old and not new for old, new in codes) and any(old and old == new for old, new in codes)


def test_passivity_observer_equals_the_reference():
    """passivity_observer_kernel gives passivity_observer_update's energy (to 1e-15 of the power's
    scale: the sum's order may differ), minimum and held force, on 200 random steps, a force with a
    NaN or an inf (zeros held) and a power that is not finite (the energy unchanged)."""
    from teleop_drake.maths.passivity import passivity_observer_update

    rng = np.random.default_rng(41)
    for k in range(204):
        E_prev, E_min = rng.normal(scale=0.1), rng.normal(scale=0.1) - 0.05
        F_prev, v, F = rng.normal(scale=20, size=12), rng.normal(scale=0.2, size=12), rng.normal(size=12)
        if k >= 200:
            (F if k % 2 else F_prev)[k % 12] = (np.nan, np.inf)[k // 202]
        expected = passivity_observer_update(E_prev, E_min, F_prev, v, F, 0.001)
        got = kernels.passivity_observer_kernel(E_prev, E_min, F_prev, v, F, 0.001)
        scale = 1e-15 * max(1.0, float(np.abs(F_prev * v).sum()))
        assert got[0] == pytest.approx(expected[0], abs=scale) and got[1] == pytest.approx(
            expected[1], abs=scale
        )
        np.testing.assert_array_equal(got[2], expected[2])
        if k >= 200 and k % 2:
            np.testing.assert_array_equal(got[2], np.zeros(12))
        if k >= 200 and not k % 2:
            assert (got[0], got[1]) == (E_prev, min(E_prev, E_min))


def test_passivity_observer_state_kernel_packs_the_observer_kernel():
    """passivity_observer_state_kernel on the block's state vector [E, min E, F_k-1] is
    passivity_observer_kernel's (E, min E, held force) bit for bit, on 100 random steps and a
    force with a NaN (zeros held); it returns a new array and leaves its input as it was."""
    rng = np.random.default_rng(43)
    for k in range(101):
        x = np.concatenate(
            ([rng.normal(scale=0.1)], [rng.normal(scale=0.1) - 0.05], rng.normal(scale=20, size=12))
        )
        x.flags.writeable = False  # as the block reads its state
        v, F = rng.normal(scale=0.2, size=12), rng.normal(size=12)
        if k == 100:
            F[3] = np.nan
        before = x.copy()
        got = kernels.passivity_observer_state_kernel(x, v, F, 0.001)
        E, E_min, held = kernels.passivity_observer_kernel(x[0], x[1], x[2:], v, F, 0.001)
        np.testing.assert_array_equal(got, np.concatenate(([E, E_min], held)))
        np.testing.assert_array_equal(x, before)
        assert not np.shares_memory(got, x)
    np.testing.assert_array_equal(got[2:], np.zeros(12))


def test_human_arm_force_equals_the_reference():
    """human_arm_force_kernel is human_arm_force (and so reference_human_arm_force), on random
    goals, handle poses and twists, with forces and torques both under and over their bounds."""
    from teleop_drake.maths.human_arm import human_arm_force, reference_human_arm_force

    rng = np.random.default_rng(16)
    capped = 0
    for _ in range(300):
        goal_p, p = rng.normal(scale=0.2, size=6), rng.normal(scale=0.2, size=6)
        goal_q, q = rng.normal(size=8), rng.normal(size=8)
        twists = rng.normal(scale=0.3, size=12)
        gains = np.array(
            [rng.uniform(50, 500), rng.uniform(1, 30), rng.uniform(1, 10), rng.uniform(0.1, 1), 20.0, 2.0]
        )
        expected = human_arm_force(goal_p, goal_q, p, q, twists, gains)
        np.testing.assert_allclose(
            reference_human_arm_force(goal_p, goal_q, p, q, twists, gains), expected, atol=1e-9
        )
        np.testing.assert_allclose(
            kernels.human_arm_force_kernel(goal_p, goal_q, p, q, twists, gains), expected, rtol=0, atol=1e-12
        )
        capped += np.linalg.norm(expected[3:6]) > 20.0 - 1e-9
    assert 0 < capped < 300


def test_scripted_operator_step_equals_the_reference():
    """ScriptedOperatorLaw.step (scripted_operator_kernel) gives scripted_operator_step's goals and
    behaviour state on random runs of 400 steps (hands lagging behind the handles so that they look
    held, and let go, a cue felt, the task given up and done), and None for non-finite positions."""
    from teleop_drake.maths.human_arm import HumanOperatorConfig, ScriptedOperatorLaw, scripted_operator_step

    rng = np.random.default_rng(17)
    seen = np.zeros(3)
    for run in range(6):
        config = HumanOperatorConfig(
            dominant_hand="left" if run % 2 else "right",
            reach_direction=list(rng.normal(size=3)),
            done_after_s=0.2,
            lag_time_constant_s=0.05,
            start_s=0.05,
        )
        law = ScriptedOperatorLaw(config)
        start = rng.normal(scale=0.3, size=6)
        goals, b = start.copy(), np.zeros(25)
        handles, hands = start.copy(), start.copy()
        for step in range(400):
            t = 0.001 * step
            handles = handles + rng.normal(scale=0.002, size=6)
            # A hand stops following its handle in stretches (held), as a robot hand at its limit.
            hands = hands + (rng.normal(scale=0.002, size=6) if (step // 50) % 3 else 0.0)
            force = rng.normal(scale=5.0, size=12)
            if step % 97 == 0:
                force[4] = np.nan
            bad_handles = handles.copy()
            if step % 53 == 0:
                bad_handles[2] = np.nan
            expected = scripted_operator_step(b, goals, bad_handles, hands, force, t, start, config, 0.001)
            got = law.step(b, goals, bad_handles, hands, force, t, start, 0.001)
            if expected is None:
                assert got is None
                continue
            np.testing.assert_allclose(got[0], expected[0], rtol=0, atol=1e-12)
            np.testing.assert_allclose(got[1], expected[1], rtol=0, atol=1e-12)
            goals, b = expected
            seen += (b[20] + b[21] > 0, b[0] > 0.5, b[24] > 0.5)
    assert np.all(seen > 0)


def test_hand_share_equals_the_reference():
    """hand_share_kernel is hand_share_limit on random convex polygons and CoM positions inside, near
    and past the edges (share 1, between, and 0) and for a NaN CoM, and reports a polygon with a
    repeated vertex."""
    from teleop_drake.maths.compliance import hand_share_limit

    rng = np.random.default_rng(18)
    shares = []
    for _ in range(300):
        angles = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(3, 9))))
        V = np.column_stack([np.cos(angles), np.sin(angles)]) * rng.uniform(0.05, 0.2)
        p = rng.normal(scale=0.1, size=2)
        margin = float(rng.choice([0.0, 0.02, 0.05]))
        expected = hand_share_limit(p, V, margin)
        share, ok = kernels.hand_share_kernel(p[0], p[1], V, margin)
        assert ok
        assert share == pytest.approx(expected, abs=1e-12)
        shares.append(expected)
    assert min(shares) == 0.0 and max(shares) == 1.0 and any(0 < s < 1 for s in shares)
    V = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    assert not kernels.hand_share_kernel(0.1, 0.1, V, 0.02)[1]
    # A NaN CoM gives a NaN share, as the reference's np.min propagates it.
    V = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]])
    assert np.isnan(hand_share_limit(np.array([np.nan, 0.0]), V, 0.02))
    assert np.isnan(kernels.hand_share_kernel(np.nan, 0.0, V, 0.02)[0])


# ----------------------------------------------------------------------------- the support polygon


def _random_feet(rng, k: int, step: int):
    """k random sole poses (a little roll and pitch; every third set at a yaw of 0, 1e-5 rad or 90
    degrees, where points line up) and CoP rectangles, as matrices, arrays and FootContacts."""
    from teleop_drake.maths.polygon import FootContact

    M, cops, feet = [], [], []
    for _ in range(k):
        yaw = rng.uniform(-np.pi, np.pi) if step % 3 else float(rng.choice([0.0, 1e-5, np.pi / 2]))
        X = RigidTransform(
            RollPitchYaw(rng.normal(0, 0.02), rng.normal(0, 0.02), yaw), rng.uniform(-0.3, 0.3, 3)
        )
        x = np.sort(rng.uniform(-0.1, 0.1, 2)) + (-0.01, 0.0)
        y = np.sort(rng.uniform(-0.06, 0.06, 2)) + (-0.01, 0.0)
        m = X.GetAsMatrix4()
        M.append(m)
        cops.append((x[0], x[1], y[0], y[1]))
        feet.append(FootContact(m[0, 3], m[1, 3], np.arctan2(m[1, 0], m[0, 0]), x[0], x[1], y[0], y[1]))
    return np.array(M), np.array(cops), feet


def test_support_polygon_equals_the_reference():
    """support_polygon_kernel gives support_polygon's vertices, in its order, for 1 to 3 random feet
    and minimum forces from 0 to a third of the weight (polygons of 4 to 14 vertices, the
    degenerate yaws included), and reports a foot pose that is not finite."""
    from teleop_drake.maths.polygon import support_polygon

    rng = np.random.default_rng(19)
    sizes = set()
    for step in range(600):
        k = int(rng.integers(1, 4))
        M, cops, feet = _random_feet(rng, k, step)
        weight = 750.0
        f_min = float(rng.choice([0.0, 10.0, 100.0, 250.0]))
        expected = support_polygon(feet, f_min, weight)
        got, ok = kernels.support_polygon_kernel(M, cops, f_min / weight)
        assert ok and got.shape == expected.shape
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
        sizes.add(len(expected))
    assert min(sizes) == 4 and max(sizes) >= 10
    M[0, 0, 3] = np.nan
    assert not kernels.support_polygon_kernel(M, cops, 0.0)[1]


def test_polygon_geometry_shrink_and_centroid_equal_the_references():
    """polygon_geometry_kernel is polygon_geometry (normals, offsets, edge distances),
    shrink_polygon_kernel is shrink_polygon (vertices, and nothing left for a large margin), and
    polygon_centroid_kernel is polygon_centroid, on random support polygons; the geometry kernel
    reports a clockwise polygon, and the centroid kernel a polygon of no area."""
    from teleop_drake.maths.command_limits import shrink_polygon
    from teleop_drake.maths.haptics import polygon_geometry
    from teleop_drake.maths.polygon import polygon_centroid, support_polygon

    rng = np.random.default_rng(20)
    shrunk_to_nothing = shrunk = 0
    for step in range(300):
        _, _, feet = _random_feet(rng, int(rng.integers(1, 3)), step)
        V = support_polygon(feet, 0.0, 750.0)
        *got, ok = kernels.polygon_geometry_kernel(V)
        assert ok
        for part, expected in zip(got, polygon_geometry(V), strict=True):
            np.testing.assert_allclose(part, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(kernels.polygon_centroid_kernel(V)[0], polygon_centroid(V), atol=1e-12)
        for margin in (0.0, 0.02, 0.08, 0.3):
            expected = shrink_polygon(V, margin)
            got, ok = kernels.shrink_polygon_kernel(V, margin)
            assert ok == (expected is not None)
            if ok:
                np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
                shrunk += 1
            else:
                shrunk_to_nothing += 1
    assert shrunk and shrunk_to_nothing
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert not kernels.polygon_geometry_kernel(square[::-1].copy())[3]
    assert not kernels.polygon_centroid_kernel(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]))[1]


def test_edge_margin_equals_the_reference():
    """edge_margin_kernel is signed_distance_to_edges(V, p).min() (what the run's monitor reads) on
    random convex polygons and points inside and outside, NaN for a NaN point, and reports a polygon
    with a repeated vertex."""
    from teleop_drake.maths.polygon import signed_distance_to_edges

    rng = np.random.default_rng(21)
    signs = set()
    for _ in range(300):
        angles = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(3, 9))))
        V = np.column_stack([np.cos(angles), np.sin(angles)]) * rng.uniform(0.05, 0.2)
        p = rng.normal(scale=0.1, size=2)
        expected = float(signed_distance_to_edges(V, p).min())
        margin, ok = kernels.edge_margin_kernel(p[0], p[1], V)
        assert ok and margin == pytest.approx(expected, abs=1e-12)
        signs.add(np.sign(expected))
    assert signs == {-1.0, 1.0}
    assert np.isnan(kernels.edge_margin_kernel(np.nan, 0.0, V)[0])
    assert not kernels.edge_margin_kernel(
        0.0, 0.0, np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    )[1]


def test_kinematics_stack_equals_the_reference():
    """kinematics_stack_kernel gives stack_jacobians' J_all, V_all, nu and J_nu (the kinematics' per-step
    products) to 1e-12 on random Jacobians and velocities of TORO's size."""
    from teleop_drake.robot.kinematics import stack_jacobians

    rng = np.random.default_rng(22)
    for _ in range(50):
        J_Cm_v = rng.normal(size=(3, 31))
        J_Cm_v[:, 3:6] = np.eye(3)
        jacobians = [rng.normal(size=(6, 31)) for _ in range(4)]
        v = rng.normal(size=31)
        for got, expected in zip(
            kernels.kinematics_stack_kernel(J_Cm_v, *jacobians, v),
            stack_jacobians(J_Cm_v, jacobians, v),
            strict=True,
        ):
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_com_jacobian_from_the_mass_matrix_equals_numpys():
    """com_jacobian_from_mass_matrix_kernel is M[3:6] / m, C-ordered, for a column-major M as Drake
    gives it (and a row-major one)."""
    rng = np.random.default_rng(23)
    M = rng.normal(size=(31, 31))
    for matrix in (np.asfortranarray(M), M):
        got = kernels.com_jacobian_from_mass_matrix_kernel(matrix, 76.4)
        np.testing.assert_allclose(got, M[3:6] / 76.4, rtol=1e-15, atol=0)
        assert got.flags.c_contiguous


def test_kernels_give_nan_not_exceptions_on_degenerate_input():
    """A zero quaternion, a NaN state or a polygon with a repeated vertex gives NaN or a finite
    answer, never a ZeroDivisionError (an exception inside a Drake callback would end a run without
    its log): the kernels divide as numpy does."""
    q = kernels.turn_quaternion_kernel(np.zeros(4), 0.1, 0.0, 0.0)
    assert np.all(np.isnan(q))
    state = np.full(26, np.nan)
    next_state, code, _ = kernels.master_update_kernel(
        state, np.zeros(12), np.zeros(12), np.ones(4), 0.001, 1.0, 1.0, 0, 0.0, np.ones(5), True
    )
    assert np.all(np.isnan(next_state)) and code == 2  # the pose check fails on NaN: a pose jump
    eye = np.eye(4)
    D = np.stack([eye] * 3)
    D[0, :3, 3] = (1.0, 1.0, 0.0)  # far outside the polygon
    inner = np.array([[0.0, 0.0], [0.0, 0.0], [0.1, 0.0], [0.0, 0.1]])
    out, flags = kernels.limit_desired_poses_kernel(
        D, eye, np.zeros(3), np.stack([eye] * 2), kernels.POLYGON_PROJECT, inner, np.zeros(2), eye,
        np.stack([eye] * 2), np.full(len(kernels.LIMIT_FIELDS), 10.0),
    )  # fmt: skip
    assert flags[0] == 1.0 and np.all(np.isfinite(out[0]))


def test_stale_kernel_caches_are_removed(tmp_path):
    """_remove_stale_caches removes, in the package's own cache folder only, the cache folders of
    other digests unused for longer than STALE_CACHE_AGE_S, and keeps the current one (however its
    path is written), a recent one and folders of other names."""
    import os

    from teleop_drake.maths.kernels import STALE_CACHE_AGE_S, _remove_stale_caches

    folders = {
        name: tmp_path / name
        for name in ("numba-0123456789abcdef", "numba-00000000000000aa", "numba-00000000000000bb", "numba-x")
    }
    for folder in folders.values():
        (folder / "sub").mkdir(parents=True)
        (folder / "sub" / "kernel.nbi").write_bytes(b"")
    old = os.path.getmtime(tmp_path) - 2 * STALE_CACHE_AGE_S
    for name in ("numba-00000000000000aa", "numba-x", "numba-0123456789abcdef"):
        for path in (folders[name], folders[name] / "sub", folders[name] / "sub" / "kernel.nbi"):
            os.utime(path, (old, old))
    # A folder that is not the package's own cache (a shared $NUMBA_CACHE_DIR) is left alone.
    _remove_stale_caches(str(folders["numba-0123456789abcdef"]))
    assert folders["numba-00000000000000aa"].exists()
    # The current folder named another way (a relative path with a doubled slash) is still it.
    current = os.path.relpath(tmp_path) + "//numba-0123456789abcdef"
    _remove_stale_caches(current, own=tmp_path)
    assert not folders["numba-00000000000000aa"].exists()  # another digest, old: removed
    assert folders["numba-00000000000000bb"].exists()  # another digest, recent: kept
    assert folders["numba-0123456789abcdef"].exists()  # the current one, however old: kept
    assert folders["numba-x"].exists()  # not a digest folder: kept
