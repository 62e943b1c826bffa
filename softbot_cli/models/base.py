"""What every static model is: its result, its linearisation, and the protocol the controller,
the calibration and the plants program against (the full FEM and the beam-reduced model both
satisfy it)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from softbot_cli.numerics.newton import ramp

FULL_YOUNG_KPA = 100.0  # the paper's equivalent modulus of Ecoflex 00-50 for the full FEM


@dataclass
class StaticResult:
    x: NDArray[np.float64]  # (N, 3) nodal positions
    tip: NDArray[np.float64]
    middle: NDArray[np.float64] | None
    iterations: int
    residual: float
    tolerance: float
    converged: bool
    seconds: float
    # every tracked point but the tip, by tracker name in the robot's order (the paper's two
    # modules: "middle"; three modules: "junction-1", "junction-2"); `middle` is trackers["middle"]
    trackers: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        with_middle(self.trackers, self.middle)

    @classmethod
    def of_newton(
        cls, x: NDArray[np.float64], observers: dict[str, Any], res: Any, tol: float, t0: float
    ) -> StaticResult:
        """The result of a Newton solve `res` (its iterations, residual, convergence) at positions x,
        the effectors read by `observers` ("tip", then every other tracker of the robot), timed from t0."""
        trackers = {key: obs(x) for key, obs in observers.items() if key != "tip"}
        return cls(
            x,
            observers["tip"](x),
            trackers.get("middle"),
            res.iterations,
            res.residual,
            tol,
            res.converged,
            time.perf_counter() - t0,
            trackers,
        )


def with_middle(trackers: dict[str, Any], middle: Any) -> None:
    """Put `middle` (a result or measurement that fills only its middle) among `trackers`."""
    if middle is not None and "middle" not in trackers:
        trackers["middle"] = middle


class LazyResult(StaticResult):
    """A StaticResult whose node positions x are computed on first access (by `positions()`): a
    model whose per-step work does not scale with the mesh reads them only when asked."""

    def __init__(self, positions: Callable[[], NDArray[np.float64]], *args: Any) -> None:
        self._positions = positions
        self._x: NDArray[np.float64] | None = None
        super().__init__(None, *args)  # type: ignore[arg-type]

    @property  # type: ignore[override]
    def x(self) -> NDArray[np.float64]:
        if self._x is None:
            self._x = self._positions()
        return self._x

    @x.setter
    def x(self, value) -> None:
        self._x = value


def mapped(res: StaticResult, point_map: Callable[[NDArray[np.float64]], NDArray[np.float64]]) -> StaticResult:
    """`res` with its points (tip, the other trackers, and lazily the node positions) mapped by `point_map`."""
    trackers = {key: point_map(p) for key, p in res.trackers.items()}
    return LazyResult(
        lambda: point_map(res.x),
        point_map(res.tip),
        trackers.get("middle"),
        res.iterations,
        res.residual,
        res.tolerance,
        res.converged,
        res.seconds,
        trackers,
    )


@dataclass
class Linearization:
    """Sensitivities at the current equilibrium, in user units (mm, kPa)."""

    tip: NDArray[np.float64]  # (3,)
    middle: NDArray[np.float64] | None
    W_ea: NDArray[np.float64]  # (3, n_pairs) mm/kPa: H_e K_r⁻¹ H_aᵀ
    W_ea_middle: NDArray[np.float64] | None
    W_aa: NDArray[np.float64]  # (n_pairs, n_pairs) mm³/kPa: H_a K_r⁻¹ H_aᵀ
    # every tracked point but the tip and its (3, n_pairs) W_ea, by tracker name (as StaticResult's)
    trackers: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    W_trackers: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        with_middle(self.trackers, self.middle)
        with_middle(self.W_trackers, self.W_ea_middle)

    def stacked(self, names: tuple[str, ...] = ()) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(y (3k,), W_ea (3k, n_pairs)): the tip then the trackers `names`, stacked (the QP's
        effectors when more points than the tip are controlled)."""
        ys = [self.tip, *(self.trackers[n] for n in names)]
        Ws = [self.W_ea, *(self.W_trackers[n] for n in names)]
        return np.concatenate(ys), np.vstack(Ws)


class StaticModel(Protocol):
    """A quasi-static robot model: equilibrium at given chamber-pair pressures (kPa)."""

    system: Any  # ForceSystem: pressures, Young's modulus, force fields
    config: Any  # MechanicsConfig

    def solve(self, pressures_kpa: NDArray[np.float64]) -> StaticResult: ...

    def reset(self) -> None: ...

    def linearization(self) -> Linearization: ...


def solve_ramped(
    model: StaticModel, pressures_kpa, max_step_kpa: float = 50.0, progress: Callable[[str], None] | None = None
) -> StaticResult:
    """Solve at `pressures_kpa` from the model's current state in load steps of at most
    `max_step_kpa` (continuation: large single steps make the full model's Newton slow to converge).
    Returns the last StaticResult with iterations and seconds summed over the steps; `progress`
    (a str callback) gets one line per load step."""
    start = np.asarray(model.system.pressures_kpa, float).copy()
    target = np.asarray(pressures_kpa, float)
    n = max(1, int(np.ceil(np.max(np.abs(target - start)) / max_step_kpa - 1e-9)))
    return ramp(model.solve, start, target, n, progress)


def solve_from_rest(model: StaticModel, pressures_kpa, max_step_kpa: float = 50.0) -> StaticResult:
    """The equilibrium at `pressures_kpa` reached from rest (the model reset, no pressure) in load
    steps of at most `max_step_kpa` (solve_ramped): a case solved on its own, not warm-started."""
    target = np.asarray(pressures_kpa, float)
    model.reset()
    model.system.set_pressures(np.zeros_like(target))
    return solve_ramped(model, target, max_step_kpa)
