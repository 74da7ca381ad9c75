"""Small dense linear algebra as loops: numba's np.dot and @ need SciPy's BLAS, which the project
does not otherwise depend on; at these sizes (up to 24 x 31) the loops are as fast."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def mat_mul(A, B):
    """A B."""
    n, k = A.shape
    m = B.shape[1]
    C = np.zeros((n, m))
    for i in range(n):
        for p in range(k):
            a = A[i, p]
            if a != 0.0:
                for j in range(m):
                    C[i, j] += a * B[p, j]
    return C


@njit(cache=True, error_model="numpy")
def mat_t_mul(A, B):
    """A^T B."""
    k, n = A.shape
    m = B.shape[1]
    C = np.zeros((n, m))
    for p in range(k):
        for i in range(n):
            a = A[p, i]
            if a != 0.0:
                for j in range(m):
                    C[i, j] += a * B[p, j]
    return C


@njit(cache=True, error_model="numpy")
def mat_vec(A, x):
    """A x."""
    n, k = A.shape
    y = np.zeros(n)
    for i in range(n):
        s = 0.0
        for p in range(k):
            s += A[i, p] * x[p]
        y[i] = s
    return y


@njit(cache=True, error_model="numpy")
def mat_t_vec(A, x):
    """A^T x."""
    k, n = A.shape
    y = np.zeros(n)
    for p in range(k):
        a = x[p]
        for i in range(n):
            y[i] += A[p, i] * a
    return y


@njit(cache=True, error_model="numpy")
def dot(x, y):
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * y[i]
    return s


@njit(cache=True, error_model="numpy")
def lu_solve_kernel(A, B):
    """np.linalg.solve(A, B) for a square A (n x n) and B (n) or (n x m), by LU with partial pivoting
    (LAPACK's dgesv): (X, whether A was non-singular). A and B are not changed."""
    n = A.shape[0]
    LU = A.copy()
    X = B.copy().reshape(n, -1)
    for k in range(n):
        p = k
        big = abs(LU[k, k])
        for i in range(k + 1, n):
            if abs(LU[i, k]) > big:
                big, p = abs(LU[i, k]), i
        if big == 0.0:
            return X, False
        if p != k:
            for j in range(n):
                LU[k, j], LU[p, j] = LU[p, j], LU[k, j]
            for j in range(X.shape[1]):
                X[k, j], X[p, j] = X[p, j], X[k, j]
        inv = 1.0 / LU[k, k]
        for i in range(k + 1, n):
            f = LU[i, k] * inv
            if f != 0.0:
                LU[i, k] = f
                for j in range(k + 1, n):
                    LU[i, j] -= f * LU[k, j]
                for j in range(X.shape[1]):
                    X[i, j] -= f * X[k, j]
    for k in range(n - 1, -1, -1):
        for j in range(X.shape[1]):
            s = X[k, j]
            for i in range(k + 1, n):
                s -= LU[k, i] * X[i, j]
            X[k, j] = s / LU[k, k]
    return X, True


@njit(cache=True, error_model="numpy")
def cholesky_factor_kernel(A):
    """(L, ok): A = L L^T for a symmetric positive definite A (n x n; its lower triangle is read);
    ok is False where a pivot is not positive and finite (L is then not meaningful)."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not (d > 0.0 and d < np.inf):
            return L, False
        L[j, j] = np.sqrt(d)
        inv = 1.0 / L[j, j]
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s * inv
    return L, True


@njit(cache=True, error_model="numpy")
def cholesky_solve_factored_kernel(L, b):
    """x with L L^T x = b (L from cholesky_factor_kernel): the two triangular solves."""
    n = L.shape[0]
    x = np.empty(n)
    for i in range(n):  # L y = b
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return x


@njit(cache=True, error_model="numpy")
def cholesky_solve_kernel(A, b):
    """np.linalg.solve(A, b) for a symmetric positive definite A (n x n; its lower triangle is
    read) and b (n), by Cholesky (A = L L^T): (x (n), whether every pivot was positive and finite;
    else the caller takes lu_solve_kernel). Half the work of LU with pivoting."""
    L, ok = cholesky_factor_kernel(A)
    if not ok:
        return np.empty(A.shape[0]), False
    return cholesky_solve_factored_kernel(L, b), True


@njit(cache=True, error_model="numpy")
def lu_solve_vector_kernel(A, b):
    """lu_solve_kernel for one right-hand side b (n): (x (n), whether A was non-singular), the same
    pivots and operations without the loops over columns of B."""
    n = A.shape[0]
    LU = A.copy()
    x = b.copy()
    for k in range(n):
        p = k
        big = abs(LU[k, k])
        for i in range(k + 1, n):
            if abs(LU[i, k]) > big:
                big, p = abs(LU[i, k]), i
        if big == 0.0:
            return x, False
        if p != k:
            for j in range(n):
                LU[k, j], LU[p, j] = LU[p, j], LU[k, j]
            x[k], x[p] = x[p], x[k]
        inv = 1.0 / LU[k, k]
        for i in range(k + 1, n):
            f = LU[i, k] * inv
            if f != 0.0:
                LU[i, k] = f
                for j in range(k + 1, n):
                    LU[i, j] -= f * LU[k, j]
                x[i] -= f * x[k]
    for k in range(n - 1, -1, -1):
        s = x[k]
        for i in range(k + 1, n):
            s -= LU[k, i] * x[i]
        x[k] = s / LU[k, k]
    return x, True
