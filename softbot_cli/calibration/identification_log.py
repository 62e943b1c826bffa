"""The log of an identification run read back (docs/identification.md §2): each hold's static
sample and the pressure series, with the checks that the log is a complete identification run.

Only what the plant shows anyone is read: the commands, the applied pressures and the tracker's
positions (/pressure/command, /pressure/applied, /measured, /measured/middle), the holds' marks in
/desired and /events, and the protocol in /meta. Never /truth, never the plant's description
(only its kind, for the calibration file's name).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softbot_cli.errors import UserError
from softbot_cli.logs.mcap import RunLog, read_log

IDENTIFY = "identify"  # the /meta `experiment` of an identification run


@dataclass(frozen=True)
class HoldSample:
    """One hold's static sample: means over its sample steps."""

    index: int
    kind: str
    kpa: NDArray[np.float64]  # mean applied pressures
    tip: NDArray[np.float64]  # mean measured tip
    middle: NDArray[np.float64] | None
    n: int  # tracker samples averaged
    scatter: NDArray[np.float64]  # (n, 3) deviations of the tip samples from their mean


@dataclass
class IdentificationData:
    path: Path
    sha256: str
    plant: str  # the plant's kind (its name only: the fit reads nothing else of it)
    n_modules: int
    dt: float
    holds: list[HoldSample]
    command: NDArray[np.float64]  # (steps, pairs): the command of every period
    applied: NDArray[np.float64]  # (steps, pairs): the applied pressure at its end
    skipped: list[str] = field(default_factory=list)
    robot: str | None = None  # the plant's robot design (its /meta plant.robot; None: the paper's)

    def sample_scatter_mm(self) -> float:
        """Pooled per-axis standard deviation of the tip within the holds' sample windows: the
        tracker's noise, plus any motion still settling."""
        dev = [h.scatter for h in self.holds if h.n > 1]
        dof = sum(len(d) - 1 for d in dev) * 3
        return float(np.sqrt(sum(float((d**2).sum()) for d in dev) / dof)) if dof else float("nan")


def _end_reason(log: RunLog) -> tuple[str | None, int]:
    ends = [e for e in log.events if e.get("event") in ("experiment_end", "interrupted", "fault", "error")]
    return (str(ends[-1]["event"]), int(ends[-1].get("step", -1))) if ends else (None, -1)


def _per_step(msgs: list[dict[str, Any]], key: str = "kpa") -> dict[int, Any]:
    """step -> the first message of that step (the stop path's vent record repeats the last step)."""
    out: dict[int, Any] = {}
    for m in msgs:
        out.setdefault(int(m["step"]), m[key] if key else m)
    return out


def _xyz(m: dict[str, Any]) -> NDArray[np.float64]:
    return np.array([m["x"], m["y"], m["z"]], dtype=float)


def read_identification(path: str | Path) -> IdentificationData:
    """The holds' samples and the pressure series of an identification log. UserError (exit 2)
    when the log is not an identification run, is cut short, or did not run to its end."""
    p = Path(path)
    log = read_log(p)
    kind = log.meta.get("experiment")
    if kind != IDENTIFY:
        raise UserError(
            f"{p}: not an identification run (its /meta says experiment {kind!r}); "
            "make one with `softbot identify --plant …`"
        )
    if log.truncated:
        why = log.problems[0] if log.problems else "no MCAP footer"
        raise UserError(f"{p}: the log is truncated ({why}); the fit needs the complete identification run")
    reason, at = _end_reason(log)
    if reason != "experiment_end":
        raise UserError(
            f"{p}: the identification run ended with {reason or 'no end event'!r} at step {at}; run it again"
        )
    ident = log.meta.get("identification") or {}
    holds_meta = ident.get("holds") or []
    n_steps = int(log.meta.get("steps", 0))
    command, applied = (
        _per_step(log.messages.get("/pressure/command", [])),
        _per_step(log.messages.get("/pressure/applied", [])),
    )
    if not holds_meta or len(command) < n_steps or len(applied) < n_steps:
        raise UserError(
            f"{p}: the log has {len(applied)} of the protocol's {n_steps} steps; the fit needs the complete run"
        )
    data = IdentificationData(
        p,
        hashlib.sha256(p.read_bytes()).hexdigest(),
        log.plant,
        int(log.meta["n_modules"]),
        float(log.meta["dt"]),
        [],
        np.array([command[k] for k in range(n_steps)], dtype=float),
        np.array([applied[k] for k in range(n_steps)], dtype=float),
        robot=(log.meta.get("plant") or {}).get("robot"),
    )
    _collect_holds(log, holds_meta, data)
    return data


def _collect_holds(log: RunLog, holds_meta: list[dict[str, Any]], data: IdentificationData) -> None:
    windows: dict[int, list[int]] = {}
    for d in log.messages.get("/desired", []):
        if d.get("scored") and d.get("trajectory") == IDENTIFY:
            windows.setdefault(int(d["point"]), []).append(int(d["step"]))
    tips = _per_step(log.messages.get("/measured", []), "")
    mids = _per_step(log.messages.get("/measured/middle", []), "")
    applied = {k: row for k, row in enumerate(data.applied)}
    for h in holds_meta:
        i = int(h["index"])
        steps = [s for s in windows.get(i, []) if s in tips]
        if not windows.get(i):
            raise UserError(f"{data.path}: hold {i} has no sample steps in /desired; the fit needs the complete run")
        if not steps:
            data.skipped.append(f"hold {i}: the tracker saw no sample of it")
            continue
        tip = np.array([_xyz(tips[s]) for s in steps])
        mid_steps = [s for s in steps if s in mids]
        middle = np.mean([_xyz(mids[s]) for s in mid_steps], axis=0) if mid_steps else None
        kpa = np.mean([applied[s] for s in steps], axis=0)
        data.holds.append(
            HoldSample(i, str(h.get("kind", "hold")), kpa, tip.mean(axis=0), middle, len(steps), tip - tip.mean(axis=0))
        )
