"""The report's pages: the configuration, Exp 1 and tracking tables, written as report.md and
report.html (figures embedded in the HTML)."""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from softbot_cli.reporting.metrics import EXPERIMENT_TITLES, RunData, loop_sort_key, quantity_label
from softbot_cli.reporting.render import (
    PAGE_CSS,
    FigureFile,
    Table,
    html_table,
    md_table,
)


def fmt_cell(v: Any, digits: int = 2) -> str:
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
                fmt_cell(meta.get("seed")),
                fmt_cell(meta.get("n_modules")),
                fmt_cell(_gains(meta.get("controller"), "kp")),
                fmt_cell(_gains(meta.get("controller"), "ki")),
                fmt_cell(_young(meta.get("calibration")), 1),
                fmt_cell(protocol.get("laps")),
                fmt_cell(meta.get("dt")),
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
    for (exp, design, plant), group in _group_rows(rows, ("experiment", "robot", "plant")).items():
        body = [
            [
                r["trajectory"],
                r["loop"],
                quantity_label(r["quantity"]),
                str(r["n"]),
                fmt_cell(r["median"]),
                fmt_cell(r["p25"]),
                fmt_cell(r["p75"]),
                fmt_cell(r["max_non_outlier"]),
                str(r["outliers"]),
                fmt_cell(r["max"]),
                fmt_cell(r["paper_median"], 1),
                fmt_cell(r["paper_max_non_outlier"], 1),
            ]
            for r in group
        ]
        note = (
            "tip: measured vs desired tip; (true): the noise-free /truth instead of the tracker. "
            "Pooled over the runs of each row. Paper: the paper's median tip error (and its maximum non-outlier, given for C30/C40 open loop)."
        )
        others = {r["quantity"].removesuffix("_true") for r in group} - {"tip", "middle"}
        if exp == "exp3" and not others:
            note += (
                " middle vs model: measured middle vs the model's simulated middle (there is no desired middle),"
                " i.e. how well the model predicts the junction."
            )
        elif others:
            note += (
                f" {', '.join(sorted(others))} vs model: the measured tracker vs the model's simulated one (there is"
                " no desired position for it), i.e. how well the model predicts the junction."
            )
        title = EXPERIMENT_TITLES.get(exp, exp)
        if design is not None:
            title = f"{title.split(' (')[0]}, robot {design} (no paper numbers: another robot)"
        tables.append(
            Table(
                f"{title}, {plant} plant: error (mm)",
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
                fmt_cell(r["mean"]),
                fmt_cell(r["max"]),
                fmt_cell(r["worst_point_desired"]),
                fmt_cell(r["worst_point_mean"]),
            ]
            line += [fmt_cell(r.get("mean_true")), fmt_cell(r.get("max_true"))] if has_true else []
            line += [fmt_cell(r["paper_mean"], 1), fmt_cell(r["paper_max"], 1), fmt_cell(r["paper_worst_point"])]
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
        loops = sorted({r["loop"] for r in group}, key=loop_sort_key)
        by_point: dict[int, dict[str, dict[str, Any]]] = {}
        for r in group:
            by_point.setdefault(r["point"], {})[r["loop"]] = r
        body = []
        for p in sorted(by_point):
            cells = by_point[p]
            desired = next(iter(cells.values()))["desired"]
            line = [str(p), fmt_cell(desired)]
            for loop in loops:
                c = cells.get(loop, {})
                line += [fmt_cell(c.get("mean")), fmt_cell(c.get("max"))]
            body.append(line)
        headers = ["point", "desired (mm)"] + [f"{loop} {k}" for loop in loops for k in ("mean", "max")]
        tables.append(Table(f"Experiment 1, {plant} plant: error per point (mm)", headers, body))
    return tables


def _group_rows(rows: list[dict[str, Any]], keys: tuple[str, ...]) -> dict[tuple[Any, ...], list[dict[str, Any]]]:
    out: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault(tuple(r.get(k) for k in keys), []).append(r)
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
