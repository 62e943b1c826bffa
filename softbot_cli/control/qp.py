"""Inverse kinematics by quadratic programming (paper §III-C, docs/design.md §10; as SoftRobots.Inverse).

At each control step the controller's model is linearised at its current equilibrium: effector
positions y (m,), actuator pressures λ (n,) in kPa, the effector–actuator compliance
W_ea = H_e K_r⁻¹ H_aᵀ (m×n, mm/kPa) and the actuator–actuator compliance W_aa = H_a K_r⁻¹ H_aᵀ
(n×n). With the free position y_free = y − W_ea λ (where the effector would be with no pressure,
to first order) the new total pressures λ' solve

    minimise    ½ ‖y_free + W_ea λ' − y_u‖² + ½ ε' λ'ᵀ W_aa λ'
    subject to  max(p_min, λ − Δ) ≤ λ' ≤ min(p_max, λ + Δ)

i.e. the box QP ½ λ'ᵀ P λ' + qᵀ λ' with

    P = W_eaᵀ W_ea + ε' W_aa,     q = W_eaᵀ (y_free − y_u).

Optional damping (`QPSettings.damping` = ρ, default 0: the formulation above exactly) adds
½ ρ' ‖λ' − λ‖² to the objective, ρ' = ρ ‖W_eaᵀ W_ea‖ (same norm as ε'): P += ρ' I, q −= ρ' λ.
It vanishes at a fixed point λ' = λ, so it does not move where a held target's pressures settle;
it only shortens each step's move along directions the tip barely sees. Needed for two modules
with a tip target (next paragraph): there the undamped QP jumps, each step, to the least-energy
point of the *current* linearisation's null space; the null space curves, the jump overshoots,
and the pressures settle into a period-2 cycle at the rate limit (measured on the two-module
controller model, target held at [31, 23.5, 110] mm: pressures alternating by 14–40 kPa per pair
for 12 steps, tip error 1.6 mm; with ρ = 1e-3 they converge, tip error 0.43 mm).

Regularisation weight (SoftRobots.Inverse `computeEnergyWeight`):

    ε' = ε ‖W_eaᵀ W_ea‖ / ‖W_aa‖        (ε' = 0 when ‖W_aa‖ ≈ 0)

with the Frobenius norm by default (`QPSettings.epsilon_norm`). SoftRobots.Inverse itself uses
the uniform norm (max absolute row sum, `"inf"`); for these symmetric n×n matrices the norms differ
by at most a factor √n, the same order at which ε is tuned, so the choice only rescales ε.
The term ½ ε' λ'ᵀ W_aa λ' is the deformation energy the actuators put into the model
(½ λᵀ H_a K⁻¹ H_aᵀ λ): among pressure sets that reach the target equally well it picks the one
that deforms the robot least.

Under-determined case. With two modules and a 3D tip target (n = 6 > m = 3) W_eaᵀW_ea has a
3-dimensional null space: infinitely many pressure sets reach the same tip. The regularisation is
then what chooses the solution — the least-energy one, which for antagonistic pairs means no
pair works against another and the two modules share the bend as their compliances dictate. With
ε = 0 the QP is only positive semi-definite and its solution is not unique (the solver returns
one of them). Callers that want the middle of the robot controlled too stack the middle tracker
under the tip (m = 6); nothing here depends on m.

Bounds. Δ = `dp_max_kpa` is the largest pressure change per control step. The hard pressure
range wins over the rate limit: if λ lies more than Δ outside [p_min, p_max] (only possible when
the caller passes such a λ) the box collapses onto the nearest pressure bound.

Solver. clarabel (interior point) on the QP with the variable scaled to u = λ'/p_max, the box
written as 2n NonnegativeConeT rows (A = [I; −I], b = [hi; −lo]); its answer is then polished by
the active-set routine below (fix the binding bounds, solve the free variables exactly), which
makes bound activity unambiguous and a reachable target hit to round-off. If clarabel does not
report Solved/AlmostSolved (or raises) the same box QP is solved by the active-set routine alone
(projected Newton with a projected-gradient safeguard) and `status` says so.

Flags. A bound is *binding* when the solution sits on it and the objective gradient g = Pλ' + q
pushes outward (positive multiplier). `saturated`: a p_min/p_max bound binds. `rate_limited`: a
rate bound binds. `unreachable`: the least-squares residual min ‖y_free + W_ea λ' − y_u‖ over the
pressure bounds alone (no rate limit — where the robot could get to in a few steps — and no
regularisation, which trades residual for energy) exceeds `unreachable_tol_mm`; the residual
itself is `bounded_residual_mm` (that problem, a diagnostic, is solved by the active-set routine
alone, warm-started at the step's answer; where the step's own residual is within the tolerance
it is that residual, an upper bound, as the step's pressures lie in the pressure box). Both are
judged on the linearised model at the current state, the only model the controller has.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy import sparse

from softbot_cli.config import check

Array = NDArray[np.float64]

#: Upper end of the regulator range (docs/design.md §13: 0–400 kPa); no setting may exceed it.
REGULATOR_MAX_KPA = 400.0
#: The smallest pressure change a regulator command can make: 12-bit over the regulator range.
REGULATOR_STEP_KPA = REGULATOR_MAX_KPA / 4095
#: Upper bound of the relative weights epsilon and damping (both are scaled by ‖W_eaᵀW_ea‖).
MAX_WEIGHT = 1e3
#: Relative ridge of the reachability test's least-squares problem (its minimiser unique for n > m).
REACH_RIDGE = 1e-9


@dataclass(frozen=True)
class QPSettings:
    """Bounds and weights of the inverse QP. Pressures in kPa, lengths in mm.

    dp_max_kpa: largest change of a pair's pressure in one control step (0.1 s). The design leaves it open;
      40 kPa per step (400 kPa/s) is chosen because (i) the protocol trajectories need far less —
      a pair swinging ±100 kPa once per 10 s lap (C40, 100 steps) changes by ≈ 6 kPa per step, and
      Exp 3's 20 s laps are no faster — so the limit never slows scored tracking; (ii) it spreads a
      target jump (an Exp 1 point change, the lead-in start) over a few steps, so each QP stays
      near the linearisation point its W_ea was computed at and the regulator (τ = 0.15 s) is
      not driven by full-range steps; 0 → 250 kPa still takes only 7 steps (0.7 s) of a 2 s hold.
    unreachable_tol_mm: predicted residual (pressure bounds only) above which a target is flagged
      unreachable. 0.5 mm = twice the tracker noise σ (0.25 mm) and well below the paper's
      closed-loop errors (≈ 1 mm), so flagged targets are ones the model truly cannot reach.
    epsilon_norm: matrix norm in ε' = ε‖W_eaᵀW_ea‖/‖W_aa‖: "fro" (Frobenius, default), "2"
      (spectral) or "inf" (max absolute row sum, as SoftRobots.Inverse).
    damping: ρ of the step damping ½ρ'‖λ' − λ‖², ρ' = ρ‖W_eaᵀW_ea‖ (0: none, the paper's QP; see
      the module docstring for why two modules need it).
    """

    p_min_kpa: float = 0.0
    p_max_kpa: float = 250.0
    dp_max_kpa: float = 40.0
    epsilon: float = 1e-3
    epsilon_norm: Literal["fro", "2", "inf"] = "fro"
    unreachable_tol_mm: float = 0.5
    damping: float = 0.0

    def __post_init__(self) -> None:
        for name in ("p_min_kpa", "p_max_kpa", "dp_max_kpa", "epsilon", "unreachable_tol_mm", "damping"):
            v = getattr(self, name)
            check(math.isfinite(v), name, f"must be a finite number, got {v!r}")
        check(
            self.p_min_kpa >= 0.0,
            "p_min_kpa",
            f"must be >= 0 kPa (the chambers are not evacuated), got {self.p_min_kpa}",
        )
        check(
            self.p_max_kpa <= REGULATOR_MAX_KPA,
            "p_max_kpa",
            f"must be <= {REGULATOR_MAX_KPA:g} kPa (regulator range), got {self.p_max_kpa}",
        )
        check(
            self.p_max_kpa > self.p_min_kpa,
            "p_max_kpa",
            f"must exceed p_min_kpa ({self.p_min_kpa}), got {self.p_max_kpa}",
        )
        check(
            REGULATOR_STEP_KPA <= self.dp_max_kpa <= REGULATOR_MAX_KPA,
            "dp_max_kpa",
            f"must be between the regulator's resolution ({REGULATOR_STEP_KPA:.3g} kPa) and its range "
            f"({REGULATOR_MAX_KPA:g} kPa) per step, got {self.dp_max_kpa}",
        )
        check(0.0 <= self.epsilon <= MAX_WEIGHT, "epsilon", f"must be between 0 and {MAX_WEIGHT:g}, got {self.epsilon}")
        check(
            0.0 < self.unreachable_tol_mm <= 1000.0,
            "unreachable_tol_mm",
            f"must be > 0 and <= 1000 mm, got {self.unreachable_tol_mm}",
        )
        check(0.0 <= self.damping <= MAX_WEIGHT, "damping", f"must be between 0 and {MAX_WEIGHT:g}, got {self.damping}")


@dataclass(frozen=True)
class QPResult:
    """Solution of one inverse step.

    pressures (n,) kPa; predicted (m,) = y_free + W_ea λ' mm; residual_mm = ‖predicted − y_u‖;
    bounded_residual_mm: the same residual for the pressure-bounded problem without rate limit;
    active: per actuator 'min' | 'max' | 'rate' | '' — the binding bound, if any;
    status: clarabel's status ('Solved', 'AlmostSolved') or 'fallback (<clarabel status>)';
    epsilon_eff: ε' actually used; iterations: solver iterations; solve_time_s: wall time.
    """

    pressures: Array
    status: str
    predicted: Array
    residual_mm: float
    saturated: bool
    rate_limited: bool
    unreachable: bool
    active: tuple[str, ...]
    bounded_residual_mm: float
    epsilon_eff: float
    iterations: int
    solve_time_s: float

    @property
    def ok(self) -> bool:
        """True when clarabel solved the QP (no fallback was needed)."""
        return self.status in ("Solved", "AlmostSolved")


# --------------------------------------------------------------------------------------------
# problem assembly
# --------------------------------------------------------------------------------------------


def _norm(a: Array, kind: str) -> float:
    if kind == "fro":
        return float(np.linalg.norm(a, "fro"))
    if kind == "2":
        return float(np.linalg.norm(a, 2))
    return float(np.abs(a).sum(axis=1).max())


def scaled_epsilon(W_ea: Array, W_aa: Array, epsilon: float, norm: str = "fro") -> float:
    """ε' = ε ‖W_eaᵀ W_ea‖ / ‖W_aa‖ (0 if ‖W_aa‖ < 1e-14 or ε = 0)."""
    if epsilon == 0.0:
        return 0.0
    nw = _norm(W_aa, norm)
    if nw < 1e-14:
        return 0.0
    return float(epsilon * _norm(W_ea.T @ W_ea, norm) / nw)


