"""`softbot report SWEEP_DIR`: the table of a sweep (parameters → median error per trajectory,
status) and plots of error against each swept parameter, from the sweep's index.yaml.

Errors are the runs' summary errors (`RunSummary.trajectories`, as `softbot run` prints them):
median of the tip error over the scored steps, mm (Exp 1: over the last steps of the holds).

Figures (matplotlib object API on the Agg canvas, PNG + SVG like `report.py`):

- `error-vs-<key>`: for each swept parameter, the median error of every ok run against the
  parameter's value, one colour per trajectory, a line through the mean at each value (other
  parameters and repeats scatter around it). A list value (controller.gains.kp) is placed at its
  number when all its elements are equal, else as a category; random axes drawn with `log: true`
  (or grids of positive values spanning 20× or more) get a log x axis.
- `error-grid`: when exactly two parameters are swept, both grids of numbers, a heat map of the
  median error (mean over repeats) per trajectory, one cell per grid point.

Output: report.md, report.html (figures embedded) and figures/ in SWEEP_DIR/report/ or `out`.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from softbot_cli.campaigns.sweep import load_index, log_complete
from softbot_cli.errors import UserError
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

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def fmt_value(v: Any) -> str:
    """A parameter value in a table cell: 0.5, [0.5, 0.5, 0.5], 'coarse'."""
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    return str(v)


def scalar(v: Any) -> float | None:
    """The number a value stands for on a plot axis: itself, or the common value of a list whose
    elements are all equal; None otherwise."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    if isinstance(v, (list, tuple)) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        if all(x == v[0] for x in v):
            return float(v[0])
    return None


def trajectories(entries: Sequence[dict[str, Any]]) -> list[str]:
    out: list[str] = []
    for e in entries:
        for t, s in (e.get("errors") or {}).items():
            if t not in out and isinstance(s, dict) and "median_mm" in s:
                out.append(t)
    return out


def median(entry: dict[str, Any], traj: str) -> float:
    s = (entry.get("errors") or {}).get(traj) or {}
    v = s.get("median_mm")
    return float(v) if isinstance(v, (int, float)) and entry.get("status") == "ok" else math.nan


def _fmt_mm(v: float) -> str:
    return "—" if not math.isfinite(v) else f"{v:.2f}"


def runs_table(entries: Sequence[dict[str, Any]], keys: Sequence[str]) -> Table:
    trajs = trajectories(entries)
    reach = any(e.get("reach") for e in entries)  # base.reach: the controller model's reach
    headers = ["run", "status", *keys, "seed", *(f"{t} median [mm]" for t in trajs)]
    headers += ["axis z [mm]", "reach [mm]"] if reach else []
    rows = []
    for e in entries:
        secs = e.get("seconds")
        r = e.get("reach") or {}
        rows.append(
            [
                e["id"],
                e["status"],
                *(fmt_value(e["params"].get(k)) for k in keys),
                str(e.get("seed", "")),
                *(_fmt_mm(median(e, t)) for t in trajs),
                *(_reach(r) if reach else ()),
                f"{secs:.1f}" if isinstance(secs, (int, float)) else "—",
            ]
        )
    note = "median tip error over the scored steps of each run, mm"
    if reach:
        note += (
            "; axis z: the tip's height with no pressure … every actuator at p_max; reach: the outer "
            "radius the controller model reaches at the path's height, least … most over 8 directions"
        )
    return Table("Runs", [*headers, "s"], rows, note)


def _reach(r: dict[str, Any]) -> tuple[str, str]:
    if not r:
        return "—", "—"
    return (
        f"{r['axis_low_mm']:.1f} … {r['axis_high_mm']:.1f}",
        f"{r['r_outer_min_mm']:.1f} … {r['r_outer_max_mm']:.1f} at z = {r['z_mm']:g}",
    )


