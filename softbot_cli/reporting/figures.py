"""The report's figures (paper Figs. 6–11), per experiment × plant: matplotlib's object API on the Agg
canvas (no screen, no pyplot state), one colour per series in every figure."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.ticker import MaxNLocator
from numpy.typing import NDArray

from softbot_cli.paper_results import PAPER, paper_median
from softbot_cli.reporting.metrics import (
    RunData,
    align_to_steps,
    exp1_point_errors,
    group_runs,
    loop_sort_key,
    mode_label,
    paper_loop,
    quantity_label,
    trajectory_sort_key,
)
from softbot_cli.reporting.render import (
    FigureFile,
    new_figure,
    safe_name,
    save_figure,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

# One colour per series, the same in every figure (paper §IV-C).
COLORS = {"desired": "red", "simulated": "green", "open": "magenta", "closed": "blue", "closed-ilc": "darkorange"}
LOOP_STYLE = {"open": ":", "closed": "-", "closed-ilc": "-"}  # Fig. 11: open loop dotted, closed loop solid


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
    return sorted(d, key=loop_sort_key)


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


def fig_xy_tracking(members: Sequence[RunData], trajectories: list[str], title: str) -> Figure:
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


def fig_xy_points(members: Sequence[RunData], title: str) -> Figure:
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


def fig_boxplots(members: Sequence[RunData], trajectories: list[str], quantities: list[str], title: str) -> Figure:
    """Figs. 8/10: error box plots per trajectory, open vs closed loop (+ = outlier; ◆ = paper median)."""
    n = len(trajectories)
    rows = len(quantities)
    fig = new_figure(max(3.0 * n, 4.5), 3.8 * rows)
    axes = fig.subplots(rows, n, squeeze=False)
    for qi, q in enumerate(quantities):
        for ti, traj in enumerate(trajectories):
            ax = axes[qi, ti]
            data, labels, colors, papers = [], [], [], []
            for loop in sorted({r.loop for r in members}, key=loop_sort_key):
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
                paper = q == "tip" and members[0].paper_robot
                papers.append(paper_median(members[0].experiment, traj, paper_loop(loop)) if paper else None)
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
            ax.set_title(f"{traj}: {quantity_label(q)}")
            ax.set_ylabel("error (mm)")
            ax.set_xlabel("loop")
            ax.set_ylim(bottom=0)
            ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(title)
    return fig


def fig_point_errors(members: Sequence[RunData], title: str) -> Figure:
    """Fig. 6b/c: mean tip error per point of the table, open vs closed loop."""
    fig = new_figure(9.0, 4.2)
    ax = fig.subplots()
    loops = sorted({r.loop for r in members}, key=loop_sort_key)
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


def fig_pressures(members: Sequence[RunData], traj: str, title: str) -> Figure | None:
    """Fig. 11: commanded pressure per pair over time, open loop dotted, closed loop solid."""
    loops = _by_loop(members, traj)
    series = {}
    for loop, r in loops.items():
        steps, kpa = _pressure(r)
        m, trel = _rel_time(r, traj)
        if not m.any() or kpa.shape[1] == 0:
            continue
        at = align_to_steps(r.step[m], steps, kpa)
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
        for loop in sorted(series, key=loop_sort_key):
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


def fig_error_time(members: Sequence[RunData], trajectories: list[str], title: str) -> Figure:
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


def fig_error_per_lap(members: Sequence[RunData], trajectories: list[str], title: str) -> Figure:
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
            None
            if not members[0].paper_robot
            else PAPER["experiment_1"]["mean_error_mm"].get("closed")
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
    groups = group_runs(
        [r for r in runs if r.scored.any()], lambda r: (r.experiment, "" if r.paper_robot else str(r.robot), r.plant)
    )
    for (exp, design, plant), members in sorted(groups.items()):
        stem = safe_name(f"{exp}-{design}-{plant}" if design else f"{exp}-{plant}")
        label = f"{exp}, {design}, {plant} plant" if design else f"{exp}, {plant} plant"
        trajectories: list[str] = []
        for r in members:
            for tr in r.trajectories():
                if tr not in trajectories and r.mask(tr).any():
                    trajectories.append(tr)
        trajectories.sort(key=trajectory_sort_key)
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
            trackers = dict.fromkeys(name for r in members for name in r.trackers())
            quantities = ["tip", *(name for name in trackers if any(r.has(name) for r in members))]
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