def pressure_box(lam: Array, settings: QPSettings) -> tuple[Array, Array, tuple[str, ...], tuple[str, ...]]:
    """Box [lo, hi] = [max(p_min, λ−Δ), min(p_max, λ+Δ)], collapsed onto the pressure range.

    Also returns, per actuator, which limit each side of the box is: 'rate' (λ ∓ Δ is the tighter
    one), 'min' or 'max' (a pressure bound; ties count as pressure bound, and a box collapsed
    because λ lies more than Δ outside [p_min, p_max] is the pressure bound it collapsed onto).
    """
    p_min, p_max, dp = settings.p_min_kpa, settings.p_max_kpa, settings.dp_max_kpa
    down = lam - dp
    up = lam + dp
    lo = np.minimum(np.maximum(p_min, down), p_max)
    hi = np.maximum(np.minimum(p_max, up), p_min)
    lo_kind = tuple("max" if d >= p_max else "rate" if d > p_min else "min" for d in down)
    hi_kind = tuple("min" if u <= p_min else "rate" if u < p_max else "max" for u in up)
    return lo, hi, lo_kind, hi_kind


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


def _clip(x: Array, lo: Array, hi: Array) -> Array:
    return np.minimum(np.maximum(x, lo), hi)


def _binding(P: Array, q: Array, x: Array, lo: Array, hi: Array) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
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
    x = _clip(np.zeros(len(q)) if x0 is None else np.asarray(x0, dtype=np.float64), lo, hi)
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


