"""Tests of the haptic shared control (teleop_drake.blocks.haptic_feedback): potentials, guidance, scaling, cues.

The independent references are finite differences of the potentials, the robot's
own forward kinematics after a small motion (does the guidance lower the
potentials?), the closed forms of eq. (11) and the corrected eq. (14) at chosen
points, and the library's support-polygon geometry.
"""

import functools
import math

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from teleop_drake.apps.keyframe import compute_standing_keyframe
from teleop_drake.blocks.haptic_feedback import HapticFeedback
from teleop_drake.common.errors import UserError
from teleop_drake.maths import haptics
from teleop_drake.maths.haptics import (
    HapticConfig,
    activation,
    balance_null_space_motion,
    balance_potential,
    cue_forces,
    desired_state_velocity,
    guidance_directions,
    master_to_robot,
    polygon_geometry,
    reference_balance_terms,
    reference_cue_forces,
    reference_scale_commands,
    reference_workspace_terms,
    scale_commands,
    validate_haptic_config,
    workspace_potential,
)
from teleop_drake.maths.polygon import (
    FootContact,
    polygon_centroid,
    polygon_edges,
    signed_distance_to_edges,
    support_polygon,
)
from teleop_drake.robot.kinematics import FEET, HANDS, compute_robot_kinematics
from teleop_drake.robot.model import add_toro, set_keyframe

WEIGHT_N = 76.4 * 9.81
CLAMP = 0.02


def _stance(feet_xy_yaw):
    return [FootContact(x, y, yaw, -0.03, 0.07, -0.05, 0.05) for x, y, yaw in feet_xy_yaw]


@pytest.fixture(scope="module")
def paper_polygon():
    """The paper's stance: feet at y = +-0.1 m, CoP x in [-3, 7] cm, y in [-5, 5] cm, f_min 50 N."""
    return support_polygon(_stance([(0.0, -0.1, 0.0), (0.0, 0.1, 0.0)]), 50.0, WEIGHT_N)


@pytest.fixture(scope="module")
def skewed_polygon():
    """A less symmetric stance (right foot forward and turned), for a polygon with more edges."""
    return support_polygon(_stance([(0.12, -0.12, -0.35), (0.0, 0.1, 0.1)]), 50.0, WEIGHT_N)


@pytest.fixture(scope="module", params=["paper", "skewed"])
def polygon(request, paper_polygon, skewed_polygon):
    return paper_polygon if request.param == "paper" else skewed_polygon


@pytest.fixture(scope="module")
def plant():
    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    return plant


@functools.cache
def _keyframe_com_behind_centroid():
    """A standing keyframe with the CoM at x = 0, 2 cm behind the paper polygon's centroid, so that
    both potentials take part."""
    return compute_standing_keyframe(com_x_m=0.0)


def _set_configuration(plant, context, name: str) -> None:
    """Named robot configurations: standing with the CoM at x = 0, and one reaching forward near
    the front edge."""
    set_keyframe(plant, context, _keyframe_com_behind_centroid())
    if name == "forward_reach":
        q = plant.GetPositions(context)
        q[4] += 0.05  # pelvis x: moves the CoM to x ~ 5 cm, 2 cm from the polygon's front edge
        plant.SetPositions(context, q)
        plant.GetJointByName("r_shoulder_pitch").set_angle(context, -1.5)
        plant.GetJointByName("r_elbow").set_angle(context, 0.0)


@pytest.fixture(scope="module")
def kin_forward(plant):
    context = plant.CreateDefaultContext()
    _set_configuration(plant, context, "forward_reach")
    return compute_robot_kinematics(plant, context)


def _edge_midpoints(V):
    return 0.5 * (V + np.roll(V, -1, axis=0))


# ---------------------------------------------------------------------------
# Balance potential H_b, eq. (10)-(11)


def test_balance_potential_closed_form(paper_polygon):
    """At x = 4.5 cm (front edge 2.5 cm away, centroid 5 cm from it) H_b = tan(pi/4)^2 = 1; mu scales it."""
    H, grad = balance_potential(np.array([0.045, 0.0]), paper_polygon, 1.0, CLAMP)
    assert H == pytest.approx(1.0, rel=1e-9)
    # dh/dx = 2 tan(u) sec^2(u) * pi / (2 d_l) with u = pi/4, d_l = 0.05 m.
    assert grad == pytest.approx([2.0 * 2.0 * math.pi / (2 * 0.05), 0.0], rel=1e-9, abs=1e-9)
    H3, _ = balance_potential(np.array([0.045, 0.0]), paper_polygon, 3.0, CLAMP)
    assert H3 == pytest.approx(3.0, rel=1e-9)


