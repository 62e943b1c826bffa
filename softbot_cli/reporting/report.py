"""`softbot report`: metrics, tables and figures from run logs (docs/design.md §15, paper Figs. 6–11).

Definitions (all in mm):

- Tip error: Euclidean 3D distance between the measured and the desired tip at a step, over the
  *scored* steps only (``/desired.scored``; the lead-in is not scored). A step without a
  ``/measured`` message (tracker missed) is left out and counted in a warning.
- True tip error (virtual plants, which log ``/truth``): the noise-free tip vs desired over the
  scored steps that have a ``/truth`` sample (also those the tracker missed). Beside the measured
  error it shows how much of it is tracker noise.
- Middle error (exp3, two modules): measured middle vs *simulated* middle — the controller's
  model prediction of the junction — because the protocol gives no desired middle. It measures
  how well the model predicts the shape, not how well the middle is controlled.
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

Layout: `report(paths, out)` dispatches — log files go to `report_logs`; a directory goes to
`report_directory`, sweep reports (softbot_cli.reporting.sweeps). `report_logs` = read → analyse
(`RunData`, `tracking_rows`, `exp1_rows`) → figures (`figures_for`) → `write_markdown` /
`write_html`. Figures use matplotlib's object API on the Agg canvas (no screen, no pyplot state).
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.ticker import MaxNLocator
from numpy.typing import NDArray

from softbot_cli.errors import UserError
from softbot_cli.logs.mcap import RunLog, read_log
from softbot_cli.paper_results import PAPER, paper_max_non_outlier, paper_median
from softbot_cli.reporting.render import (
    PAGE_CSS,
    FigureFile,
    Table,
    html_table,
    md_table,
    new_figure,
    safe_name,
    save_figure,
)

# One colour per series, the same in every figure (paper §IV-C).
COLORS = {"desired": "red", "simulated": "green", "open": "magenta", "closed": "blue", "closed-ilc": "darkorange"}
LOOP_STYLE = {"open": ":", "closed": "-", "closed-ilc": "-"}  # Fig. 11: open loop dotted, closed loop solid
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

    def error(self, quantity: str) -> NDArray[np.float64]:
        """Per-step error (mm) for a quantity of `QUANTITIES`; NaN where a sample is missing."""
        a, b = {
            "tip": ("/measured", None),
            "tip_true": ("/truth", None),
            "middle": ("/measured/middle", "/simulated/middle"),
            "middle_true": ("/truth/middle", "/simulated/middle"),
        }[quantity]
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


def _align(step: NDArray[np.int64], series_step: NDArray[np.int64], values: NDArray[np.float64]) -> NDArray[np.float64]:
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
            rd.pos[topic] = _align(rd.step, series.step, series.xyz)
    return rd


# ---------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------


def _group(runs: Sequence[RunData], key: Callable[[RunData], tuple[Any, ...]]) -> dict[tuple[Any, ...], list[RunData]]:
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


def _loop_order(loop: str) -> int:
    return LOOPS.index(loop) if loop in LOOPS else len(LOOPS)


def _traj_order(name: str) -> tuple[int, str]:
    return (TRAJECTORY_ORDER.index(name) if name in TRAJECTORY_ORDER else len(TRAJECTORY_ORDER), name)


def tracking_rows(runs: Sequence[RunData]) -> list[dict[str, Any]]:
    """Exp 2/3 (and any non-exp1 run): statistics per plant × trajectory × loop × quantity."""
    cells: dict[tuple[str, str, str, str], list[RunData]] = {}
    for r in runs:
        if r.experiment == "exp1":
            continue
        for traj in r.trajectories():
            if r.mask(traj).any():
                cells.setdefault((r.experiment, r.plant, traj, r.loop), []).append(r)
    rows = []
    for (exp, plant, traj, loop), members in sorted(
        cells.items(), key=lambda kv: (kv[0][0], kv[0][1], _traj_order(kv[0][2]), _loop_order(kv[0][3]))
    ):
        for q in QUANTITIES:
            if q != "tip" and not any(r.has(q) for r in members):
                continue
            values = np.concatenate([r.error(q)[r.mask(traj)] for r in members])
            row: dict[str, Any] = {"experiment": exp, "plant": plant, "trajectory": traj, "loop": loop, "quantity": q}
            row.update(box_stats(values))
            row["runs"] = [r.name for r in members]
            row["paper_median"] = paper_median(exp, traj, paper_loop(loop)) if q == "tip" else None
            row["paper_max_non_outlier"] = paper_max_non_outlier(exp, traj, paper_loop(loop)) if q == "tip" else None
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
    groups = _group([r for r in runs if r.experiment == "exp1"], lambda r: (r.plant, r.loop))
    for (plant, loop), members in sorted(groups.items(), key=lambda kv: (kv[0][0], _loop_order(kv[0][1]))):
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


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------


def _legend(ax: Any, **kw: Any) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, **kw)


def _by_loop(members: Sequence[RunData], traj: str | None = None) -> dict[str, RunData]:
    """The first run of each loop (with scored steps of `traj`, if given): figures show one run per
    loop, tables pool them."""
    out: dict[str, RunData] = {}
    for r in members:
        if traj is None or r.mask(traj).any():
            out.setdefault(r.loop, r)
    return out


def _loops_sorted(d: dict[str, RunData]) -> list[str]:
    return sorted(d, key=_loop_order)


def _loop_color(loop: str) -> str:
    return COLORS.get(loop, "black")


def _rel_time(r: RunData, traj: str) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    m = r.mask(traj)
    t0 = r.t[m][0] if m.any() else 0.0
    return m, r.t - t0


def _closed_ring(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """A lap's desired points, closed by its first point when its end is within 1.5 median steps
    of its start (a circle, a figure-eight), left open otherwise (a path run once, a helix's lap)."""
    if len(points) < 3:
        return points
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    gap = float(np.linalg.norm(points[-1] - points[0]))
    return np.vstack([points, points[:1]]) if gap <= 1.5 * float(np.median(steps)) else points


def fig_xy_tracking(members: Sequence[RunData], trajectories: list[str], title: str) -> Any:
    """Figs. 7/9: x-y path of the first scored lap: desired, model, measured open and closed."""
    n = len(trajectories)
    cols = min(n, 2)
    rows = math.ceil(n / cols)
    fig = new_figure(5.0 * cols, 4.6 * rows)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, traj in zip(axes, trajectories):
        loops = _by_loop(members, traj)
        drawn_ref = False
        sim_src = loops.get("open") or next(iter(loops.values()))
        for loop in _loops_sorted(loops):
            r = loops[loop]
            m = r.mask(traj)
            if not m.any():
                continue
            first_lap = r.lap[m][0]
            lap = m & (r.lap == first_lap)
            if not drawn_ref:  # a closed path's lap ends where it starts; an open one does not
                ring = _closed_ring(r.desired[lap])
                ax.plot(ring[:, 0], ring[:, 1], color=COLORS["desired"], lw=1.5, label="desired")
                drawn_ref = True
            if r is sim_src and "/simulated" in r.pos:
                sim = r.pos["/simulated"][lap]
                ax.plot(
                    sim[:, 0],
                    sim[:, 1],
                    color=COLORS["simulated"],
                    lw=1.0,
                    ls="--",
                    label=f"simulated ({mode_label(loop)})",
                )
            if "/measured" in r.pos:
                meas = r.pos["/measured"][lap]
                ax.plot(
                    meas[:, 0],
                    meas[:, 1],
                    color=_loop_color(loop),
                    lw=1.0,
                    marker=".",
                    ms=3,
                    label=f"measured, {mode_label(loop)}",
                )
        ax.set_title(f"{traj}, first lap")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        _legend(ax, fontsize=7, loc="best")
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle(title)
    return fig


def fig_xy_points(members: Sequence[RunData], title: str) -> Any:
    """Fig. 6a: desired points, model and measured tips at the end of each hold (every repetition)."""
    fig = new_figure(6.0, 5.4)
    ax = fig.subplots()
    loops = _by_loop(members)
    sim_src = loops.get("open") or next(iter(loops.values()))
    ref_done = False
    for loop in _loops_sorted(loops):
        r = loops[loop]
        m = r.scored & r.hold_last
        if not m.any():
            continue
        if not ref_done:
            uniq = np.unique(r.desired[m], axis=0)
            ax.scatter(uniq[:, 0], uniq[:, 1], s=60, marker="x", color=COLORS["desired"], label="desired", zorder=3)
            ref_done = True
        if r is sim_src and "/simulated" in r.pos:
            s = r.pos["/simulated"][m]
            ax.scatter(
                s[:, 0],
                s[:, 1],
                s=14,
                marker="o",
                facecolors="none",
                edgecolors=COLORS["simulated"],
                label=f"simulated ({mode_label(loop)})",
            )
        if "/measured" in r.pos:
            p = r.pos["/measured"][m]
            ax.scatter(p[:, 0], p[:, 1], s=8, color=_loop_color(loop), label=f"measured, {mode_label(loop)}")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    _legend(ax, fontsize=8, loc="best")
    ax.set_title(title)
    return fig


def fig_boxplots(members: Sequence[RunData], trajectories: list[str], quantities: list[str], title: str) -> Any:
    """Figs. 8/10: error box plots per trajectory, open vs closed loop (+ = outlier; ◆ = paper median)."""
    n = len(trajectories)
    rows = len(quantities)
    fig = new_figure(max(3.0 * n, 4.5), 3.8 * rows)
    axes = fig.subplots(rows, n, squeeze=False)
    for qi, q in enumerate(quantities):
        for ti, traj in enumerate(trajectories):
            ax = axes[qi, ti]
            data, labels, colors, papers = [], [], [], []
            for loop in sorted({r.loop for r in members}, key=_loop_order):
                rs = [r for r in members if r.loop == loop and r.mask(traj).any()]
                if not rs:
                    continue
                v = np.concatenate([r.error(q)[r.mask(traj)] for r in rs])
                v = v[np.isfinite(v)]
                if v.size == 0:
                    continue
                data.append(v)
                labels.append(loop)
                colors.append(_loop_color(loop))
                papers.append(paper_median(members[0].experiment, traj, paper_loop(loop)) if q == "tip" else None)
            if data:
                bp = ax.boxplot(data, whis=1.5, widths=0.5, sym="+")
                ax.set_xticks(np.arange(1, len(labels) + 1))
                ax.set_xticklabels(labels)
                for i, c in enumerate(colors):
                    bp["boxes"][i].set_color(c)
                    for part in ("whiskers", "caps"):
                        for line in bp[part][2 * i : 2 * i + 2]:
                            line.set_color(c)
                    bp["fliers"][i].set_markeredgecolor(c)
                    bp["medians"][i].set_color("black")
                xs = [i + 1.32 for i, p in enumerate(papers) if p is not None]
                ys = [p for p in papers if p is not None]
                if xs:
                    ax.scatter(xs, ys, marker="D", s=22, color="grey", zorder=3, label="paper median")
                    _legend(ax, fontsize=7, loc="best")
            ax.set_title(f"{traj}: {QUANTITIES[q]}")
            ax.set_ylabel("error (mm)")
            ax.set_xlabel("loop")
            ax.set_ylim(bottom=0)
            ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(title)
    return fig


def fig_point_errors(members: Sequence[RunData], title: str) -> Any:
    """Fig. 6b/c: mean tip error per point of the table, open vs closed loop."""
    fig = new_figure(9.0, 4.2)
    ax = fig.subplots()
    loops = sorted({r.loop for r in members}, key=_loop_order)
    width = 0.8 / max(len(loops), 1)
    labels: dict[int, str] = {}
    for li, loop in enumerate(loops):
        idx_all, where_all, err_all = [], [], []
        for r in members:
            if r.loop != loop:
                continue
            i, w, e = exp1_point_errors(r)
            idx_all.append(i)
            where_all.append(w)
            err_all.append(e)
        if not idx_all:
            continue
        idx = np.concatenate(idx_all)
        where = np.concatenate(where_all).reshape(-1, 3)
        err = np.concatenate(err_all)
        pts, means = [], []
        for p in np.unique(idx):
            e = err[(idx == p) & np.isfinite(err)]
            if e.size:
                pts.append(int(p))
                means.append(float(e.mean()))
                labels.setdefault(int(p), "[" + ",".join(f"{v:g}" for v in where[idx == p][0]) + "]")
        ax.bar(
            np.array(pts) + (li - (len(loops) - 1) / 2) * width,
            means,
            width,
            color=_loop_color(loop),
            label=mode_label(loop),
        )
    ticks = sorted(labels)
    ax.set_xticks(ticks)
    ax.set_xticklabels([labels[k] for k in ticks], rotation=60, fontsize=7)
    ax.set_xlabel("desired point (mm)")
    ax.set_ylabel("mean tip error (mm)")
    ax.grid(True, axis="y", alpha=0.3)
    _legend(ax, fontsize=8)
    ax.set_title(title)
    return fig


def _pressure(r: RunData, topic: str = "/pressure/command") -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    msgs = r.log.messages.get(topic, [])
    steps = np.array([m.get("step", -1) for m in msgs], dtype=np.int64)
    width = max((len(m.get("kpa") or []) for m in msgs), default=0)
    kpa = np.full((len(msgs), width), np.nan)
    for i, m in enumerate(msgs):
        vals = [v if isinstance(v, (int, float)) else np.nan for v in (m.get("kpa") or [])]
        kpa[i, : len(vals)] = vals
    return steps, kpa


def fig_pressures(members: Sequence[RunData], traj: str, title: str) -> Any | None:
    """Fig. 11: commanded pressure per pair over time, open loop dotted, closed loop solid."""
    loops = _by_loop(members, traj)
    series = {}
    for loop, r in loops.items():
        steps, kpa = _pressure(r)
        m, trel = _rel_time(r, traj)
        if not m.any() or kpa.shape[1] == 0:
            continue
        at = _align(r.step[m], steps, kpa)
        series[loop] = (trel[m], at)
    if not series:
        return None
    n_pairs = max(v[1].shape[1] for v in series.values())
    cols = 3
    rows = math.ceil(n_pairs / cols)
    fig = new_figure(4.2 * cols, 3.0 * rows)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for k in range(n_pairs):
        ax = axes[k]
        for loop in sorted(series, key=_loop_order):
            t, kpa = series[loop]
            if k < kpa.shape[1]:
                ax.plot(
                    t,
                    kpa[:, k],
                    color=_loop_color(loop),
                    ls=LOOP_STYLE.get(loop, "-"),
                    lw=1.2,
                    label=mode_label(loop),
                )
        module = f", module {k // 3 + 1}" if n_pairs > 3 else ""
        ax.set_title(f"pair {k}{module}")
        ax.set_xlabel("time since first scored step (s)")
        ax.set_ylabel("commanded pressure (kPa)")
        ax.grid(True, alpha=0.3)
        _legend(ax, fontsize=7)
    for ax in axes[n_pairs:]:
        ax.set_visible(False)
    fig.suptitle(title)
    return fig


def fig_error_time(members: Sequence[RunData], trajectories: list[str], title: str) -> Any:
    """Tip error over time per trajectory, open and closed loop, with the lap boundaries."""
    n = len(trajectories)
    fig = new_figure(9.0, 2.8 * n + 0.6)
    axes = fig.subplots(n, 1, squeeze=False).ravel()
    for ax, traj in zip(axes, trajectories):
        loops = _by_loop(members, traj)
        bounds_done = False
        for loop in _loops_sorted(loops):
            r = loops[loop]
            m, trel = _rel_time(r, traj)
            if not m.any():
                continue
            e = r.error("tip")
            ax.plot(trel[m], e[m], color=_loop_color(loop), lw=0.9, label=mode_label(loop))
            if not bounds_done:
                lap = r.lap[m]
                starts = trel[m][np.r_[True, lap[1:] != lap[:-1]]]
                for i, ts in enumerate(starts):
                    ax.axvline(ts, color="grey", ls="--", lw=0.7, label="lap start" if i == 0 else None)
                bounds_done = True
        ax.set_title(traj)
        ax.set_xlabel("time since first scored step (s)")
        ax.set_ylabel("tip error (mm)")
        ax.set_ylim(bottom=0)
        ax.grid(True, alpha=0.3)
        _legend(ax, fontsize=7, loc="upper right")
    fig.suptitle(title)
    return fig


def lap_errors(r: RunData, traj: str, quantity: str = "tip") -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """(laps, error per lap): the median over a lap's scored steps of `traj`; Exp 1 ("points"):
    the mean over a repetition's holds (their last steps), as the paper scores them."""
    e = r.error(quantity)
    m = r.mask(traj) & np.isfinite(e)
    if traj == "points":
        m &= r.hold_last
    laps = np.unique(r.lap[m])
    stat = np.mean if traj == "points" else np.median
    return laps, np.array([float(stat(e[m & (r.lap == j)])) for j in laps])


def fig_error_per_lap(members: Sequence[RunData], trajectories: list[str], title: str) -> Any:
    """Tip error per lap (Exp 1: per repetition), one line per mode, the noise-free truth dashed
    where the plant logs it, the paper's figure for the closed loop as a grey line."""
    n = len(trajectories)
    cols = min(n, 2)
    rows = math.ceil(n / cols)
    fig = new_figure(5.0 * cols, 3.4 * rows + 0.6)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, traj in zip(axes, trajectories):
        loops = _by_loop(members, traj)
        for loop in _loops_sorted(loops):
            r = loops[loop]
            laps, med = lap_errors(r, traj)
            ax.plot(laps + 1, med, color=_loop_color(loop), marker="o", ms=3, lw=1.0, label=mode_label(loop))
            if r.has("tip_true"):
                laps_t, med_t = lap_errors(r, traj, "tip_true")
                ax.plot(laps_t + 1, med_t, color=_loop_color(loop), ls="--", lw=0.9, label=f"{mode_label(loop)}, truth")
        exp = members[0].experiment
        ref = (
            PAPER["experiment_1"]["mean_error_mm"].get("closed")
            if traj == "points"
            else paper_median(exp, traj, "closed")
        )
        if ref is not None:
            ax.axhline(float(ref), color="grey", lw=1.0, ls=":", label="paper, closed loop")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(traj if traj != "points" else "all points (mean per repetition)")
        ax.set_xlabel("lap" if traj != "points" else "repetition")
        ax.set_ylabel("tip error (mm)" + ("" if traj == "points" else ", median"))
        ax.set_ylim(bottom=0)
        ax.grid(True, alpha=0.3)
        _legend(ax, fontsize=7, loc="upper right")
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle(title)
    return fig


def figures_for(runs: Sequence[RunData], folder: Path) -> list[FigureFile]:
    """Every figure, per experiment × plant."""
    folder.mkdir(parents=True, exist_ok=True)
    out: list[FigureFile] = []
    groups = _group([r for r in runs if r.scored.any()], lambda r: (r.experiment, r.plant))
    for (exp, plant), members in sorted(groups.items()):
        stem = safe_name(f"{exp}-{plant}")
        label = f"{exp}, {plant} plant"
        trajectories: list[str] = []
        for r in members:
            for tr in r.trajectories():
                if tr not in trajectories and r.mask(tr).any():
                    trajectories.append(tr)
        trajectories.sort(key=_traj_order)
        if exp == "exp1":
            out.append(
                save_figure(
                    fig_xy_points(members, f"{label}: tip at the end of each hold"),
                    folder,
                    f"{stem}-xy",
                    f"{label}: x-y positions at the end of each hold (paper Fig. 6a)",
                )
            )
            out.append(
                save_figure(
                    fig_point_errors(members, f"{label}: mean tip error per point"),
                    folder,
                    f"{stem}-points",
                    f"{label}: mean tip error per point, open vs closed loop (paper Fig. 6b/c)",
                )
            )
        else:
            out.append(
                save_figure(
                    fig_xy_tracking(members, trajectories, f"{label}: x-y tracking"),
                    folder,
                    f"{stem}-xy",
                    f"{label}: x-y path of the first lap (paper Figs. 7/9)",
                )
            )
            quantities = ["tip"] + (["middle"] if any(r.has("middle") for r in members) else [])
            out.append(
                save_figure(
                    fig_boxplots(members, trajectories, quantities, f"{label}: tracking error"),
                    folder,
                    f"{stem}-box",
                    f"{label}: error box plots, open vs closed loop (paper Figs. 8/10)",
                )
            )
        for traj in trajectories:
            fig = fig_pressures(members, traj, f"{label}, {traj}: commanded pressure (open dotted, closed solid)")
            if fig is not None:
                out.append(
                    save_figure(
                        fig,
                        folder,
                        f"{stem}-pressure-{safe_name(traj)}",
                        f"{label}, {traj}: commanded pressures, open vs closed loop (paper Fig. 11)",
                    )
                )
        out.append(
            save_figure(
                fig_error_per_lap(members, trajectories, f"{label}: tip error per lap"),
                folder,
                f"{stem}-error-lap",
                f"{label}: tip error per lap (Exp 1: per repetition), every controller, with the truth",
            )
        )
        out.append(
            save_figure(
                fig_error_time(members, trajectories, f"{label}: tip error over time"),
                folder,
                f"{stem}-error-time",
                f"{label}: tip error over time with lap boundaries",
            )
        )
    return out


# ---------------------------------------------------------------------------------------------
# Markdown and HTML
# ---------------------------------------------------------------------------------------------


def _f(v: Any, digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(f"{x:g}" if isinstance(x, (int, float)) else str(x) for x in v) + "]"
    return str(v)


def _gains(controller: Any, key: str) -> Any:
    if not isinstance(controller, dict):
        return None
    for k in (key, key.upper(), key.capitalize(), f"{key[0]}_{key[1:]}"):
        if k in controller:
            return controller[k]
    gains = controller.get("gains")
    return _gains(gains, key) if isinstance(gains, dict) else None


def _young(calibration: Any) -> Any:
    if not isinstance(calibration, dict):
        return None
    for k in ("young_kpa", "E_kpa", "young", "E"):
        if k in calibration:
            return calibration[k]
    return None


def config_table(runs: Sequence[RunData]) -> Table:
    rows = []
    for r in runs:
        meta = r.log.meta
        protocol: dict[str, Any] = meta["protocol"] if isinstance(meta.get("protocol"), dict) else {}
        status = "cut short" if r.log.truncated else "complete"
        if r.log.problems and any("damaged" in p for p in r.log.problems):
            status += ", damaged"
        rows.append(
            [
                r.log.path.name,
                r.experiment,
                r.plant,
                r.loop,
                _f(meta.get("seed")),
                _f(meta.get("n_modules")),
                _f(_gains(meta.get("controller"), "kp")),
                _f(_gains(meta.get("controller"), "ki")),
                _f(_young(meta.get("calibration")), 1),
                _f(protocol.get("laps")),
                _f(meta.get("dt")),
                str(len(r.step)),
                f"{r.log.last_time:.1f}",
                status,
            ]
        )
    return Table(
        "Runs",
        [
            "log",
            "experiment",
            "plant",
            "loop",
            "seed",
            "modules",
            "K_p",
            "K_i",
            "calibration E (kPa)",
            "laps",
            "dt (s)",
            "steps",
            "last t (s)",
            "status",
        ],
        rows,
    )


def tracking_tables(rows: list[dict[str, Any]]) -> list[Table]:
    tables = []
    for (exp, plant), group in _group_rows(rows, ("experiment", "plant")).items():
        body = [
            [
                r["trajectory"],
                r["loop"],
                QUANTITIES[r["quantity"]],
                str(r["n"]),
                _f(r["median"]),
                _f(r["p25"]),
                _f(r["p75"]),
                _f(r["max_non_outlier"]),
                str(r["outliers"]),
                _f(r["max"]),
                _f(r["paper_median"], 1),
                _f(r["paper_max_non_outlier"], 1),
            ]
            for r in group
        ]
        note = (
            "tip: measured vs desired tip; (true): the noise-free /truth instead of the tracker. "
            "Pooled over the runs of each row. Paper: the paper's median tip error (and its maximum non-outlier, given for C30/C40 open loop)."
        )
        if exp == "exp3":
            note += (
                " middle vs model: measured middle vs the model's simulated middle (there is no desired middle),"
                " i.e. how well the model predicts the junction."
            )
        tables.append(
            Table(
                f"{EXPERIMENT_TITLES.get(exp, exp)}, {plant} plant: error (mm)",
                [
                    "trajectory",
                    "loop",
                    "error",
                    "n",
                    "median",
                    "p25",
                    "p75",
                    "max non-outlier",
                    "outliers",
                    "max",
                    "paper median",
                    "paper max non-outlier",
                ],
                body,
                note,
            )
        )
    return tables


def exp1_tables(summary: list[dict[str, Any]], points: list[dict[str, Any]]) -> list[Table]:
    tables = []
    for (plant,), group in _group_rows(summary, ("plant",)).items():
        has_true = any("mean_true" in r for r in group)
        headers = ["loop", "holds", "mean", "max", "worst point", "worst point mean"]
        headers += ["mean (true)", "max (true)"] if has_true else []
        headers += ["paper mean", "paper max", "paper worst point"]
        body = []
        for r in group:
            line = [
                r["loop"],
                str(r["n_holds"]),
                _f(r["mean"]),
                _f(r["max"]),
                _f(r["worst_point_desired"]),
                _f(r["worst_point_mean"]),
            ]
            line += [_f(r.get("mean_true")), _f(r.get("max_true"))] if has_true else []
            line += [_f(r["paper_mean"], 1), _f(r["paper_max"], 1), _f(r["paper_worst_point"])]
            body.append(line)
        tables.append(
            Table(
                f"{EXPERIMENT_TITLES['exp1']}, {plant} plant: tip error (mm)",
                headers,
                body,
                "A point's error is the error at the last step of its hold; mean and max over every "
                "(point, repetition); worst point = largest mean over its repetitions.",
            )
        )
    for (plant,), group in _group_rows(points, ("plant",)).items():
        loops = sorted({r["loop"] for r in group}, key=_loop_order)
        by_point: dict[int, dict[str, dict[str, Any]]] = {}
        for r in group:
            by_point.setdefault(r["point"], {})[r["loop"]] = r
        body = []
        for p in sorted(by_point):
            cells = by_point[p]
            desired = next(iter(cells.values()))["desired"]
            line = [str(p), _f(desired)]
            for loop in loops:
                c = cells.get(loop, {})
                line += [_f(c.get("mean")), _f(c.get("max"))]
            body.append(line)
        headers = ["point", "desired (mm)"] + [f"{loop} {k}" for loop in loops for k in ("mean", "max")]
        tables.append(Table(f"Experiment 1, {plant} plant: error per point (mm)", headers, body))
    return tables


def _group_rows(rows: list[dict[str, Any]], keys: tuple[str, ...]) -> dict[tuple[Any, ...], list[dict[str, Any]]]:
    out: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    return out


def _sections(result: dict[str, Any], runs: Sequence[RunData]) -> list[tuple[str, list[Table]]]:
    sections = [("Configuration", [config_table(runs)])]
    if result["tables"]["exp1"]:
        sections.append(("Experiment 1", exp1_tables(result["tables"]["exp1"], result["tables"]["exp1_points"])))
    if result["tables"]["tracking"]:
        sections.append(("Trajectory tracking", tracking_tables(result["tables"]["tracking"])))
    return sections


def write_markdown(path: Path, result: dict[str, Any], runs: Sequence[RunData], figures: list[FigureFile]) -> None:
    parts = [
        "# softbot report",
        "",
        f"Logs: {', '.join(r.log.path.name for r in runs)}. Errors in mm; paper numbers from "
        "the paper's §IV-C (reduced-FEM soft robot).",
        "",
    ]
    if result["warnings"]:
        parts += ["## Warnings", ""] + [f"- {w}" for w in result["warnings"]] + [""]
    for title, tables in _sections(result, runs):
        parts += [f"## {title}", ""] + [md_table(t) for t in tables]
    if figures:
        parts += ["## Figures", ""]
        for fig in figures:
            rel_png = fig.png.relative_to(path.parent).as_posix()
            rel_svg = fig.svg.relative_to(path.parent).as_posix()
            parts += [f"![{fig.caption}]({rel_png})", "", f"_{fig.caption}_ ([SVG]({rel_svg}))", ""]
    path.write_text("\n".join(parts))


def write_html(path: Path, result: dict[str, Any], runs: Sequence[RunData], figures: list[FigureFile]) -> None:
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>softbot report</title><style>{PAGE_CSS}</style></head><body>",
        "<h1>softbot report</h1>",
        f"<p>Logs: {html.escape(', '.join(r.log.path.name for r in runs))}. Errors in mm.</p>",
    ]
    if result["warnings"]:
        parts.append(
            "<h2>Warnings</h2><ul>"
            + "".join(f"<li class='warn'>{html.escape(w)}</li>" for w in result["warnings"])
            + "</ul>"
        )
    for title, tables in _sections(result, runs):
        parts.append(f"<h2>{html.escape(title)}</h2>" + "".join(html_table(t) for t in tables))
    if figures:
        parts.append("<h2>Figures</h2>")
        for fig in figures:
            data = base64.b64encode(fig.png.read_bytes()).decode()
            parts.append(
                f"<figure><img alt='{html.escape(fig.caption)}' src='data:image/png;base64,{data}'>"
                f"<figcaption>{html.escape(fig.caption)}</figcaption></figure>"
            )
    parts.append("</body></html>")
    path.write_text("\n".join(parts))


# ---------------------------------------------------------------------------------------------
# Entry points
# ---------------------------------------------------------------------------------------------


def default_out(paths: Sequence[Path]) -> Path:
    """reports/<first log's stem>/ for one log, reports/campaign/ for several."""
    name = paths[0].stem if len(paths) == 1 else "campaign"
    return Path("reports") / name


def report(paths: Sequence[str | Path], out: str | Path | None = None, figures: bool = True) -> dict[str, Any]:
    """`softbot report` dispatch: log files, or one directory (sweep reports, see `report_directory`)."""
    ps = [Path(p) for p in paths]
    if not ps:
        raise UserError("report: give at least one .mcap run log")
    missing = [p for p in ps if not p.exists()]
    if missing:
        raise UserError(f"{missing[0]}: no such file")
    dirs = [p for p in ps if p.is_dir()]
    if dirs:
        if len(ps) > 1:
            raise UserError(f"{dirs[0]}: give either one sweep directory or run log files, not both")
        return report_directory(ps[0], Path(out) if out is not None else None, figures)
    return report_logs(ps, Path(out) if out is not None else None, figures)


def report_directory(path: Path, out: Path | None, figures: bool = True) -> dict[str, Any]:
    """`softbot report SWEEP_DIR`: the sweep's table and error-vs-parameter plots, written by
    `sweep_report.report_sweep` into SWEEP_DIR/report/ (or `out`); the same kind of dict as
    `report_logs` (tables, figures, warnings; the table is tables.sweep)."""
    from softbot_cli.reporting.sweeps import report_sweep

    return report_sweep(path, out, figures)


def report_logs(paths: Sequence[Path], out: Path | None = None, figures: bool = True) -> dict[str, Any]:
    """Read the logs, compute the §11 tables, draw the figures (unless ``figures=False``), write
    report.md and report.html into ``out`` (default `default_out`). Returns the JSON result."""
    logs = [read_log(p) for p in paths]  # UserError on the first unreadable one
    runs = [run_data(log) for log in logs]
    names = [r.name for r in runs]
    for r in runs:
        if names.count(r.name) > 1:
            r.name = str(r.log.path)
    out_dir = out if out is not None else default_out(list(paths))
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"{out_dir}: cannot create the output folder ({e.strerror})") from None

    warnings: list[str] = []
    for r in runs:
        warnings.extend(run_warnings(r))
    tracking = tracking_rows(runs)
    exp1_summary, exp1_points = exp1_rows(runs)
    for row in tracking:
        if row["quantity"] == "tip" and len(row["runs"]) > 1:
            warnings.append(
                f"{row['experiment']} {row['plant']} {row['trajectory']} {row['loop']} loop: {len(row['runs'])} runs pooled"
            )
    for row in exp1_summary:
        if row["n_holds"] == 0:
            warnings.append(f"exp1 {row['plant']} {row['loop']} loop: no completed holds with a measurement")

    figure_files = figures_for(runs, out_dir / "figures") if figures else []
    result: dict[str, Any] = {
        "out": str(out_dir),
        "report_md": str(out_dir / "report.md"),
        "report_html": str(out_dir / "report.html"),
        "logs": [
            {
                "path": str(r.log.path),
                "experiment": r.experiment,
                "plant": r.plant,
                "loop": r.loop,
                "seed": r.log.meta.get("seed"),
                "steps": int(len(r.step)),
                "truncated": r.log.truncated,
                "last_time": r.log.last_time,
                "problems": r.log.problems,
            }
            for r in runs
        ],
        "tables": {"tracking": tracking, "exp1": exp1_summary, "exp1_points": exp1_points},
        "figures": [str(p) for f in figure_files for p in (f.png, f.svg)],
        "warnings": warnings,
    }
    write_markdown(out_dir / "report.md", result, runs, figure_files)
    write_html(out_dir / "report.html", result, runs, figure_files)
    return result


