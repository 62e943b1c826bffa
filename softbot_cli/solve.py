"""Static Newton with backtracking line search, shared by the full model (unknowns x) and the
reduced model (unknowns q).

The caller supplies `evaluate(state) -> (r, T)` with r = −Σ g (the force imbalance on the unknowns)
and T its tangent ∂g/∂u, `step(T, r) -> d` (a linear solve) and `retract(state, d) -> state`.
Converged when ‖r‖₂ ≤ tol; a line-search step is accepted when ‖r‖ decreases by the Armijo factor
(1 − 1e-4 α), halving α down to 1/64. Non-convergence is reported (ConvergenceError), never hidden.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .errors import ConvergenceError


@dataclass
class NewtonResult:
    state: Any
    iterations: int
    residual: float
    converged: bool
    history: list[float] = field(default_factory=list)
    tangent: Any = None  # tangent at the returned state (valid for reuse)
    tangents: int = 0  # tangent evaluations (factorisations) made by the solver


def newton(state: Any, evaluate: Callable[[Any], tuple[np.ndarray, Any]],
           step: Callable[[Any, np.ndarray], np.ndarray], retract: Callable[[Any, np.ndarray], Any],
           tol: float, max_iterations: int = 60, raise_on_failure: bool = True) -> NewtonResult:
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
    converged = history[-1] <= tol
    result = NewtonResult(state, len(history) - 1, history[-1], converged, history, T)
    if not converged and raise_on_failure:
        raise ConvergenceError(
            f"Newton did not converge: residual {history[-1]:.3e} > tolerance {tol:.3e} "
            f"after {len(history) - 1} iterations")
    return result


def modified_newton(state: Any, residual: Callable[[Any], np.ndarray], tangent: Callable[[Any], Any],
                    step: Callable[[Any, np.ndarray], np.ndarray], retract: Callable[[Any, np.ndarray], Any],
                    tol: float, max_iterations: int = 60, raise_on_failure: bool = True,
                    tangent0: Any = None, refresh_ratio: float = 0.25) -> NewtonResult:
    """Newton with tangent (factorisation) reuse: `residual(state) -> r` is cheap, `tangent(state)`
    (the exact tangent, or its factorisation, at a state) is the expensive part and is refreshed
    only when needed. `tangent0` is a tangent valid near the start (e.g. of the previous solve).

    Refresh rule: a step taken with a reused tangent is accepted when the full step decreases ‖r‖
    (Armijo); if its contraction ‖r_new‖/‖r‖ exceeds `refresh_ratio` the tangent is refreshed at
    the new state (so a slow linear phase never lasts). A reused tangent whose step does not
    decrease ‖r‖ is refreshed at the current state and the step retried. With a fresh tangent the
    iteration is plain Newton with the backtracking line search of `newton`.
    The result's `tangent` is the last tangent used (not necessarily at the returned state)."""
    r = residual(state)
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
            try:
                r_t = residual(trial)
                n_t = float(np.linalg.norm(r_t))
            except ConvergenceError:
                n_t = np.inf
            if np.isfinite(n_t) and n_t <= (1.0 - 1e-4) * rn:
                state, r = trial, r_t
                history.append(n_t)
                it += 1
                if n_t > refresh_ratio * rn and n_t > tol:
                    T, fresh = tangent(state), True
                    refreshes += 1
                continue
            T, fresh = tangent(state), True  # stale tangent failed: refresh here and retry
            refreshes += 1
            continue
        alpha, accepted, fallback = 1.0, None, None
        while alpha >= 1.0 / 64:
            trial = retract(state, alpha * d)
            try:
                r_t = residual(trial)
            except ConvergenceError:
                alpha *= 0.5
                continue
            n_t = float(np.linalg.norm(r_t))
            if np.isfinite(n_t) and n_t <= (1.0 - 1e-4 * alpha) * rn:
                accepted = (trial, r_t, n_t)
                break
            if np.isfinite(n_t):
                fallback = (trial, r_t, n_t)
            alpha *= 0.5
        if accepted is None:
            if fallback is None:
                break
            accepted = fallback
        state, r, n_new = accepted
        history.append(n_new)
        it += 1
        if n_new > refresh_ratio * rn and n_new > tol:
            T, fresh = tangent(state), True
            refreshes += 1
        else:
            fresh = False
    converged = history[-1] <= tol
    result = NewtonResult(state, len(history) - 1, history[-1], converged, history, T, refreshes)
    if not converged and raise_on_failure:
        raise ConvergenceError(
            f"Newton did not converge: residual {history[-1]:.3e} > tolerance {tol:.3e} "
            f"after {len(history) - 1} iterations")
    return result