def test_balance_potential_zero_at_centroid_and_monotone_toward_edges(polygon):
    """H_b is 0 at the centroid and increases strictly along the way to every edge and past it;
    it stays finite at and past the edge, where minus its finite gradient points inward."""
    c = polygon_centroid(polygon)
    H0, g0 = balance_potential(c, polygon, 1.0, CLAMP)
    assert H0 == pytest.approx(0.0, abs=1e-12)
    assert np.abs(g0).max() < 1e-9
    normals, _ = polygon_edges(polygon)
    for m, n in zip(_edge_midpoints(polygon), normals, strict=True):
        ts = np.linspace(0.0, 1.3, 400)
        H = np.array([balance_potential(c + t * (m - c), polygon, 1.0, CLAMP)[0] for t in ts])
        assert np.all(np.isfinite(H))
        assert np.all(np.diff(H) > 0.0)
        for t in (1.0, 1.3, 5.0):
            Ht, gt = balance_potential(c + t * (m - c), polygon, 1.0, CLAMP)
            assert np.isfinite(Ht) and np.all(np.isfinite(gt))
            assert np.dot(-gt, n) < 0.0  # -grad points into the polygon
    # Large but clamped: at the edge H_b is of the order of tan((1 - clamp) pi/2)^2, not inf.
    assert (
        balance_potential(_edge_midpoints(polygon)[0], polygon, 1.0, CLAMP)[0]
        < 10 * math.tan(0.49 * math.pi) ** 2
    )


def test_balance_gradient_matches_finite_differences(polygon):
    """dH_b/dp agrees with central finite differences inside (away from the clamp) and past the edges."""
    rng = np.random.default_rng(7)
    c = polygon_centroid(polygon)
    mids = _edge_midpoints(polygon)
    points = [
        c + rng.uniform(0.0, 0.9) * (mids[i] - c) + rng.normal(scale=0.003, size=2)
        for i in rng.integers(0, len(mids), 20)
    ]
    points += [c + 1.2 * (m - c) for m in mids]  # outside, in the linear continuation
    eps = 1e-7
    checked = 0
    for p in points:
        d = signed_distance_to_edges(polygon, p)
        normals, offsets = polygon_edges(polygon)
        d_l = offsets - normals @ c
        s = 1.0 - d / d_l
        if np.any(np.abs(s - (1.0 - CLAMP)) < 1e-3):
            continue  # straddles the clamp's kink in the second derivative
        H, g = balance_potential(p, polygon, 1.0, CLAMP)
        fd = np.array(
            [
                (
                    balance_potential(p + eps * e, polygon, 1.0, CLAMP)[0]
                    - balance_potential(p - eps * e, polygon, 1.0, CLAMP)[0]
                )
                / (2 * eps)
                for e in np.eye(2)
            ]
        )
        assert g == pytest.approx(fd, rel=1e-5, abs=1e-5 * (1.0 + np.abs(g).max()))
        checked += 1
    assert checked >= 20


def test_balance_zero_at_library_centroid_of_skewed_polygon(skewed_polygon):
    """For a general polygon H_b vanishes exactly at the area centroid (d_i = d_l_i for every edge) and not 1 mm away."""
    c = polygon_centroid(skewed_polygon)
    assert balance_potential(c, skewed_polygon, 1.0, CLAMP)[0] < 1e-20
    assert balance_potential(c + [0.001, 0.0], skewed_polygon, 1.0, CLAMP)[0] > 1e-6


# ---------------------------------------------------------------------------
# Workspace potential H_d, corrected eq. (14)

D_S, D_TH = 0.55, 0.95


def _hand_at(distance, direction=(0.6, -0.3, 0.2)):
    p_Cm = np.array([0.01, -0.02, 0.9])
    direction = np.asarray(direction, float)
    return p_Cm, p_Cm + distance * direction / np.linalg.norm(direction)


def test_workspace_potential_closed_form():
    """A quarter of the way from d_s to d_th, h = rho tan(pi/8)^2 (the printed eq. 14 would give tan(3 pi/8)^2)."""
    p_Cm, p_H = _hand_at(D_S + 0.25 * (D_TH - D_S))
    h, _, _ = workspace_potential(p_Cm, p_H, D_S, D_TH, 2.0, CLAMP)
    assert h == pytest.approx(2.0 * math.tan(math.pi / 8) ** 2, rel=1e-9)


def test_workspace_potential_shape():
    """h is 0 (zero gradient) below d_s, strictly increasing from d_s through d_th and past it, and finite there."""
    for d in (0.0, 0.2, D_S - 1e-6, D_S):
        h, g_H, g_C = workspace_potential(*_hand_at(d), D_S, D_TH, 1.0, CLAMP)
        assert h == 0.0 and not np.any(g_H) and not np.any(g_C)
    ds = np.linspace(D_S + 1e-3, D_TH + 0.3, 500)
    hs = np.array([workspace_potential(*_hand_at(d), D_S, D_TH, 1.0, CLAMP)[0] for d in ds])
    assert np.all(np.isfinite(hs)) and np.all(np.diff(hs) > 0.0)
    for d in (D_TH, D_TH + 0.3, 10.0):
        p_Cm, p_H = _hand_at(d)
        h, g_H, g_C = workspace_potential(p_Cm, p_H, D_S, D_TH, 1.0, CLAMP)
        assert np.isfinite(h) and np.all(np.isfinite(g_H))
        assert np.dot(g_H, p_H - p_Cm) > 0.0  # -grad pulls the hand back toward the CoM


