"""`softbot report`: metrics, tables and figures from run logs (docs/design.md §15, paper Figs. 6–11).

Layout: `report(paths, out)` dispatches — log files go to `report_logs`; a directory goes to
`report_directory`, sweep reports (softbot_cli.reporting.sweeps). `report_logs` = read → analyse
(metrics.py: `RunData`, `tracking_rows`, `exp1_rows`, with the definitions of every metric) →
figures (figures.py: `figures_for`) → `write_markdown` / `write_html` (pages.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from softbot_cli.errors import UserError
from softbot_cli.logs.mcap import read_log
from softbot_cli.reporting.figures import figures_for
from softbot_cli.reporting.metrics import exp1_rows, quantity_label, run_data, run_warnings, tracking_rows
from softbot_cli.reporting.pages import fmt_cell, write_html, write_markdown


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
            f"exp1 {row['plant']} {row['loop']:10s} holds {row['n_holds']:4d}  mean {fmt_cell(row['mean'])} mm "
            f"(paper {fmt_cell(row['paper_mean'], 1)})  max {fmt_cell(row['max'])} mm (paper {fmt_cell(row['paper_max'], 1)})  "
            f"worst {fmt_cell(row['worst_point_desired'])} {fmt_cell(row['worst_point_mean'])} mm"
        )
    for row in result["tables"]["tracking"]:
        lines.append(
            f"{row['experiment']} {row['plant']} {row['trajectory']:4s} {row['loop']:10s} {quantity_label(row['quantity']):22s} "
            f"n {row['n']:5d}  median {fmt_cell(row['median'])} [{fmt_cell(row['p25'])}, {fmt_cell(row['p75'])}]  "
            f"max non-outlier {fmt_cell(row['max_non_outlier'])}  outliers {row['outliers']}  paper median {fmt_cell(row['paper_median'], 1)}"
        )
    lines.append(f"report: {result['report_md']} and {result['report_html']} ({len(result['figures']) // 2} figures)")
    lines += [f"warning: {w}" for w in result["warnings"]]
    return "\n".join(lines)
