"""The foot-wrench distribution QP, paper eq. (4)-(6) (Henze, Roa, Ott 2016).

Decision variables: F = (F_r, F_l), each foot's contact wrench [tau; f] at its
sole centre S, in the sole frame (N m, N): 12 entries; and s in [0, 1], the share of
the hands' wrench the feet carry (balance before the hands). The program

    minimise    |A F - (b_0 + s h)|_W^2 + (F - F_def)^T P Q P (F - F_def) + (w_h |h|_W^2 + eps) (1 - s)^2
    subject to  0 <= s <= 1
                per foot k:  f_z >= f_min
                             |f_x|, |f_y| <= mu f_z               (friction pyramid)
                             x_min f_z <= -tau_y <= x_max f_z      (CoP inside S_k)
                             y_min f_z <=  tau_x <= y_max f_z
                             |tau_z| <= mu_torsion f_z             (torsional friction)

where P = I - A^+ A projects onto the wrenches that do not change A F (the internal wrenches
between the feet): the regulariser Q picks among the foot wrenches that meet the demand equally
well and never trades the demand for staying near F_def (with Q on all of F, a 1e-4 regulariser
left 0.5 % of a pitch moment unmet at the keyframe once the pitch weight was 0.01). A F is
the wrench the feet apply at the CoM (A_k = Ad_k^T blockdiag(R_WS, R_WS)),
b_0 the wrench the balance needs there (gravity compensation + CoM compliance) and h the
hands' reactions, so that b = b_0 + h is eq. (5)'s demand. The equality of eq. (5) is a
heavily weighted cost, so that the program is always feasible: when the demanded wrench
cannot be met, the residual A F - b is non-zero and reported instead of the solve failing.

The equality's weight W puts the tipping moment about the feet's forward axis (roll) first
(ROLL_MOMENT_WEIGHT) and the horizontal forces before the moment about their lateral axis
(pitch, PITCH_MOMENT_WEIGHT); W = diag(W_tau, 1, 1, 1, 1) with the 2 x 2 moment block
W_tau = w_roll u u^T + w_pitch n n^T, u the feet's mean forward direction (their sole x axes) and
n = z x u (equality_weight_matrix). Across the stance, when the feet cannot carry the whole
wrench, what is left unmet is the sideways force (the CoM then accelerates as the CoP at the
edge of a foot allows: the ankle strategy at its limit), not the roll moment, which would roll
the robot onto one foot's edge and lift the other. Along the stance the force is met first and
the pitch moment is left: the body then pitches about the CoM, and that turning carries the
horizontal force the CoP at the toe or heel cannot (the hip strategy). A 0.1 s forward push at
the pelvis of 160 N tipped the robot with w_pitch = w_roll = 100 and is held with w_pitch = 0.01,
while roll-first kept the sideways pushes (330 N) that w_roll = 0.01 lost from 280 N. The yaw
moment keeps weight 1: a feet pair can make it only with opposed friction forces, and asking
those hard makes the feet slip.

Balance before the hands. While the feet can carry the whole demand, s = 1 and the program
is the paper's. When they cannot (a hand pulling the robot over), the hands give way (the
balancer then applies s W_int at the hands). Across the stance, dropping a newton metre of the
hands' roll moment costs w_h w_roll = 1 (per (N m)^2), about what the unmet sideways force that
would otherwise carry it costs (1 per N^2, a newton of force at the CoM height makes 0.94 N m),
so the excess is shared between the two and the roll moment is met. Along it, dropping the
hands' pitch moment costs w_h w_pitch = 1e-4, less than leaving it unmet (w_pitch = 0.01): a
sustained pull of the hands is given up by the hands, not carried by the body's pitch, which
serves only a short push. The balancer also caps s (hand_share_max) as the CoM nears an edge,
so there the hands give way entirely.

The inequalities are constant in the sole frames: they are built once. Each
step only updates the quadratic cost in place (``UpdateCoefficients``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import (
    ClarabelSolver,
    DaqpSolver,
    DaqpSolverDetails,
    MathematicalProgram,
    MathematicalProgramResult,
    OsqpSolver,
    SolverOptions,
)

from teleop_drake.common.errors import UserError
from teleop_drake.maths.kernels import wrench_qp_cost_kernel

_perf_counter = time.perf_counter

#: w_roll: a newton metre of unmet moment about the feet's forward axis costs as much as 10 N of
#: unmet force (the moment arm of a force at the CoM about the feet is about 1 m: this is 10x that).
ROLL_MOMENT_WEIGHT = 100.0
#: w_pitch: a newton metre of unmet moment about the feet's lateral axis costs as much as 0.1 N of
#: unmet force (1/10 of the arm's): the horizontal force first, the body pitches (module docstring).
PITCH_MOMENT_WEIGHT = 0.01
#: w_h: the cost of the hands' wrench the feet do not carry, relative to the same wrench left
#: unmet at the CoM (in the weighted norm |.|_W).
HAND_YIELD_WEIGHT = 0.01
#: A pull of s toward 1: dropping the hands' whole wrench costs at least what 1 N of unmet CoM
#: force does. It defines s when the hands ask nothing (h = 0), and keeps the step smooth when they
#: ask little (with 1e-6 the share wandered on a nearly flat cost, and a 1e-3 m/s perturbation of
#: a leg joint's velocity bent the one-step map 16x more than the linear model allows).
_HAND_SCALE_REGULARIZATION = 1.0


@dataclass
class CopRectangle:
    """A foot's CoP rectangle S_k in its sole frame (m)."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float


