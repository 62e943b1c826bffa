"""Metrics of run logs: one run aligned on its desired steps (`RunData`), its errors, their box
statistics, the pooled rows of the report's tables and the warnings of a run.

Definitions (all in mm):

- Tip error: Euclidean 3D distance between the measured and the desired tip at a step, over the
  *scored* steps only (``/desired.scored``; the lead-in is not scored). A step without a
  ``/measured`` message (tracker missed) is left out and counted in a warning.
- True tip error (virtual plants, which log ``/truth``): the noise-free tip vs desired over the
  scored steps that have a ``/truth`` sample (also those the tracker missed). Beside the measured
  error it shows how much of it is tracker noise.
- Middle error (exp3, two modules) and, alike, each other tracker's error (``junction-1``,
  ``junction-2`` of three modules): measured tracker vs *simulated* tracker — the controller's
  model prediction of the junction — because the protocol gives no desired middle. It measures
  how well the model predicts the shape, not how well the middle is controlled.
- Runs of a robot design other than the paper's (``/meta`` robot) have their own rows, titled
  with the design, and no paper column: the paper measured its own robot only.
- A run's loop is its mode: `open`, `closed` (the paper's PI) or `closed-<kind>` for another
  closed-loop controller (`controller.kind` in /meta, e.g. `closed-ilc`); each mode has its own
  rows and its own line in every figure, and is compared with the paper's closed loop.
- Exp 2/3 statistics per trajectory × mode (runs of the same plant, experiment, trajectory and
  mode are pooled): median, 25th/75th percentiles (numpy's default linear interpolation, as
  matplotlib's box plots), maximum non-outlier = the largest value ≤ Q3 + 1.5 IQR (matplotlib's
  upper whisker), the number of outliers (beyond either whisker), n, and the paper's median.
- Exp 1: a point's error is the error at the last step of its hold (``hold_last``); per point the
  mean over the repetitions; overall mean and maximum over every (point, repetition); the worst
  point is the one with the largest mean. The paper's "maximum error" (10.2 mm open loop) is set
  beside our maximum over all holds.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softbot_cli.logs.mcap import RunLog, tracker_topic
from softbot_cli.paper_results import PAPER, paper_max_non_outlier, paper_median

# A run's "loop" in the report is its mode: open, closed (the paper's PI) or closed-<kind> for
# another closed-loop controller (controller.kind in /meta), so that runs of different controllers
# are compared, never pooled.
LOOPS = ("open", "closed", "closed-ilc")
QUANTITIES = {
    "tip": "tip",
    "tip_true": "tip (true)",
    "middle": "middle vs model",
    "middle_true": "middle vs model (true)",
}
#: the designs whose runs are set beside the paper's numbers (None: a log without a robot in /meta)
PAPER_ROBOTS = (None, "paper-1module", "paper-2module")


def tracker_quantities(name: str) -> tuple[str, str]:
    """The quantities of a tracker other than the tip: measured and noise-free, vs the model."""
    return name, f"{name}_true"


def quantity_label(q: str) -> str:
    """How tables and figures name a quantity ("junction-1 vs model (true)")."""
    if q in QUANTITIES:
        return QUANTITIES[q]
    name, true = (q.removesuffix("_true"), True) if q.endswith("_true") else (q, False)
    return f"{name} vs model" + (" (true)" if true else "")


# Panel / row order of the paper's figures (Fig. 8: R20, R30, C30, C40; Fig. 10: C80, R60).
TRAJECTORY_ORDER = ("R20", "R30", "C30", "C40", "C80", "R60", "points")
EXPERIMENT_TITLES = {
    "exp1": "Experiment 1 — point-to-point (one module)",
    "exp2": "Experiment 2 — trajectory tracking (one module)",
    "exp3": "Experiment 3 — trajectory tracking (two modules)",
}


# ---------------------------------------------------------------------------------------------
# Statistics
# ---------------------------------------------------------------------------------------------


def box_stats(values: Iterable[float]) -> dict[str, Any]:
    """Box-plot statistics with matplotlib's rule (whis = 1.5): quartiles by numpy's linear
    percentiles, whiskers at the most extreme data within 1.5 IQR of the box, outliers beyond."""
    v = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return {
            "n": 0,
            "median": None,
            "p25": None,
            "p75": None,
            "min_non_outlier": None,
            "max_non_outlier": None,
            "outliers": 0,
            "max": None,
            "mean": None,
        }
    q1, med, q3 = np.percentile(v, [25.0, 50.0, 75.0])
    iqr = q3 - q1
    inside = v[(v >= q1 - 1.5 * iqr) & (v <= q3 + 1.5 * iqr)]
    return {
        "n": n,
        "median": float(med),
        "p25": float(q1),
        "p75": float(q3),
        "min_non_outlier": float(inside.min()),
        "max_non_outlier": float(inside.max()),
        "outliers": int(n - inside.size),
        "max": float(v.max()),
        "mean": float(v.mean()),
    }


# ---------------------------------------------------------------------------------------------
# One run, aligned on its desired steps
# ---------------------------------------------------------------------------------------------


@dataclass
class RunData:
    """A run's /desired steps with every position topic aligned to them (NaN where absent)."""

    log: RunLog
    name: str
    step: NDArray[np.int64]
    t: NDArray[np.float64]
    desired: NDArray[np.float64]
    trajectory: NDArray[np.str_]
    lap: NDArray[np.int64]
    point: NDArray[np.int64]
    scored: NDArray[np.bool_]
    hold_last: NDArray[np.bool_]
    pos: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    @property
    def experiment(self) -> str:
        return self.log.experiment

    @property
    def loop(self) -> str:
        """The run's mode: open, closed (PI) or closed-<controller kind> (see LOOPS)."""
        return run_mode(self.log.loop, (self.log.meta.get("controller") or {}).get("kind", "pi"))

    @property
    def plant(self) -> str:
        return self.log.plant

    @property
    def robot(self) -> str | None:
        """The run's robot design (/meta robot.name; None: a log that does not say)."""
        robot = self.log.meta.get("robot")
        name = robot.get("name") if isinstance(robot, dict) else None
        return str(name) if name is not None else None

    @property
    def paper_robot(self) -> bool:
        return self.robot in PAPER_ROBOTS

    def trackers(self) -> list[str]:
        """The run's trackers other than the tip, in log order (those with a /simulated or /measured series)."""
        seen: dict[str, None] = {}
        for topic in self.pos:
            named = tracker_topic(topic)
            if named is not None and named[0] in ("simulated", "measured"):
                seen.setdefault(named[1], None)
        return list(seen)

    def quantities(self) -> list[str]:
        """tip, tip_true, then each tracker's two quantities (tracker_quantities)."""
        return ["tip", "tip_true", *(q for name in self.trackers() for q in tracker_quantities(name))]

    def error(self, quantity: str) -> NDArray[np.float64]:
        """Per-step error (mm) for a quantity (tip, tip_true, <tracker>, <tracker>_true); NaN where a
        sample is missing."""
        if quantity in ("tip", "tip_true"):
            a, b = ("/measured" if quantity == "tip" else "/truth"), None
        else:
            name = quantity.removesuffix("_true")
            a = f"/truth/{name}" if quantity.endswith("_true") else f"/measured/{name}"
            b = f"/simulated/{name}"
        ref = self.desired if b is None else self.pos.get(b)
        got = self.pos.get(a)
        if got is None or ref is None:
            return np.full(len(self.step), np.nan)
        return np.linalg.norm(got - ref, axis=1)

    def has(self, quantity: str) -> bool:
        return bool(np.isfinite(self.error(quantity)).any())

    def trajectories(self) -> list[str]:
        seen: dict[str, None] = {}
        for name in self.trajectory:
            seen.setdefault(str(name), None)
        return list(seen)

    def mask(self, trajectory: str) -> NDArray[np.bool_]:
        """Scored steps of a trajectory."""
        return (self.trajectory == trajectory) & self.scored