def best_rows(entries: Sequence[dict[str, Any]], keys: Sequence[str]) -> list[dict[str, Any]]:
    """Per trajectory, the ok run with the lowest median error."""
    out = []
    for t in trajectories(entries):
        ok = [e for e in entries if math.isfinite(median(e, t))]
        if ok:
            e = min(ok, key=lambda x: median(x, t))
            out.append(
                {
                    "trajectory": t,
                    "id": e["id"],
                    "median_mm": median(e, t),
                    "params": {k: e["params"].get(k) for k in keys},
                }
            )
    return out


def text_table(entries: Sequence[dict[str, Any]], keys: Sequence[str]) -> str:
    """The runs table as aligned plain text (for the terminal)."""
    t = runs_table(entries, keys)
    cells = [t.headers] + t.rows
    widths = [max(len(r[i]) for r in cells) for i in range(len(t.headers))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in cells)


# ---------------------------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------------------------


def _positions(values: Sequence[Any]) -> tuple[list[float], list[str] | None]:
    """x positions of parameter values: numbers, or category indices with their labels."""
    nums = [scalar(v) for v in values]
    if all(n is not None for n in nums):
        return [float(n) for n in nums if n is not None], None
    labels: list[str] = []
    for v in values:
        if fmt_value(v) not in labels:
            labels.append(fmt_value(v))
    return [float(labels.index(fmt_value(v))) for v in values], labels


def _log_axis(desc: dict[str, Any], xs: Sequence[float], categorical: bool) -> bool:
    if categorical or not xs:
        return False
    if desc.get("kind") == "random":
        return bool(desc.get("log"))
    lo, hi = min(xs), max(xs)
    return lo > 0 and hi / lo >= 20


