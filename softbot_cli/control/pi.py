"""Task-space controllers (paper eq. 11, Fig. 5; docs/design.md §12).

Both controllers turn the desired tip position y_d (mm) and the measured one y_m (mm, or None when
the tracker gave no sample) into the input y_u of the inverse QP (`softbot_cli.control.qp`).

Open loop:   y_u = y_d.
Closed loop: y_u = y_d + K_p e + K_i ∫ e dt,   e = y_d − y_m,   K_p, K_i diagonal (per axis).

Discretisation (control period dt, 0.1 s in the paper): backward rectangle,
    I_k = I_{k−1} + e_k dt,    y_u,k = y_d,k + K_p e_k + K_i I_k,
so the measurement taken this step acts this step. For a plant that reproduces y_u with a constant
offset and one step of delay (y_m,k = y_u,k−1 − c, constant y_d) each axis' error obeys
    e_{k+1} − e_k = −K_p (e_k − e_{k−1}) − K_i dt e_k,   i.e.  z² + (K_p + K_i dt − 1) z − K_p = 0,
stable (Jury) for 0 ≤ K_p < 1 and 0 < K_i dt < 2 (1 − K_p). Defaults K_p = 0.5, K_i = 2 s⁻¹,
dt = 0.1 s: poles 0.87 and −0.57, so the offset decays by ≈ 13 % per step (to 1 % in ≈ 3.5 s).
A plant whose gain differs from the model's scales K_p and K_i by that ratio.

Anti-windup (the paper names no scheme; this one):
  * Conditional integration. When the *previous* QP step reported a binding pressure bound
    (`saturated=True`, `QPResult.saturated`), the integrator may only move towards zero: per
    axis, e_k dt is added only if it reduces |I|. Freezing completely would also be safe, but
    then an integral wound up against a bound could not unwind while the bound stays active
    — the robot would stay pinned even after the target moves back inside the workspace.
    The rate limit (`QPResult.rate_limited`) is a transient, not a saturation: the caller should
    pass only `saturated`.
  * Backstop clamp |K_i I| ≤ integral_limit_mm per axis, always. Default 15 mm: larger than any
    model/plant mismatch the controller is meant to correct (the paper's worst open-loop error is
    10.2 mm), small compared with the workspace, so a stuck integral cannot drive the target
    across it.
  * A missing measurement (y_m is None) freezes the integrator and the controller applies only the
    held integral correction K_i I (y_u = y_d + K_i I): the last error belongs to a past target
    and a stale proportional term would replay it; the integral is the slowly varying estimate of
    the model mismatch and stays valid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from softbot_cli.config import check

Array = NDArray[np.float64]

#: Gain bounds: far above any stable setting (K_p < 1, K_i dt < 2 (1 - K_p), module docstring),
#: low enough that y_u stays a position and never overflows.
MAX_KP = 100.0
MAX_KI = 1000.0  # 1/s
MAX_INTEGRAL_MM = 1000.0


def check_gains(vals: tuple[float, ...], name: str, high: float) -> None:
    """Range check of a per-axis gain (x, y, z): three finite numbers in [0, high]."""
    check(len(vals) == 3, name, f"expected 3 values (x, y, z), got {len(vals)}")
    for i, v in enumerate(vals):
        check(
            math.isfinite(v) and 0.0 <= v <= high,
            f"{name}[{i}]",
            f"must be a finite number between 0 and {high:g}, got {v!r}",
        )


@dataclass(frozen=True)
class PIGains:
    """Diagonal PI gains per axis (x, y, z): kp dimensionless, ki in 1/s, integral_limit_mm in mm.

    Defaults are a reasonable start (see the module docstring), to be tuned on the plant.
    """

    kp: tuple[float, float, float] = (0.5, 0.5, 0.5)
    ki: tuple[float, float, float] = (2.0, 2.0, 2.0)
    integral_limit_mm: float = 15.0

    def __post_init__(self) -> None:
        check_gains(self.kp, "kp", MAX_KP)
        check_gains(self.ki, "ki", MAX_KI)
        check(
            math.isfinite(self.integral_limit_mm) and 0.0 < self.integral_limit_mm <= MAX_INTEGRAL_MM,
            "integral_limit_mm",
            f"must be a finite number > 0 and <= {MAX_INTEGRAL_MM:g} mm, got {self.integral_limit_mm!r}",
        )


@dataclass(frozen=True)
class ControllerState:
    """Loggable controller state: integral ∫e dt (mm·s), last error e (mm, None before the first
    measurement), correction y_u − y_d (mm), whether the integrator was held this step."""

    integral: tuple[float, float, float]
    last_error: tuple[float, float, float] | None
    correction: tuple[float, float, float]
    held: bool


class Phase(Protocol):
    """Where a target lies in its protocol (softbot_cli.experiment.protocol.Target satisfies it):
    desired tip (mm), trajectory name, lap (−1 in a lead-in), index within the lap (Exp 1: the
    point), phase 'lead_in' | 'track' | 'hold'."""

    @property
    def desired(self) -> Array: ...
    @property
    def trajectory(self) -> str: ...
    @property
    def lap(self) -> int: ...
    @property
    def index(self) -> int: ...
    @property
    def phase(self) -> str: ...


class Controller(Protocol):
    def update(
        self,
        y_d: Array,
        y_m: Array | None,
        saturated: bool = False,
        phase: Phase | None = None,
        unreachable: bool = False,
    ) -> Array: ...

    def reset(self) -> None: ...

    @property
    def state(self) -> ControllerState: ...


def _t3(a: Array) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


def _vec3(v: Array, name: str) -> Array:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers, got {v!r}")
    return a


@dataclass
class OpenLoop:
    """y_u = y_d: the inverse model alone decides the pressures."""

    _last: tuple[float, float, float] | None = field(default=None, repr=False)

    def update(
        self,
        y_d: Array,
        y_m: Array | None = None,
        saturated: bool = False,
        phase: Phase | None = None,
        unreachable: bool = False,
    ) -> Array:
        y_d = _vec3(y_d, "y_d")
        if y_m is not None:
            self._last = _t3(y_d - _vec3(y_m, "y_m"))
        return y_d.copy()

    def reset(self) -> None:
        self._last = None

    @property
    def state(self) -> ControllerState:
        return ControllerState((0.0, 0.0, 0.0), self._last, (0.0, 0.0, 0.0), False)


class PIController:
    """y_u = y_d + K_p e + K_i ∫e dt with conditional-integration anti-windup (module docstring)."""

    def __init__(self, gains: PIGains = PIGains(), dt: float = 0.1):
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be > 0 s, got {dt}")
        self.gains = gains
        self.dt = float(dt)
        self._kp = np.asarray(gains.kp, dtype=float)
        self._ki = np.asarray(gains.ki, dtype=float)
        # |K_i I| ≤ limit  ⇔  |I| ≤ limit / K_i  (no bound needed on axes with K_i = 0)
        self._i_max = np.divide(gains.integral_limit_mm, self._ki, out=np.full(3, np.inf), where=self._ki > 0)
        self.reset()

    def reset(self) -> None:
        self.integral = np.zeros(3)
        self.last_error: Array | None = None
        self._correction = np.zeros(3)
        self._held = False

    def update(
        self,
        y_d: Array,
        y_m: Array | None,
        saturated: bool = False,
        phase: Phase | None = None,
        unreachable: bool = False,
    ) -> Array:
        """One control step. `saturated`: the previous QP step had a binding pressure bound.
        `phase` (where the target is in the protocol) and `unreachable` (the previous QP's target
        was out of reach within the pressure bounds) are not used by the PI."""
        y_d = _vec3(y_d, "y_d")
        if y_m is None:
            return y_d + self.correct(None, saturated)
        return y_d + self.correct(y_d - _vec3(y_m, "y_m"), saturated)

    def correct(self, e: Array | None, saturated: bool = False) -> Array:
        """The correction K_p e + K_i ∫e dt for error `e` (None: no measurement — the integrator
        holds and only K_i I is applied), with the module docstring's anti-windup."""
        if e is None:
            self._held = True
            self._correction = self._ki * self.integral
            return self._correction
        step = e * self.dt
        if saturated:  # integrate only towards zero
            step = np.where(step * self.integral < 0.0, step, 0.0)
            # do not overshoot through zero in one step while unwinding
            step = np.where(np.abs(step) > np.abs(self.integral), -self.integral, step)
        self.integral = np.clip(self.integral + step, -self._i_max, self._i_max)
        self.last_error = e
        self._held = bool(saturated and np.all(step == 0.0))
        self._correction = self._kp * e + self._ki * self.integral
        return self._correction

    def absorb(self, delta: Array) -> None:
        """Hand `delta` (mm) of the integral correction K_i I over to a feed-forward: I −= delta/K_i
        on the axes with K_i > 0, within the integral limit."""
        shift = np.divide(delta, self._ki, out=np.zeros(3), where=self._ki > 0)
        self.integral = np.clip(self.integral - shift, -self._i_max, self._i_max)

    @property
    def state(self) -> ControllerState:
        return ControllerState(
            _t3(self.integral),
            None if self.last_error is None else _t3(self.last_error),
            _t3(self._correction),
            self._held,
        )