def _solve_box(P: Array, q: Array, lo: Array, hi: Array, pscale: float, x0: Array) -> tuple[Array, str, int]:
    """clarabel on the scaled problem, polished to the exact active-set solution; if clarabel
    fails, the active-set routine alone. Returns (x, status, iterations)."""
    s = pscale
    xu, guess, status, iters = _clarabel_solve(P * (s * s), q * s, lo / s, hi / s)
    if xu is not None and guess is not None:
        x = _clip(xu * s, lo, hi)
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


# --------------------------------------------------------------------------------------------
# public entry point
# --------------------------------------------------------------------------------------------


def _reach_residual(W_ea: Array, WtW: Array, offset: Array, x: Array, settings: QPSettings) -> tuple[float, int]:
    """The smallest predicted residual ‖offset + W_ea λ'‖ over the pressure bounds (rate limit,
    damping and regularisation ignored), from the step's answer x, and the active-set iterations
    it took.

    A diagnostic, not the step: the regularisation trades residual for energy, and near the
    pressure range's edge that trade alone can exceed the tolerance (0.55 mm measured at an Exp 1
    point reached to 0.1 mm), so the least-squares problem itself decides reachability. A ridge of
    1e-9 ‖W_eaᵀW_ea‖ makes its minimiser unique when n > m; it moves the residual by round-off.
    """
    n = len(x)
    lo, hi = np.full(n, settings.p_min_kpa), np.full(n, settings.p_max_kpa)
    P = WtW + (REACH_RIDGE * _norm(WtW, settings.epsilon_norm)) * np.eye(n)
    xb, iters, _ = active_set_box_qp(P, W_ea.T @ offset, lo, hi, x0=_clip(x, lo, hi), max_iter=50)
    return float(np.linalg.norm(offset + W_ea @ xb)), iters


