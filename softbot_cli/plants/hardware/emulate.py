"""`softbot hw emulate` as a library: the rig's emulators on pseudo-terminals for another program.

`start_emulated_rig(EmulateOptions(rig=...))` checks the options, starts the board and tracker
emulators (emulators.py) and, with `write_rig`, writes a copy of the rig file naming their pty
paths; it returns an `EmulatedRig`. `EmulatedRig.serve(duration)` blocks until `duration` seconds
have passed (0: forever), Ctrl-C or SIGTERM, then stops; `EmulatedRig.stop()` stops the emulators
and removes the written rig file (it names ptys that are gone) unless another file was put there
since. Bad options are a UserError naming the `softbot hw emulate` option, raised before any
emulator starts or any file is written.
"""

from __future__ import annotations

import os
import signal
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from softbot_cli.config import load_yaml
from softbot_cli.errors import UserError
from softbot_cli.outputs import check_output_file, write_text
from softbot_cli.plants.hardware.emulators import RigEmulator, parse_fault, resolve_physics
from softbot_cli.plants.hardware.plant import default_modules
from softbot_cli.plants.hardware.rig import load_rig
from softbot_cli.resources import EXPERIMENTS, find

PHYSICS = ("auto", "linear")

FileIdentity = tuple[int, int, int, int]


@dataclass(frozen=True)
class EmulateOptions:
    """What to emulate. `rig`: a rig file or the name of a shipped one; `modules`: None for the
    rig's own (2 with a middle tool and six channels, else 1); `faults`: `NAME[:after_s]` specs;
    `physics`: auto, linear or None (the rig's `emulator.physics`); `write_rig`: where to write the
    rig file naming the ptys (None: none), `force` letting it replace an existing file."""

    rig: str | Path
    modules: int | None = None
    faults: tuple[str, ...] = ()
    physics: str | None = None
    write_rig: Path | None = None
    force: bool = False


@dataclass
class EmulatedRig:
    """Running emulators, what `softbot hw emulate` reports about them (`info`), and the rig file
    written for them (None: none)."""

    emulator: RigEmulator
    info: dict[str, Any]
    written: Path | None = None
    _identity: FileIdentity | None = field(default=None, repr=False)

    @property
    def board_port(self) -> str:
        return self.emulator.board_port

    @property
    def tracker_port(self) -> str:
        return self.emulator.tracker_port

    def stop(self) -> None:
        """Stop the emulators and remove the rig file written for them, never one put there since.
        Idempotent."""
        self.emulator.stop()
        if self.written is not None and self._identity is not None and file_identity(self.written) == self._identity:
            try:
                self.written.unlink()
            except OSError:
                pass
        self._identity = None

    def serve(self, duration: float = 0.0) -> None:
        """Serve until `duration` seconds have passed (0: no limit), Ctrl-C or SIGTERM (the latter
        handled only in the main thread), then stop."""
        stop = threading.Event()
        old = None
        in_main = threading.current_thread() is threading.main_thread()
        if in_main:
            old = signal.signal(signal.SIGTERM, lambda *_: stop.set())
        try:
            stop.wait(duration if duration > 0 else None)
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()
            if in_main and old is not None:
                signal.signal(signal.SIGTERM, old)

    def __enter__(self) -> EmulatedRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def file_identity(path: Path) -> FileIdentity | None:
    """What tells the file written for the emulators from one put there since (None: no file)."""
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def start_emulated_rig(options: EmulateOptions) -> EmulatedRig:
    """Check `options`, start the emulators and write the rig file naming their ptys (see the
    module docstring)."""
    rig = options.rig
    cfg = load_rig(str(rig))
    rig_file = find(EXPERIMENTS, rig, "rig file", prefix="rig-")
    if options.physics is not None and options.physics not in PHYSICS:
        raise UserError(f"--physics: expected auto or linear, got {options.physics!r}")
    faults = []
    for spec in options.faults:
        try:
            faults.append(parse_fault(spec))
        except ValueError as e:
            raise UserError(f"--fault: {e}") from None
    n = default_modules(cfg) if options.modules is None else options.modules
    if cfg.board.n_channels < 3 * n:
        raise UserError(f"{rig}: board.n_channels: {cfg.board.n_channels} channels cannot drive {3 * n} pairs")
    write_rig = options.write_rig
    data = None
    if write_rig is not None:
        if write_rig.exists() and write_rig.resolve() == rig_file.resolve():
            raise UserError(f"--write-rig: {write_rig} is the --rig file itself; name another file")
        check_output_file(write_rig, "--write-rig", force=options.force)
        data = load_yaml(rig_file)
    physics, name = resolve_physics(options.physics or cfg.emulator.physics, n)
    emu = RigEmulator(cfg, n, physics, name)
    for f, after in faults:
        emu.inject(f, after)
    emu.start()
    identity = None
    if write_rig is not None and data is not None:
        data.setdefault("board", {})["port"] = emu.board_port
        data.setdefault("tracker", {})["port"] = emu.tracker_port
        header = f"# written by 'softbot hw emulate' (pid {os.getpid()}); valid while it runs\n"
        try:
            write_text(write_rig, header + yaml.safe_dump(data, sort_keys=False), force=options.force)
        except BaseException:
            emu.stop()
            raise
        identity = file_identity(write_rig)
    info = {
        "board_port": emu.board_port,
        "tracker_port": emu.tracker_port,
        "n_modules": n,
        "physics": name,
        "faults": [f"{f}:{a:g}" for f, a in faults],
        "rig": str(rig),
        "written_rig": None if write_rig is None else str(write_rig),
        "pid": os.getpid(),
    }
    return EmulatedRig(emu, info, write_rig, identity)


__all__ = ["EmulateOptions", "EmulatedRig", "start_emulated_rig", "file_identity"]
