"""Online affine regression of the model-mismatch correction on the target (docs/control.md).

The correction the closed loop must supply, n = u + e (the correction applied plus the error it
left), is for the rigs' differences from the controller model (pair efficiencies, a base tilt, the
material) a smooth, nearly affine function of where the tip is asked to go. A recursive
least-squares fit

    n ≈ Θᵀ φ(y_d),   φ(y_d) = [1, (y_d − y_0)/s],   s = 10 mm,

(y_0 the first target it is given) predicts it at targets not visited yet: the first lap of a
path, the first visit of an Exp 1 point, a new trajectory after another. No forgetting (the
differences are static): the estimate is the least-squares fit of everything seen; directions the
targets have not explored keep the prior 0 (RLS does not move unexcited directions).
"""

from __future__ import annotations

import numpy as np

from softbot_cli.control.pi import Array

SCALE_MM = 10.0
PRIOR = 1e2  # initial covariance: the prior Θ = 0 weighs as one sample of 0.1 mm²-scale variance


class AffineMismatch:
    """RLS fit of a 3-vector on [1, (y − y_0)/s]; `predict` is 0 before the first sample."""

    def __init__(self) -> None:
        self.theta = np.zeros((4, 3))
        self.P = PRIOR * np.eye(4)
        self.origin: Array | None = None
        self.samples = 0

    def _phi(self, y: Array) -> Array:
        if self.origin is None:
            self.origin = np.asarray(y, float).copy()
        return np.concatenate([[1.0], (y - self.origin) / SCALE_MM])

    def predict(self, y: Array) -> Array:
        return self._phi(y) @ self.theta

    def update(self, y: Array, n: Array) -> None:
        phi = self._phi(y)
        Pphi = self.P @ phi
        k = Pphi / (1.0 + phi @ Pphi)
        self.theta += np.outer(k, n - phi @ self.theta)
        self.P -= np.outer(k, Pphi)
        self.P = 0.5 * (self.P + self.P.T)  # keep it symmetric over many updates
        self.samples += 1