def test_workspace_gradients_match_finite_differences():
    """dh/dp_H and dh/dp_Cm agree with central finite differences (inside (d_s, d_th) and past d_th); they sum to 0."""
    rng = np.random.default_rng(3)
    eps = 1e-7
    for d in list(rng.uniform(D_S + 0.01, D_TH - 0.02, 10)) + [D_TH + 0.05, D_TH + 0.2]:
        p_Cm, p_H = _hand_at(d, rng.normal(size=3))
        h, g_H, g_C = workspace_potential(p_Cm, p_H, D_S, D_TH, 1.0, CLAMP)

        def f(pc, ph):
            return workspace_potential(pc, ph, D_S, D_TH, 1.0, CLAMP)[0]

        fd_H = np.array([(f(p_Cm, p_H + eps * e) - f(p_Cm, p_H - eps * e)) / (2 * eps) for e in np.eye(3)])
        fd_C = np.array([(f(p_Cm + eps * e, p_H) - f(p_Cm - eps * e, p_H)) / (2 * eps) for e in np.eye(3)])
        tol = 1e-5 * (1.0 + np.abs(g_H).max())
        assert g_H == pytest.approx(fd_H, rel=1e-5, abs=tol)
        assert g_C == pytest.approx(fd_C, rel=1e-5, abs=tol)
        np.testing.assert_allclose(g_C, -g_H)


# ---------------------------------------------------------------------------
# Activation alpha, eq. (20)


def test_activation_on_a_grid(paper_polygon):
    """alpha in [0, 1] everywhere; 0 beyond the activation distances, 1 at (and past) the limits, linear between."""
    cfg = HapticConfig()
    d_p, d_act, d_th = cfg.polygon_activation_distance_m, cfg.hand_activation_distance_m, cfg.hand_limit_m
    d_l = cfg.polygon_limit_distance_m
    for x in np.linspace(-0.06, 0.1, 17):
        for y in np.linspace(-0.17, 0.17, 9):
            edge_d = signed_distance_to_edges(paper_polygon, np.array([x, y]))
            for dh in np.linspace(0.0, 1.2, 13):
                alpha, a_poly, a_hands = activation(edge_d, np.array([dh, 0.3]), d_p, d_act, d_th, d_l)
                assert 0.0 <= a_poly <= 1.0 and np.all((0.0 <= a_hands) & (a_hands <= 1.0))
                assert alpha == max(a_poly, a_hands.max())
                if edge_d.min() >= d_p:
                    assert a_poly == 0.0
                if edge_d.min() <= d_l:
                    assert a_poly == 1.0
                assert a_hands[1] == 0.0
                if dh <= d_act:
                    assert a_hands[0] == 0.0
                if dh >= d_th:
                    assert a_hands[0] == 1.0
    # Linear in between: half way to either limit gives 0.5.
    edge_d = signed_distance_to_edges(paper_polygon, np.array([0.07 - (d_p + d_l) / 2, 0.0]))
    assert activation(edge_d, np.zeros(2), d_p, d_act, d_th, d_l)[1] == pytest.approx(0.5)
    assert activation(np.ones(4), np.array([0.0, (d_act + d_th) / 2]), d_p, d_act, d_th)[2][
        1
    ] == pytest.approx(0.5)


# ---------------------------------------------------------------------------
# Desired state velocity (16) and guidance directions (21)


def _total_potential(kin, V, cfg):
    H_b = balance_potential(kin.p_WCm[:2], V, cfg.balance_gain_mu, cfg.potential_clamp_fraction)[0]
    H_d = sum(
        workspace_potential(
            kin.p_WCm,
            kin.end_effectors[h].X_WE.translation(),
            cfg.hand_potential_start_m,
            cfg.hand_limit_m,
            cfg.workspace_gain_rho,
            cfg.potential_clamp_fraction,
        )[0]
        for h in HANDS
    )
    return H_b + H_d, H_b, H_d


