"""Standard errors and correlations of least-squares parameters (docs/identification.md §4).

At the solution of min ½‖r(x)‖², the covariance of x is s² (JᵀJ)⁻¹ with s² = ‖r‖² / (m − n) the
residual variance (m residuals, n parameters) and J the Jacobian of the residuals. Directions the
data do not determine make JᵀJ near singular; the pseudo-inverse keeps them finite but large, so
a parameter that only looks precise shows a large standard error. Derived parameters h(x) get
H C Hᵀ (H = ∂h/∂x, here by central differences: h is cheap and smooth).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray


def covariance(jac: NDArray[np.float64], residual: NDArray[np.float64]) -> NDArray[np.float64]:
    """s² (JᵀJ)⁺ at a least-squares solution."""
    m, n = jac.shape
    s2 = float(residual @ residual) / max(m - n, 1)
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)
    keep = sv > sv[0] * 1e-12 if len(sv) else sv > 0
    inv = (vt[keep].T / sv[keep] ** 2) @ vt[keep]
    return np.asarray(s2 * inv)


def propagate(
    h: Callable[[NDArray[np.float64]], NDArray[np.float64]], x: NDArray[np.float64], cov: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(h(x), its covariance H C Hᵀ)."""
    y = np.asarray(h(x), float)
    H = np.empty((len(y), len(x)))
    for j in range(len(x)):
        step = 1e-6 * max(1.0, abs(x[j]))
        e = np.zeros(len(x))
        e[j] = step
        H[:, j] = (np.asarray(h(x + e)) - np.asarray(h(x - e))) / (2 * step)
    return y, H @ cov @ H.T


def correlations(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        c = cov / np.outer(sd, sd)
    return np.asarray(np.where(np.outer(sd, sd) > 0, c, 0.0))
