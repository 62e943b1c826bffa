"""Box-constrained convex quadratic programs: minimise ½ xᵀP x + qᵀx subject to lo ≤ x ≤ hi.

`solve_box_qp` runs clarabel (interior point) on the problem with the variable scaled to
u = x / scale, the box written as 2n NonnegativeConeT rows (A = [I; −I], b = [hi; −lo]); its answer
is then polished by the active-set routine (fix the binding bounds, solve the free variables
exactly), which makes bound activity unambiguous and an interior optimum exact to round-off. If
clarabel does not report Solved/AlmostSolved (or raises) the same QP is solved by the active-set
routine alone (`active_set_box_qp`: projected Newton with a projected-gradient safeguard) and the
returned status says so.

A bound is *binding* (`binding_bounds`) when the solution sits on it and the objective gradient
g = Px + q pushes outward (a positive multiplier). Sized for the controller's inverse step
(n ≤ 12 variables): the small kernels are compiled, since numpy's per-call overhead would be the
whole cost.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy import sparse

Array = NDArray[np.float64]


@lru_cache(maxsize=8)
def _structure(n: int) -> tuple[NDArray[np.int64], NDArray[np.int64], sparse.csc_matrix, sparse.csc_matrix]:
    """Cached per n: upper-triangle (row, col) indices in CSC order, a CSC template for P with that
    pattern (its .data is overwritten each call; clarabel copies the data when it is built) and
    the box matrix A = [I; −I]. Building scipy matrices costs more than the solve itself."""
    rows, cols = np.triu_indices(n)
    order = np.lexsort((rows, cols))  # column-major, rows ascending within a column
    rows, cols = rows[order], cols[order]
    indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=n))])
    P_template = sparse.csc_matrix((np.ones(len(rows)), rows, indptr), shape=(n, n))
    A = sparse.vstack([sparse.eye(n), -sparse.eye(n)], format="csc")
    return rows, cols, P_template, A


@lru_cache(maxsize=1)
def _clarabel_settings():
    """clarabel's default settings, quiet (built once: the solver copies them)."""
    import clarabel

    st = clarabel.DefaultSettings()
    st.verbose = False
    return st


def _clarabel_solve(
    P: Array, q: Array, lo: Array, hi: Array
) -> tuple[Array | None, NDArray[np.bool_] | None, str, int]:
    """Solve min ½xᵀPx + qᵀx, lo ≤ x ≤ hi with clarabel.

    Returns (x or None, guess of the active bounds as a (2, n) mask [upper; lower] from
    complementarity — dual z above slack s — or None, status, iterations).
    """
    import clarabel

    n = len(q)
    rows, cols, Ps, A = _structure(n)
    Ps.data[:] = P[rows, cols]
    b = np.concatenate([hi, -lo])
    try:
        solver = clarabel.DefaultSolver(Ps, q, A, b, [clarabel.NonnegativeConeT(2 * n)], _clarabel_settings())
        sol = solver.solve()
    except BaseException as e:  # noqa: BLE001 - pyo3 panics derive from BaseException
        if isinstance(e, (KeyboardInterrupt, SystemExit, GeneratorExit)):
            raise
        return None, None, f"error: {type(e).__name__}", 0
    status = str(sol.status)
    x = np.asarray(sol.x, dtype=float)
    if status not in ("Solved", "AlmostSolved") or x.shape != (n,) or not np.all(np.isfinite(x)):
        return None, None, status, int(sol.iterations)
    z = np.asarray(sol.z, dtype=float)
    sl = np.asarray(sol.s, dtype=float)
    return x, (z > sl).reshape(2, n), status, int(sol.iterations)


def _objective(P: Array, q: Array, x: Array) -> float:
    return float(0.5 * x @ P @ x + q @ x)


def clip(x: Array, lo: Array, hi: Array) -> Array:
    """x clipped into the box [lo, hi]."""
    return np.minimum(np.maximum(x, lo), hi)


