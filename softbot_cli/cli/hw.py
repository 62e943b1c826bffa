"""`softbot hw check | emulate | register`: the real rig (pressure board + NDI Aurora) and its emulators."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from softbot_cli.cli.common import ROBOT_HELP, check_number, emit
from softbot_cli.errors import UserError

RigOpt = Annotated[
    Path, typer.Option("--rig", help="Rig file (YAML), e.g. experiments/rig-emulated.yaml.", show_default=False)
]
JsonFlag = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout and nothing else.")]
ModulesOpt = Annotated[
    Optional[int],
    typer.Option(
        "--modules", min=1, max=2, help="1 or 2 modules (default: 2 if the rig has a middle tool and 6 channels)."
    ),
]


def _run(as_json: bool, fn: Callable[[], dict[str, Any]], human: Callable[[dict[str, Any]], str]) -> None:
    """Run `fn` and print its result (errors go to the one error wrapper of softbot_cli.cli.main)."""
    emit(fn(), as_json, human)


#: Longest `hw emulate --duration` (a year): beyond, a wait overflows.
MAX_DURATION_S = 365 * 24 * 3600.0


def _fmt_xyz(v: Any) -> str:
    return "[" + ", ".join(f"{c:.2f}" for c in v) + "]" if v is not None else "—"


def _emulate_text(r: dict[str, Any]) -> str:
    text = (
        f"pressure board: {r['board_port']}\ntracker:        {r['tracker_port']}\n"
        f"physics: {r['physics']} ({r['n_modules']} module(s))"
    )
    if r["faults"]:
        text += "\nfaults: " + ", ".join(r["faults"])
    if r["written_rig"]:
        text += f"\nrig file with these ports: {r['written_rig']}"
    return text + "\n(Ctrl-C or SIGTERM to stop)"


def _check_text(r: dict[str, Any]) -> str:
    b, t = r["board"], r["tracker"]
    lines = [
        f"pressure board {b['port']}: firmware {b['firmware']}, {b['n_channels']} channels, firmware clamp "
        f"{b['firmware_max_kpa']:g} kPa, limit set {b['limit_kpa']:g} kPa, watchdog {b['watchdog_ms']} ms, {b['state']}",
        f"tracker {t['port']}: {t.get('version', '?')} at {t.get('baud', '?')} baud",
    ]
    for role, tool in t.get("tools", {}).items():
        lines.append(f"  {role}: handle {tool['handle']} (port {tool['port']}, channel {tool['channel']})")
    for f in r["frames"]:
        parts = []
        for role in t.get("tools", {}):
            rec = f.get(role, {})
            parts.append(f"{role} #{rec.get('frame', '?')} {rec.get('state')} {_fmt_xyz(rec.get('experiment_mm'))}")
        age = f" (position age {f['tracker_age_ms']:.0f} ms)" if "tracker_age_ms" in f else ""
        lines.append("  frame: " + "; ".join(parts) + age)
    channels = ", ".join(f"{a} on {c}" for a, c in r.get("channels", {}).items())
    lines.append(f"channels{' (' + r['robot'] + ')' if r.get('robot') else ''}: {channels}")
    lines.append("vented: " + ("yes" if r["vented"] else "NOT CONFIRMED"))
    return "\n".join(lines)


def register(app: typer.Typer) -> None:
    hw = typer.Typer(
        help="The real rig: pressure board and NDI Aurora over serial, and their emulators.", no_args_is_help=True
    )
    app.add_typer(hw, name="hw")

    @hw.command()
    def check(
        rig: RigOpt,
        modules: ModulesOpt = None,
        robot: Annotated[
            Optional[str],
            typer.Option("--robot", help=ROBOT_HELP + " Its actuators are mapped by the rig file's channels."),
        ] = None,
        frames: Annotated[int, typer.Option("--frames", min=1, max=1000, help="Tracker frames to read.")] = 5,
        as_json: JsonFlag = False,
    ) -> None:
        """Connect, handshake both devices, read a few tracker frames, vent, and report what was found."""

        def go() -> dict[str, Any]:
            from softbot_cli.plants.hardware.plant import check_rig
            from softbot_cli.plants.hardware.rig import load_rig

            design = None
            if robot is not None:
                from softbot_cli.robot.description import resolve_design

                design = resolve_design(robot, modules)
            cfg = load_rig(str(rig))
            n = modules if design is None else design.geometry.n_modules
            own = None if design is None or design.is_paper else design
            return check_rig(cfg, rig_path=str(rig), n_modules=n, frames=frames, robot=own)

        _run(as_json, go, _check_text)

    @hw.command()
    def emulate(
        rig: RigOpt,
        modules: ModulesOpt = None,
        fault: Annotated[
            Optional[list[str]], typer.Option("--fault", help="NAME[:after_s], repeatable (see docs/hardware.md).")
        ] = None,
        physics: Annotated[
            Optional[str], typer.Option("--physics", help="auto (reduced-model rig if available) or linear.")
        ] = None,
        write_rig: Annotated[
            Optional[Path],
            typer.Option(
                "--write-rig",
                help="Also write a rig file naming the pty paths (removed again when the emulators stop).",
            ),
        ] = None,
        force: Annotated[bool, typer.Option("--force", help="Let --write-rig replace an existing file.")] = False,
        duration: Annotated[
            float, typer.Option("--duration", min=0.0, help="Stop after this many seconds (0: until Ctrl-C/SIGTERM).")
        ] = 0.0,
        as_json: JsonFlag = False,
    ) -> None:
        """Emulated pressure board and Aurora on pseudo-terminals; prints their paths, runs until Ctrl-C/SIGTERM."""
        from softbot_cli.plants.hardware.emulate import EmulateOptions, start_emulated_rig

        check_number(duration, "--duration", 0.0, MAX_DURATION_S)
        options = EmulateOptions(rig, modules, tuple(fault or ()), physics, write_rig, force)
        running = start_emulated_rig(options)
        try:
            emit(running.info, as_json, _emulate_text)
            sys.stdout.flush()
        except BaseException:
            running.stop()
            raise
        running.serve(duration)
        if not as_json:
            typer.echo("emulators stopped", err=True)

    @hw.command("register")
    def register_cmd(
        rig: RigOpt,
        points: Annotated[
            Path,
            typer.Option(
                "--points", help="YAML: points: [{tracker: [x,y,z], experiment: [x,y,z]}, ...]", show_default=False
            ),
        ],
        write: Annotated[
            bool, typer.Option("--write", help="Write the fitted matrix into the rig file's registration.")
        ] = False,
        as_json: JsonFlag = False,
    ) -> None:
        """Fit the tracker -> experiment registration (rigid, least squares) from point pairs; report the RMS residual."""

        def go() -> dict[str, Any]:
            from softbot_cli.plants.hardware.registration import fit_registration, load_points, write_registration
            from softbot_cli.plants.hardware.rig import load_rig

            load_rig(str(rig))  # the rig file must be valid before we touch it
            tr, ex = load_points(str(points))
            try:
                reg = fit_registration(tr, ex)
            except ValueError as e:
                raise UserError(f"{points}: {e}") from None
            if write:
                write_registration(str(rig), reg, len(tr))
                load_rig(str(rig))
            return {
                "matrix": reg.matrix.tolist(),
                "rms_mm": reg.rms_mm,
                "max_mm": reg.max_mm,
                "residuals_mm": reg.residuals_mm.tolist(),
                "n_points": len(tr),
                "written": bool(write),
                "rig": str(rig),
            }

        def human(r: dict[str, Any]) -> str:
            rows = "\n".join("  [" + ", ".join(f"{v:10.5f}" for v in row) + "]" for row in r["matrix"])
            tail = f"\nwritten to {r['rig']}" if r["written"] else "\n(not written: add --write)"
            return (
                f"registration tracker -> experiment from {r['n_points']} points:\n{rows}\n"
                f"RMS residual {r['rms_mm']:.3f} mm, max {r['max_mm']:.3f} mm{tail}"
            )

        _run(as_json, go, human)