@pytest.mark.parametrize("configuration", ["keyframe", "forward_reach"])
def test_motion_along_guidance_lowers_potentials(plant, paper_polygon, configuration):
    """A small step of nu = N_bal nu_des (mapped to Drake's v by S^-1, integrated in q) lowers H_b + H_d
    at the rate -|N_bal nu_des|^2, keeps the feet still, and moves the hands with the twists v_tilde.
    (d_s = 0.55 m, below the keyframe's hand distance of 0.60 m, so that both potentials take part.)"""
    cfg = HapticConfig(hand_potential_start_m=0.55)
    context = plant.CreateDefaultContext()
    _set_configuration(plant, context, configuration)
    kin = compute_robot_kinematics(plant, context)
    H, H_b, H_d = _total_potential(kin, paper_polygon, cfg)
    assert H_b > 0.1 and H_d > 0.01  # both potentials take part
    nu_des = desired_state_velocity(kin, paper_polygon, cfg)
    nu = balance_null_space_motion(kin, nu_des)
    v_tilde = guidance_directions(kin, nu_des)
    dt = 1e-4 / np.abs(nu).max()
    v = kin.S_inv @ nu
    q = kin.q + dt * plant.MapVelocityToQDot(context, v)
    q[:4] /= np.linalg.norm(q[:4])
    plant.SetPositions(context, q)
    kin2 = compute_robot_kinematics(plant, context)
    H2 = _total_potential(kin2, paper_polygon, cfg)[0]
    predicted = -dt * float(nu_des @ nu)
    assert H2 < H
    assert H2 - H == pytest.approx(predicted, rel=0.05)
    # The feet do not move; the hands move (to first order) by v_tilde dt.
    for name in FEET:
        moved = kin2.end_effectors[name].X_WE.translation() - kin.end_effectors[name].X_WE.translation()
        assert np.linalg.norm(moved) < 1e-3 * dt * np.linalg.norm(v_tilde)
    for k, name in enumerate(HANDS):
        moved = kin2.end_effectors[name].X_WE.translation() - kin.end_effectors[name].X_WE.translation()
        np.testing.assert_allclose(
            moved / dt, v_tilde[6 * k + 3 : 6 * k + 6], rtol=0.02, atol=0.02 * np.abs(v_tilde).max()
        )
    # The opposite of the guidance (the printed sign of eq. 21) raises the potentials.
    plant.SetPositions(context, kin.q)
    q_back = kin.q - dt * plant.MapVelocityToQDot(context, v)
    q_back[:4] /= np.linalg.norm(q_back[:4])
    plant.SetPositions(context, q_back)
    assert _total_potential(compute_robot_kinematics(plant, context), paper_polygon, cfg)[0] > H


def test_desired_state_velocity_is_minus_the_gradient(plant, kin_forward, paper_polygon):
    """nu_des . e_k equals minus the directional derivative of H_b + H_d along nu = e_k, for a few
    coordinates (CoM-frame linear, angular and joint rates), by finite differences through the plant."""
    cfg = HapticConfig()
    nu_des = desired_state_velocity(kin_forward, paper_polygon, cfg)
    context = plant.CreateDefaultContext()
    eps = 1e-6
    for k in (1, 3, 4, 5, 12, 14, 20):
        values = []
        for sign in (1.0, -1.0):
            plant.SetPositions(context, kin_forward.q)
            nu = np.zeros(31)
            nu[k] = sign
            q = kin_forward.q + eps * plant.MapVelocityToQDot(context, kin_forward.S_inv @ nu)
            plant.SetPositions(context, q)
            values.append(_total_potential(compute_robot_kinematics(plant, context), paper_polygon, cfg)[0])
        derivative = (values[0] - values[1]) / (2 * eps)
        assert -nu_des[k] == pytest.approx(derivative, rel=1e-3, abs=1e-3 * np.abs(nu_des).max())


# ---------------------------------------------------------------------------
# Command scaling (22)


def test_scaling_only_opposing_commands():
    """A hand command opposing its v_tilde is scaled by (1 - alpha); one that does not (or is orthogonal) passes unchanged."""
    rng = np.random.default_rng(11)
    for _ in range(50):
        v_tilde = rng.normal(size=12)
        alpha = rng.uniform()
        v = rng.normal(size=12)
        v[:6] -= (2.0 + v[:6] @ v_tilde[:6] / (v_tilde[:6] @ v_tilde[:6])) * v_tilde[:6]  # opposes
        v[6:] += (2.0 - v[6:] @ v_tilde[6:] / (v_tilde[6:] @ v_tilde[6:])) * v_tilde[6:]  # agrees
        assert v[:6] @ v_tilde[:6] < 0 < v[6:] @ v_tilde[6:]
        out = scale_commands(v, v_tilde, alpha)
        np.testing.assert_allclose(out[:6], (1 - alpha) * v[:6])
        np.testing.assert_array_equal(out[6:], v[6:])
        swapped = scale_commands(
            np.concatenate([v[6:], v[:6]]), np.concatenate([v_tilde[6:], v_tilde[:6]]), alpha
        )
        np.testing.assert_array_equal(swapped[:6], v[6:])
        np.testing.assert_allclose(swapped[6:], (1 - alpha) * v[:6])
    orthogonal = np.zeros(12)
    orthogonal[[3, 10]] = 1.0
    np.testing.assert_array_equal(scale_commands(orthogonal, np.eye(12)[4] + np.eye(12)[9], 0.7), orthogonal)