def summary_text(result: dict[str, Any]) -> str:
    """Human output of `softbot report`: the tables in plain text, the files, the warnings."""
    lines = []
    for row in result["tables"]["exp1"]:
        lines.append(
            f"exp1 {row['plant']} {row['loop']:10s} holds {row['n_holds']:4d}  mean {_f(row['mean'])} mm "
            f"(paper {_f(row['paper_mean'], 1)})  max {_f(row['max'])} mm (paper {_f(row['paper_max'], 1)})  "
            f"worst {_f(row['worst_point_desired'])} {_f(row['worst_point_mean'])} mm"
        )
    for row in result["tables"]["tracking"]:
        lines.append(
            f"{row['experiment']} {row['plant']} {row['trajectory']:4s} {row['loop']:10s} {QUANTITIES[row['quantity']]:22s} "
            f"n {row['n']:5d}  median {_f(row['median'])} [{_f(row['p25'])}, {_f(row['p75'])}]  "
            f"max non-outlier {_f(row['max_non_outlier'])}  outliers {row['outliers']}  paper median {_f(row['paper_median'], 1)}"
        )
    lines.append(f"report: {result['report_md']} and {result['report_html']} ({len(result['figures']) // 2} figures)")
    lines += [f"warning: {w}" for w in result["warnings"]]
    return "\n".join(lines)
