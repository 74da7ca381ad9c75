"""The foot-wrench distribution QP, paper eq. (4)-(6) (Henze, Roa, Ott 2016).

Decision variable: F = (F_r, F_l), each foot's contact wrench [tau; f] at its
sole centre S, in the sole frame (N m, N): 12 entries. The program

    minimise    (F - F_def)^T Q (F - F_def) + w |A F - b|^2
    subject to  per foot k:  f_z >= f_min
                             |f_x|, |f_y| <= mu f_z               (friction pyramid)
                             x_min f_z <= -tau_y <= x_max f_z      (CoP inside S_k)
                             y_min f_z <=  tau_x <= y_max f_z
                             |tau_z| <= mu_torsion f_z             (torsional friction)

where A F is the wrench the feet apply at the CoM (A_k = Ad_k^T blockdiag(R_WS, R_WS))
and b the wrench demanded there (gravity compensation + CoM compliance + hand
reactions). The equality of eq. (5) is a heavily weighted cost, so that the
program is always feasible: when the demanded wrench cannot be met, the
residual A F - b is non-zero and reported instead of the solve failing.

The inequalities are constant in the sole frames: they are built once. Each
step only updates the quadratic cost in place (``UpdateCoefficients``).
"""

from __future__ import annotations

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

from teleop_drake.errors import UserError

_perf_counter = time.perf_counter


@dataclass
class CopRectangle:
    """A foot's CoP rectangle S_k in its sole frame (m)."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float


@dataclass
class WrenchSolution:
    """One solve. F_S: (12,) foot wrenches in the sole frames; residual: (6,) A F - b at the
    CoM [tau; f] (N m, N); status: 0 solved, otherwise the solver's failure; iterations; solve_us."""

    F_S: np.ndarray
    residual: np.ndarray
    status: int
    iterations: int
    solve_us: float
    solver: str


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
    ):
        self.cops = list(cops)
        self.f_min_N, self.mu, self.mu_torsion_m = f_min_N, mu, mu_torsion_m
        self.prog = MathematicalProgram()
        self.F = self.prog.NewContinuousVariables(6 * len(self.cops), "F")
        for k, cop in enumerate(self.cops):
            C, lb, ub = foot_constraints(cop, f_min_N, mu, mu_torsion_m)
            self.prog.AddLinearConstraint(C, lb, ub, self.F[6 * k : 6 * k + 6])
        q = np.tile(np.r_[[regularization_torque] * 3, [regularization_force] * 3], len(self.cops))
        self.Q = np.diag(q)
        n = len(self.F)
        self._cost = self.prog.AddQuadraticCost(np.eye(n), np.zeros(n), self.F, is_convex=True)
        self._cost_evaluator = self._cost.evaluator()
        # The variables are the program's only ones, in order: get_x_val() is F.
        assert self.prog.num_vars() == n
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

    def default_wrenches(self, weight_N: float) -> np.ndarray:
        """F_def: half the weight on each foot, no torque (sole frames)."""
        F_def = np.zeros(len(self.F))
        F_def[5::6] = weight_N / len(self.cops)
        return F_def

    def solve(self, A: np.ndarray, b: np.ndarray, F_def: np.ndarray) -> WrenchSolution:
        """Solves with the equality A F = b weighted by 1 and the regulariser Q toward F_def."""
        return self._solve(A, b, F_def, -2.0 * (self.Q @ F_def + A.T @ b))

    def _solve(self, A: np.ndarray, b: np.ndarray, F_def: np.ndarray, g: np.ndarray) -> WrenchSolution:
        """:meth:`solve` with the cost's linear term g = -2 (Q F_def + A^T b) given."""
        # Cost 0.5 x^T H x + g^T x, H = 2 (Q + A^T A).
        H = A.T @ A  # exactly symmetric (numpy computes A^T A as a symmetric rank-k update)
        H += self.Q
        H *= 2.0
        # H.T: the same (symmetric) matrix in the column-major order the binding wants, without a copy.
        self._cost_evaluator.UpdateCoefficients(H.T, g, 0.0, True)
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
            status = 0
            F = result.get_x_val()
        else:
            status = int(result.get_solution_result().value) or 1
            F = F_def.copy()
        residual = A @ F
        residual -= b
        return WrenchSolution(F, residual, status, _iterations(result), solve_us, solver_name)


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
    **kwargs,
) -> WrenchSolution:
    """One-shot convenience: builds the QP for these feet and solves it (for tests and scripts)."""
    qp = WrenchDistributionQP(cops, f_min_N=f_min_N, mu=mu, **kwargs)
    A = np.hstack([foot_wrench_map(R, p) for R, p in zip(R_WS, p_CmS_W, strict=True)])
    return qp.solve(A, np.asarray(b, float), qp.default_wrenches(weight_N))


def gravity_compensation_wrench(mass_kg: float, gravity_m_s2: float = 9.81) -> np.ndarray:
    """g_c: the wrench [tau; f] at the CoM that holds the robot's weight (world frame)."""
    return np.array([0.0, 0.0, 0.0, 0.0, 0.0, mass_kg * gravity_m_s2])