def test_master_to_robot_rotates_both_parts():
    """R_k rotates each hand's angular and linear part by the yaw about z; the inverse yaw undoes it."""
    v = np.arange(12.0)
    out = master_to_robot(v, math.pi / 2)
    np.testing.assert_allclose(out[:3], [-1.0, 0.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(out[9:], [-10.0, 9.0, 11.0], atol=1e-12)
    np.testing.assert_allclose(master_to_robot(out, -math.pi / 2), v, atol=1e-12)


# ---------------------------------------------------------------------------
# Cue forces (23)


def _damping_matrix(cfg):
    return np.diag([cfg.damping_rotational_N_m_s_per_rad] * 3 + [cfg.damping_translational_N_s_per_m] * 3)


def test_cue_force_bounded():
    """|F_m,h| <= F_max + |B v_m,h| per hand over random inputs, with equality when v_m = 0 and alpha = 1."""
    rng = np.random.default_rng(5)
    cfg = HapticConfig(master_to_robot_yaw_rad=0.7)
    B = _damping_matrix(cfg)
    for _ in range(200):
        v_tilde = rng.normal(size=12) * rng.choice([1e-9, 1.0, 1e3])
        v_m = rng.normal(size=12) * rng.choice([0.0, 0.1, 3.0])
        alpha = rng.uniform()
        F = cue_forces(v_tilde, alpha, v_m, cfg)
        for k in range(2):
            sl = slice(6 * k, 6 * k + 6)
            assert np.linalg.norm(F[sl]) <= cfg.max_force_N + np.linalg.norm(B @ v_m[sl]) + 1e-9
    F = cue_forces(rng.normal(size=12), 1.0, np.zeros(12), cfg)
    assert np.linalg.norm(F[:6]) == pytest.approx(cfg.max_force_N)
    assert np.linalg.norm(F[6:]) == pytest.approx(cfg.max_force_N)


def test_cue_direction_in_master_frame():
    """The cue is a force F_max alpha v_h / |v_h| along the translational part v_h of v_tilde,
    mapped to the master frame (R_k F_cue is along v_h), with no cue torque."""
    rng = np.random.default_rng(9)
    cfg = HapticConfig(master_to_robot_yaw_rad=0.9)
    v_tilde = rng.normal(size=12)
    F = cue_forces(v_tilde, 0.4, np.zeros(12), cfg)
    F_W = master_to_robot(F, cfg.master_to_robot_yaw_rad)
    for k in range(2):
        linear = v_tilde[6 * k + 3 : 6 * k + 6]
        np.testing.assert_allclose(F_W[6 * k : 6 * k + 3], 0.0, atol=1e-12)
        np.testing.assert_allclose(
            F_W[6 * k + 3 : 6 * k + 6], cfg.max_force_N * 0.4 * linear / np.linalg.norm(linear)
        )


def test_cue_zero_guidance_and_disabled():
    """No cue term where |v_tilde_h| = 0 (no NaN) or with guidance disabled: only the damping -B v_m remains."""
    rng = np.random.default_rng(2)
    v_m = rng.normal(size=12)
    cfg = HapticConfig()
    B = _damping_matrix(cfg)
    v_tilde = np.concatenate([np.zeros(6), rng.normal(size=6)])
    F = cue_forces(v_tilde, 1.0, v_m, cfg)
    assert np.all(np.isfinite(F))
    np.testing.assert_allclose(F[:6], -B @ v_m[:6])
    assert np.linalg.norm(F[6:] + B @ v_m[6:]) == pytest.approx(cfg.max_force_N)
    off = cue_forces(rng.normal(size=12), 1.0, v_m, HapticConfig(guidance_enabled=False))
    np.testing.assert_allclose(off, -np.concatenate([B @ v_m[:6], B @ v_m[6:]]))


def test_damping_passivity():
    """The damping term's power on the handles, F_damp . v_m, is <= 0 (removes energy) with the corrected
    sign, and >= 0 (injects energy) with the paper's printed + B v_m."""
    rng = np.random.default_rng(4)
    corrected, printed = HapticConfig(), HapticConfig(damping_sign="printed")
    powers_c, powers_p = [], []
    for _ in range(200):
        v_m = rng.normal(size=12) * rng.uniform(0.0, 2.0)
        v_tilde = rng.normal(size=12)
        # The damping part: the force minus the cue part (the force at alpha = 0 has no cue).
        powers_c.append(cue_forces(v_tilde, 0.0, v_m, corrected) @ v_m)
        powers_p.append(cue_forces(v_tilde, 0.0, v_m, printed) @ v_m)
        B = [corrected.damping_rotational_N_m_s_per_rad] * 3 + [corrected.damping_translational_N_s_per_m] * 3
        damping = (-np.array(B * 2) * v_m).reshape(2, 2, 3)
        total = cue_forces(v_tilde, 0.6, np.zeros(12), corrected).reshape(2, 2, 3) + damping
        if all(
            np.linalg.norm(f[:, 1], axis=1).max() < corrected.max_force_N
            and np.linalg.norm(f[:, 0], axis=1).max() < corrected.max_torque_N_m
            for f in (total, damping)
        ):  # within the device's bounds, the cue and the damping add up
            np.testing.assert_allclose(
                cue_forces(v_tilde, 0.6, v_m, corrected) - cue_forces(v_tilde, 0.6, np.zeros(12), corrected),
                cue_forces(v_tilde, 0.0, v_m, corrected),
            )
    assert max(powers_c) <= 0.0 and min(powers_c) < -1e-3
    assert min(powers_p) >= 0.0 and max(powers_p) > 1e-3


# ---------------------------------------------------------------------------
# The system


def _fixed_system(cfg, kin, V, v_m, v_coupled):
    system = HapticFeedback(cfg)
    context = system.CreateDefaultContext()
    system.robot_kinematics_input.FixValue(context, kin)
    system.support_polygon_input.FixValue(context, V)
    system.handle_twists_input.FixValue(context, v_m)
    system.coupled_handle_twists_input.FixValue(context, v_coupled)
    return system, context


def test_system_outputs_equal_pure_functions(kin_forward, paper_polygon):
    """With fixed inputs, every output has its documented size and equals the pure functions' composition."""
    # Activation distances that put this posture's CoM (about 1 cm inside the front edge) where
    # alpha is strictly between 0 and 1.
    cfg = HapticConfig(
        master_to_robot_yaw_rad=0.3, polygon_activation_distance_m=0.02, polygon_limit_distance_m=0.0
    )
    V = paper_polygon
    nu_des = desired_state_velocity(kin_forward, V, cfg)
    v_tilde = guidance_directions(kin_forward, nu_des)
    # Right hand opposes its guidance (in the robot frame), left agrees.
    v_robot = np.concatenate(
        [-v_tilde[:6] / np.linalg.norm(v_tilde[:6]), v_tilde[6:] / np.linalg.norm(v_tilde[6:])]
    )
    v_m = master_to_robot(v_robot, -cfg.master_to_robot_yaw_rad)
    system, context = _fixed_system(cfg, kin_forward, V, v_m, v_m)

    H_b = balance_potential(kin_forward.p_WCm[:2], V, cfg.balance_gain_mu, cfg.potential_clamp_fraction)[0]
    hands = [
        workspace_potential(
            kin_forward.p_WCm,
            kin_forward.end_effectors[h].X_WE.translation(),
            cfg.hand_potential_start_m,
            cfg.hand_limit_m,
            cfg.workspace_gain_rho,
            cfg.potential_clamp_fraction,
        )[0]
        for h in HANDS
    ]
    hand_d = [
        np.linalg.norm(kin_forward.end_effectors[h].X_WE.translation() - kin_forward.p_WCm) for h in HANDS
    ]
    alpha = activation(
        signed_distance_to_edges(V, kin_forward.p_WCm[:2]),
        np.array(hand_d),
        cfg.polygon_activation_distance_m,
        cfg.hand_activation_distance_m,
        cfg.hand_limit_m,
        cfg.polygon_limit_distance_m,
    )[0]
    assert 0.0 < alpha < 1.0  # the scaling is exercised
    expected = {
        "hand_velocity_command": scale_commands(
            master_to_robot(v_m, cfg.master_to_robot_yaw_rad), v_tilde, alpha
        ),
        "feedback_force": cue_forces(v_tilde, alpha, v_m, cfg),
        "alpha": [alpha],
        "balance_potential": [H_b],
        "workspace_potential": [sum(hands)],
        "guidance_direction": v_tilde,
        "desired_state_velocity": nu_des,
    }
    sizes = {"hand_velocity_command": 12, "feedback_force": 12, "alpha": 1, "balance_potential": 1}
    sizes |= {"workspace_potential": 1, "guidance_direction": 12, "desired_state_velocity": 31}
    assert system.num_output_ports() == len(expected)
    for name, value in expected.items():
        port = system.GetOutputPort(name)
        assert port.size() == sizes[name]
        np.testing.assert_allclose(port.Eval(context), value, rtol=1e-12, atol=1e-12)
    command = system.hand_velocity_command_output.Eval(context)
    np.testing.assert_allclose(command[:6], (1 - alpha) * v_robot[:6], atol=1e-12)
    np.testing.assert_allclose(command[6:], v_robot[6:], atol=1e-12)
    # A new input value reaches the outputs (the cache depends on the inputs).
    system.handle_twists_input.FixValue(context, np.zeros(12))
    np.testing.assert_allclose(
        system.feedback_force_output.Eval(context), cue_forces(v_tilde, alpha, np.zeros(12), cfg)
    )


def test_system_clutched_arm_and_guidance_off(kin_forward, paper_polygon):
    """A clutched arm (zero coupled twist) gets a zero hand command while its handle is still damped;
    with guidance off the command is R_k v_coupled unscaled and the force is damping only."""
    rng = np.random.default_rng(8)
    cfg = HapticConfig(
        master_to_robot_yaw_rad=-0.4, polygon_activation_distance_m=0.02, polygon_limit_distance_m=0.0
    )
    v_m = rng.normal(size=12)
    coupled = v_m.copy()
    coupled[:6] = 0.0
    system, context = _fixed_system(cfg, kin_forward, paper_polygon, v_m, coupled)
    command = system.hand_velocity_command_output.Eval(context)
    np.testing.assert_array_equal(command[:6], np.zeros(6))
    assert np.linalg.norm(command[6:]) > 0.1
    B = _damping_matrix(cfg)
    F = system.feedback_force_output.Eval(context)
    alpha = system.alpha_output.Eval(context)[0]
    assert alpha > 0.0
    assert np.linalg.norm(F[:6] + B @ v_m[:6]) == pytest.approx(cfg.max_force_N * alpha)

    off = HapticConfig(guidance_enabled=False, master_to_robot_yaw_rad=-0.4)
    system, context = _fixed_system(off, kin_forward, paper_polygon, v_m, v_m)
    np.testing.assert_allclose(system.hand_velocity_command_output.Eval(context), master_to_robot(v_m, -0.4))
    np.testing.assert_allclose(
        system.feedback_force_output.Eval(context), -np.concatenate([B @ v_m[:6], B @ v_m[6:]])
    )


# ---------------------------------------------------------------------------
# Validation


def test_default_config_is_valid():
    """The defaults pass validation and the system builds with them."""
    validate_haptic_config(HapticConfig(), "haptics")
    HapticFeedback(HapticConfig())


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"hand_limit_m": 0.5, "hand_activation_distance_m": 0.45}, "hand_limit_m"),
        ({"hand_limit_m": 0.55, "hand_activation_distance_m": 0.5}, "hand_limit_m"),
        ({"max_force_N": -1.0}, "max_force_N"),
        ({"damping_sign": "positive"}, "damping_sign"),
        ({"potential_clamp_fraction": 0.0}, "potential_clamp_fraction"),
        ({"hand_activation_distance_m": 1.05}, "hand_activation_distance_m"),
        ({"polygon_limit_distance_m": 0.05}, "polygon_limit_distance_m"),
        ({"damping_translational_N_s_per_m": float("nan")}, "damping_translational_N_s_per_m"),
    ],
)
def test_validate_rejects_bad_fields(changes, field):
    """validate_haptic_config raises UserError naming prefix.field for an out-of-range field, and the system refuses it."""
    cfg = HapticConfig(**changes)
    with pytest.raises(UserError, match=rf"^teleop\.{field}\b"):
        validate_haptic_config(cfg, "teleop")
    with pytest.raises(UserError, match=field):
        HapticFeedback(cfg)


