"""Actuator dynamics from a log: a first-order lag with a dead time per channel
(docs/identification.md §3).

Model: the applied pressure a(t) of a channel follows its command u, held constant over each
control period (zero-order hold) and delayed by the dead time d, through a first-order lag τ:
τ ȧ = u(t − d) − a. Sampled at the end of every period it is exact: within period k the delayed
command is c_{k−m−1} for the first f seconds and c_{k−m} for the rest (d = m·dt + f). τ and d are
fitted by bounded least squares (scipy.optimize.least_squares) to /pressure/applied against
/pressure/command, from a few starting dead times (the residual is not convex in d).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from softbot_cli.calibration.uncertainty import covariance


@dataclass(frozen=True)
class LagFit:
    tau_s: float
    dead_time_s: float
    residual_rms_kpa: float
    tau_std_s: float
    dead_time_std_s: float


def simulate_lag(command: NDArray[np.float64], dt: float, tau_s: float, dead_time_s: float) -> NDArray[np.float64]:
    """Applied pressure at the end of every period for commands `command` (one per period), from
    rest (everything before the first period at 0)."""
    m = int(math.floor(dead_time_s / dt + 1e-12))
    f = dead_time_s - m * dt
    c = np.concatenate([np.zeros(m + 1), np.asarray(command, float)])  # c[j + m + 1] = command j
    e1 = math.exp(-f / tau_s) if tau_s > 0 else 0.0
    e2 = math.exp(-(dt - f) / tau_s) if tau_s > 0 else 0.0
    a, out = 0.0, np.empty(len(command))
    for k in range(len(command)):
        old, new = c[k], c[k + 1]  # commands k − m − 1 and k − m
        a = old + (a - old) * e1
        a = new + (a - new) * e2
        out[k] = a
    return out


def fit_lag(command: NDArray[np.float64], applied: NDArray[np.float64], dt: float) -> LagFit:
    """τ and the dead time of one channel; standard errors from the Jacobian at the solution."""
    command, applied = np.asarray(command, float), np.asarray(applied, float)

    def residual(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return simulate_lag(command, dt, x[0], x[1]) - applied

    best = None
    for d0 in (0.2 * dt, 1.2 * dt, 2.5 * dt):
        r = least_squares(residual, [2 * dt, d0], bounds=([1e-3, 0.0], [10.0, 20 * dt]), x_scale=[dt, dt])
        if best is None or r.cost < best.cost:
            best = r
    assert best is not None
    cov = covariance(best.jac, best.fun)
    return LagFit(
        float(best.x[0]),
        float(best.x[1]),
        float(np.sqrt(np.mean(best.fun**2))),
        float(np.sqrt(cov[0, 0])),
        float(np.sqrt(cov[1, 1])),
    )