def fig_error_vs(
    entries: Sequence[dict[str, Any]], key: str, desc: dict[str, Any], trajs: Sequence[str], title: str
) -> Figure:
    fig = new_figure(6.0, 4.0)
    ax = fig.add_subplot()
    ok = [e for e in entries if e.get("status") == "ok"]
    xs, labels = _positions([e["params"].get(key) for e in ok])
    for i, t in enumerate(trajs):
        color = f"C{i}"
        ys = [median(e, t) for e in ok]
        pts = [(x, y) for x, y in zip(xs, ys) if math.isfinite(y)]
        if not pts:
            continue
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o", color=color, alpha=0.6, label=t)
        by_x: dict[float, list[float]] = {}
        for x, y in pts:
            by_x.setdefault(x, []).append(y)
        ux = sorted(by_x)
        if len(ux) > 1:
            ax.plot(ux, [float(np.mean(by_x[x])) for x in ux], "-", color=color, alpha=0.8)
    if labels is not None:
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(
            labels,
            rotation=20 if max(len(s) for s in labels) > 8 else 0,
            ha="right" if max(len(s) for s in labels) > 8 else "center",
        )
    elif _log_axis(desc, xs, False):
        ax.set_xscale("log")
    ax.set_xlabel(key)
    ax.set_ylabel("median tip error [mm]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    if trajs:
        ax.legend(fontsize=8)
    return fig


def grid_axes(index: dict[str, Any]) -> tuple[str, str, list[float], list[float]] | None:
    """(key x, key y, values x, values y) when exactly two grid parameters of numbers are swept."""
    params = index.get("sweep", {}).get("parameters") or {}
    if len(params) != 2 or any(d.get("kind") != "grid" for d in params.values()):
        return None
    (kx, dx), (ky, dy) = params.items()
    vx, vy = [scalar(v) for v in dx["values"]], [scalar(v) for v in dy["values"]]
    if any(v is None for v in vx + vy):
        return None
    return kx, ky, [float(v) for v in vx if v is not None], [float(v) for v in vy if v is not None]


def fig_error_grid(
    entries: Sequence[dict[str, Any]], axes: tuple[str, str, list[float], list[float]], trajs: Sequence[str], title: str
) -> Figure:
    kx, ky, vx, vy = axes
    n = max(len(trajs), 1)
    fig = new_figure(min(4.2 * n, 12.0), 3.8)
    for i, t in enumerate(trajs):
        ax = fig.add_subplot(1, n, i + 1)
        grid = np.full((len(vy), len(vx)), np.nan)
        cells: dict[tuple[int, int], list[float]] = {}
        for e in entries:
            x, y = scalar(e["params"].get(kx)), scalar(e["params"].get(ky))
            if x is None or y is None or x not in vx or y not in vy:
                continue
            cells.setdefault((vy.index(y), vx.index(x)), []).append(median(e, t))
        for (r, c), vals in cells.items():
            good = [v for v in vals if math.isfinite(v)]
            grid[r, c] = float(np.mean(good)) if good else np.nan
        im = ax.imshow(grid, origin="lower", cmap="viridis", aspect="auto")
        for r, c in cells:
            v = grid[r, c]
            txt = f"{v:.2f}" if math.isfinite(v) else "failed"
            lum = cast(float, im.norm(v)) if math.isfinite(v) else 1.0  # a scalar in, a scalar out
            ax.text(c, r, txt, ha="center", va="center", fontsize=8, color="white" if lum < 0.5 else "black")
        ax.set_xticks(range(len(vx)))
        ax.set_xticklabels([f"{v:g}" for v in vx])
        ax.set_yticks(range(len(vy)))
        ax.set_yticklabels([f"{v:g}" for v in vy])
        ax.set_xlabel(kx)
        ax.set_ylabel(ky)
        ax.set_title(f"{t}: median tip error [mm]", fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.85)
    fig.suptitle(title, fontsize=10)
    return fig


def sweep_figures(index: dict[str, Any], folder: Path) -> list[FigureFile]:
    folder.mkdir(parents=True, exist_ok=True)
    entries = index["runs"]
    sweep = index.get("sweep", {})
    name = sweep.get("name", "sweep")
    params = sweep.get("parameters") or {}
    trajs = trajectories(entries)
    out: list[FigureFile] = []
    if not any(e.get("status") == "ok" for e in entries):
        return out
    for key, desc in params.items():
        fig = fig_error_vs(entries, key, desc, trajs, f"sweep {name}: median tip error vs {key}")
        out.append(
            save_figure(
                fig, folder, f"error-vs-{safe_name(key)}", f"sweep {name}: median tip error of each run against {key}"
            )
        )
    axes = grid_axes(index)
    if axes is not None and trajs:
        fig = fig_error_grid(entries, axes, trajs, f"sweep {name}: {axes[0]} × {axes[1]}")
        out.append(
            save_figure(
                fig, folder, "error-grid", f"sweep {name}: median tip error over the {axes[0]} × {axes[1]} grid"
            )
        )
    return out


# ---------------------------------------------------------------------------------------------
# report
# ---------------------------------------------------------------------------------------------


def _base_text(sweep: dict[str, Any]) -> str:
    b = sweep.get("base") or {}
    parts = [
        f"{k} {b[k]}" for k in ("experiment", "plant", "loop", "trajectory", "laps", "mesh") if b.get(k) is not None
    ]
    return ", ".join(parts)


def report_sweep(folder: str | Path, out: str | Path | None = None, figures: bool = True) -> dict[str, Any]:
    """Read SWEEP_DIR/index.yaml; write report.md, report.html and figures/ into `out` (default
    SWEEP_DIR/report/); return the JSON result (tables, figures, warnings)."""
    folder = Path(folder)
    index = load_index(folder)
    entries = [e for e in index["runs"] if isinstance(e, dict) and "id" in e]
    for e in entries:
        e.setdefault("params", {})
        e.setdefault("status", "pending")
    sweep = index.get("sweep") or {}
    keys = list((sweep.get("parameters") or {}).keys())
    out_dir = Path(out) if out is not None else folder / "report"
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"{out_dir}: cannot create the output folder ({e.strerror})") from None

    warnings = [f"{e['id']} failed: {e.get('error')}" for e in entries if e["status"] == "failed"]
    for status in ("interrupted", "pending"):
        n = sum(e["status"] == status for e in entries)
        if n:
            warnings.append(f"{n} run(s) {status} (the sweep did not finish; rerun `softbot sweep` to resume)")
    missing = [e["id"] for e in entries if e["status"] == "ok" and not log_complete(folder / str(e.get("log", "")))]
    if missing:
        warnings.append(f"{len(missing)} ok run(s) without a complete log in {folder} ({missing[0]} …)")

    trajs = trajectories(entries)
    rows = [
        {
            "id": e["id"],
            "status": e["status"],
            "params": {k: e["params"].get(k) for k in keys},
            "seed": e.get("seed"),
            "median_mm": {t: (None if not math.isfinite(median(e, t)) else median(e, t)) for t in trajs},
            "errors": e.get("errors") or {},
            "error": e.get("error"),
            "log": str(folder / str(e.get("log", ""))),
            "seconds": e.get("seconds"),
        }
        for e in entries
    ]
    best = best_rows(entries, keys)
    figure_files = sweep_figures({**index, "runs": entries}, out_dir / "figures") if figures else []
    counts = {s: sum(e["status"] == s for e in entries) for s in ("ok", "failed", "interrupted", "pending")}
    result: dict[str, Any] = {
        "out": str(out_dir),
        "report_md": str(out_dir / "report.md"),
        "report_html": str(out_dir / "report.html"),
        "sweep": sweep.get("name"),
        "folder": str(folder),
        "runs": len(entries),
        **counts,
        "parameters": keys,
        "trajectories": trajs,
        "tables": {"tracking": [], "exp1": [], "exp1_points": [], "sweep": rows, "best": best},
        "figures": [str(p) for f in figure_files for p in (f.png, f.svg)],
        "warnings": warnings,
    }
    tables = [runs_table(entries, keys)]
    if best:
        tables.insert(
            0,
            Table(
                "Best run per trajectory",
                ["trajectory", "run", "median [mm]", *keys],
                [
                    [b["trajectory"], b["id"], _fmt_mm(b["median_mm"]), *(fmt_value(b["params"][k]) for k in keys)]
                    for b in best
                ],
            ),
        )
    intro = (
        f"Sweep `{sweep.get('name')}` ({sweep.get('file')}): {len(entries)} runs — {counts['ok']} ok, "
        f"{counts['failed']} failed, {counts['interrupted']} interrupted, {counts['pending']} pending. "
        f"Base: {_base_text(sweep)}. Swept: {', '.join(keys) or 'nothing (repeats only)'}."
    )
    _write_md(out_dir / "report.md", sweep, intro, tables, warnings, figure_files)
    _write_html(out_dir / "report.html", sweep, intro, tables, warnings, figure_files)
    return result


