"""Tests of the static support polygon (teleop_drake.maths.polygon).

The independent check is a linear-programming feasibility test of static
equilibrium in the variables (f_k, y_k = f_k p_WPk), solved with Drake's CLP
interface (scipy is not installed in this environment).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.solvers import ClpSolver, MathematicalProgram

from teleop_drake.common.errors import UserError
from teleop_drake.maths.polygon import (
    FootContact,
    convex_hull_2d,
    is_inside,
    polygon_area,
    polygon_centroid,
    polygon_edges,
    signed_distance_to_edges,
    support_polygon,
    validate_foot_contact,
)

WEIGHT_N = 76.4 * 9.81
LP_MARGIN_M = 1e-4
PROBE_OFFSET_M = 1.2e-4  # probes just beyond the margin, so they are classified


def _foot(x: float, y: float, yaw_deg: float = 0.0, rect=(-0.03, 0.07, -0.05, 0.05)) -> FootContact:
    return FootContact(x, y, math.radians(yaw_deg), *rect)


STANCES = {
    "side_by_side": [_foot(0.0, 0.10), _foot(0.0, -0.10)],
    "offset": [
        _foot(0.12, 0.10, rect=(-0.08, 0.14, -0.045, 0.045)),
        _foot(-0.06, -0.10, rect=(-0.08, 0.14, -0.045, 0.045)),
    ],
    "yawed": [
        _foot(0.0, 0.12, 20.0, rect=(-0.08, 0.14, -0.045, 0.045)),
        _foot(0.0, -0.12, -20.0, rect=(-0.08, 0.14, -0.045, 0.045)),
    ],
    "yawed_offset": [_foot(0.10, 0.11, 20.0), _foot(-0.05, -0.09, -20.0)],
    "three_feet": [_foot(0.0, 0.12, 10.0), _foot(0.0, -0.12, -10.0), _foot(0.25, 0.0, 90.0)],
}


# ----------------------------------------------------------------------------- helpers


def _lp_feasible(feet: list[FootContact], f_min_N: float, weight_N: float, p_WC: np.ndarray) -> bool:
    """Static equilibrium as an LP feasibility problem, written from the foot data alone.

    Variables per foot: f_k (N) and y_k = f_k p_WPk (N m). Constraints: the CoP
    p_WPk = y_k / f_k lies in the rectangle, i.e. R_WSk^T (y_k - f_k p_WSk) is in
    [f_k x_min, f_k x_max] x [f_k y_min, f_k y_max]; f_k >= f_min;
    sum_k f_k = m g; sum_k y_k = m g p_WC.
    """
    prog = MathematicalProgram()
    K = len(feet)
    f = prog.NewContinuousVariables(K, "f")
    y = prog.NewContinuousVariables(K, 2, "y")
    for k, foot in enumerate(feet):
        c, s = math.cos(foot.yaw_rad), math.sin(foot.yaw_rad)
        R_WS = np.array([[c, -s], [s, c]])
        p_WS = np.array([foot.x_m, foot.y_m])
        # Rows of R_WS^T are the sole axes in W; r . (y - f p_WS) - f bound <= 0.
        rows = []
        for axis, lo, hi in (
            (0, foot.cop_x_min_m, foot.cop_x_max_m),
            (1, foot.cop_y_min_m, foot.cop_y_max_m),
        ):
            r = R_WS[:, axis]
            rows.append([-(r @ p_WS) - hi, r[0], r[1]])  # r.y - f (r.p + hi) <= 0
            rows.append([(r @ p_WS) + lo, -r[0], -r[1]])  # -r.y + f (r.p + lo) <= 0
        A = np.array(rows)
        prog.AddLinearConstraint(A, np.full(4, -np.inf), np.zeros(4), np.array([f[k], y[k, 0], y[k, 1]]))
        prog.AddBoundingBoxConstraint(f_min_N, np.inf, f[k])
    prog.AddLinearEqualityConstraint(np.ones((1, K)), [weight_N], f)
    for axis in range(2):
        prog.AddLinearEqualityConstraint(np.ones((1, K)), [weight_N * p_WC[axis]], y[:, axis])
    result = ClpSolver().Solve(prog)
    return result.is_success()


def _probe_points(vertices: np.ndarray, bbox_points: np.ndarray, n_grid: int = 25) -> np.ndarray:
    """A grid over the bounding box (plus 2 cm) and points just inside/outside every edge and vertex."""
    lo = bbox_points.min(axis=0) - 0.02
    hi = bbox_points.max(axis=0) + 0.02
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], n_grid), np.linspace(lo[1], hi[1], n_grid))
    points = [np.column_stack([gx.ravel(), gy.ravel()])]
    normals, _ = polygon_edges(vertices)
    N = len(vertices)
    for i in range(N):
        a, b = vertices[i], vertices[(i + 1) % N]
        for t in (0.1, 0.5, 0.9):
            q = a + t * (b - a)
            points.append(np.array([q + PROBE_OFFSET_M * normals[i], q - PROBE_OFFSET_M * normals[i]]))
        bisector = normals[i - 1] + normals[i]
        bisector /= np.linalg.norm(bisector)
        points.append(np.array([a + 4 * PROBE_OFFSET_M * bisector, a - 4 * PROBE_OFFSET_M * bisector]))
    return np.vstack(points)


def _assert_convex_ccw(vertices: np.ndarray) -> None:
    N = len(vertices)
    assert N >= 3
    for i in range(N):
        o, a, b = vertices[i - 1], vertices[i], vertices[(i + 1) % N]
        cross = (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
        assert cross > 1e-12, f"vertex {i} is not a strict left turn (cross = {cross})"


def _sorted_rows(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points)
    return points[np.lexsort((points[:, 1], points[:, 0]))]


# ----------------------------------------------------------------------------- geometry helpers


def test_cop_corners_W_rotate_translate_and_stay_ccw():
    """cop_corners_W applies p_WC = p_WS + R_WS p_SC (checked at yaw = 90 deg) and lists the corners CCW."""
    foot = FootContact(1.0, 2.0, math.pi / 2, -0.1, 0.2, -0.05, 0.05)
    corners = foot.cop_corners_W()
    expected = np.array([[1.05, 1.9], [1.05, 2.2], [0.95, 2.2], [0.95, 1.9]])
    np.testing.assert_allclose(corners, expected, atol=1e-12)
    assert polygon_area(corners) == pytest.approx(0.3 * 0.1)


def test_convex_hull_drops_interior_repeated_and_collinear_points():
    """convex_hull_2d returns only the strict corners, CCW from the lexicographic minimum."""
    points = np.array(
        [
            [0, 0],
            [1, 0],
            [1, 1],
            [0, 1],
            [0.5, 0],
            [1, 0.5],
            [0.5, 1],
            [0, 0.5],  # corners and edge midpoints
            [0.5, 0.5],
            [0.2, 0.7],
            [1, 1],
            [0, 0],
            [1.0 + 1e-17, 0.25],
        ],  # interior, repeats, near-collinear
        dtype=float,
    )
    hull = convex_hull_2d(points)
    np.testing.assert_allclose(hull, [[0, 0], [1, 0], [1, 1], [0, 1]], atol=1e-15)
    np.testing.assert_allclose(convex_hull_2d([[0, 0], [1, 1], [2, 2], [0.5, 0.5]]), [[0, 0], [2, 2]])
    np.testing.assert_allclose(convex_hull_2d([[3, 4], [3, 4]]), [[3, 4]])


def test_edges_signed_distance_centroid_and_is_inside_on_a_known_polygon():
    """On the square [0,2] x [0,1]: outward unit normals, distances to edge lines (positive inside), centroid, margins."""
    V = np.array([[0, 0], [2, 0], [2, 1], [0, 1]], dtype=float)
    normals, offsets = polygon_edges(V)
    np.testing.assert_allclose(normals, [[0, -1], [1, 0], [0, 1], [-1, 0]], atol=1e-15)
    np.testing.assert_allclose(offsets, [0, 2, 1, 0], atol=1e-15)
    np.testing.assert_allclose(signed_distance_to_edges(V, [0.5, 0.25]), [0.25, 1.5, 0.75, 0.5])
    np.testing.assert_allclose(signed_distance_to_edges(V, [3.0, 0.5]), [0.5, -1.0, 0.5, 3.0])
    np.testing.assert_allclose(polygon_centroid(V), [1.0, 0.5])
    # A triangle, whose area centroid is the vertex mean, far from the origin.
    T = np.array([[1000.0, 1000.0], [1003.0, 1000.0], [1000.0, 1003.0]])
    np.testing.assert_allclose(polygon_centroid(T), [1001.0, 1001.0], atol=1e-9)
    assert is_inside(V, [0.5, 0.25])
    assert is_inside(V, [0.5, 0.25], margin=0.25)
    assert not is_inside(V, [0.5, 0.25], margin=0.26)
    assert not is_inside(V, [2.1, 0.5])
    assert is_inside(V, [2.1, 0.5], margin=-0.1 - 1e-12)


# ----------------------------------------------------------------------------- the support polygon


def test_zero_f_min_is_the_hull_of_side_by_side_rectangles():
    """With f_min = 0 and side-by-side feet, the polygon is exactly the bounding rectangle of both CoP rectangles."""
    feet = [
        _foot(0.0, 0.10, rect=(-0.1, 0.15, -0.05, 0.05)),
        _foot(0.0, -0.10, rect=(-0.1, 0.15, -0.05, 0.05)),
    ]
    poly = support_polygon(feet, 0.0, WEIGHT_N)
    expected = np.array([[-0.1, -0.15], [0.15, -0.15], [0.15, 0.15], [-0.1, 0.15]])
    assert poly.shape == (4, 2)
    np.testing.assert_allclose(_sorted_rows(poly), _sorted_rows(expected), atol=1e-12)
    _assert_convex_ccw(poly)
    assert polygon_area(poly) == pytest.approx(0.25 * 0.30)


@pytest.mark.parametrize("name", sorted(STANCES))
def test_zero_f_min_is_the_hull_of_the_rectangles_union(name):
    """With f_min = 0 the polygon is convex, contains every CoP corner, and its vertices are CoP corners (so it is their hull)."""
    feet = STANCES[name]
    poly = support_polygon(feet, 0.0, WEIGHT_N)
    _assert_convex_ccw(poly)
    corners = np.vstack([foot.cop_corners_W() for foot in feet])
    for c in corners:
        assert is_inside(poly, c, margin=-1e-12), f"corner {c} outside"
    for v in poly:
        assert np.min(np.linalg.norm(corners - v, axis=1)) < 1e-12, f"vertex {v} is not a CoP corner"


@pytest.mark.parametrize("f_min_fraction", [0.1, 0.4, 0.8])
@pytest.mark.parametrize("name", sorted(STANCES))
def test_polygon_agrees_with_equilibrium_lp(name, f_min_fraction):
    """Points inside the polygon by 1e-4 m are LP-feasible static equilibria; points outside by 1e-4 m are not.

    f_min is the given fraction of its largest feasible value m g / K.
    """
    feet = STANCES[name]
    f_min_N = f_min_fraction * WEIGHT_N / len(feet)
    poly = support_polygon(feet, f_min_N, WEIGHT_N)
    _assert_convex_ccw(poly)
    corners = np.vstack([foot.cop_corners_W() for foot in feet])
    n_inside = n_outside = 0
    for p in _probe_points(poly, corners):
        d = float(np.min(signed_distance_to_edges(poly, p)))
        if d >= LP_MARGIN_M:
            assert _lp_feasible(feet, f_min_N, WEIGHT_N, p), f"{p} is inside by {d} m but LP-infeasible"
            n_inside += 1
        elif d <= -LP_MARGIN_M:
            assert not _lp_feasible(feet, f_min_N, WEIGHT_N, p), f"{p} is outside by {-d} m but LP-feasible"
            n_outside += 1
    assert n_inside > 50 and n_outside > 50


def test_lp_check_can_tell_shrunk_from_unshrunk_polygon():
    """The LP check is sensitive: some f_min = 0 hull vertices are infeasible at f_min = 150 N (so a wrong polygon would fail)."""
    feet = STANCES["offset"]
    hull = support_polygon(feet, 0.0, WEIGHT_N)
    assert any(not _lp_feasible(feet, 150.0, WEIGHT_N, v) for v in hull)
    assert all(_lp_feasible(feet, 0.0, WEIGHT_N, v) for v in hull)


@pytest.mark.parametrize("name", sorted(STANCES))
def test_shrunk_polygon_is_nested_and_area_decreases_with_f_min(name):
    """As f_min grows (up to m g / K) each polygon lies inside the previous one and its area strictly decreases."""
    feet = STANCES[name]
    f_mins = np.linspace(0.0, WEIGHT_N / len(feet), 9)
    previous = None
    for f_min_N in f_mins:
        poly = support_polygon(feet, float(f_min_N), WEIGHT_N)
        _assert_convex_ccw(poly)
        if previous is not None:
            for v in poly:
                assert is_inside(previous, v, margin=-1e-12)
            assert polygon_area(poly) < polygon_area(previous) - 1e-9
        previous = poly
    assert polygon_area(previous) > 0.0


def test_symmetric_stance_spans_the_paper_x_range_and_has_the_expected_centroid():
    """Feet at y = +-0.10 m with CoP x in [-0.03, 0.07], y in [-0.05, 0.05], f_min = 50 N: the polygon is
    the rectangle x in [-0.03, 0.07], |y| <= 0.15 - 0.2 eps with eps = f_min / (m g), centroid (0.02, 0)."""
    feet = [_foot(0.0, 0.10), _foot(0.0, -0.10)]
    f_min_N = 50.0
    poly = support_polygon(feet, f_min_N, WEIGHT_N)
    eps = f_min_N / WEIGHT_N
    # The heavy foot's rectangle (1 - eps) S_heavy + eps S_light: y in [0.05 - 0.2 eps, 0.15 - 0.2 eps].
    y_half = 0.15 - 0.2 * eps
    expected = np.array([[-0.03, -y_half], [0.07, -y_half], [0.07, y_half], [-0.03, y_half]])
    assert poly.shape == (4, 2)
    np.testing.assert_allclose(_sorted_rows(poly), _sorted_rows(expected), atol=1e-12)
    assert poly[:, 0].min() == pytest.approx(-0.03, abs=1e-12)
    assert poly[:, 0].max() == pytest.approx(0.07, abs=1e-12)
    np.testing.assert_allclose(polygon_centroid(poly), [0.02, 0.0], atol=1e-12)
    assert polygon_area(poly) == pytest.approx(0.10 * 2 * y_half, rel=1e-12)
    assert y_half == pytest.approx(0.136658, abs=1e-6)


def test_single_foot_polygon_is_its_rectangle_for_any_feasible_f_min():
    """With K = 1 the polygon is the foot's CoP rectangle whatever f_min <= m g."""
    foot = _foot(0.3, -0.2, 35.0)
    for f_min_N in (0.0, 100.0, WEIGHT_N):
        poly = support_polygon([foot], f_min_N, WEIGHT_N)
        np.testing.assert_allclose(_sorted_rows(poly), _sorted_rows(foot.cop_corners_W()), atol=1e-12)


