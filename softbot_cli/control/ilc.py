"""Learning closed loop: a correction learned per path phase, lap over lap, with a PI on the
residual (iterative learning control; docs/control.md).

The controller model's tip and the robot's differ by a correction the closed loop must supply —
millimetres, and on a circle it rotates with the target once per lap. A PI alone trails it. The
protocols repeat each path (Exp 2/3: laps of the same trajectory; Exp 1: repetitions of the point
table), so the correction at a phase of the path is learned from the laps before:

    y_u(k) = y_d(k) + C(k) + K_p e + K_i ∫ e dt,

C a table over the phases of the path (Exp 2/3: the index within the lap; Exp 1: one entry per
point, held through the point's hold), the PI acting only on what C leaves.

Error alignment. The measurement a step receives is the tip reached under the *previous* step's
command, so its error is e = y_d(k−1) − y_m — the error of the target that command was for. (The
paper's PI compares it with the current target y_d(k); on C40 the target moves 1.26 mm per step,
so that error carries a constant tangential offset that the integrator turns into a lead of the
tip ahead of the target.)

Learning. For each step the controller records what the correction should have been,
n(k) = u(k) + e(k) (u = y_u − y_d, the whole correction applied: table and PI), and at the end of
each lap (Exp 1: each hold) updates its table from them:

    C_{j+1}(k) = C_j(k) + γ · Q[n_j − C_j](k),

Q a circular Gaussian smoothing along the lap (σ = filter_steps; a normalised convolution, so
missing phases take their neighbours' value or none), γ the learning rate. A path's first lap
is copied whole (γ = 1): after it the table holds what the PI had found. Exp 1's hold takes the
mean of n over its last `hold_window` steps. Whenever the table has an entry for the phase the
target enters — each lap after the first, each hold after the first repetition — the PI's
integrator restarts from zero: the table has absorbed it, and keeping both would count the same
correction twice (the PI's integral and the learned term would fight).

Convergence. With the PI off, lap-to-lap e_{j+1} = (1 − γ G Q) e_j; the plant seen by the table is
the regulator's first-order lag times the ratio of the robot's and the model's gains, G(z) ≈
g (1 − a)/(1 − a z⁻¹), a = exp(−dt/τ). Its real part is positive at every frequency, so
|1 − γ g G| < 1 for 0 < γ g < 2; Q (positive, ≤ 1 at every frequency) keeps it so and stops the
learning of what the lag cannot follow and of tracker noise (each lap's n carries it; the
smoothing averages ≈ 2√π σ_Q phases). γ = 0.6 (chosen by the sweep in docs/control.md) leaves a
margin for a plant gain up to 3.3× the model's.

First visits. Where the table has no entry yet (a path's first lap, a point's first hold, the
lead-in) the feed-forward is an online regression of n on the target and the target's step
(softbot_cli.control.mismatch): fitted from every sample so far, it predicts the correction ahead of
the tip — the part of the mismatch a PI would trail, and the regulators' lag behind a moving target. When a sample moves the regression's
prediction at the current target, the integrator gives that amount up, so the total correction
does not jump and the PI keeps only the regression's residual.

Paths run once and paths that cross themselves. The table is keyed on the trajectory and the
sample's index within the lap, never on the position: a figure-eight passes its centre twice, at
two indices and in two directions, and keeps a correction for each (what the lag asks for
differs between them). A path run once (an open waypoint path, a spiral) never comes back to a
phase: its correction is the first-visit regression and the PI throughout; `usage()` says which
parts acted and how much.

Anti-windup and missing samples.
  * A step whose QP could not reach its target within the pressure bounds (`unreachable`,
    reported at the next step with its measurement) is not learned from (neither table nor
    regression): the correction it asked for was not applied, so n would wind them up. A bound
    that merely binds (`saturated`) does not stop the learning: with two modules the least-energy
    solution rests some pairs on 0 kPa on most steps (C80: 58 % of the steps saturated, 3 %
    unreachable) while the tip still reaches y_u. The PI keeps its conditional integration on
    `saturated` (pi.py).
  * A missing tracker sample (y_m None) is not learned from, the integrator holds, and the step
    applies the feed-forward + K_i I only (pi.py's rule).
  * |C| ≤ correction_limit_mm per axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from softbot_cli.config import check
from softbot_cli.control.mismatch import AffineMismatch
from softbot_cli.control.pi import (
    MAX_KI,
    MAX_KP,
    Array,
    ControllerState,
    Phase,
    PIController,
    PIGains,
    _t3,
    _vec3,
    check_gains,
)


@dataclass(frozen=True)
class LearningGains:
    """Learning part of the `ilc` controller (its residual PI uses the controller's `gains`).

    learning_rate γ (per lap, dimensionless), filter_steps σ of the smoothing along the path
    (control steps; 0 = none), hold_window: last steps of an Exp 1 hold averaged, correction_limit_mm: |C| per axis,
    regression: the first-visit regression's feed-forward where the table has no entry;
    regression_lead: its terms in the target's step (the lead the regulators' lag asks for on a
    moving target; off: affine in the target only).
    residual_kp, residual_ki: the residual PI's gains (None: the controller's `gains`, the
    paper's PI's). A lower K_p passes less tracker noise into the command where the table
    already holds the correction (Exp 1's holds: docs/control.md).
    """

    learning_rate: float = 0.6
    filter_steps: float = 3.0
    hold_window: int = 5
    correction_limit_mm: float = 20.0
    regression: bool = True
    regression_lead: bool = True
    residual_kp: tuple[float, float, float] | None = None
    residual_ki: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        check(
            math.isfinite(self.learning_rate) and 0.0 <= self.learning_rate <= 2.0,
            "learning_rate",
            f"must be in [0, 2], got {self.learning_rate!r}",
        )
        check(
            math.isfinite(self.filter_steps) and self.filter_steps >= 0.0,
            "filter_steps",
            f"must be a finite number >= 0 steps, got {self.filter_steps!r}",
        )
        check(self.hold_window >= 1, "hold_window", f"must be >= 1, got {self.hold_window!r}")
        check(
            math.isfinite(self.correction_limit_mm) and self.correction_limit_mm > 0.0,
            "correction_limit_mm",
            f"must be a finite number > 0 mm, got {self.correction_limit_mm!r}",
        )
        for name, high in (("residual_kp", MAX_KP), ("residual_ki", MAX_KI)):  # the PI's bounds
            if getattr(self, name) is not None:
                check_gains(getattr(self, name), name, high)


def smooth_circular(d: Array, sigma: float) -> Array:
    """Normalised circular Gaussian smoothing of (N, 3) rows along axis 0; NaN rows carry no
    weight, a row with no valid neighbour comes out 0."""
    valid = np.isfinite(d[:, 0])
    if sigma <= 0.0:
        return np.where(valid[:, None], d, 0.0)
    n = len(d)
    half = min(int(math.ceil(3.0 * sigma)), (n - 1) // 2)
    offsets = np.arange(-half, half + 1)
    w = np.exp(-0.5 * (offsets / sigma) ** 2)
    vals = np.where(valid[:, None], d, 0.0)
    num = np.zeros_like(vals)
    den = np.zeros(n)
    for o, wo in zip(offsets, w):
        num += wo * np.roll(vals, -o, axis=0)
        den += wo * np.roll(valid, -o)
    return np.divide(num, den[:, None], out=np.zeros_like(num), where=den[:, None] > 0)


@dataclass
class _Segment:
    """The stretch of protocol the table learns at once: a lap of a trajectory, or one hold."""

    key: tuple[str, str, int]  # (trajectory, phase, point index for a hold / −1 for a lap)
    lap: int
    observed: list[tuple[int, Array]] = field(default_factory=list)  # (phase index, n) in step order


class LearningController:
    """y_u = y_d + C(phase) + PI(residual), C learned lap over lap (module docstring)."""

    def __init__(self, gains: PIGains = PIGains(), learning: LearningGains = LearningGains(), dt: float = 0.1):
        residual = replace(
            gains,
            kp=gains.kp if learning.residual_kp is None else learning.residual_kp,
            ki=gains.ki if learning.residual_ki is None else learning.residual_ki,
        )
        self.pi = PIController(residual, dt)
        self.learning = learning
        self.reset()

    def reset(self) -> None:
        self.pi.reset()
        self.regression = AffineMismatch(self.learning.regression_lead) if self.learning.regression else None
        self.tables: dict[tuple[str, str, int], Array] = {}
        self._segment: _Segment | None = None
        self._prev: tuple[Array, Array, int, Array] | None = None  # (y_d, u, phase index, y_d step) of the last step
        self._correction = np.zeros(3)
        self._parts: dict[str, list[float]] = {
            "table": [0, 0.0],
            "regression": [0, 0.0],
            "pi": [0, 0.0],
        }  # steps, Σ|part| mm

    def update(
        self,
        y_d: Array,
        y_m: Array | None,
        saturated: bool = False,
        phase: Phase | None = None,
        unreachable: bool = False,
    ) -> Array:
        """One control step; `phase` is where y_d lies in the protocol (None: no learning).
        `saturated` (a binding pressure bound in the previous QP) drives the PI's anti-windup,
        `unreachable` (its target was out of reach within the bounds) stops the learning."""
        y_d = _vec3(y_d, "y_d")
        e, sample = None, None
        if y_m is not None:
            y_m = _vec3(y_m, "y_m")
            e = (self._prev[0] if self._prev is not None else y_d) - y_m
            if self._prev is not None and not unreachable:
                sample = (self._prev[0], self._prev[3], self._prev[1] + e)
                if self._segment is not None:
                    self._observe(self._prev[2], sample[2])
        step = y_d - self._prev[0] if self._prev is not None else np.zeros(3)
        index = self._enter(phase)
        table = self.tables.get(self._segment.key) if self._segment is not None else None
        if table is not None and index < len(table):
            feed = table[index]
            part: str | None = "table"
            if self.regression is not None and sample is not None:
                self.regression.update(*sample)
        else:
            feed = self._predicted(y_d, step, sample)
            part = "regression" if self.regression is not None else None
        pi = self.pi.correct(e, saturated)
        u = feed + pi
        for name, value in ((part, feed), ("pi", pi)):
            if name is not None:
                self._parts[name][0] += 1
                self._parts[name][1] += float(np.linalg.norm(value))
        self._prev = (y_d, u, index, step)
        self._correction = u
        return y_d + u

    def _predicted(self, y_d: Array, step: Array, sample: tuple[Array, Array, Array] | None) -> Array:
        """The regression's correction at y_d (reached by `step`) where the table has none, after
        learning `sample` (a target, its step, its n);
        the integrator gives up what the update added here, so the total correction does not
        jump (the PI keeps only the residual of the regression)."""
        if self.regression is None:
            return np.zeros(3)
        before = self.regression.predict(y_d, step)
        if sample is not None:
            self.regression.update(*sample)
        after = self.regression.predict(y_d, step)
        self.pi.absorb(after - before)
        return after

    def _observe(self, index: int, n: Array) -> None:
        assert self._segment is not None
        self._segment.observed.append((index, n))

    def _enter(self, phase: Phase | None) -> int:
        """Close the segment `phase` leaves, open the one it enters; returns the table index."""
        if phase is None or phase.phase == "lead_in":
            key, lap, index = None, 0, 0
        elif phase.phase == "hold":
            key, lap, index = (phase.trajectory, "hold", int(phase.index)), int(phase.lap), 0
        else:
            key, lap, index = (phase.trajectory, "track", -1), int(phase.lap), int(phase.index)
        seg = self._segment
        if seg is not None and (key, lap) == (seg.key, seg.lap):
            return index
        if seg is not None:
            self._learn(seg)
        self._segment = None if key is None else _Segment(key, lap)
        if key is not None and key in self.tables:
            self.pi.reset()  # the table has absorbed the integrator (module docstring)
        return index

    def _learn(self, seg: _Segment) -> None:
        if not seg.observed:
            return
        lg = self.learning
        old = self.tables.get(seg.key)
        if seg.key[1] == "hold":
            target = np.mean([n for _, n in seg.observed[-lg.hold_window :]], axis=0)[None, :]
            new = target if old is None else old + lg.learning_rate * (target - old)
        else:
            size = max(max(i for i, _ in seg.observed) + 1, 0 if old is None else len(old))
            base = np.zeros((size, 3)) if old is None else np.pad(old, ((0, size - len(old)), (0, 0)))
            d = np.full((size, 3), np.nan)
            for i, n in seg.observed:
                d[i] = n - base[i]
            new = base + (1.0 if old is None else lg.learning_rate) * smooth_circular(d, lg.filter_steps)
        self.tables[seg.key] = np.clip(new, -lg.correction_limit_mm, lg.correction_limit_mm)

    def usage(self) -> dict[str, dict[str, float]]:
        """Which parts made the correction since the last reset: per part (table — the learned
        table —, regression — the first-visit regression —, pi — the residual PI) the steps it
        acted on and its mean size there (mm). A path run once has no table steps."""
        return {name: {"steps": int(n), "mean_mm": total / n if n else 0.0} for name, (n, total) in self._parts.items()}

    @property
    def state(self) -> ControllerState:
        s = self.pi.state
        return ControllerState(s.integral, s.last_error, _t3(self._correction), s.held)