@dataclass
class WrenchSolution:
    """One solve. F_S: (12,) foot wrenches in the sole frames; residual: (6,) A F - (b_0 + s h)
    at the CoM [tau; f] (N m, N), the unmet part of what the feet were to carry; status: 0
    solved, otherwise the solver's failure; iterations; solve_us; hand_wrench_scale: s."""

    F_S: np.ndarray
    residual: np.ndarray
    status: int
    iterations: int
    solve_us: float
    solver: str
    hand_wrench_scale: float = 1.0


def equality_weight_matrix(
    forward_W: np.ndarray, roll_weight: float = ROLL_MOMENT_WEIGHT, pitch_weight: float = PITCH_MOMENT_WEIGHT
) -> np.ndarray:
    """W (6 x 6), the weight of eq. (5)'s equality on [tau; f] at the CoM (world frame): the moment
    about the horizontal direction forward_W (its x, y; any length but zero) weighs roll_weight, about
    the horizontal direction across it pitch_weight, every other entry 1."""
    c, s = float(forward_W[0]), float(forward_W[1])
    norm = math.hypot(c, s)
    if not norm > 0.0:
        c, s = 1.0, 0.0
    else:
        c, s = c / norm, s / norm
    W = np.eye(6)
    W[0, 0] = roll_weight * c * c + pitch_weight * s * s
    W[1, 1] = roll_weight * s * s + pitch_weight * c * c
    W[0, 1] = W[1, 0] = (roll_weight - pitch_weight) * c * s
    return W