def binding_bounds(P: Array, q: Array, x: Array, lo: Array, hi: Array) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Masks of lower / upper bounds that are active with a positive multiplier.

    Active: within 1e-9·max|bound| of the bound; positive multiplier: the gradient g = Px + q
    exceeds 1e-9·(max|P|·max|bound| + max|q|) in the outward direction (round-off level
    after the exact polish, so a genuinely binding bound is never missed).
    """
    at_lo, at_hi = np.empty(len(q), dtype=np.bool_), np.empty(len(q), dtype=np.bool_)
    _binding_kernel(P, q, x, lo, hi, at_lo, at_hi)
    return at_lo, at_hi


@njit(cache=True)
def _scales(P, q, lo, hi):
    """(max(1, max|bound|), max|P|, max|q|): what the round-off tolerances are relative to."""
    scale, pmax, qmax = 1.0, 0.0, 0.0
    for i in range(len(q)):
        scale = max(scale, abs(lo[i]), abs(hi[i]))
        qmax = max(qmax, abs(q[i]))
        for j in range(len(q)):
            pmax = max(pmax, abs(P[i, j]))
    return scale, pmax, qmax


@njit(cache=True)
def _binding_kernel(P, q, x, lo, hi, at_lo, at_hi):
    n = len(q)
    scale, pmax, qmax = _scales(P, q, lo, hi)
    xtol = 1e-9 * scale
    gtol = 1e-9 * (pmax * scale + qmax + 1e-300)
    for i in range(n):
        g = q[i]
        for j in range(n):
            g += P[i, j] * x[j]
        at_lo[i] = x[i] <= lo[i] + xtol and g > gtol
        at_hi[i] = x[i] >= hi[i] - xtol and g < -gtol


@njit(cache=True)
def _solve_sym(A, b):
    """A x = b for a symmetric positive semi-definite A (n ≤ 12): Cholesky when A is positive
    definite (the usual case, ε > 0), else the least-squares solution."""
    n = len(b)
    L = np.zeros((n, n))
    for a in range(n):
        for c in range(a + 1):
            acc = A[a, c]
            for k in range(c):
                acc -= L[a, k] * L[c, k]
            if a == c:
                if acc <= 0.0:
                    return np.linalg.lstsq(A, b, rcond=1e-13)[0]
                L[a, a] = np.sqrt(acc)
            else:
                L[a, c] = acc / L[c, c]
    y = np.empty(n)
    for a in range(n):
        acc = b[a]
        for k in range(a):
            acc -= L[a, k] * y[k]
        y[a] = acc / L[a, a]
    x = np.empty(n)
    for a in range(n - 1, -1, -1):
        acc = y[a]
        for k in range(a + 1, n):
            acc -= L[k, a] * x[k]
        x[a] = acc / L[a, a]
    return x


@njit(cache=True)
def _solve_free(P, rhs, free):
    """P_FF x_F = rhs_F on the variables `free` (indices)."""
    nf = len(free)
    A = np.empty((nf, nf))
    b = np.empty(nf)
    for a in range(nf):
        b[a] = rhs[free[a]]
        for c in range(nf):
            A[a, c] = P[free[a], free[c]]
    return _solve_sym(A, b)


def active_set_box_qp(
    P: Array, q: Array, lo: Array, hi: Array, x0: Array | None = None, max_iter: int = 200
) -> tuple[Array, int, bool]:
    """Box-constrained convex QP by projected Newton (Bertsekas) with a projected-gradient safeguard.

    Each iteration splits the variables into the ε-active set B (within ε_k = min(1e-3·scale, w_k)
    of a bound with the gradient pushing outward, w_k the projected-gradient norm), which take a
    diagonally scaled gradient step −g_i/P_ii, and the free set F, which takes the Newton step
    d_F = −P_FF⁺ g_F (least squares if P_FF is singular); it then searches along the projection
    arc x(t) = clip(x + t d) with Armijo backtracking. If d is not a descent direction, or the
    search fails, a projected-gradient step of length 1/L (L = ‖P‖_F ≥ ‖P‖₂) is used instead. Stops when the projected gradient
    ‖x − clip(x − g/L)‖ ≤ 1e-10·max|bound| or no step decreases the objective beyond round-off.
    Returns (x, iterations, converged). Compiled (_active_set_kernel): for n ≤ 12 numpy's
    per-call overhead was the whole cost.
    """
    P, q = np.ascontiguousarray(P, dtype=np.float64), np.ascontiguousarray(q, dtype=np.float64)
    lo, hi = np.ascontiguousarray(lo, dtype=np.float64), np.ascontiguousarray(hi, dtype=np.float64)
    x = clip(np.zeros(len(q)) if x0 is None else np.asarray(x0, dtype=np.float64), lo, hi)
    it, converged = _active_set_kernel(P, q, lo, hi, x, max_iter)
    return x, int(it), bool(converged)


@njit(cache=True)
def _pg_norm(x, g, lo, hi, L):
    """‖x − clip(x − g/L)‖ (g the gradient at x): the projected-gradient step's length."""
    s = 0.0
    for i in range(len(x)):
        d = x[i] - min(max(x[i] - g[i] / L, lo[i]), hi[i])
        s += d * d
    return np.sqrt(s)


