"""Online regression of the model-mismatch correction on the target and its motion (docs/control.md).

The correction the closed loop must supply, n = u + e (the correction applied plus the error it
left), has two parts a first visit can predict. The rigs' differences from the controller model
(pair efficiencies, a base tilt, the material) make a smooth, nearly affine function of where the
tip is asked to go; the pressure regulators' lag makes a part proportional to how fast the target
moves (a first-order lag τ trails a target moving v per step by about v·τ/dt). A recursive
least-squares fit

    n ≈ Θᵀ φ,   φ = [1, (y_d − y_0)/s, Δy_d/s_Δ],   s = 10 mm, s_Δ = 1 mm,

(y_0 the first target it is given, Δy_d = y_d(k) − y_d(k−1) the target's step) predicts it at
targets not visited yet: the first lap of a path, the first visit of an Exp 1 point, a new
trajectory after another, a recorded path run once. No forgetting (the differences and the lag
are static): the estimate is the least-squares fit of everything seen; directions the targets
have not explored keep the prior 0 (RLS does not move unexcited directions: a target that holds
still never excites the step terms).
"""

from __future__ import annotations

import numpy as np

from softbot_cli.control.pi import Array

SCALE_MM = 10.0
STEP_SCALE_MM = 1.0
PRIOR = 1e2  # initial covariance: the prior Θ = 0 weighs as one sample of 0.1 mm²-scale variance
# ... of the step terms: a hundred times tighter. A target moving at a constant step (a lead-in's
# straight ramp) makes the step a constant, which the data cannot tell from the intercept; the
# tighter prior gives it to the intercept, and the step terms move only once the step varies
PRIOR_LEAD = 1.0


class AffineMismatch:
    """RLS fit of a 3-vector on [1, (y − y_0)/s, Δy/s_Δ] (without the step terms if not `lead`);
    `predict` is 0 before the first sample."""

    def __init__(self, lead: bool = True) -> None:
        self.lead = lead
        size = 7 if lead else 4
        self.theta = np.zeros((size, 3))
        self.P = np.diag([PRIOR] * 4 + [PRIOR_LEAD] * (size - 4))
        self.origin: Array | None = None
        self.samples = 0

    def _phi(self, y: Array, step: Array) -> Array:
        if self.origin is None:
            self.origin = np.asarray(y, float).copy()
        affine = np.concatenate([[1.0], (y - self.origin) / SCALE_MM])
        return np.concatenate([affine, step / STEP_SCALE_MM]) if self.lead else affine

    def predict(self, y: Array, step: Array) -> Array:
        return self._phi(y, step) @ self.theta

    def update(self, y: Array, step: Array, n: Array) -> None:
        phi = self._phi(y, step)
        Pphi = self.P @ phi
        k = Pphi / (1.0 + phi @ Pphi)
        self.theta += np.outer(k, n - phi @ self.theta)
        self.P -= np.outer(k, Pphi)
        self.P = 0.5 * (self.P + self.P.T)  # keep it symmetric over many updates
        self.samples += 1