def _with_collinear_points(vertices: np.ndarray, copies: int) -> np.ndarray:
    """The same polygon with points inserted along each edge and every vertex repeated."""
    out = []
    for i, v in enumerate(vertices):
        nxt = vertices[(i + 1) % len(vertices)]
        out.append(v)
        out.append(v.copy())  # a duplicate
        out.extend(v + (nxt - v) * (k / (copies + 1)) for k in range(1, copies + 1))
    return np.array(out)


@pytest.mark.parametrize("p", [[0.04, 0.0], [0.065, 0.05], [-0.02, -0.1], [0.02, 0.0]])
def test_balance_potential_ignores_collinear_and_repeated_vertices(paper_polygon, skewed_polygon, p):
    """H_b sums one barrier per true edge: inserting collinear points and repeating vertices
    (one tessellation against another of the same polygon) changes H_b and its gradient by < 1 %."""
    for polygon in (paper_polygon, skewed_polygon):
        H0, g0 = balance_potential(np.array(p), polygon, 1.0, CLAMP)
        for copies in (1, 3):
            H, g = balance_potential(np.array(p), _with_collinear_points(polygon, copies), 1.0, CLAMP)
            assert H == pytest.approx(H0, rel=0.01, abs=1e-12)
            assert np.linalg.norm(g - g0) <= 0.01 * np.linalg.norm(g0) + 1e-12