# ----------------------------------------------------------------------------- bad input


def test_zero_area_rectangle_raises_naming_the_field():
    """A CoP rectangle with x_max == x_min (or y_max < y_min) raises UserError naming the foot's field."""
    good = _foot(0.0, 0.1)
    flat = FootContact(0.0, -0.1, 0.0, 0.02, 0.02, -0.05, 0.05)
    with pytest.raises(UserError, match=r"feet\[1\]\.cop_x_max_m = 0\.02"):
        support_polygon([good, flat], 0.0, WEIGHT_N)
    inverted = FootContact(0.0, -0.1, 0.0, -0.03, 0.07, 0.05, -0.05)
    with pytest.raises(UserError, match=r"stance\.right\.cop_y_max_m = -0\.05.*cop_y_min_m = 0\.05"):
        validate_foot_contact(inverted, "stance.right")
    with pytest.raises(UserError, match=r"feet\[0\]\.yaw_rad = nan"):
        support_polygon([FootContact(0.0, 0.1, math.nan, -0.03, 0.07, -0.05, 0.05), good], 0.0, WEIGHT_N)
    validate_foot_contact(good, "stance.left")  # no error


def test_f_min_above_half_the_weight_raises_naming_f_min():
    """With K = 2, f_min > m g / 2 is infeasible and raises UserError naming f_min_N and the values; m g / 2 itself is allowed."""
    feet = STANCES["side_by_side"]
    with pytest.raises(UserError, match=r"f_min_N = 400\.0.*weight_N = 749\.48"):
        support_polygon(feet, 400.0, WEIGHT_N)
    assert polygon_area(support_polygon(feet, WEIGHT_N / 2, WEIGHT_N)) > 0.0
    with pytest.raises(UserError, match="f_min_N"):
        support_polygon(feet, -1.0, WEIGHT_N)
    with pytest.raises(UserError, match="weight_N"):
        support_polygon(feet, 0.0, 0.0)
    with pytest.raises(UserError, match="feet"):
        support_polygon([], 0.0, WEIGHT_N)


def test_simplify_keeps_the_corners_and_drops_what_is_no_corner():
    """simplify_convex_polygon drops repeated vertices and points within 0.1 mm of the line through
    their neighbours (whatever their distance from the origin), and keeps every true corner."""
    from teleop_drake.maths.polygon import simplify_convex_polygon

    square = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]])
    for offset in (np.zeros(2), np.array([100.0, -50.0])):
        noisy = np.array(
            [[0.0, 0.0], [0.05, -2e-5], [0.1, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1], [0.0, 0.05]]
        )
        np.testing.assert_allclose(simplify_convex_polygon(noisy + offset), square + offset)
    # A real cut corner (1 cm) stays.
    cut = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.09], [0.09, 0.1], [0.0, 0.1]])
    assert len(simplify_convex_polygon(cut)) == 5
