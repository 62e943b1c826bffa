"""Small dense linear algebra, compiled (numba, `cache=True`): LU with partial pivoting, its solve and
the Broyden update, for the reduced tangent (n_q ≤ a few hundred).

Compiled rather than through numpy/scipy LAPACK: with a multi-threaded OpenBLAS next to the
kernels' OpenMP threads, a 120 × 120 np.linalg.solve measured 0.1 ms alone but ~100 ms inside
the control loop (thread hand-off under load), and scipy's lu_solve 3–8 ms even at n = 60.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def lu_factor_dense(A):
    """LU with partial pivoting of a square matrix: (LU, piv) with P A = L U, L unit lower."""
    n = A.shape[0]
    LU = A.copy()
    piv = np.arange(n)
    for k in range(n):
        p = k
        m = abs(LU[k, k])
        for i in range(k + 1, n):
            v = abs(LU[i, k])
            if v > m:
                m = v
                p = i
        if p != k:
            for j in range(n):
                t = LU[k, j]
                LU[k, j] = LU[p, j]
                LU[p, j] = t
            t2 = piv[k]
            piv[k] = piv[p]
            piv[p] = t2
        d = LU[k, k]
        if d == 0.0:
            continue
        inv = 1.0 / d
        rk = LU[k, k + 1 :]  # row views: the update loop vectorises (1.5x faster at n = 126)
        for i in range(k + 1, n):
            f = LU[i, k] * inv
            LU[i, k] = f
            if f != 0.0:
                ri = LU[i, k + 1 :]
                for j in range(rk.shape[0]):
                    ri[j] -= f * rk[j]
    return LU, piv


@njit(cache=True)
def lu_solve_dense(LU, piv, B):
    """Solve A X = B (B: (n,) or (n, m)) from lu_factor_dense. A zero pivot gives non-finite X."""
    n = LU.shape[0]
    X = np.empty_like(B)
    X2 = X.reshape(n, -1)
    B2 = B.reshape(n, -1)
    m = B2.shape[1]
    for i in range(n):
        for c in range(m):
            X2[i, c] = B2[piv[i], c]
    for c in range(m):
        for i in range(n):
            s = X2[i, c]
            for j in range(i):
                s -= LU[i, j] * X2[j, c]
            X2[i, c] = s
        for i in range(n - 1, -1, -1):
            s = X2[i, c]
            for j in range(i + 1, n):
                s -= LU[i, j] * X2[j, c]
            X2[i, c] = s / LU[i, i]
    return X


@njit(cache=True)
def broyden_update(T, d, dr):
    """T + (dr − T d) dᵀ / dᵀd (a new array)."""
    n = T.shape[0]
    dd = 0.0
    for j in range(n):
        dd += d[j] * d[j]
    out = T.copy()
    if dd <= 0.0:
        return out
    for i in range(n):
        s = dr[i]
        for j in range(n):
            s -= T[i, j] * d[j]
        s /= dd
        for j in range(n):
            out[i, j] += s * d[j]
    return out