@pytest.mark.parametrize("yaw", [1e-4, -1e-4])
def test_balance_potential_unchanged_by_a_tiny_foot_yaw(paper_polygon, yaw):
    """A foot yawed by 1e-4 rad (a contact's compliance) leaves H_b and its gradient within 1 %
    at x = 4 cm and near the front corner, although the hull then has extra near-collinear vertices."""
    yawed = support_polygon(_stance([(0.0, -0.1, yaw), (0.0, 0.1, 0.0)]), 50.0, WEIGHT_N)
    for p in ([0.04, 0.0], [0.06, 0.1]):
        H0, g0 = balance_potential(np.array(p), paper_polygon, 1.0, CLAMP)
        H, g = balance_potential(np.array(p), yawed, 1.0, CLAMP)
        assert H == pytest.approx(H0, rel=0.01)
        assert np.linalg.norm(g - g0) <= 0.01 * np.linalg.norm(g0)


def test_rendered_force_never_exceeds_the_device_bounds():
    """Whatever the handle speed and alpha, each handle's force (cue plus damping) is at most F_max
    and its torque at most max_torque_N_m, and the bounded damping still only removes energy."""
    rng = np.random.default_rng(5)
    cfg = HapticConfig()
    for _ in range(200):
        v_m = rng.normal(size=12) * rng.uniform(0.0, 20.0)
        F = cue_forces(rng.normal(size=12), rng.uniform(0.0, 1.0), v_m, cfg).reshape(2, 2, 3)
        assert np.linalg.norm(F[:, 1], axis=1).max() <= cfg.max_force_N * (1 + 1e-12)
        assert np.linalg.norm(F[:, 0], axis=1).max() <= cfg.max_torque_N_m * (1 + 1e-12)
        assert cue_forces(np.zeros(12), 0.0, v_m, cfg) @ v_m <= 0.0