def skew(r: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def foot_wrench_map(R_WS: np.ndarray, p_CmS_W: np.ndarray) -> np.ndarray:
    """A_k (6 x 6): a foot wrench [tau; f] at S in the sole frame -> the wrench at the CoM in W.

    Ad_k^T applied to the world-frame wrench: tau_Cm = tau + r x f, f_Cm = f, with r = p_CmS_W.
    """
    A = np.zeros((6, 6))
    A[:3, :3] = R_WS
    A[:3, 3:] = skew(p_CmS_W) @ R_WS
    A[3:, 3:] = R_WS
    return A


def foot_constraints(cop: CopRectangle, f_min_N: float, mu: float, mu_torsion_m: float):
    """(C, lb, ub) with lb <= C F_k <= ub for one foot's wrench [tau_x, tau_y, tau_z, f_x, f_y, f_z]."""
    inf = np.inf
    rows = [
        ([0, 0, 0, 0, 0, 1], f_min_N, inf),  # f_z >= f_min
        ([0, 0, 0, 1, 0, -mu], -inf, 0.0),  # f_x <= mu f_z
        ([0, 0, 0, -1, 0, -mu], -inf, 0.0),  # -f_x <= mu f_z
        ([0, 0, 0, 0, 1, -mu], -inf, 0.0),
        ([0, 0, 0, 0, -1, -mu], -inf, 0.0),
        ([0, -1, 0, 0, 0, -cop.x_max_m], -inf, 0.0),  # -tau_y <= x_max f_z
        ([0, 1, 0, 0, 0, cop.x_min_m], -inf, 0.0),  # x_min f_z <= -tau_y
        ([1, 0, 0, 0, 0, -cop.y_max_m], -inf, 0.0),  # tau_x <= y_max f_z
        ([-1, 0, 0, 0, 0, cop.y_min_m], -inf, 0.0),  # y_min f_z <= tau_x
        ([0, 0, 1, 0, 0, -mu_torsion_m], -inf, 0.0),  # tau_z <= mu_t f_z
        ([0, 0, -1, 0, 0, -mu_torsion_m], -inf, 0.0),
    ]
    C = np.array([r[0] for r in rows], dtype=float)
    lb = np.array([r[1] for r in rows], dtype=float)
    ub = np.array([r[2] for r in rows], dtype=float)
    return C, lb, ub


def constraint_violation(F_S: np.ndarray, cops, f_min_N: float, mu: float, mu_torsion_m: float) -> float:
    """The largest violation of the inequalities by a solution (N or N m; 0 when all hold)."""
    worst = 0.0
    for k, cop in enumerate(cops):
        C, lb, ub = foot_constraints(cop, f_min_N, mu, mu_torsion_m)
        value = C @ F_S[6 * k : 6 * k + 6]
        worst = max(
            worst, float(np.max(np.maximum(lb - value, 0.0))), float(np.max(np.maximum(value - ub, 0.0)))
        )
    return worst


def wrench_qp_cost(
    A: np.ndarray,
    b: np.ndarray,
    h: np.ndarray,
    F_def: np.ndarray,
    q_diagonal: np.ndarray,
    roll_weight: float,
    pitch_weight: float,
    H: np.ndarray | None = None,
    g: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The QP's cost 0.5 x^T H x + g^T x over x = (F, s) (WrenchDistributionQP.solve).

    The residual is B x - b with B = [A, -h]; H = 2 (B^T W B + diag(P Q P, w)) and
    g = -2 (B^T W b + (P Q P F_def, w)), with W = equality_weight_matrix (along the feet's mean
    forward direction, the sum of their sole x axes: A's force blocks), P = I - A^T (A A^T)^-1 A
    the projector on A's null space, Q = diag(q_diagonal) and w = w_h |h|_W^2 + eps.
    H (n+1 x n+1) and g (n+1) are written into the arrays given, else new ones.
    """
    n = A.shape[1]
    H = np.zeros((n + 1, n + 1)) if H is None else H
    g = np.zeros(n + 1) if g is None else g
    forward = (A[3, 3] + A[3, 9], A[4, 3] + A[4, 9]) if n == 12 else A[3:5, 3::6].sum(axis=1)
    W = equality_weight_matrix(forward, roll_weight, pitch_weight)
    WA = W @ A
    Wh = W @ h
    hWh = float(h @ Wh)
    w = HAND_YIELD_WEIGHT * hWh + _HAND_SCALE_REGULARIZATION
    P = np.eye(n) - A.T @ (np.linalg.inv(A @ A.T) @ A)
    PQP = (P * q_diagonal) @ P  # P Q P, Q diagonal
    H[:n, :n] = A.T @ WA
    H[:n, :n] += PQP
    AtWh = A.T @ Wh
    H[:n, n] = -AtWh
    H[n, :n] = -AtWh
    H[n, n] = hWh + w
    H *= 2.0
    g[:n] = PQP @ F_def
    g[:n] += WA.T @ b
    g[n] = w - float(Wh @ b)
    g *= -2.0
    return H, g


class WrenchDistributionQP:
    """The QP, built once; :meth:`solve` updates the cost in place and solves.

    Args:
        cops: the two feet's CoP rectangles (right, left).
        f_min_N: minimum normal force per foot.
        mu: friction coefficient (pyramid).
        mu_torsion_m: torsional friction bound |tau_z| <= mu_torsion_m f_z (m).
        regularization_torque, regularization_force: the diagonal of Q for torque
            (1/(N m)^2) and force (1/N^2) entries, relative to the equality weight of 1.
        solver: "daqp" (default), "osqp" or "clarabel".
        roll_moment_weight, pitch_moment_weight: w_roll and w_pitch of the equality's weight W
            (equality_weight_matrix), relative to a force's 1 (N^2 / (N m)^2).
    """

    def __init__(
        self,
        cops,
        f_min_N: float = 50.0,
        mu: float = 1.0,
        mu_torsion_m: float = 0.02,
        regularization_torque: float = 1e-4,
        regularization_force: float = 1e-5,
        solver: str = "daqp",
        roll_moment_weight: float = ROLL_MOMENT_WEIGHT,
        pitch_moment_weight: float = PITCH_MOMENT_WEIGHT,
    ):
        self._arguments = dict(
            cops=list(cops),
            f_min_N=f_min_N,
            mu=mu,
            mu_torsion_m=mu_torsion_m,
            regularization_torque=regularization_torque,
            regularization_force=regularization_force,
            solver=solver,
            roll_moment_weight=roll_moment_weight,
            pitch_moment_weight=pitch_moment_weight,
        )
        self.cops = list(cops)
        self.f_min_N, self.mu, self.mu_torsion_m = f_min_N, mu, mu_torsion_m
        self.prog = MathematicalProgram()
        self.F = self.prog.NewContinuousVariables(6 * len(self.cops), "F")
        self.s = self.prog.NewContinuousVariables(1, "hand_wrench_scale")
        for k, cop in enumerate(self.cops):
            C, lb, ub = foot_constraints(cop, f_min_N, mu, mu_torsion_m)
            self.prog.AddLinearConstraint(C, lb, ub, self.F[6 * k : 6 * k + 6])
        self._s_bounds = self.prog.AddBoundingBoxConstraint(0.0, 1.0, self.s)
        self._s_max = 1.0
        q = np.tile(np.r_[[regularization_torque] * 3, [regularization_force] * 3], len(self.cops))
        self._q_diagonal = q
        n = len(self.F) + 1
        x = np.concatenate([self.F, self.s])
        self._cost = self.prog.AddQuadraticCost(np.eye(n), np.zeros(n), x, is_convex=True)
        self._cost_evaluator = self._cost.evaluator()
        # The variables are the program's only ones, in order: get_x_val() is (F, s).
        assert self.prog.num_vars() == n
        self.roll_moment_weight, self.pitch_moment_weight = (
            float(roll_moment_weight),
            float(pitch_moment_weight),
        )
        self._H = np.zeros((n, n))
        self._g = np.zeros(n)
        solvers = {"daqp": DaqpSolver, "osqp": OsqpSolver, "clarabel": ClarabelSolver}
        if solver not in solvers:
            raise UserError(f"solver must be one of {sorted(solvers)}, got {solver!r}")
        self.solver = solvers[solver]()
        if not self.solver.available():
            self.solver = ClarabelSolver()
        self.options = SolverOptions()
        if isinstance(self.solver, OsqpSolver):
            self.options.SetOption(OsqpSolver.id(), "polishing", 0)  # its message prints to stdout
            self.options.SetOption(OsqpSolver.id(), "verbose", 0)
            self.options.SetOption(OsqpSolver.id(), "eps_abs", 1e-7)
            self.options.SetOption(OsqpSolver.id(), "eps_rel", 1e-7)
        self.fallback = ClarabelSolver()
        self._result = MathematicalProgramResult()  # reused by every solve
        self._named_solver, self._solver_name = None, ""

    def __deepcopy__(self, memo) -> WrenchDistributionQP:
        """A new program with the same contact model, weights and solver: what a QP holds between
        solves is scratch (each solve sets the whole cost), so a copy need not carry it. A cache
        entry holding one per Context is cloned this way with its Context."""
        return WrenchDistributionQP(**self._arguments)

    def default_wrenches(self, weight_N: float) -> np.ndarray:
        """F_def: half the weight on each foot, no torque (sole frames)."""
        F_def = np.zeros(len(self.F))
        F_def[5::6] = weight_N / len(self.cops)
        return F_def

    def solve(
        self,
        A: np.ndarray,
        b: np.ndarray,
        F_def: np.ndarray,
        hand_wrench: np.ndarray | None = None,
        hand_share_max: float = 1.0,
    ) -> WrenchSolution:
        """Solves with the equality A F = b + s h weighted by W, the regulariser Q toward F_def, and
        the hands' share s in [0, hand_share_max] (module docstring). b: b_0 (6,), what the balance
        needs at the CoM; hand_wrench: h (6,), the hands' reactions at the CoM (None: no hands)."""
        A = np.asarray(A, float)
        b = np.asarray(b, float)
        h = np.zeros(6) if hand_wrench is None else np.asarray(hand_wrench, float)
        n = A.shape[1]
        H, g = self._H, self._g
        # Two feet: wrench_qp_cost's compiled twin (one call instead of some thirty numpy calls).
        if not (
            n == 12
            and wrench_qp_cost_kernel(
                A,
                b,
                h,
                F_def,
                self._q_diagonal,
                self.roll_moment_weight,
                self.pitch_moment_weight,
                HAND_YIELD_WEIGHT,
                _HAND_SCALE_REGULARIZATION,
                H,
                g,
            )
        ):
            wrench_qp_cost(
                A,
                b,
                h,
                F_def,
                self._q_diagonal,
                self.roll_moment_weight,
                self.pitch_moment_weight,
                H,
                g,
            )
        x, status, iterations, solve_us, solver_name, s_max = self.solve_cost(hand_share_max)
        if status == 0:
            F, scale = x[:n], min(max(float(x[n]), 0.0), s_max)
        else:
            F, scale = F_def.copy(), s_max
        residual = A @ F
        residual -= b
        residual -= scale * h
        return WrenchSolution(F, residual, status, iterations, solve_us, solver_name, scale)

    @property
    def cost_weights(self) -> tuple[np.ndarray, float, float, float, float]:
        """(q_diagonal, roll_moment_weight, pitch_moment_weight, HAND_YIELD_WEIGHT, eps): the
        weights wrench_qp_cost_kernel takes after A, b, h and F_def (eps regularises s)."""
        return (
            self._q_diagonal,
            self.roll_moment_weight,
            self.pitch_moment_weight,
            HAND_YIELD_WEIGHT,
            _HAND_SCALE_REGULARIZATION,
        )

    @property
    def cost_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(H (n+1 x n+1), g (n+1)): the cost's arrays, which :meth:`solve_cost` hands to the
        program; :meth:`solve` writes them, and so may a caller that computes the cost itself."""
        return self._H, self._g

    def solve_cost(
        self, hand_share_max: float = 1.0
    ) -> tuple[np.ndarray | None, int, int, float, str, float]:
        """Solves with the cost now in :attr:`cost_arrays` and s in [0, hand_share_max]:
        (x = (F, s) or None, status (0 solved), iterations, solve time (us), solver name, the
        bound on s in use). Where the solver fails, the fallback (Clarabel) tries."""
        s_max = min(max(float(hand_share_max), 0.0), 1.0)
        if s_max != self._s_max:
            self._s_bounds.evaluator().UpdateUpperBound([s_max])
            self._s_max = s_max
        # H is symmetric (to round-off; Drake symmetrises the cost): pass its transpose, the same
        # matrix in the column-major order the binding wants, without a copy.
        self._cost_evaluator.UpdateCoefficients(self._H.T, self._g, 0.0, True)
        solver = self.solver
        if solver is not self._named_solver:
            self._named_solver, self._solver_name = solver, solver.SolverName()
        result = self._result
        start = _perf_counter()
        solver.Solve(self.prog, None, self.options, result)
        solve_us = (_perf_counter() - start) * 1e6
        solver_name = self._solver_name
        success = result.is_success()
        if not success:
            result = self.fallback.Solve(self.prog, None, None)
            solver_name = "clarabel (fallback)"
            success = result.is_success()
        if success:
            return result.get_x_val(), 0, _iterations(result), solve_us, solver_name, s_max
        status = int(result.get_solution_result().value) or 1
        return None, status, _iterations(result), solve_us, solver_name, s_max


def _iterations(result) -> int:
    details = result.get_solver_details()
    if isinstance(details, DaqpSolverDetails):
        return int(details.iterations)
    for name in ("iter", "iterations", "iteration_count"):
        value = getattr(details, name, None)
        if value is not None:
            try:
                return int(value)
            except (TypeError, ValueError):
                pass
    return -1


def solve_wrench_distribution(
    R_WS: list[np.ndarray],
    p_CmS_W: list[np.ndarray],
    cops,
    b: np.ndarray,
    weight_N: float,
    f_min_N: float = 50.0,
    mu: float = 1.0,
    hand_wrench: np.ndarray | None = None,
    **kwargs,
) -> WrenchSolution:
    """One-shot convenience: builds the QP for these feet and solves it (for tests and scripts).
    b: the wrench the balance needs at the CoM; hand_wrench: the hands' (see WrenchDistributionQP.solve)."""
    qp = WrenchDistributionQP(cops, f_min_N=f_min_N, mu=mu, **kwargs)
    A = np.hstack([foot_wrench_map(R, p) for R, p in zip(R_WS, p_CmS_W, strict=True)])
    return qp.solve(A, np.asarray(b, float), qp.default_wrenches(weight_N), hand_wrench)


def gravity_compensation_wrench(mass_kg: float, gravity_m_s2: float = 9.81) -> np.ndarray:
    """g_c: the wrench [tau; f] at the CoM that holds the robot's weight (world frame)."""
    return np.array([0.0, 0.0, 0.0, 0.0, 0.0, mass_kg * gravity_m_s2])
