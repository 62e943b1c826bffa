"""Tracking errors of a run: per trajectory (Exp 2, 3) and per point (Exp 1), from the scored
steps' measured tips (docs/design.md §14)."""

from __future__ import annotations

from typing import Any

import numpy as np

from softbot_cli.experiment.protocol import Target


class Scorer:
    """Collects |measured − desired| of the scored steps."""

    def __init__(self, points: bool):
        self.points = points  # Exp 1: score per point and repetition
        self.errors: dict[str, list[float]] = {}
        self.point_errors: list[tuple[int, int, float]] = []  # (repetition, point, error)

    def add(self, target: Target, measured: np.ndarray | None) -> None:
        if measured is None or not target.scored:
            return
        e = float(np.linalg.norm(measured - target.desired))
        if self.points:
            self.point_errors.append((target.lap, target.index, e))
        else:
            self.errors.setdefault(target.trajectory, []).append(e)

    def running(self, trajectory: str) -> float | None:
        """The figure a progress line shows: the trajectory's median (Exp 1: the mean) so far."""
        if self.points:
            return float(np.mean([e for *_, e in self.point_errors])) if self.point_errors else None
        e = self.errors.get(trajectory)
        return float(np.median(e)) if e else None

    def summary(self) -> tuple[dict[str, dict[str, float]], list[dict[str, Any]] | None]:
        return summarize(self.errors, self.point_errors if self.points else None)


def summarize(errors: dict[str, list[float]], exp1: list[tuple[int, int, float]] | None):
    """({trajectory: median, p25, p75, max, n}, Exp 1 per-point mean/max or None)."""
    traj = {}
    for name, e in errors.items():
        if not e:
            continue
        a = np.asarray(e)
        traj[name] = {
            "median_mm": float(np.median(a)),
            "p25_mm": float(np.percentile(a, 25)),
            "p75_mm": float(np.percentile(a, 75)),
            "max_mm": float(a.max()),
            "n": int(len(a)),
        }
    points = None
    if exp1:
        by_point: dict[int, list[float]] = {}
        for _, j, err in exp1:
            by_point.setdefault(j, []).append(err)
        points = [
            {"point": j, "mean_mm": float(np.mean(v)), "max_mm": float(np.max(v)), "n": len(v)}
            for j, v in sorted(by_point.items())
        ]
        allv = np.array([e for _, _, e in exp1])
        traj["points"] = {
            "mean_mm": float(allv.mean()),
            "max_mm": float(allv.max()),
            "median_mm": float(np.median(allv)),
            "n": int(len(allv)),
        }
    return traj, points