def align_to_steps(
    step: NDArray[np.int64], series_step: NDArray[np.int64], values: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Rows of `values` at the given steps (last sample wins on duplicates); NaN where missing."""
    out = np.full((len(step), values.shape[1]), np.nan)
    if len(series_step) == 0 or len(step) == 0:
        return out
    order = np.argsort(series_step, kind="stable")
    s_sorted = series_step[order]
    idx = np.searchsorted(s_sorted, step, side="right") - 1
    ok = (idx >= 0) & (s_sorted[np.clip(idx, 0, None)] == step)
    out[ok] = values[order[idx[ok]]]
    return out


def run_data(log: RunLog) -> RunData:
    msgs = log.messages.get("/desired", [])
    d = log.positions.get("/desired")
    if d is None or not msgs:
        return RunData(
            log,
            log.path.stem,
            np.zeros(0, np.int64),
            np.zeros(0),
            np.zeros((0, 3)),
            np.array([], dtype=str),
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            np.zeros(0, bool),
            np.zeros(0, bool),
        )

    def ints(key: str, default: int) -> NDArray[np.int64]:
        return np.array(
            [m.get(key) if isinstance(m.get(key), int) and not isinstance(m.get(key), bool) else default for m in msgs],
            dtype=np.int64,
        )

    default_traj = "points" if log.experiment == "exp1" else "?"
    rd = RunData(
        log=log,
        name=log.path.stem,
        step=d.step,
        t=d.t,
        desired=d.xyz,
        trajectory=np.array([str(m.get("trajectory") or default_traj) for m in msgs]),
        lap=ints("lap", 0),
        point=ints("point", -1),
        scored=np.array([m.get("scored", True) is True for m in msgs]),
        hold_last=np.array([m.get("hold_last", False) is True for m in msgs]),
    )
    for topic, series in log.positions.items():
        if topic != "/desired":
            rd.pos[topic] = align_to_steps(rd.step, series.step, series.xyz)
    return rd


# ---------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------


def group_runs(
    runs: Sequence[RunData], key: Callable[[RunData], tuple[Any, ...]]
) -> dict[tuple[Any, ...], list[RunData]]:
    groups: dict[tuple[Any, ...], list[RunData]] = {}
    for r in runs:
        groups.setdefault(key(r), []).append(r)
    return groups


def run_mode(loop: str, kind: str) -> str:
    """open, closed (the paper's PI) or closed-<kind>."""
    return f"{loop}-{kind}" if loop == "closed" and kind not in ("pi", "", None) else loop


def mode_label(mode: str) -> str:
    """How figures name a mode: open loop, closed loop (PI), closed loop (<kind>)."""
    if mode == "closed":
        return "closed loop (PI)"
    if mode.startswith("closed-"):
        return f"closed loop ({mode.removeprefix('closed-')})"
    return f"{mode} loop"


def paper_loop(mode: str) -> str:
    """The paper's column for a mode: every closed-loop controller is compared with its closed loop."""
    return "closed" if mode.startswith("closed") else mode


def loop_sort_key(loop: str) -> int:
    return LOOPS.index(loop) if loop in LOOPS else len(LOOPS)


def trajectory_sort_key(name: str) -> tuple[int, str]:
    return (TRAJECTORY_ORDER.index(name) if name in TRAJECTORY_ORDER else len(TRAJECTORY_ORDER), name)


def tracking_rows(runs: Sequence[RunData]) -> list[dict[str, Any]]:
    """Exp 2/3 (and any non-exp1 run): statistics per plant × trajectory × loop × quantity."""
    cells: dict[tuple[str, str, str, str, str], list[RunData]] = {}
    for r in runs:
        if r.experiment == "exp1":
            continue
        for traj in r.trajectories():
            if r.mask(traj).any():
                design = "" if r.paper_robot else str(r.robot)
                cells.setdefault((r.experiment, design, r.plant, traj, r.loop), []).append(r)
    rows = []
    for (exp, design, plant, traj, loop), members in sorted(
        cells.items(),
        key=lambda kv: (kv[0][0], kv[0][1], kv[0][2], trajectory_sort_key(kv[0][3]), loop_sort_key(kv[0][4])),
    ):
        quantities: dict[str, None] = {}
        for r in members:
            quantities.update(dict.fromkeys(r.quantities()))
        for q in quantities:
            if q != "tip" and not any(r.has(q) for r in members):
                continue
            values = np.concatenate([r.error(q)[r.mask(traj)] for r in members])
            row: dict[str, Any] = {"experiment": exp, "plant": plant, "trajectory": traj, "loop": loop, "quantity": q}
            if design:
                row["robot"] = design
            row.update(box_stats(values))
            row["runs"] = [r.name for r in members]
            paper = q == "tip" and not design
            row["paper_median"] = paper_median(exp, traj, paper_loop(loop)) if paper else None
            row["paper_max_non_outlier"] = paper_max_non_outlier(exp, traj, paper_loop(loop)) if paper else None
            rows.append(row)
    return rows


def _fmt_point(xyz: NDArray[np.float64] | Sequence[float]) -> list[float]:
    return [float(round(v, 3)) for v in xyz]


def exp1_point_errors(
    r: RunData, quantity: str = "tip"
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Exp 1 rule: one error per hold, at its last step. Returns (point index, desired xyz, error)."""
    m = r.scored & r.hold_last
    return r.point[m], r.desired[m], r.error(quantity)[m]


def exp1_rows(runs: Sequence[RunData]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Exp 1 summary per plant × loop, and the per-point table."""
    summary, points = [], []
    paper = PAPER["experiment_1"]
    groups = group_runs([r for r in runs if r.experiment == "exp1"], lambda r: (r.plant, r.loop))
    for (plant, loop), members in sorted(groups.items(), key=lambda kv: (kv[0][0], loop_sort_key(kv[0][1]))):
        idx = np.concatenate([exp1_point_errors(r)[0] for r in members])
        where = np.concatenate([exp1_point_errors(r)[1] for r in members]).reshape(-1, 3)
        err = np.concatenate([exp1_point_errors(r)[2] for r in members])
        has_truth = any(r.has("tip_true") for r in members)
        err_true = np.concatenate([exp1_point_errors(r, "tip_true")[2] for r in members]) if has_truth else None
        per_point = []
        for p in np.unique(idx):
            sel = idx == p
            e = err[sel]
            e = e[np.isfinite(e)]
            row = {
                "plant": plant,
                "loop": loop,
                "point": int(p),
                "desired": _fmt_point(where[sel][0]),
                "n": int(e.size),
                "mean": float(e.mean()) if e.size else None,
                "max": float(e.max()) if e.size else None,
            }
            if err_true is not None:
                et = err_true[sel]
                et = et[np.isfinite(et)]
                row["mean_true"] = float(et.mean()) if et.size else None
            per_point.append(row)
        points.extend(per_point)
        finite = err[np.isfinite(err)]
        scored = [p for p in per_point if p["mean"] is not None]
        worst = max(scored, key=lambda p: p["mean"]) if scored else None
        row = {
            "plant": plant,
            "loop": loop,
            "n_holds": int(finite.size),
            "n_missing": int(err.size - finite.size),
            "mean": float(finite.mean()) if finite.size else None,
            "max": float(finite.max()) if finite.size else None,
            "worst_point": worst["point"] if worst else None,
            "worst_point_desired": worst["desired"] if worst else None,
            "worst_point_mean": worst["mean"] if worst else None,
            "runs": [r.name for r in members],
            "paper_mean": paper["mean_error_mm"].get(paper_loop(loop)),
            "paper_max": paper["max_error_mm"].get(paper_loop(loop)),
            "paper_worst_point": paper["open_loop_worst_point"] if loop == "open" else None,
        }
        if err_true is not None:
            ft = err_true[np.isfinite(err_true)]
            row["mean_true"] = float(ft.mean()) if ft.size else None
            row["max_true"] = float(ft.max()) if ft.size else None
        summary.append(row)
    return summary, points


# ---------------------------------------------------------------------------------------------
# Warnings
# ---------------------------------------------------------------------------------------------


def run_warnings(r: RunData) -> list[str]:
    log = r.log
    out = []
    if log.truncated:
        last = log.last_step
        at = f" (step {last})" if last is not None else ""
        out.append(f"{log.path.name}: cut short at t = {log.last_time:.2f} s{at}; reported up to there")
    out.extend(f"{log.path.name}: {p}" for p in log.problems if "without the MCAP footer" not in p)
    if r.experiment not in EXPERIMENT_TITLES:
        out.append(f"{log.path.name}: unknown experiment {r.experiment!r} in /meta; reported as trajectory tracking")
    if not r.scored.any():
        out.append(f"{log.path.name}: no scored steps")
    missing = r.scored & ~np.isfinite(r.error("tip"))
    if missing.any():
        out.append(
            f"{log.path.name}: no tip measurement at {int(missing.sum())} scored step(s); left out of the errors"
        )
    names = [str(e.get("event")) for e in log.events]
    if names.count("unreachable"):
        out.append(f"{log.path.name}: {names.count('unreachable')} target(s) flagged unreachable by the inverse model")
    for e in log.events:
        if e.get("event") in ("fault", "interrupted", "error"):
            detail = f": {e['message']}" if isinstance(e.get("message"), str) else ""
            out.append(f"{log.path.name}: run {e['event']} at t = {float(e.get('t', 0)):.2f} s{detail}")
    return out