def solve_pressures(
    y: Array, W_ea: Array, W_aa: Array, lam: Array, y_u: Array, settings: QPSettings = QPSettings()
) -> QPResult:
    """One inverse-kinematics step: the pressures λ' (kPa) that bring the effectors to y_u.

    y (m,) current effector positions [mm]; W_ea (m, n) [mm/kPa]; W_aa (n, n) regularisation
    metric (symmetric PSD, any consistent units: ε' makes the weight dimensionless); lam (n,)
    current pressures [kPa]; y_u (m,) target [mm]. See the module docstring for the QP.
    """
    t0 = time.perf_counter()
    y = np.asarray(y, dtype=float)
    W_ea = np.asarray(W_ea, dtype=float)
    W_aa = np.asarray(W_aa, dtype=float)
    lam = np.asarray(lam, dtype=float)
    y_u = np.asarray(y_u, dtype=float)
    if W_ea.ndim != 2:
        raise ValueError(f"W_ea must be 2-D (m, n), got shape {W_ea.shape}")
    m, n = W_ea.shape
    if y.shape != (m,) or y_u.shape != (m,):
        raise ValueError(f"y and y_u must have shape ({m},), got {y.shape} and {y_u.shape}")
    if lam.shape != (n,) or W_aa.shape != (n, n):
        raise ValueError(f"lam must be ({n},) and W_aa ({n}, {n}), got {lam.shape} and {W_aa.shape}")
    if not math.isfinite(float(y.sum() + W_ea.sum() + W_aa.sum() + lam.sum() + y_u.sum())):
        for name, a in (("y", y), ("W_ea", W_ea), ("W_aa", W_aa), ("lam", lam), ("y_u", y_u)):
            if not np.all(np.isfinite(a)):  # (a finite sum rules all of them out at once)
                raise ValueError(f"{name} contains non-finite values")

    W_aa = 0.5 * (W_aa + W_aa.T)
    y_free = y - W_ea @ lam
    eps = scaled_epsilon(W_ea, W_aa, settings.epsilon, settings.epsilon_norm)
    WtW = W_ea.T @ W_ea
    P0 = WtW + eps * W_aa
    P0 = 0.5 * (P0 + P0.T)
    offset = y_free - y_u
    q0 = W_ea.T @ offset
    rho = settings.damping * _norm(WtW, settings.epsilon_norm)
    P, q = (P0 + rho * np.eye(n), q0 - rho * lam) if rho > 0.0 else (P0, q0)
    pscale = max(settings.p_max_kpa, 1.0)

    lo, hi, lo_kind, hi_kind = pressure_box(lam, settings)
    x, status, iters = _solve_box(P, q, lo, hi, pscale, x0=_clip(lam, lo, hi))

    at_lo, at_hi = _binding(P, q, x, lo, hi)
    active = tuple(lo_kind[i] if at_lo[i] else hi_kind[i] if at_hi[i] else "" for i in range(n))
    saturated = any(a in ("min", "max") for a in active)
    rate_limited = "rate" in active

    predicted = y_free + W_ea @ x
    residual = float(np.linalg.norm(predicted - y_u))
    if residual > settings.unreachable_tol_mm and (rate_limited or rho > 0.0 or eps > 0.0):
        bounded_residual, it_b = _reach_residual(W_ea, WtW, offset, x, settings)
        iters += it_b
    else:  # x solves the least-squares problem, or (in the pressure box) is within the tolerance
        bounded_residual = residual
    return QPResult(
        pressures=x,
        status=status,
        predicted=predicted,
        residual_mm=residual,
        saturated=saturated,
        rate_limited=rate_limited,
        unreachable=bounded_residual > settings.unreachable_tol_mm,
        active=active,
        bounded_residual_mm=bounded_residual,
        epsilon_eff=eps,
        iterations=iters,
        solve_time_s=time.perf_counter() - t0,
    )
