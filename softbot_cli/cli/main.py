"""`softbot` entry point: builds the typer app from the command modules and maps errors to exit codes."""

from __future__ import annotations

import functools
import importlib
import json
import sys
from typing import Any

import typer

from softbot_cli import signals
from softbot_cli.errors import SoftbotError

app = typer.Typer(
    name="softbot",
    help="Experiment runner for pneumatic fiber-reinforced soft continuum robots.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# Each module defines register(app). Listed here so the command order in --help is stable.
COMMAND_MODULES = [
    "build",
    "simulate",
    "calibrate",
    "identify",
    "run",
    "workspace",
    "report",
    "export_vtk",
    "bench",
    "hw",
    "sweep",
    "robot",
]

for _name in COMMAND_MODULES:
    importlib.import_module(f"softbot_cli.cli.{_name}").register(app)


def error_line(e: object) -> str:
    """The message of `e` as one line (the exception's name when it has none)."""
    return " ".join(str(e).split()) or type(e).__name__


def report_error(message: str, exit_code: int, as_json: bool) -> None:
    """The one error report of every command: with --json, exactly one JSON object
    {"error": message, "exit_code": N} on stdout; always `softbot: error: message` on stderr."""
    if as_json:
        sys.stdout.write(json.dumps({"error": message, "exit_code": exit_code}) + "\n")
        sys.stdout.flush()
    typer.echo(f"softbot: error: {message}", err=True)


def _guarded(callback):
    """Wrap a command so user mistakes and runtime faults end as one line on stderr (and, when the
    command was given --json, one JSON object on stdout) and exit 2 / 1, also under typer's
    CliRunner (which bypasses main())."""

    @functools.wraps(callback)
    def wrapper(*args, **kwargs):
        try:
            return callback(*args, **kwargs)
        except SoftbotError as e:
            report_error(error_line(e), e.exit_code, bool(kwargs.get("as_json", False)))
            raise typer.Exit(e.exit_code) from None

    return wrapper


def _guard_all(t: typer.Typer) -> None:
    group = t.registered_callback  # a group's own callback (`softbot bench` without a benchmark)
    if group is not None and group.callback is not None and not getattr(group.callback, "__wrapped__", None):
        group.callback = _guarded(group.callback)
    for cmd in t.registered_commands:
        if cmd.callback is not None and not getattr(cmd.callback, "__wrapped__", None):
            cmd.callback = _guarded(cmd.callback)
    for group in t.registered_groups:
        if group.typer_instance is not None:
            _guard_all(group.typer_instance)


_guard_all(app)


def _is_usage_error(e: Exception) -> bool:
    """A click/typer usage error (bad option value, unknown option): it knows how to show itself."""
    return all(callable(getattr(e, a, None)) for a in ("show", "format_message")) and isinstance(
        getattr(e, "exit_code", None), int
    )


@functools.lru_cache(maxsize=1)
def _command() -> Any:
    """The click command of the app (typer's own click), built once: building it inspects every
    command's signature."""
    return typer.main.get_command(app)


def main(argv: list[str] | None = None) -> None:
    """Run the app on `argv` (default: sys.argv[1:]); user mistakes and runtime faults become one
    line on stderr, never a traceback. Usage errors (an unknown option, a value of the wrong type)
    exit 2 as well; with --json they too print the one JSON error object. SIGTERM stops a command as
    Ctrl-C does (a run vents and closes its log); an interrupted command exits 130 after SIGINT,
    143 after SIGTERM. Always ends in SystemExit."""
    args = sys.argv[1:] if argv is None else list(argv)
    as_json = "--json" in args
    signals.reset()
    try:
        with signals.sigterm_as_interrupt():
            code = _command().main(args=args, prog_name="softbot", standalone_mode=False)
    except typer.Abort:
        typer.echo("softbot: interrupted", err=True)
        sys.exit(signals.interrupt_exit_code())
    except SoftbotError as e:
        report_error(error_line(e), e.exit_code, as_json)
        sys.exit(e.exit_code)
    except Exception as e:
        if not _is_usage_error(e):
            raise
        if as_json:
            report_error(error_line(e.format_message()), e.exit_code, True)  # type: ignore[attr-defined]
        else:
            e.show()  # type: ignore[attr-defined]
        sys.exit(e.exit_code)  # type: ignore[attr-defined]
    except KeyboardInterrupt:
        typer.echo("softbot: interrupted", err=True)
        sys.exit(signals.interrupt_exit_code())
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
