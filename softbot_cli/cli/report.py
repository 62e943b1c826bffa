"""`softbot report LOG… [--out DIR]`: tables of docs/design.md §15 beside the paper's numbers, figures, report.md/html."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from softbot_cli.cli.common import emit


def register(app: typer.Typer) -> None:
    @app.command()
    def report(
        logs: Annotated[
            list[Path], typer.Argument(help="Run logs (.mcap); several make one campaign report.", show_default=False)
        ],
        out: Annotated[
            Optional[Path],
            typer.Option("--out", help="Output folder (default reports/<log name>/ or reports/campaign/)."),
        ] = None,
        force: Annotated[
            bool, typer.Option("--force", help="Replace a report already in --out (report.md, report.html).")
        ] = False,
        allow_duplicates: Annotated[
            bool,
            typer.Option(
                "--allow-duplicates", help="Accept a log given more than once (it then counts once per mention)."
            ),
        ] = False,
        no_figures: Annotated[
            bool, typer.Option("--no-figures", help="Tables only (fast); no PNG/SVG figures.")
        ] = False,
        as_json: Annotated[
            bool, typer.Option("--json", help="Print one JSON object on stdout and nothing else.")
        ] = False,
    ) -> None:
        """Error statistics per trajectory and loop, paper comparison, figures (Figs. 6–11), report.md and report.html."""
        from softbot_cli.errors import UserError
        from softbot_cli.outputs import check_output_folder
        from softbot_cli.reporting import report as report_mod

        if not allow_duplicates:
            _refuse_duplicates(logs)
        if out is not None:
            check_output_folder(out, "--out")
            taken = [out / name for name in ("report.md", "report.html") if (out / name).exists()]
            if taken and not force:
                raise UserError(f"--out: {taken[0]} exists (use --force to replace the report in {out})")
        emit(report_mod.report(logs, out, figures=not no_figures), as_json, report_mod.summary_text)


def _refuse_duplicates(logs: list[Path]) -> None:
    """The same log given twice (under any name) would be pooled with itself: an error (unless
    --allow-duplicates)."""
    import os

    from softbot_cli.errors import UserError

    seen: dict[str, Path] = {}
    for log in logs:
        key = os.path.realpath(log)
        if key in seen:
            same = "" if str(seen[key]) == str(log) else f" (as {seen[key]})"
            raise UserError(
                f"{log}: given twice{same}; each log is reported once (--allow-duplicates pools it once per mention)"
            )
        seen[key] = log
