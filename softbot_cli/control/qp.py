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

Solver. The box QP goes to numerics.boxqp.solve_box_qp with the variable scale p_max: clarabel
(interior point), polished by an exact active-set solve, which makes bound activity unambiguous
and a reachable target hit to round-off; if clarabel fails the active-set routine alone solves it
and `status` says so.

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
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from softbot_cli.config import check
from softbot_cli.numerics.boxqp import active_set_box_qp, binding_bounds, clip, solve_box_qp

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
    xb, iters, _ = active_set_box_qp(P, W_ea.T @ offset, lo, hi, x0=clip(x, lo, hi), max_iter=50)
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
    x, status, iters = solve_box_qp(P, q, lo, hi, pscale, x0=clip(lam, lo, hi))

    at_lo, at_hi = binding_bounds(P, q, x, lo, hi)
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
