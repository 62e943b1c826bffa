"""The run's timing figures, from each step's /solver record: the controller's work per step, and
for a plant on the fixed-rate schedule (plants/schedule.py) the periods it kept and the deadlines
it missed. `LoopTiming.summary()` is the run summary's `timing`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

CONTROL_PARTS = ("controller", "qp", "model")  # the controller's side of a step (experiment/loop.py)


def percentiles(values: list[float]) -> dict[str, float]:
    """median, p99 and max of `values` (ms), rounded to µs."""
    a = np.asarray(values, float)
    return {
        "median": round(float(np.median(a)), 3),
        "p99": round(float(np.percentile(a, 99)), 3),
        "max": round(float(a.max()), 3),
    }


class LoopTiming:
    """Collects the steps' timing (see the module docstring)."""

    def __init__(self) -> None:
        self.control_ms: list[float] = []
        self.period_ms: list[float] = []
        self.target_ms: float | None = None
        self.missed = 0
        self.lateness_ms: list[float] = []

    def add(self, solver: dict[str, Any]) -> None:
        parts = solver.get("step_ms") or {}
        if all(k in parts for k in CONTROL_PARTS):
            self.control_ms.append(sum(float(parts[k]) for k in CONTROL_PARTS))
        if "period_ms" in solver:
            self.period_ms.append(float(solver["period_ms"]))
            self.target_ms = float(solver.get("period_target_ms", self.target_ms or 0.0))
            self.missed += bool(solver.get("deadline_missed"))
            self.lateness_ms.append(float(solver.get("lateness_ms", 0.0)))

    def summary(self) -> dict[str, Any] | None:
        """{control_ms: {median, p99, max}} and, on a fixed-rate plant, {period_ms, period_target_ms,
        jitter_ms (|period − target|), deadline_missed, lateness_ms}; None without steps."""
        if not self.control_ms:
            return None
        out: dict[str, Any] = {"steps": len(self.control_ms), "control_ms": percentiles(self.control_ms)}
        if self.period_ms:
            target = self.target_ms or float(np.median(self.period_ms))
            out.update(
                period_target_ms=round(target, 3),
                period_ms=percentiles(self.period_ms),
                jitter_ms=percentiles([abs(p - target) for p in self.period_ms]),
                deadline_missed=self.missed,
                lateness_ms=percentiles(self.lateness_ms),
            )
        return out


def describe(timing: dict[str, Any] | None) -> list[str]:
    """The summary's timing as lines for a person."""
    if not timing:
        return []
    c = timing["control_ms"]
    lines = [f"control step [ms]: median {c['median']:.2f}  p99 {c['p99']:.2f}  max {c['max']:.2f}"]
    if "period_ms" in timing:
        p, j = timing["period_ms"], timing["jitter_ms"]
        lines.append(
            f"period [ms] (target {timing['period_target_ms']:.1f}): median {p['median']:.2f}  p99 {p['p99']:.2f}"
            f"  max {p['max']:.2f}; jitter p99 {j['p99']:.2f}; deadlines missed {timing['deadline_missed']}"
            f" of {timing['steps']}"
        )
    return lines