@njit(cache=True)
def _active_set_kernel(P, q, lo, hi, x, max_iter):
    n = len(q)
    L = max(np.sqrt(np.sum(P * P)), 1e-300)
    scale = max(1.0, np.max(np.abs(lo)), np.max(np.abs(hi)))
    tol = 1e-10 * scale
    f = 0.5 * x @ P @ x + q @ x
    for it in range(1, max_iter + 1):
        g = P @ x + q
        w = _pg_norm(x, g, lo, hi, L)
        if w <= tol:
            return it - 1, True
        # ε-active set (Bertsekas): variables within ε_k = min(ε0, w_k) of a bound with an outward
        # gradient take a diagonally scaled gradient step (the projection puts them on the bound);
        # the others take the Newton step of the reduced problem, so clipping near a bound cannot
        # distort the Newton direction.
        eps_k = min(1e-3 * scale, w)
        d = np.zeros(n)
        free = np.empty(n, dtype=np.int64)
        nf = 0
        for i in range(n):
            if (x[i] <= lo[i] + eps_k and g[i] > 0) or (x[i] >= hi[i] - eps_k and g[i] < 0):
                d[i] = -g[i] / max(P[i, i], 1e-12 * L)
            else:
                free[nf] = i
                nf += 1
        if nf > 0:
            dF = _solve_free(P, -g, free[:nf])
            for a in range(nf):
                d[free[a]] = dF[a]
        if not g @ d < 0.0:
            d = -g / L
        # round-off level of the objective, so the line search cannot stall on noise
        ftol = 1e-13 * (abs(f) + np.abs(q) @ np.abs(x) + np.abs(x) @ np.abs(P) @ np.abs(x))
        t = 1.0
        ok = False
        for _ in range(40):
            x_new = np.minimum(np.maximum(x + t * d, lo), hi)
            f_new = 0.5 * x_new @ P @ x_new + q @ x_new
            if f_new <= f + 1e-4 * (g @ (x_new - x)) + ftol:
                ok = True
                break
            t *= 0.5
        if not ok:  # no decrease along d: projected-gradient step
            x_new = np.minimum(np.maximum(x - g / L, lo), hi)
            f_new = 0.5 * x_new @ P @ x_new + q @ x_new
        if f_new > f + ftol or np.sqrt(np.sum((x_new - x) ** 2)) <= 1e-15 * scale:
            # no progress: converged only if the projected gradient vanishes
            return it, w <= tol  # x (and its gradient g) unchanged since w was measured
        x[:] = x_new
        f = f_new
    return max_iter, False


def _polish(
    P: Array, q: Array, lo: Array, hi: Array, upper: NDArray[np.bool_], lower: NDArray[np.bool_]
) -> Array | None:
    """Exact solution for a guessed active set: fix those variables on their bounds, solve
    P_FF x_F = −(q_F + P_FB x_B) for the rest; None unless the result satisfies the KKT
    conditions (feasible, free gradient ≈ 0, multipliers of the fixed bounds non-negative)."""
    x = np.empty(len(q))
    ok = _polish_kernel(P, q, lo, hi, upper, lower & ~upper, x)  # both flagged (lo = hi): upper
    return x if ok else None


@njit(cache=True)
def _polish_kernel(P, q, lo, hi, upper, lower, x):
    """_polish in place (compiled: n ≤ 12 variables, where numpy's per-call overhead is the cost).
    Returns False when the guessed active set does not satisfy the KKT conditions."""
    n = len(q)
    free = np.empty(n, dtype=np.int64)
    nf = 0
    for i in range(n):
        if upper[i]:
            x[i] = hi[i]
        elif lower[i]:
            x[i] = lo[i]
        else:
            x[i] = lo[i]
            free[nf] = i
            nf += 1
    if nf > 0:
        rhs = np.empty(n)  # −(q + P_FB x_B), the fixed variables' share moved to the right
        for i in range(n):
            acc = q[i]
            for j in range(n):
                if upper[j] or lower[j]:
                    acc += P[i, j] * x[j]
            rhs[i] = -acc
        sol = _solve_free(P, rhs, free[:nf])
        for a in range(nf):
            x[free[a]] = sol[a]
    scale, pmax, qmax = _scales(P, q, lo, hi)
    xtol = 1e-9 * scale
    for i in range(n):
        if x[i] < lo[i] - xtol or x[i] > hi[i] + xtol:
            return False
        x[i] = min(max(x[i], lo[i]), hi[i])
    gtol = 1e-8 * (pmax * scale + qmax + 1e-300)
    for i in range(n):
        g = q[i]
        for j in range(n):
            g += P[i, j] * x[j]
        if upper[i]:
            if g > gtol:
                return False
        elif lower[i]:
            if g < -gtol:
                return False
        elif abs(g) > gtol:
            return False
    return True


def solve_box_qp(P: Array, q: Array, lo: Array, hi: Array, scale: float, x0: Array) -> tuple[Array, str, int]:
    """clarabel on the problem scaled by `scale` (the variables' magnitude), polished to the exact
    active-set solution; if clarabel fails, the active-set routine alone from x0. Returns (x, status,
    iterations): status is clarabel's ('Solved', 'AlmostSolved') or 'fallback (<clarabel status>)'
    ('fallback-unconverged (…)' if the active-set routine did not converge either)."""
    s = scale
    xu, guess, status, iters = _clarabel_solve(P * (s * s), q * s, lo / s, hi / s)
    if xu is not None and guess is not None:
        x = clip(xu * s, lo, hi)
        xp = _polish(P, q, lo, hi, guess[0], guess[1])
        if xp is None:  # wrong guess (degenerate bound): let the active-set routine finish
            xp, it2, _ = active_set_box_qp(P, q, lo, hi, x0=x, max_iter=50)
            iters += it2
        f = _objective(P, q, x)
        if _objective(P, q, xp) <= f + 1e-12 * (abs(f) + 1.0):
            x = xp
        return x, status, iters
    x, it2, converged = active_set_box_qp(P, q, lo, hi, x0=x0)
    tag = "fallback" if converged else "fallback-unconverged"
    return x, f"{tag} ({status})", iters + it2
