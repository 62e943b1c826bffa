"""`softbot` entry point: builds the typer app from the command modules and maps errors to exit codes."""

from __future__ import annotations

import importlib
import sys

import typer

from ..errors import SoftbotError

app = typer.Typer(
    name="softbot",
    help="Experiment runner for pneumatic fiber-reinforced soft continuum robots.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# Each module defines register(app). Listed here so the command order in --help is stable.
COMMAND_MODULES = ["build", "simulate", "calibrate", "run", "report", "bench", "hw", "sweep"]

for _name in COMMAND_MODULES:
    try:
        _mod = importlib.import_module(f"softbot_cli.cli.{_name}")
    except ModuleNotFoundError as _e:  # a command group not written yet
        if _e.name != f"softbot_cli.cli.{_name}":
            raise
        continue
    _mod.register(app)


def main() -> None:
    """Run the app; user mistakes and runtime faults become one line on stderr, never a traceback."""
    try:
        app()  # standalone mode: usage errors exit 2 with typer's message
    except SoftbotError as e:
        typer.echo(f"softbot: error: {e}", err=True)
        sys.exit(e.exit_code)
    except KeyboardInterrupt:
        typer.echo("softbot: interrupted", err=True)
        sys.exit(130)
