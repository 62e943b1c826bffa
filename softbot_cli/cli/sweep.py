"""`softbot sweep SWEEP.yaml`: many runs over a grid or a random sample, locally or on Ray."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from softbot_cli.cli.common import ADDRESS_HELP, Backend, emit, exit_after_result


def register(app: typer.Typer) -> None:
    @app.command()
    def sweep(
        sweep_file: Annotated[
            Path, typer.Argument(help="Sweep file (YAML), e.g. experiments/sweep-gains.yaml.", show_default=False)
        ],
        backend: Annotated[
            Backend,
            typer.Option("--backend", help="local (process pool) or ray (a Ray cluster, or a local Ray instance)."),
        ] = Backend.local,
        address: Annotated[
            Optional[str],
            typer.Option(
                "--address",
                help=ADDRESS_HELP,
            ),
        ] = None,
        workers: Annotated[
            Optional[int],
            typer.Option("--workers", help="Runs at a time (default: CPU count; on a Ray cluster: no cap)."),
        ] = None,
        threads: Annotated[
            Optional[int],
            typer.Option("--threads", help="BLAS/numba threads per run (default: CPUs / workers; 1 on a Ray cluster)."),
        ] = None,
        out: Annotated[
            Optional[Path], typer.Option("--out", help="Sweep folder (default: the file's `out`, else sweeps/<name>/).")
        ] = None,
        force: Annotated[
            bool, typer.Option("--force", help="Run every run again, also those already complete.")
        ] = False,
        dry_run: Annotated[bool, typer.Option("--dry-run", help="List the runs (parameters, seeds) and stop.")] = False,
        ship_code: Annotated[
            bool,
            typer.Option(
                "--ship-code/--no-ship-code",
                help="With --address: send this softbot package to the cluster (Ray runtime_env py_modules).",
            ),
        ] = True,
        no_progress: Annotated[bool, typer.Option("--no-progress", help="No progress lines on stderr.")] = False,
        as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
    ) -> None:
        """Run a sweep: one MCAP log per run and an index (index.yaml, index.csv); re-running resumes."""
        from softbot_cli.campaigns.sweep import load_sweep, plan, run_sweep
        from softbot_cli.cli.common import check_number
        from softbot_cli.errors import RuntimeFault
        from softbot_cli.outputs import check_output_folder

        check_number(workers, "--workers", 1, 1024)
        check_number(threads, "--threads", 1, 1024)
        sw = load_sweep(sweep_file, out)
        check_output_folder(sw.out, "--out" if out is not None else f"{sweep_file}: out")
        if dry_run:
            from softbot_cli.campaigns.sweep_runs import expand
            from softbot_cli.campaigns.validate import check_runs

            check_runs(expand(sw), str(sweep_file))  # a value every run would reject fails here
            emit(plan(sw), as_json, _human_plan)
            return
        result = run_sweep(
            sw,
            backend.value,
            workers=workers,
            address=address,
            threads=threads,
            force=force,
            progress=not no_progress,
            ship_code=ship_code,
            command=list(sys.argv),
        )
        emit(result, as_json, _human)
        if result["stopped_early"]:
            from softbot_cli.signals import interrupt_exit_code

            sys.exit(interrupt_exit_code())
        if result["failed"]:  # the result (with the failures) is the one JSON object on stdout
            first = result["failures"][0]
            exit_after_result(
                f"{result['failed']} of {result['runs']} runs failed (first: {first['id']}: "
                f"{first['error']}); see {result['index_yaml']}",
                RuntimeFault.exit_code,
            )


def _human_plan(p: dict[str, Any]) -> str:
    from softbot_cli.reporting.sweeps import fmt_value

    lines = [f"sweep {p['sweep']}: {p['runs']} runs into {p['out']}"]
    for e in p["index"]:
        params = ", ".join(f"{k}={fmt_value(v)}" for k, v in e["params"].items())
        lines.append(f"  {e['id']}  seed {e['seed']:>10d}  {params}")
    return "\n".join(lines)


def _human(r: dict[str, Any]) -> str:
    from softbot_cli.reporting.sweeps import text_table

    lines = [
        f"sweep {r['sweep']}: {r['runs']} runs — {r['ok']} ok, {r['failed']} failed, {r['interrupted']} interrupted, "
        f"{r['pending']} pending; {r['ran']} ran, {r['skipped']} skipped; {r['seconds']:.1f} s on {r['backend']}"
    ]
    lines.append(text_table(r["index"], r["parameters"]))
    lines.append(f"index: {r['index_yaml']}, {r['index_csv']}")
    return "\n".join(lines)