def _write_md(
    path: Path, sweep: dict[str, Any], intro: str, tables: list[Table], warnings: list[str], figures: list[FigureFile]
) -> None:
    parts = [f"# softbot sweep report: {sweep.get('name')}", "", intro, ""]
    if warnings:
        parts += ["## Warnings", ""] + [f"- {w}" for w in warnings] + [""]
    parts += [md_table(t) for t in tables]
    if figures:
        parts += ["## Figures", ""]
        for fig in figures:
            rel = fig.png.relative_to(path.parent).as_posix()
            parts += [
                f"![{fig.caption}]({rel})",
                "",
                f"_{fig.caption}_ ([SVG]({fig.svg.relative_to(path.parent).as_posix()}))",
                "",
            ]
    path.write_text("\n".join(parts))


def _write_html(
    path: Path, sweep: dict[str, Any], intro: str, tables: list[Table], warnings: list[str], figures: list[FigureFile]
) -> None:
    title = html.escape(f"softbot sweep report: {sweep.get('name')}")
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>{title}</title><style>{PAGE_CSS}</style></head><body>",
        f"<h1>{title}</h1>",
        f"<p>{html.escape(intro)}</p>",
    ]
    if warnings:
        parts.append(
            "<h2>Warnings</h2><ul>" + "".join(f"<li class='warn'>{html.escape(w)}</li>" for w in warnings) + "</ul>"
        )
    parts += [html_table(t) for t in tables]
    for fig in figures:
        data = base64.b64encode(fig.png.read_bytes()).decode()
        parts.append(
            f"<figure><img alt='{html.escape(fig.caption)}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{html.escape(fig.caption)}</figcaption></figure>"
        )
    parts.append("</body></html>")
    path.write_text("\n".join(parts))
