"""Static Newton with backtracking line search, shared by the full model (unknowns x) and the
reduced model (unknowns q).

The caller supplies `evaluate(state) -> (r, T)` with r = −Σ g (the force imbalance on the unknowns)
and T its tangent ∂g/∂u, `step(T, r) -> d` (a linear solve) and `retract(state, d) -> state`.
Converged when ‖r‖₂ ≤ tol; a line-search step is accepted when ‖r‖ decreases by the Armijo factor
(1 − 1e-4 α), halving α down to 1/64. Non-convergence is reported (ConvergenceError), never hidden.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np

from softbot_cli.errors import ConvergenceError


@dataclass
class NewtonResult:
    state: Any
    iterations: int
    residual: float
    converged: bool
    history: list[float] = field(default_factory=list)
    tangent: Any = None  # tangent at the returned state (valid for reuse)
    tangents: int = 0  # tangent evaluations (factorisations) made by the solver


def _result(
    state: Any,
    history: list[float],
    T: Any,
    tangents: int,
    tol: float,
    raise_on_failure: bool,
    answered: bool = False,
) -> NewtonResult:
    """The NewtonResult of an iteration whose residual norms are `history`; ConvergenceError when
    it ended above `tol` (and did not pass an answer-based test: `answered`) and the caller asked
    for that."""
    converged = answered or history[-1] <= tol
    if not converged and raise_on_failure:
        raise ConvergenceError(
            f"Newton did not converge: residual {history[-1]:.3e} > tolerance {tol:.3e} "
            f"after {len(history) - 1} iterations"
        )
    return NewtonResult(state, len(history) - 1, history[-1], converged, history, T, tangents)


def newton(
    state: Any,
    evaluate: Callable[[Any], tuple[np.ndarray, Any]],
    step: Callable[[Any, np.ndarray], np.ndarray],
    retract: Callable[[Any, np.ndarray], Any],
    tol: float,
    max_iterations: int = 60,
    raise_on_failure: bool = True,
) -> NewtonResult:
    r, T = evaluate(state)
    history = [float(np.linalg.norm(r))]
    for it in range(max_iterations):
        rn = history[-1]
        if rn <= tol:
            return NewtonResult(state, it, rn, True, history, T)
        d = step(T, r)
        alpha, accepted, fallback = 1.0, None, None
        while alpha >= 1.0 / 64:
            trial = retract(state, alpha * d)
            try:
                r_t, T_t = evaluate(trial)
            except ConvergenceError:  # e.g. an inverted element: shorten the step
                alpha *= 0.5
                continue
            n_t = float(np.linalg.norm(r_t))
            if np.isfinite(n_t) and n_t <= (1.0 - 1e-4 * alpha) * rn:
                accepted = (trial, r_t, T_t, n_t)
                break
            if np.isfinite(n_t):
                fallback = (trial, r_t, T_t, n_t)  # the shortest finite trial so far
            alpha *= 0.5
        if accepted is None:  # no decrease along d: take the shortest finite trial, keep counting
            if fallback is None:
                break
            accepted = fallback
        state, r, T, n_new = accepted
        history.append(n_new)
    return _result(state, history, T, 0, tol, raise_on_failure)


def modified_newton(
    state: Any,
    residual: Callable[[Any], np.ndarray],
    tangent: Callable[[Any], Any],
    step: Callable[[Any, np.ndarray], np.ndarray],
    retract: Callable[[Any, np.ndarray], Any],
    tol: float,
    max_iterations: int = 60,
    raise_on_failure: bool = True,
    tangent0: Any = None,
    refresh_ratio: float = 0.25,
    secant: Callable[[Any, np.ndarray, np.ndarray, np.ndarray], Any] | None = None,
    tangent_cost: float | None = None,
    eager_tangent: bool = False,
    eager_margin: float = 0.3,
    r0: np.ndarray | None = None,
) -> NewtonResult:
    """Newton with tangent (factorisation) reuse: `residual(state) -> r` is cheap, `tangent(state)`
    (the exact tangent, or its factorisation, at a state) is the expensive part and is refreshed
    only when needed. `tangent0` is a tangent valid near the start (e.g. of the previous solve).

    Refresh rule: a step taken with a reused tangent is accepted when the full step decreases ‖r‖
    (Armijo); if its contraction ‖r_new‖/‖r‖ exceeds `refresh_ratio` the tangent is refreshed at
    the new state (so a slow linear phase never lasts). A reused tangent whose step does not
    decrease ‖r‖ is refreshed at the current state and the step retried. With a fresh tangent the
    iteration is plain Newton with the backtracking line search of `newton`.
    With `tangent_cost` (a tangent evaluation's cost in residual evaluations) the refresh is
    instead decided by cost: refresh when the steps still needed at the observed contraction,
    log(tol/‖r‖)/log(ratio), exceed tangent_cost + 1.
    `eager_tangent`: when the last contraction, repeated, predicts the next step to land below
    `eager_margin`·tol, evaluate the tangent at the trial together with its residual (for a caller
    that needs the tangent at the solution anyway and whose `tangent(state)` also caches the
    residual there); if the step does not converge, that fresh tangent is used. The margin keeps
    a step predicted to land just at tol (a coin flip) on a residual evaluation: a tangent at a
    state that then needs one more step is wasted.
    `secant(T, d, r_old, r_new) -> T'` (optional) updates a reused tangent after each accepted step
    d (a Broyden update: T' d = T d + r_old − r_new, for cheap dense tangents), which turns the
    linear phase of modified Newton superlinear without new tangent evaluations.
    `r0` is the residual at `state` if the caller has it.
    The result's `tangent` is the last tangent used (not necessarily at the returned state)."""

    def want_refresh(n_new: float, n_old: float) -> bool:
        if n_new <= tol:
            return False
        ratio = n_new / n_old
        if tangent_cost is None:
            return ratio > refresh_ratio
        if ratio >= 1.0:
            return True
        return np.log(tol / n_new) / np.log(max(ratio, 1e-12)) > tangent_cost + 1.0

    def eager() -> bool:  # the next step predicted to converge, with the caller wanting its tangent
        return eager_tangent and len(history) >= 2 and history[-1] ** 2 / history[-2] <= eager_margin * tol

    r = residual(state) if r0 is None else r0
    history = [float(np.linalg.norm(r))]
    T, fresh = (tangent0, False) if tangent0 is not None else (tangent(state), True)
    refreshes = 0 if tangent0 is not None else 1
    it = 0
    while it < max_iterations:
        rn = history[-1]
        if rn <= tol:
            break
        d = step(T, r)
        if not fresh:
            trial = retract(state, d)
            T_trial = None
            try:
                if eager():
                    T_trial = tangent(trial)
                    refreshes += 1
                r_t = residual(trial)
                n_t = float(np.linalg.norm(r_t))
            except ConvergenceError:
                n_t = np.inf
            if np.isfinite(n_t) and n_t <= (1.0 - 1e-4) * rn:
                if T_trial is not None:
                    T, fresh = T_trial, True
                elif secant is not None:
                    T = secant(T, d, r, r_t)
                state, r = trial, r_t
                history.append(n_t)
                it += 1
                if T_trial is None and want_refresh(n_t, rn):
                    T, fresh = tangent(state), True
                    refreshes += 1
                continue
            T, fresh = tangent(state), True  # stale tangent failed: refresh here and retry
            refreshes += 1
            continue
        alpha, accepted, fallback = 1.0, None, None
        T_full = None  # the eager tangent at the full step's trial
        while alpha >= 1.0 / 64:
            trial = retract(state, alpha * d)
            try:
                if alpha == 1.0 and eager():
                    T_full = tangent(trial)
                    refreshes += 1
                r_t = residual(trial)
            except ConvergenceError:
                alpha *= 0.5
                continue
            n_t = float(np.linalg.norm(r_t))
            if np.isfinite(n_t) and n_t <= (1.0 - 1e-4 * alpha) * rn:
                accepted = (trial, r_t, n_t, alpha)
                break
            if np.isfinite(n_t):
                fallback = (trial, r_t, n_t, alpha)
            alpha *= 0.5
        if accepted is None:
            if fallback is None:
                break
            accepted = fallback
        if secant is not None:
            T = secant(T, accepted[3] * d, r, accepted[1])
        state, r, n_new, alpha = accepted
        history.append(n_new)
        it += 1
        if T_full is not None and alpha == 1.0:
            T, fresh = T_full, True
        elif want_refresh(n_new, rn):
            T, fresh = tangent(state), True
            refreshes += 1
        else:
            fresh = False
    return _result(state, history, T, refreshes, tol, raise_on_failure)


def anderson_newton(
    state: Any,
    residual: Callable[[Any], np.ndarray],
    tangent: Callable[[Any], Any],
    step: Callable[[Any, np.ndarray], np.ndarray],
    retract: Callable[[Any, np.ndarray], Any],
    tol: float,
    max_iterations: int = 60,
    raise_on_failure: bool = True,
    tangent0: Any = None,
    r0: np.ndarray | None = None,
    memory: int = 5,
    stall: float = 0.8,
    mixer: AndersonMixer | None = None,
    answer: Callable[[np.ndarray], bool] | None = None,
    coarse: Callable[[Any, np.ndarray], tuple[Any, np.ndarray, np.ndarray]] | None = None,
    settle: Callable[[np.ndarray], bool] | None = None,
) -> NewtonResult:
    """Newton for the minimum of an energy (r = −∇E: a conservative system, symmetric tangent)
    with one tangent factorisation reused for as long as it pays, for large sparse tangents.

    - Steps with the tangent T at hand (`tangent0`, e.g. of an earlier solve, or the last one made
      here) are Anderson-accelerated (AndersonMixer, `memory` steps): d = T⁻¹ r corrected by the
      secant information of the last steps, residuals and solves only, no new tangent.
    - Every step is taken along a residual-only line search on the energy (`energy_search`): the
      directional derivative −r·s of E along the step, from residuals the iteration computes anyway,
      cuts an overshooting step (the Neo-Hookean chamber walls overshoot by ≈ 2×) at the secant root
      instead of accepting only decreases of ‖r‖ (which halves good steps into a crawl).
    - The tangent is refreshed at the current state only when a step with it fails or the
      iteration stops contracting: the Newton decrement √(r·T⁻¹r) (the error in the energy norm)
      falls by less than the factor `stall` in a step. Not ‖r‖: it is dominated by the stiff, nearly
      incompressible modes and rises on good steps (measured: a start 0.03 mm from the solution
      has ‖r‖ 0.7, and an exact Newton step from there takes ‖r‖ from 1.1e-3 to 1.3e-3 on its way
      to 2e-9). Refreshing earlier, whenever the contraction predicted more steps than a tangent
      costs, measured dearer on the virtual rig (two modules, coarse, CPU per solve: 435 ms against
      378 ms): after a refresh the iteration is not quadratic for long either.
    Converged when ‖r‖₂ ≤ tol (the same test as `newton`), or, with `answer`, as soon as
    `answer(increment)` accepts the increment a step took (an answer-based test on the remaining
    error, e.g. AnswerTest); with `settle`, ‖r‖ ≤ tol is not enough: the iteration goes on
    until the increment of its last step passes `settle(increment)` too (an answer-based guard: a
    small ‖r‖ can leave a soft mode off); `r0` is the residual at `state` if the caller has it.
    `coarse(state, r) -> (state, r, increment)` (optional) corrects the state after every step.
    The result's `tangent` is the last tangent used, `tangents` the ones made here."""

    def evaluate(inc: np.ndarray):
        trial = retract(state, inc)
        return trial, residual(trial)

    def want_refresh(dd: float, dd_prev: float) -> bool:
        """The iteration with this T stopped contracting: the Newton decrement √(r·T⁻¹r) fell by
        less than `stall` in one step (or T⁻¹ is no descent direction any more)."""
        return dd <= 0.0 or dd >= (stall * stall) * dd_prev

    r = residual(state) if r0 is None else r0
    history = [float(np.linalg.norm(r))]
    T, fresh = (tangent0, False) if tangent0 is not None else (tangent(state), True)
    refreshes = 0 if tangent0 is not None else 1
    if mixer is None:
        mixer = AndersonMixer(memory)
    mixer.restart(T)
    dd_prev: float | None = None  # r·T⁻¹r of the last step taken with this T
    it = 0
    answered = False
    settled = settle is None  # the last step's increment passed `settle` (or no such test)
    while it < max_iterations and (history[-1] > tol or not settled) and not answered:
        rn = history[-1]
        d = step(T, r)
        dd = float(d @ r)
        if not fresh and dd_prev is not None and want_refresh(dd, dd_prev):
            T, fresh = tangent(state), True
            refreshes += 1
            mixer.restart(T)
            d = step(T, r)
            dd = float(d @ r)
        s = mixer.propose(d)
        got = energy_search(evaluate, s, r, rn) if float(s @ r) > 0.0 or not mixer.depth else None
        if got is None and mixer.depth:  # the accelerated step failed: the plain one
            mixer.reset()
            s = mixer.propose(d)
            got = energy_search(evaluate, s, r, rn)
        if got is None:
            if fresh:  # not even a fresh tangent's step decreases anything
                break
            T, fresh = tangent(state), True
            refreshes += 1
            mixer.restart(T)
            dd_prev = None
            continue
        state, r, n_new, alpha = got
        inc = alpha * s
        if coarse is not None:
            state, r, extra = coarse(state, r)
            n_new, inc = float(np.linalg.norm(r)), inc + extra
        mixer.accept(inc)
        history.append(n_new)
        it += 1
        fresh, dd_prev = False, dd
        answered = answer is not None and answer(inc)
        settled = settle is None or settle(inc)
    return _result(state, history, T, refreshes, tol, raise_on_failure, answered)


def energy_search(
    evaluate: Callable[[np.ndarray], tuple[Any, np.ndarray]],
    direction: np.ndarray,
    r0: np.ndarray,
    n0: float,
    max_trials: int = 8,
):
    """Line search along `direction` for r = −∇E, residuals only: `evaluate(inc) -> (state, r)`
    (ConvergenceError for an inadmissible state, e.g. an inverted element). With σ(α) = r(α)·dir
    (−dE/dα, σ(0) > 0 for a descent direction) a length α is accepted when ‖r‖ decreased (Armijo)
    or σ(α) ≥ −σ(0)/2 — still descending, or past the minimum by less than the quadratic model's
    factor 2, so E decreased. Otherwise the root of σ is bracketed and cut by regula falsi (an
    overshoot of 2× is cut to α ≈ ½ at once), inadmissible trials by halving. Returns
    (state, r, ‖r‖, α) or None after `max_trials` evaluations or α < 1/64."""
    s0 = float(direction @ r0)
    lo, s_lo, alpha = 0.0, s0, 1.0
    for _ in range(max_trials):
        if alpha < 1.0 / 64:
            return None
        try:
            trial, r = evaluate(alpha * direction)
        except ConvergenceError:
            alpha = lo + 0.5 * (alpha - lo)
            continue
        n = float(np.linalg.norm(r))
        if not np.isfinite(n):
            alpha = lo + 0.5 * (alpha - lo)
            continue
        if n <= (1.0 - 1e-4 * alpha) * n0:
            return trial, r, n, alpha
        s = float(direction @ r)
        if s0 <= 0.0:  # not a descent direction of E: only ‖r‖ can decide
            alpha *= 0.5
            continue
        if s >= -0.5 * s0:
            return trial, r, n, alpha
        if s_lo > 0.0:  # regula falsi on σ between (lo, σ_lo > 0) and (α, σ < 0), kept off the ends
            t = float(np.clip(s_lo / (s_lo - s), 0.1, 0.9))
            alpha = lo + t * (alpha - lo)
    return None


class SubspaceStart:
    """Galerkin correction of a warm start on the sequence's own global basis (a two-level start:
    a coarse space recycled from step to step, no factorisation, no assembly).

    The basis V: the differences of the last `depth` + 1 solutions (`remember`, newest first), the
    remainders (solution − corrected start) of the last `recycle` solves — what the correction
    missed before, which changes little from one step to the next — and the caller's extra
    directions (the step T⁻¹r of the tangent at hand), orthonormalised. From the start x, `steps`
    Newton steps restricted to x + V a: (VᵀKV) a = Vᵀr, with the columns KV by finite differences
    of residuals (one residual per column, a displacement of `fd` mm) at the first step and every
    `refresh` steps after it, each step cut by the energy line search. Why: along a closed-loop
    pressure path the extrapolated start is 0.1-1.5 mm from the solution at the tip on the virtual
    rig (`medium`), an error in the body's bending that the recent solutions nearly span and that
    a factorisation of the previous step resolves poorly (its first step must be cut to α ≈ 0.3);
    corrected, the start is 0.002-0.1 mm off. Measured (docs/performance.md §9.2): 3.8 Newton
    iterations per solve instead of 9.7 at the same tolerance, and 1.0 factorisations instead
    of 2.0, for about 30 residual evaluations (1.8 ms each on `medium`)."""

    def __init__(self, depth: int = 6, steps: int = 6, fd: float = 1e-4, recycle: int = 3, refresh: int = 3) -> None:
        self.depth, self.steps, self.fd, self.recycle, self.refresh = depth, steps, fd, recycle, refresh
        self.solutions: list[np.ndarray] = []  # the last solutions (vectors of unknowns), newest first
        self.remainders: list[np.ndarray] = []  # solution − corrected start of the last solves
        self._V: np.ndarray | None = None  # the last correction's basis and reduced tangent (chord)
        self._A: np.ndarray | None = None

    def reset(self) -> None:
        self.solutions, self.remainders = [], []
        self._V = self._A = None

    def remember(self, u: np.ndarray, start: np.ndarray | None = None) -> None:
        """A solution u (and the corrected start its solve began at, for the remainders)."""
        self.solutions = [np.array(u, float)] + self.solutions[: self.depth]
        if start is not None and self.recycle:
            self.remainders = [np.asarray(u, float) - start] + self.remainders[: self.recycle - 1]

    def basis(self, extra: list[np.ndarray]) -> np.ndarray | None:
        """V (orthonormal columns), or None before two solutions are known."""
        h = self.solutions
        if len(h) < 2:
            return None
        cols = [u - h[0] for u in h[1:]] + [e for e in self.remainders if np.any(e)] + list(extra)
        Q, R = np.linalg.qr(np.stack(cols, axis=1))
        diag = np.abs(np.diag(R))
        return Q[:, diag > 1e-10 * diag.max()]

    def correct(
        self,
        state: Any,
        r: np.ndarray,
        evaluate: Callable[[Any, np.ndarray], tuple[Any, np.ndarray]],
        extra: list[np.ndarray] = [],  # noqa: B006 (never mutated)
    ) -> tuple[Any, np.ndarray]:
        """The corrected (state, r); `evaluate(state, increment) -> (state', r')` (ConvergenceError
        for an inadmissible state). Unchanged when the basis is not known yet or a step fails."""
        V = self.basis(extra)
        self._V = self._A = None
        if V is None:
            return state, r
        A: np.ndarray | None = None
        for k in range(self.steps):
            if A is None or k % self.refresh == 0:  # VᵀKV by finite differences at this state
                h = self.fd / max(float(np.abs(V).max()), 1e-300)
                KV = np.empty_like(V)
                try:
                    for j in range(V.shape[1]):
                        KV[:, j] = (r - evaluate(state, h * V[:, j])[1]) / h
                except ConvergenceError:
                    break
                A = V.T @ KV
                A = 0.5 * (A + A.T)
            try:
                a = np.linalg.solve(A, V.T @ r)
            except np.linalg.LinAlgError:
                break
            got = energy_search(partial(evaluate, state), V @ a, r, float(np.linalg.norm(r)))
            if got is None:
                break
            state, r = got[0], got[1]
        self._V, self._A = V, A
        return state, r

    def chord(self, state: Any, r: np.ndarray, evaluate: Callable[[Any, np.ndarray], tuple[Any, np.ndarray]]):
        """One more Galerkin step on the last correction's basis with its reduced tangent (no
        differences): (state, r, increment); unchanged (increment 0) without them or on failure."""
        V, A = self._V, self._A
        if V is None or A is None:
            return state, r, np.zeros_like(r)
        try:
            a = np.linalg.solve(A, V.T @ r)
        except np.linalg.LinAlgError:
            return state, r, np.zeros_like(r)
        got = energy_search(partial(evaluate, state), V @ a, r, float(np.linalg.norm(r)), max_trials=3)
        if got is None:
            return state, r, np.zeros_like(r)
        return got[0], got[1], got[3] * (V @ a)


class AnswerTest:
    """An answer-based stopping test for an iteration that converges linearly (modified Newton,
    Anderson-accelerated steps): after a step with increment s, the error left is estimated by the
    geometric series of the observed contraction, e ≈ |s| c/(1 − c) with c = |s|/|s_prev|, per
    measure; the iteration may stop when every estimate is within its bound for `confirm`
    consecutive steps (one is not enough: an Anderson step can be short by chance, so that c is
    small while the error is not; measured on the virtual rig's closed-loop steps, a single
    estimate let errors 100x the bound through, two consecutive ones kept every step within 0.45
    of it). `measure(s)` gives the sizes of an increment that are bounded (e.g. the largest nodal
    displacement, the largest tracked-point displacement), `bounds` their bounds, divided by
    `safety`. A contraction of `max_contraction` or more is no evidence (the estimate is then
    infinite). `restart()` at the start of every solve."""

    def __init__(
        self,
        measure: Callable[[np.ndarray], np.ndarray],
        bounds: np.ndarray,
        safety: float = 1.0,
        max_contraction: float = 0.9,
        confirm: int = 2,
    ) -> None:
        self.measure, self.max_contraction, self.confirm = measure, max_contraction, confirm
        self.bounds = np.asarray(bounds, float) / safety
        self._last: np.ndarray | None = None
        self._passed = 0  # consecutive steps whose estimate was within the bounds
        self.estimate: np.ndarray | None = None  # the last step's error estimate

    def restart(self) -> None:
        self._last = self.estimate = None
        self._passed = 0

    def __call__(self, s: np.ndarray) -> bool:
        m = np.asarray(self.measure(s), float)
        last, self._last = self._last, m
        if last is None:
            return False
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.where(last > 0.0, m / last, np.inf)
        self.estimate = np.where(c < self.max_contraction, m * c / (1.0 - c), np.inf)
        self._passed = self._passed + 1 if bool(np.all(self.estimate <= self.bounds)) else 0
        return self._passed >= self.confirm


class AndersonMixer:
    """Anderson acceleration (memory m, mixing 1) of the fixed-point map u ↦ u + f(u), f = T⁻¹ r(u)
    the step of modified Newton with a reused tangent T. With the last m increments s_j and the
    changes of f between them as columns of ΔU and ΔF, the next increment is
    s = f − (ΔU + ΔF) γ, γ = argmin ‖f − ΔF γ‖: a multi-secant correction of T⁻¹ learnt from the
    residuals the iteration computes anyway (on a linear problem it is GMRES preconditioned by T).
    `propose(f)` gives the increment for the step f at the current iterate; `accept(s)` records the
    increment actually taken; `reset()` forgets (a new tangent, a rejected step)."""

    def __init__(self, memory: int = 5, carry: bool = False) -> None:
        self.memory, self.carry = memory, carry
        self.reset()

    def reset(self) -> None:
        self._du: list[np.ndarray] = []
        self._df: list[np.ndarray] = []
        self._f: np.ndarray | None = None
        self._s: np.ndarray | None = None
        self._tangent: Any = None

    def restart(self, tangent: Any) -> None:
        """A new solve (or a new tangent) begins. With the same tangent as before the secant pairs
        are kept — they describe T⁻¹K near the last solution, which changes little from one
        control step to the next — but no pair is formed across the restart (the load changed in
        between); with another tangent everything is forgotten."""
        if tangent is not self._tangent or not self.carry:
            self.reset()
        self._tangent = tangent
        self._f = self._s = None

    @property
    def depth(self) -> int:
        return len(self._df)

    def propose(self, f: np.ndarray) -> np.ndarray:
        if self._f is not None and self._s is not None:
            self._du.append(self._s)
            self._df.append(f - self._f)
            if len(self._df) > self.memory:
                del self._du[0], self._df[0]
        self._f, self._s = f, None
        if not self._df:
            return f
        dF = np.stack(self._df, axis=1)
        gamma = np.linalg.lstsq(dF, f, rcond=1e-12)[0]
        return f - (np.stack(self._du, axis=1) + dF) @ gamma

    def accept(self, s: np.ndarray) -> None:
        self._s = s


class RemainderPredictor:
    """Second-order predictor for a sequence of nearby static solves (control steps).

    Each solve starts at the previous solution with a first Newton step d1 (cheap: the tangent of
    the previous solution is already factorised); the rest of the way, e = δ_total − d1, is the
    second-order remainder. Along a smooth trajectory consecutive remainders are alike, so the
    next solve starts at d1 + s² e_prev with s = |d1|/|d1_prev| (when d1 still points within 60°
    of d1_prev; otherwise at d1; the added term is capped at |d1|/2). `increment` returns d1 itself
    when it adds nothing; callers keep the prediction only if its residual beats the plain step's
    start. Convergence is still decided by the exact residual."""

    def __init__(self) -> None:
        self.history: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        self.history = None

    def increment(self, d1: np.ndarray) -> np.ndarray:
        h = self.history
        if h is None:
            return d1
        d1_prev, e_prev = h
        n, n_prev = float(np.linalg.norm(d1)), float(np.linalg.norm(d1_prev))
        if n == 0.0 or n_prev == 0.0 or float(d1 @ d1_prev) < 0.5 * n * n_prev:
            return d1
        s = min(n / n_prev, 2.0)
        e = (s * s) * e_prev
        ne = float(np.linalg.norm(e))
        if ne > 0.5 * n:  # a second-order term should be small against the first-order step
            e *= 0.5 * n / ne
        return d1 + e

    def remember(self, d1: np.ndarray, total: np.ndarray) -> None:
        self.history = (d1.copy(), total - d1)


class TrajectoryPredictor:
    """Start guess for the next of a sequence of static solves along a pressure path (control
    steps): an affine combination x ≈ Σ w_j x_j (Σ w_j = 1) of the last solutions x_0 (newest),
    x_1, …, chosen so that the same combination of their pressures predicts the new pressures to
    within `trust` of the pressure change:
    - polynomial extrapolation in the step index, w = (2, −1) or (3, −3, 1), on smooth paths;
    - else the secant plane through the last m + 1 solutions (m = 1, 2; deeper planes, up to 6,
      made worse starts: 8.4 iterations per step against 7.0):
      x_0 + Σ c_j (x_j − x_0) with c the least-squares fit of the pressure change by the
      pressure differences, |c|₁ ≤ 3 (no far extrapolation) — this follows noisy closed-loop
      commands, where no polynomial does.
    Otherwise None (start at the last solution). Measured on the virtual rig (Neo-Hookean, C40):
    from the last solution Newton takes 6–7 iterations per step (its first steps overshoot 2x
    and are damped), from the quadratic extrapolation 2–3; on closed-loop commands (tracker noise
    through the PI gains) 7.5 from the last solution, 7.9 polynomial only, 7.0 with the secants.
    Convergence is still decided by the exact residual."""

    COEFFS = ((2.0, -1.0), (3.0, -3.0, 1.0))

    def __init__(self, trust: float = 0.3, depth: int = 3) -> None:
        self.trust, self.depth = trust, depth
        self.history: list[tuple[np.ndarray, np.ndarray]] = []  # (pressures, solution), newest first

    def reset(self) -> None:
        self.history = []

    def weights(self, pressures: np.ndarray) -> np.ndarray | None:
        """Affine weights over `history` for `pressures`, or None."""
        h = self.history
        if not h:
            return None
        dp = pressures - h[0][0]
        bound = self.trust * float(np.linalg.norm(dp))
        if bound == 0.0:
            return None
        best, best_err = None, bound
        for c in self.COEFFS:
            if len(h) < len(c):
                break
            err = float(np.linalg.norm(pressures - sum(ci * p for ci, (p, _) in zip(c, h))))
            if err <= best_err:
                best, best_err = np.array(c), err
        if best is not None:
            return best
        for m in range(1, len(h)):
            D = np.stack([p - h[0][0] for p, _ in h[1 : m + 1]], axis=1)
            c = np.linalg.lstsq(D, dp, rcond=None)[0]
            if float(np.linalg.norm(D @ c - dp)) <= bound and float(np.abs(c).sum()) <= 3.0:
                return np.concatenate([[1.0 - c.sum()], c])
        return None

    def predict(self, pressures: np.ndarray) -> np.ndarray | None:
        """The combined solution (vectors in a linear space), or None."""
        w = self.weights(pressures)
        return np.sum([wi * x for wi, (_, x) in zip(w, self.history)], axis=0) if w is not None else None

    def remember(self, pressures: np.ndarray, solution: np.ndarray) -> None:
        self.history = [(pressures.copy(), solution.copy())] + self.history[: self.depth - 1]


class StartPolicy:
    """Which tangent a solve of a sequence (control steps) starts with: the one at hand (reused
    from the last solve: no factorisation) or a fresh one at the start state (one factorisation,
    and a far better first step where the tangent changes fast from one step to the next: on the
    virtual rig's Neo-Hookean chambers at 100-240 kPa the tangent of the previous solution is off
    by a factor 0.2-4.4 in the cap modes, so its first step has to be cut to α ≈ 0.3). Decided by
    the work of the solves (`record`: a count the caller makes, e.g. residual evaluations with a
    factorisation weighted by its cost; never wall time, so the choice is reproducible): the
    cheaper of the two running means (weight 0.3 on the newest solve), each tried first once, the
    other one again every `explore` solves so that a change is noticed."""

    def __init__(self, explore: int = 10) -> None:
        self.explore = explore
        self.mean: dict[bool, float | None] = {False: None, True: None}
        self.solves = 0

    def fresh(self) -> bool:
        """Whether the next solve should start with a fresh tangent."""
        self.solves += 1
        stale, fresh = self.mean[False], self.mean[True]
        if stale is None or fresh is None:
            return stale is not None
        better = fresh < stale
        return (not better) if self.solves % self.explore == 0 else better

    def record(self, fresh: bool, work: float) -> None:
        m = self.mean[fresh]
        self.mean[fresh] = work if m is None else 0.7 * m + 0.3 * work


def ramp(
    solve_once: Callable[[np.ndarray], Any],
    p_old: np.ndarray,
    p_new: np.ndarray,
    n: int,
    progress: Callable[[str], None] | None = None,
):
    """Solve p_old → p_new in n equal load steps, each warm-started from the last; the last
    StaticResult with iterations and seconds summed over the steps. `progress` gets one line per step."""
    iterations, seconds = 0, 0.0
    for i in range(1, n + 1):
        p = p_old + (p_new - p_old) * (i / n)
        res = solve_once(p)
        iterations += res.iterations
        seconds += res.seconds
        if progress:
            progress(
                f"load step {i}/{n}: {', '.join(f'{v:g}' for v in np.round(p, 2))} kPa, "
                f"{res.iterations} Newton iterations, {res.seconds:.1f} s"
            )
    res.iterations, res.seconds = iterations, seconds
    return res


def solve_in_load_steps(
    solve_once: Callable[[np.ndarray], Any],
    restore: Callable[[], None],
    p_old: np.ndarray,
    p_new: np.ndarray,
    splits: tuple[int, ...] = (2, 4, 8, 16, 32, 64),
):
    """Continuation fallback for a failed static solve: retry the pressure change p_old → p_new in
    n equal load steps (n = 2, 4, …, 64: a rate-limited control step of ≤ 40 kPa then goes down to
    steps under 1 kPa), each warm-started, after `restore()` puts the model back at the last
    equilibrium. Returns (result of the last load step with iterations and seconds summed, n); when
    every split fails the model is restored and a ConvergenceError names the pressures. Measured need: with
    the undamped two-module QP's ±40 kPa swings (its null-space cycle, see inverse.py) the reduced
    tangent at the old equilibrium can be nearly singular (cond ~1e9: a 2·10⁴ mm Newton step),
    which no line search repairs; 4 load steps do."""
    error: ConvergenceError | None = None
    for n in splits:
        restore()
        try:
            return ramp(solve_once, p_old, p_new, n), n
        except ConvergenceError as e:
            error = e
    restore()
    raise ConvergenceError(
        f"no equilibrium found at {np.round(p_new, 1).tolist()} kPa, even in "
        f"{splits[-1]} load steps from {np.round(p_old, 1).tolist()} kPa ({error})"
    )


def solve_with_load_steps(model: Any, attr: str, rest: Callable[[], Any], pressures_kpa: np.ndarray, warm_start: bool):
    """`model._solve_once(p, warm_start)`; if Newton fails, the pressure change is retried in load
    steps (solve_in_load_steps) from the last equilibrium (`model.<attr>`, or `rest()` for a cold
    start). Shared by the full and the reduced model's `solve`."""
    p_new = np.asarray(pressures_kpa, float)
    p_old = model.system.pressures_kpa.copy() if warm_start else np.zeros_like(p_new)
    s_old = getattr(model, attr) if warm_start else rest()
    try:
        return model._solve_once(p_new, warm_start)
    except ConvergenceError:

        def restore() -> None:
            setattr(model, attr, s_old)
            model.system.set_pressures(p_old)

        res, _ = solve_in_load_steps(lambda p: model._solve_once(p, True), restore, p_old, p_new)
        model.load_step_retries += 1
        return res