def test_system_keeps_the_polygon_geometry_only_while_the_polygon_is_unchanged(kin_forward, paper_polygon):
    """The block's memo of the polygon's geometry (a cache entry) gives the outputs of a fresh
    compute_haptics for each polygon it is given, in turn: the paper's polygon, the same moved 2 cm
    back (every output changes), and the first again."""
    from teleop_drake.maths.haptics import compute_haptics

    cfg = HapticConfig(polygon_activation_distance_m=0.02, polygon_limit_distance_m=0.0)
    v_m = np.linspace(-0.1, 0.1, 12)
    system, context = _fixed_system(cfg, kin_forward, paper_polygon, v_m, v_m)
    moved = paper_polygon - np.array([0.02, 0.0])
    for V in (paper_polygon, moved, paper_polygon):
        system.support_polygon_input.FixValue(context, V)
        fresh = compute_haptics(kin_forward, V, v_m, v_m, cfg)
        # To round-off: the block computes with the compiled kernel (tests/test_kernels.py); a stale
        # memo would be off by the 2 cm move's effect, many orders more.
        for port, expected in (
            (system.feedback_force_output, fresh.feedback_force),
            (system.balance_potential_output, [fresh.H_b]),
            (system.desired_state_velocity_output, fresh.nu_des),
        ):
            np.testing.assert_allclose(port.Eval(context), expected, rtol=1e-12, atol=1e-12)
    assert (
        compute_haptics(kin_forward, moved, v_m, v_m, cfg).H_b
        != compute_haptics(kin_forward, paper_polygon, v_m, v_m, cfg).H_b
    )


def test_fast_cue_forces_and_scaling_equal_their_numpy_references():
    """cue_forces and scale_commands (floats) give reference_cue_forces and
    reference_scale_commands (the equations in numpy) to 1e-9 of size on random twists, gains,
    yaws, both damping signs, guidance on and off, a zero guidance direction and saturated cues."""
    rng = np.random.default_rng(13)
    for i in range(300):
        config = HapticConfig(
            master_to_robot_yaw_rad=float(rng.uniform(-math.pi, math.pi)),
            damping_sign="corrected" if i % 2 else "printed",
            guidance_enabled=bool(i % 3),
        )
        v_tilde = rng.normal(size=12)
        if i % 7 == 0:
            v_tilde[3:6] = 0.0
        v_m = rng.normal(size=12) * rng.uniform(0.0, 20.0)  # fast handles saturate the damping
        alpha = float(rng.uniform())
        expected = reference_cue_forces(v_tilde, alpha, v_m, config)
        np.testing.assert_allclose(
            cue_forces(v_tilde, alpha, v_m, config),
            expected,
            rtol=0,
            atol=1e-9 * max(1.0, np.abs(expected).max()),
        )
        np.testing.assert_allclose(
            scale_commands(v_m, v_tilde, alpha),
            reference_scale_commands(v_m, v_tilde, alpha),
            rtol=0,
            atol=1e-9,
        )


def test_fast_potential_terms_equal_their_numpy_references():
    """The loop's float potentials (balance: H_b, its gradient, the edge distances; workspace: h,
    dh/dp_H, the distances per hand) equal reference_balance_terms and reference_workspace_terms
    to 1e-9 of size, for CoMs inside, near and beyond the edges (past the clamp) and hands
    inside d_s, between and beyond the limit, on random polygons."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        angles = np.sort(rng.uniform(0.0, 2.0 * math.pi, int(rng.integers(3, 8))))
        vertices = np.column_stack([np.cos(angles), np.sin(angles)]) * rng.uniform(0.05, 0.3)
        if haptics.polygon_area(vertices) <= 1e-6:
            continue
        p = rng.normal(size=2) * 0.2
        mu, clamp = float(rng.uniform(0.001, 0.1)), float(rng.uniform(0.01, 0.2))
        geometry = polygon_geometry(vertices)
        for fast, ref in zip(
            haptics._balance_terms(p, vertices, mu, clamp, geometry),
            reference_balance_terms(p, vertices, mu, clamp, geometry),
            strict=True,
        ):
            np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9 * max(1.0, np.abs(ref).max()))
        p_WCm = rng.normal(size=3)
        P_WH = p_WCm + rng.normal(size=(2, 3)) * rng.uniform(0.1, 1.0)
        args = (p_WCm, P_WH, 0.55, 0.85, float(rng.uniform(0.01, 1.0)), clamp)
        for fast, ref in zip(haptics._workspace_terms(*args), reference_workspace_terms(*args), strict=True):
            np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9 * max(1.0, np.abs(ref).max()))
