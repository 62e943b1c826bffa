"""Reachability of a path before a run, and the workspace at a height.

`check_trajectories` drives the controller's model open loop (y_u = y_d, the run's QP without its
rate limit, so the model sits on each sample in turn) from rest through each trajectory's targets
— its lead-in and first lap (a helix: every lap, each at its own height; a path run once: all of
it) — and notes every sample of the path the model cannot follow:

* outside the pressure bounds: the QP's `unreachable` (its least-squares residual within
  p_min … p_max above `unreachable_tol_mm`). The lead-in's are counted apart: it is not scored,
  and a straight line from home may cut below the rest height, where only a bent robot reaches;
* too fast for the per-step pressure change: a pair's pressure changing by more than
  `dp_max_kpa` from one sample of the path to the next. (How fast the lead-in arrives at the
  path's start is the lead-in's affair, not the path's.)

The check drives a copy of the model, from rest for each trajectory, so the run's own model (and
every number of the run) is exactly as without it. A model that cannot be copied (the
deformable-section model holds a module) is driven itself and reset before the run starts.

`workspace_slice` maps the reachable region at a height z: along rays from the axis it marches
outwards, bringing the model to each point by repeated QP steps without the rate limit (the run's QP
otherwise: its regularisation keeps the model short of the pressure bounds' own extremes), and
bisects the edges where the region starts and ends. Below the rest height the region is a ring
(bending lowers the tip): the ray's last reachable stretch wider than one step is taken.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softbot_cli.control.qp import QPSettings, solve_pressures
from softbot_cli.errors import UserError
from softbot_cli.experiment.protocol import ExperimentFile, TrajectoryExperimentConfig, select_trajectories, targets

Array = NDArray[np.float64]


@dataclass
class PathReach:
    """The check of one trajectory: samples checked, unreachable samples, and the first of them
    (its index along the trajectory from 0 — lap·(samples per lap) + index in the lap —, its
    position in mm, why, and the model's miss in mm)."""

    trajectory: str
    samples: int
    unreachable: int = 0
    first_index: int | None = None
    first_position: list[float] | None = None
    reason: str | None = None
    miss_mm: float | None = None
    lead_in_unreachable: int = 0  # lead-in steps out of reach (not scored, not refused)

    def message(self) -> str:
        where = ", ".join(f"{c:.2f}" for c in self.first_position or [])
        return (
            f"trajectory {self.trajectory}: sample {self.first_index} at ({where}) mm is out of the controller "
            f"model's reach ({self.reason}{'' if self.miss_mm is None else f', missed by {self.miss_mm:.2f} mm'}); "
            f"{self.unreachable} of "
            f"{self.samples} samples are"
        )


def _drive(model: Any, n_pairs: int) -> Array:
    model.reset()
    command = np.zeros(n_pairs)
    model.solve(command)
    return command


def check_trajectories(
    exp: ExperimentFile, model: Any, trajectory: str | None = None, laps: int | None = None
) -> list[PathReach]:
    """The reachability of each trajectory `exp` runs (module docstring); [] for Exp 1. The check
    drives a copy of `model`: the run's own model is left exactly as it was."""
    proto = exp.protocol
    if not isinstance(proto, TrajectoryExperimentConfig):
        return []
    model = _copy(model)
    settings = exp.controller.qp
    free = replace(settings, dp_max_kpa=max(settings.p_max_kpa, settings.dp_max_kpa))  # no rate limit
    n_pairs = model.mesh.n_pairs  # the robot's actuators
    out = []
    for name in select_trajectories(exp, trajectory):
        samples = proto.samples(name)
        check_laps = samples.laps(laps or proto.laps) if np.any(samples.lap_offset) else 1
        n_lap = len(samples.points)
        command = _drive(model, n_pairs)
        reach = PathReach(name, 0)
        pressures: list[Array] = []  # at each tracking sample
        for tg in targets(exp, name, check_laps):
            lin = model.linearization()
            qp = solve_pressures(lin.tip, lin.W_ea, lin.W_aa, command, tg.desired, free)
            command = qp.pressures
            model.solve(command)
            if tg.phase != "track":
                reach.lead_in_unreachable += int(qp.unreachable)
                continue
            reach.samples += 1
            index = tg.lap * n_lap + tg.index
            pressures.append(command.copy())
            if qp.unreachable:
                _note(reach, index, tg.desired, "pressure bounds", qp.bounded_residual_mm)
                continue
            step = float(np.max(np.abs(pressures[-1] - pressures[-2]))) if len(pressures) > 1 else 0.0
            if step > settings.dp_max_kpa:
                reason = f"a step of {step:.0f} kPa, more than {settings.dp_max_kpa:g} kPa per control period"
                _note(reach, index, tg.desired, reason, None)
        out.append(reach)
    model.reset()
    return out


def _copy(model: Any) -> Any:
    """A copy of `model` to drive, or `model` itself (reset afterwards by ControlLoop.start) where
    it cannot be copied (a model that holds a module, as the deformable-section one does)."""
    try:
        return copy.deepcopy(model)
    except (TypeError, copy.Error, RecursionError):
        return model


def refuse_unreachable(reach: list[dict[str, Any]], refuse: bool) -> None:
    """UserError naming the first unreachable sample of the first trajectory that has one (when
    `refuse`); otherwise nothing."""
    bad = [r for r in reach if r["unreachable"]]
    if refuse and bad:
        raise UserError(PathReach(**bad[0]).message() + " (--allow-unreachable runs it anyway)")


def _note(reach: PathReach, index: int, where: Array, reason: str, miss: float | None) -> None:
    reach.unreachable += 1
    if reach.first_index is None:
        reach.first_index, reach.first_position = index, [float(c) for c in where]
        reach.reason, reach.miss_mm = reason, None if miss is None else float(miss)


# --------------------------------------------------------------------------------------------
# the workspace at a height
# --------------------------------------------------------------------------------------------


@dataclass
class WorkspaceSlice:
    """The reachable region at height z (mm): per ray angle (degrees from +x) the radii where it
    starts and ends (NaN: the ray meets none of it), mm."""

    z: float
    angle_deg: list[float]
    r_inner_mm: list[float]
    r_outer_mm: list[float]
    solves: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


class _Reacher:
    """Brings the model to a target by QP steps without the rate limit (warm-started)."""

    def __init__(self, model: Any, settings: QPSettings, n_pairs: int, iterations: int = 8):
        self.model = model
        self.settings = replace(settings, dp_max_kpa=max(settings.p_max_kpa, settings.dp_max_kpa))
        self.command = _drive(model, n_pairs)
        self.iterations = iterations
        self.solves = 1

    def reach(self, target: Array) -> bool:
        tol = self.settings.unreachable_tol_mm
        for _ in range(self.iterations):
            lin = self.model.linearization()
            qp = solve_pressures(lin.tip, lin.W_ea, lin.W_aa, self.command, target, self.settings)
            step = float(np.max(np.abs(qp.pressures - self.command)))
            self.command = qp.pressures
            tip = self.model.solve(self.command).tip
            self.solves += 1
            miss = float(np.linalg.norm(tip - target))
            if qp.unreachable and step < 1.0:
                return False
            if miss <= tol and step < 1.0:
                return True
        return miss <= tol

    def restore(self, command: Array) -> None:
        self.command = command.copy()
        self.model.solve(self.command)
        self.solves += 1


def workspace_slice(
    model: Any,
    z: float,
    settings: QPSettings = QPSettings(),
    n_pairs: int = 3,
    rays: int = 24,
    r_max_mm: float = 60.0,
    dr_mm: float = 2.0,
    bisections: int = 3,
) -> WorkspaceSlice:
    """The reachable region of the controller's model at height z (module docstring)."""
    r = _Reacher(model, settings, n_pairs)
    angles = 360.0 * np.arange(rays) / rays
    inner, outer = [], []
    radii = np.arange(0.0, r_max_mm + 1e-9, dr_mm)
    for a in angles:
        u = np.array([math.cos(math.radians(a)), math.sin(math.radians(a)), 0.0])
        r.restore(np.zeros(n_pairs))
        first = last = None  # the current reachable stretch of the ray
        last_command = None
        for rad in radii:
            if r.reach(_on_ray(z, u, rad)):
                if first is None or (last is not None and rad - last > 1.5 * dr_mm):
                    first = rad  # a new stretch starts (below the rest height the axis is a point)
                last, last_command = rad, r.command.copy()
            elif first is not None and last is not None and last - first >= dr_mm:
                break  # past the outer edge of a stretch wider than one step
        if first is None or last is None or last_command is None:
            inner.append(math.nan)
            outer.append(math.nan)
            continue
        lo, hi = last, min(last + dr_mm, r_max_mm)
        for _ in range(bisections if last < r_max_mm else 0):
            mid = 0.5 * (lo + hi)
            r.restore(last_command)
            if r.reach(_on_ray(z, u, mid)):
                lo, last_command = mid, r.command.copy()
            else:
                hi = mid
        inside = first
        if first > 0.0:  # the region starts away from the axis: bisect its inner edge too
            lo_in, hi_in = first - dr_mm, first
            for _ in range(bisections):
                mid = 0.5 * (lo_in + hi_in)
                r.restore(last_command)
                if r.reach(_on_ray(z, u, mid)):
                    hi_in = mid
                else:
                    lo_in = mid
            inside = hi_in
        inner.append(float(inside))
        outer.append(float(lo))
    model.reset()
    return WorkspaceSlice(float(z), [float(a) for a in angles], inner, outer, r.solves)


def _on_ray(z: float, u: Array, radius: float) -> Array:
    return np.array([0.0, 0.0, z]) + radius * u


def axis_range(model: Any, settings: QPSettings = QPSettings(), n_pairs: int = 3) -> tuple[float, float]:
    """The tip heights on the axis at no pressure and at every pair at p_max (mm)."""
    model.reset()
    low = float(model.solve(np.zeros(n_pairs)).tip[2])
    high = float(model.solve(np.full(n_pairs, settings.p_max_kpa)).tip[2])
    model.reset()
    return low, high
