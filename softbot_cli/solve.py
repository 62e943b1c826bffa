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
