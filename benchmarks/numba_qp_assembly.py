"""Would compiled maths pay for itself? The foot-wrench QP's cost assembly
(teleop_drake.maths.wrench_distribution.wrench_qp_cost: 12 x 12 products, a 6 x 6 inverse) in
numpy against the same maths compiled by numba, measured in one run, printed as a ratio.

numba is not a dependency of the project (README, "Compiled maths"). To run this, in a
separate environment with the project installed:

    python -m venv /tmp/numba-venv && /tmp/numba-venv/bin/pip install -e . numba
    /tmp/numba-venv/bin/python benchmarks/numba_qp_assembly.py

numba's matrix product and np.linalg need SciPy's BLAS; without SciPy the kernel below writes its
products and its Cholesky inverse as loops. It checks that both give the same H and g (1e-9).
"""

from __future__ import annotations

import sys
import time
import timeit

import numpy as np

from teleop_drake.maths.wrench_distribution import (
    HAND_YIELD_WEIGHT,
    PITCH_MOMENT_WEIGHT,
    ROLL_MOMENT_WEIGHT,
    foot_wrench_map,
    wrench_qp_cost,
)

try:
    from numba import njit
except ImportError:  # the kernels are only defined where numba is installed
    njit = None

if njit is not None:

    @njit(cache=True)
    def matmul(A, B):
        n, k = A.shape
        m = B.shape[1]
        C = np.zeros((n, m))
        for i in range(n):
            for j in range(m):
                s = 0.0
                for p in range(k):
                    s += A[i, p] * B[p, j]
                C[i, j] = s
        return C

    @njit(cache=True)
    def matvec(M, x):
        n, k = M.shape
        y = np.zeros(n)
        for i in range(n):
            s = 0.0
            for p in range(k):
                s += M[i, p] * x[p]
            y[i] = s
        return y

    @njit(cache=True)
    def spd_inverse(M):
        n = M.shape[0]
        L = np.zeros((n, n))
        for i in range(n):
            for j in range(i + 1):
                s = M[i, j]
                for p in range(j):
                    s -= L[i, p] * L[j, p]
                L[i, j] = np.sqrt(s) if i == j else s / L[j, j]
        Linv = np.zeros((n, n))
        for i in range(n):
            Linv[i, i] = 1.0 / L[i, i]
            for j in range(i):
                s = 0.0
                for p in range(j, i):
                    s -= L[i, p] * Linv[p, j]
                Linv[i, j] = s / L[i, i]
        return matmul(Linv.T.copy(), Linv)

    @njit(cache=True)
    def cost(A, b, h, F_def, q, roll, pitch, yield_weight, eps):
        n = A.shape[1]
        c, s = A[3, 3] + A[3, 9], A[4, 3] + A[4, 9]
        norm = np.hypot(c, s)
        c, s = c / norm, s / norm
        W = np.eye(6)
        W[0, 0] = roll * c * c + pitch * s * s
        W[1, 1] = roll * s * s + pitch * c * c
        W[0, 1] = (roll - pitch) * c * s
        W[1, 0] = W[0, 1]
        At = A.T.copy()
        WA = matmul(W, A)
        Wh = matvec(W, h)
        hWh = np.sum(h * Wh)
        w = yield_weight * hWh + eps
        P = np.eye(n) - matmul(At, matmul(spd_inverse(matmul(A, At)), A))
        PQP = matmul(P * q, P)
        H = np.zeros((n + 1, n + 1))
        g = np.zeros(n + 1)
        H[:n, :n] = matmul(At, WA) + PQP
        AtWh = matvec(At, Wh)
        H[:n, n] = -AtWh
        H[n, :n] = -AtWh
        H[n, n] = hWh + w
        g[:n] = matvec(PQP, F_def) + matvec(WA.T.copy(), b)
        g[n] = w - np.sum(Wh * b)
        return 2.0 * H, -2.0 * g


def _numba_version() -> str:
    import numba

    return numba.__version__


def main() -> int:
    if njit is None:
        print("numba is not installed here; see this script's docstring for how to run it", file=sys.stderr)
        return 2
    from teleop_drake.maths import wrench_distribution

    eps = wrench_distribution._HAND_SCALE_REGULARIZATION
    rng = np.random.default_rng(0)
    A = np.hstack([foot_wrench_map(np.eye(3), np.array([0.01, y, -0.94])) for y in (-0.1, 0.1)])
    b, h, F_def = rng.normal(size=6), rng.normal(size=6), rng.normal(size=12)
    q = np.tile([1e-4] * 3 + [1e-5] * 3, 2)
    start = time.perf_counter()
    H, g = cost(A, b, h, F_def, q, ROLL_MOMENT_WEIGHT, PITCH_MOMENT_WEIGHT, HAND_YIELD_WEIGHT, eps)
    first_s = time.perf_counter() - start
    H_ref, g_ref = wrench_qp_cost(A, b, h, F_def, q, ROLL_MOMENT_WEIGHT, PITCH_MOMENT_WEIGHT)
    error = max(np.abs(H - H_ref).max() / np.abs(H_ref).max(), np.abs(g - g_ref).max() / np.abs(g_ref).max())
    assert error < 1e-9, error

    def best(function) -> float:
        return min(timeit.repeat(function, number=2000, repeat=5)) / 2000

    numpy_s = best(lambda: wrench_qp_cost(A, b, h, F_def, q, ROLL_MOMENT_WEIGHT, PITCH_MOMENT_WEIGHT))
    numba_s = best(
        lambda: cost(A, b, h, F_def, q, ROLL_MOMENT_WEIGHT, PITCH_MOMENT_WEIGHT, HAND_YIELD_WEIGHT, eps)
    )
    print(f"numba {_numba_version()}: the QP cost assembly, best of 5 x 2000 calls, measured in this run")
    print(f"  numpy (the project's)  {numpy_s * 1e6:8.1f} us")
    print(f"  numba                  {numba_s * 1e6:8.1f} us   ({numpy_s / numba_s:.1f}x faster)")
    print(f"  first call (compile, or load numba's on-disk cache): {first_s:.2f} s")
    print(f"  same H and g to {error:.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
