"""Emulated pressure board and NDI Aurora on pseudo-terminals, with fault injection.

`RigEmulator(rig, n_modules)` opens two ptys (os.openpty) and serves them from two threads:
- the board: runs `FirmwareModel` (the firmware's protocol logic, watchdog included) and a
  first-order regulator lag (tau_s) from the set-points to the chamber pressures;
- the tracker: the NDI API subset of aurora.py; every 1/sample_hz it samples
  `physics(chamber_kpa) -> (tip_xyz, middle_xyz | None)` (experiment frame, mm) and reports the
  tools in the tracker frame through the inverse of the rig's registration.

Physics: `resolve_physics('auto', n)` uses `softbot_cli.plants.emulator_physics(n_modules)` when
that exists, else `linear_physics(n)`: tip = rest + G p, pair k pushing the tip towards
120°·k + 180° at 0.08 mm/kPa plus 0.01 mm/kPa elongation along +z (two modules: the middle
moves with module 1's pairs, the tip by twice that plus module 2's pairs).

Times: `speed` scales the robot's dynamics (lag, sampling) against wall time; the firmware
watchdog and the fault times (`after_s`, wall seconds since start) are not scaled.
Every board command received and every vent is recorded (`board.received`, `board.vents`).
"""

from __future__ import annotations

import importlib
import os
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softbot_cli.errors import RuntimeFault, UserError
from softbot_cli.plants.hardware.aurora import (
    BAUD_CODES,
    PORT_ENABLED,
    PORT_INITIALIZED,
    PORT_OCCUPIED,
    PORT_OUT_OF_VOLUME,
    HandleData,
    format_port_location,
    format_tx,
    matrix_to_quaternion,
    reply_bytes,
)
from softbot_cli.plants.hardware.crc import crc16_hex
from softbot_cli.plants.hardware.faults import FAULTS, SLOW_DELAY_S, parse_fault
from softbot_cli.plants.hardware.firmware_model import FirmwareModel

Physics = Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64] | None]]


# ----------------------------------------------------------------------------- physics
def linear_physics(n_modules: int, gain_mm_per_kpa: float = 0.08, elongation_mm_per_kpa: float = 0.01) -> Physics:
    """The documented linear stand-in (see module docstring)."""
    if n_modules not in (1, 2):
        raise ValueError("n_modules must be 1 or 2")
    ang = np.deg2rad(120.0 * np.arange(3) + 180.0)
    g = np.zeros((3, 3))
    g[0], g[1], g[2] = gain_mm_per_kpa * np.cos(ang), gain_mm_per_kpa * np.sin(ang), elongation_mm_per_kpa

    def physics(p: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        p = np.asarray(p, dtype=float)
        if n_modules == 1:
            return np.array([0.0, 0.0, 50.0]) + g @ p[:3], None
        d1 = g @ p[:3]
        middle = np.array([0.0, 0.0, 50.0]) + d1
        tip = np.array([0.0, 0.0, 105.0]) + 2.0 * d1 * np.array([1.0, 1.0, 0.5]) + g @ p[3:6]
        return tip, middle

    return physics


def resolve_physics(
    kind: str, n_modules: int, robot: Any = None, n_actuators: int | None = None
) -> tuple[Physics, str]:
    """('auto' | 'linear', n) -> (physics, description). RuntimeFault if the auto physics fails to
    build. `robot`: a robot design (None: the paper's robot), which only the auto physics
    simulates; the linear stand-in has the paper's three pairs per module."""
    own = robot is not None and not robot.is_paper
    if kind == "auto":
        plants = importlib.import_module("softbot_cli.plants")
        factory = getattr(plants, "emulator_physics", None)
        if factory is not None:
            name = "softbot_cli.plants.emulator_physics"
            try:
                return (factory(n_modules, robot=robot) if own else factory(n_modules)), name
            except UserError:
                raise
            except Exception as e:
                raise RuntimeFault(f"emulator physics {name}({n_modules}) failed: {type(e).__name__}: {e}") from None
    if own and n_actuators != 3 * n_modules:
        raise UserError(
            f"emulator.physics: the linear stand-in has three pairs per module, the robot {robot.name} "
            f"{n_actuators} actuators; use physics: auto"
        )
    return linear_physics(n_modules), "linear stand-in (0.08 mm/kPa bending, 0.01 mm/kPa elongation)"


# ----------------------------------------------------------------------------- pty device
class _PtyDevice:
    """One pty served by one thread: lines in, replies out (with fault injection), plus `_tick`."""

    terminator = b"\n"
    kind = "device"
    tick_s = 0.002

    def __init__(self, t0: float, rng: np.random.Generator):
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)
        self.t0 = t0
        self.rng = rng
        self.faults: dict[str, float] = {}  # short name -> wall time (monotonic) it becomes active
        self.connected = True
        self.lock = threading.RLock()
        self._stop = threading.Event()
        self._pending: list[tuple[float, bytes]] = []
        self._thread = threading.Thread(target=self._run, name=f"softbot-emu-{self.kind}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._close_pty()

    def now(self) -> float:
        return time.monotonic() - self.t0

    def active(self, fault: str) -> bool:
        at = self.faults.get(fault)
        return at is not None and time.monotonic() >= at

    def _close_pty(self) -> None:
        with self.lock:
            if self.connected:
                self.connected = False
                for fd in (self.master, self._slave):
                    try:
                        os.close(fd)
                    except OSError:
                        pass

    def _run(self) -> None:
        buf = b""
        while not self._stop.is_set():
            if self.connected and self.active("disconnect"):
                self._close_pty()
            if self.connected:
                try:
                    ready, _, _ = select.select([self.master], [], [], self.tick_s)
                    data = os.read(self.master, 4096) if ready else b""
                except (OSError, ValueError):
                    data = b""
                buf += data
                while self.terminator in buf:
                    line, buf = buf.split(self.terminator, 1)
                    reply = self._handle(line)
                    if reply is not None:
                        self._send(reply)
                self._flush_pending()
            else:
                self._stop.wait(self.tick_s)
            self._tick()

    def _send(self, reply: bytes) -> None:
        term = reply[-1:]
        if self.active("garbled"):
            reply = bytes(self.rng.integers(0, 256, size=max(len(reply) - 1, 4), dtype=np.uint8)) + term
        elif self.active("bad_crc"):
            reply = self._corrupt_crc(reply)
        delay = SLOW_DELAY_S if self.active("slow") else 0.0
        self._pending.append((time.monotonic() + delay, reply))
        self._flush_pending()

    def _flush_pending(self) -> None:
        now = time.monotonic()
        due = [r for t, r in self._pending if t <= now]
        self._pending = [(t, r) for t, r in self._pending if t > now]
        for r in due:
            try:
                os.write(self.master, r)
            except (BlockingIOError, OSError):
                pass  # nobody reading (or pty gone): the reply is lost, as on a real wire

    def _corrupt_crc(self, reply: bytes) -> bytes:
        raise NotImplementedError

    def _handle(self, line: bytes) -> bytes | None:
        raise NotImplementedError

    def _tick(self) -> None:
        pass


# ----------------------------------------------------------------------------- board
@dataclass(frozen=True)
class ReceivedCommand:
    t: float  # s since emulator start
    line: str  # as received (without '\n')
    command: str  # 'P', 'X', ... ('' when unparseable)
    seq: str  # the sequence-number field as received ('' when absent)
    values_kpa: tuple[float, ...] | None  # P: the values as sent (before any firmware clamp)
    reply: str


@dataclass(frozen=True)
class Vent:
    t: float
    reason: str  # 'command' (X), 'watchdog', 'power_off'
    had_pressure: bool


class BoardEmulator(_PtyDevice):
    kind = "board"

    def __init__(
        self, t0: float, rng: np.random.Generator, n_channels: int, hard_max_kpa: float, tau_s: float, speed: float
    ):
        super().__init__(t0, rng)
        self.firmware = FirmwareModel(n_channels, hard_max_kpa)
        self.tau_s = tau_s
        self.speed = speed
        self.chamber_kpa = np.zeros(n_channels)
        self.received: list[ReceivedCommand] = []
        self.vents: list[Vent] = []
        self._last_tick = time.monotonic()
        self._n_events = 0

    def now_ms(self) -> int:
        return int(self.now() * 1000.0)

    def setpoints_kpa(self) -> NDArray[np.float64]:
        with self.lock:
            return np.array(self.firmware.applied_tenths, dtype=float) / 10.0

    def chamber(self) -> NDArray[np.float64]:
        with self.lock:
            return self.chamber_kpa.copy()

    def sent_pressures(self) -> list[tuple[float, tuple[float, ...]]]:
        """(t, values) of every well-formed P command received, in order, one per set-point: a
        client retry (the same sequence number again, after a late reply) is not a new one."""
        with self.lock:
            out, last_seq = [], None
            for c in self.received:
                if c.command == "P" and c.values_kpa is not None and c.reply.startswith("A "):
                    if c.seq != last_seq:
                        out.append((c.t, c.values_kpa))
                    last_seq = c.seq
            return out

    def _handle(self, line: bytes) -> bytes | None:
        with self.lock:
            raw = line[:-1] if line.endswith(b"\r") else line
            replies = self.firmware.feed(line + b"\n", self.now_ms())
            reply = replies[0] if replies else None
            text = raw.decode("latin-1")
            body = text.rsplit("*", 1)[0]
            parts = body.split(" ")
            values = None
            if parts[0] == "P" and len(parts) > 2:
                try:
                    values = tuple(float(v) for v in parts[2:])
                except ValueError:
                    values = None
            self.received.append(
                ReceivedCommand(
                    self.now(),
                    text,
                    parts[0] if reply else "",
                    parts[1] if len(parts) > 1 else "",
                    values,
                    reply.decode("ascii").rstrip("\n") if reply else "",
                )
            )
            self._collect_events()
            return reply

    def _tick(self) -> None:
        now = time.monotonic()
        dt = (now - self._last_tick) * self.speed
        self._last_tick = now
        with self.lock:
            self.firmware.tick(self.now_ms())
            self._collect_events()
            target = np.array(self.firmware.applied_tenths, dtype=float) / 10.0
            a = 1.0 if self.tau_s <= 0 else 1.0 - np.exp(-dt / self.tau_s)
            self.chamber_kpa += a * (target - self.chamber_kpa)

    def _collect_events(self) -> None:
        for ev in self.firmware.events[self._n_events :]:
            self.vents.append(Vent(ev.now_ms / 1000.0, "command" if ev.kind == "vent" else "watchdog", ev.had_pressure))
        self._n_events = len(self.firmware.events)

    def power_off(self) -> None:
        with self.lock:
            had = any(self.firmware.counts)
            self.firmware.counts = [0] * self.firmware.n
            self.vents.append(Vent(self.now(), "power_off", had))

    def _corrupt_crc(self, reply: bytes) -> bytes:
        body, _, crc = reply.rstrip(b"\n").rpartition(b"*")
        bad = (int(crc, 16) ^ 0x5A5A) if body else 0x5A5A
        return body + b"*" + f"{bad:04X}".encode() + b"\n"


# ----------------------------------------------------------------------------- tracker
@dataclass
class _Tool:
    role: str
    handle: int
    port: int
    channel: int
    initialized: bool = False
    enabled: bool = False


class AuroraEmulator(_PtyDevice):
    kind = "tracker"
    terminator = b"\r"

    def __init__(
        self,
        t0: float,
        rng: np.random.Generator,
        tools: list[_Tool],
        board: BoardEmulator,
        physics: Physics,
        n_pairs: int,
        registration: NDArray[np.float64],
        sample_hz: float,
        noise_mm: float,
        speed: float,
        channels: tuple[int, ...] | None = None,
    ):
        """`channels`: the board channel of each of the `n_pairs` actuators the physics takes, in
        its order (None: actuator k on channel k)."""
        super().__init__(t0, rng)
        self.tools = tools
        self.board = board
        self.physics = physics
        self.n_pairs = n_pairs
        self.channels = list(range(n_pairs) if channels is None else channels)
        self.reg = np.asarray(registration, dtype=float)
        self.period_s = 1.0 / (sample_hz * speed)
        self.noise_mm = noise_mm
        self.initialised = False
        self.tracking = False
        self.baud = 9600
        self.frame = 0
        self.truth: dict[str, NDArray[np.float64] | None] = {}
        self.measured: dict[str, NDArray[np.float64] | None] = {}  # tracker frame
        self.commands: list[str] = []
        self.physics_errors: list[str] = []
        self._next_sample = 0.0
        self._quat = matrix_to_quaternion(self.reg[:3, :3].T)
        try:
            self._publish(self.physics(self.board.chamber()[self.channels]))
        except Exception as e:
            self._close_pty()
            raise RuntimeFault(f"emulator physics failed at rest: {type(e).__name__}: {e}") from None
        self._sample()
        self._physics_thread = threading.Thread(target=self._physics_loop, name="softbot-emu-physics", daemon=True)

    def start(self) -> None:
        super().start()
        self._physics_thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._physics_thread.is_alive():
            self._physics_thread.join(timeout=30.0)
        super().stop()

    def _publish(self, result: tuple[Any, Any]) -> None:
        tip, middle = result
        with self.lock:
            self.truth = {
                "tip": np.asarray(tip, dtype=float),
                "middle": None if middle is None else np.asarray(middle, dtype=float),
            }

    def _physics_loop(self) -> None:
        """Recompute the physics whenever the chamber pressures moved (it may be slow: a reduced
        model solve takes a fraction of a second); the tracker reports the latest result."""
        last: NDArray[np.float64] | None = self.board.chamber()[self.channels]
        while not self._stop.is_set():
            p = self.board.chamber()[self.channels]
            if last is not None and np.max(np.abs(p - last), initial=0.0) <= 0.01:
                self._stop.wait(self.period_s)
                continue
            try:
                self._publish(self.physics(p))
            except Exception as e:  # a physics failure must not kill the emulator: keep the last result
                self.physics_errors.append(f"{type(e).__name__}: {e}")
                self._stop.wait(self.period_s)
            last = p

    def _sample(self) -> None:
        """One tracker frame: the latest physics result in the tracker frame, plus noise."""
        r, t = self.reg[:3, :3], self.reg[:3, 3]
        with self.lock:
            self.frame = (self.frame + 1) % (1 << 32)
            self.measured = {}
            for role, x in self.truth.items():
                if x is None:
                    self.measured[role] = None
                    continue
                noise = self.rng.normal(0.0, self.noise_mm, 3) if self.noise_mm > 0 else 0.0
                self.measured[role] = r.T @ (x - t) + noise

    def _tick(self) -> None:
        now = time.monotonic()
        if now >= self._next_sample:
            self._next_sample = now + self.period_s
            self._sample()

    def _tool(self, args: str) -> _Tool | None:
        try:
            h = int(args[:2], 16)
        except ValueError:
            return None
        return next((tl for tl in self.tools if tl.handle == h), None)

    def _handle(self, line: bytes) -> bytes | None:
        text = line.decode("latin-1")
        with self.lock:
            self.commands.append(text)
        if not text:
            return None
        if ":" in text:
            name, rest = text.split(":", 1)
            if len(rest) < 4 or crc16_hex(f"{name}:{rest[:-4]}") != rest[-4:].upper():
                return reply_bytes("ERROR04")
            args = rest[:-4]
        else:
            name, _, args = text.partition(" ")
        return reply_bytes(self._command(name, args))

    def _command(self, name: str, args: str) -> str:
        with self.lock:
            if name == "INIT":
                self.initialised, self.tracking = True, False
                return "OKAY"
            if name == "COMM":
                codes = {v: k for k, v in BAUD_CODES.items()}
                if len(args) != 5 or args[0] not in codes or args[1:] != "0000":
                    return "ERROR06"
                self.baud = codes[args[0]]
                return "OKAY"
            if name == "VER":
                return "NDI AURORA (softbot emulator)\nControl Firmware Version 1.0\nsoftbot-emu"
            if not self.initialised:
                return "ERROR10"
            if name == "PHSR":
                return self._phsr(args or "00")
            if name in ("PHF", "PINIT", "PENA", "PHINF"):
                if self.tracking:
                    return "ERROR0C"
                tool = self._tool(args)
                if tool is None:
                    return "ERROR08"
                if name == "PINIT":
                    tool.initialized = True
                elif name == "PENA":
                    if args[2:] not in ("S", "D", "B"):
                        return "ERROR09"
                    if not tool.initialized:
                        return "ERROR0E"
                    tool.enabled = True
                elif name == "PHINF":
                    if args[2:] != "0020":
                        return "ERROR09"
                    return format_port_location(tool.port, tool.channel)
                return "OKAY"
            if name == "TSTART":
                if args == "80":
                    self.frame = 0
                self.tracking = True
                return "OKAY"
            if name == "TSTOP":
                self.tracking = False
                return "OKAY"
            if name == "TX":
                if not self.tracking:
                    return "ERROR0C"
                if args not in ("", "0001"):
                    return "ERROR09"
                return self._tx()
            return "ERROR01"

    def _phsr(self, mode: str) -> str:
        sel = {
            "00": lambda tl: True,
            "01": lambda tl: False,
            "02": lambda tl: not tl.initialized,
            "03": lambda tl: tl.initialized and not tl.enabled,
            "04": lambda tl: tl.enabled,
        }.get(mode)
        if sel is None:
            return "ERROR09"
        chosen = [tl for tl in self.tools if sel(tl)]
        return f"{len(chosen):02X}" + "".join(f"{tl.handle:02X}{self._port_bits(tl):03X}" for tl in chosen)

    @staticmethod
    def _port_bits(tool: _Tool) -> int:
        return PORT_OCCUPIED | (PORT_INITIALIZED if tool.initialized else 0) | (PORT_ENABLED if tool.enabled else 0)

    def _tx(self) -> str:
        records = []
        for tool in self.tools:
            bits = self._port_bits(tool)
            if not tool.enabled:
                records.append(HandleData(tool.handle, "disabled"))
                continue
            pos = self.measured.get(tool.role)
            missing = pos is None or (tool.role == "tip" and (self.active("missing") or self.active("out_of_volume")))
            missing = missing or (tool.role == "middle" and self.active("missing_middle"))
            if pos is not None and not missing and np.any(np.abs(pos) >= 9999.99):
                missing, bits = True, bits | PORT_OUT_OF_VOLUME
            if tool.role == "tip" and self.active("out_of_volume"):
                bits |= PORT_OUT_OF_VOLUME
            if missing:
                records.append(HandleData(tool.handle, "missing", bits, self.frame))
            else:
                assert pos is not None
                xyz = (float(pos[0]), float(pos[1]), float(pos[2]))
                records.append(HandleData(tool.handle, "ok", bits, self.frame, self._quat, xyz, 0.01))
        return format_tx(records, 0)

    def _corrupt_crc(self, reply: bytes) -> bytes:
        body, crc = reply[:-5], reply[-5:-1]
        try:
            bad = int(crc, 16) ^ 0x5A5A
        except ValueError:
            bad = 0x5A5A
        return body + f"{bad:04X}".encode() + b"\r"


# ----------------------------------------------------------------------------- both
class RigEmulator:
    """Board + tracker emulators for one rig. Use as a context manager or start()/stop()."""

    def __init__(
        self,
        rig: Any,
        n_modules: int,
        physics: Physics | None = None,
        physics_name: str | None = None,
        channels: tuple[int, ...] | None = None,
        robot: Any = None,
    ):
        """`channels`: the board channel of each actuator (None: actuator k on channel k);
        `robot`: the robot design the auto physics simulates (None: the paper's robot)."""
        em = rig.emulator
        self.channels = tuple(range(3 * n_modules)) if channels is None else tuple(channels)
        if physics is None:
            physics, physics_name = resolve_physics(em.physics, n_modules, robot, len(self.channels))
        self.physics_name = physics_name or getattr(physics, "__name__", "custom")
        self.n_modules = n_modules
        t0 = time.monotonic()
        self.t0 = t0
        self.board = BoardEmulator(
            t0, np.random.default_rng([em.seed, 1]), rig.board.n_channels, em.firmware_max_kpa, em.tau_s, em.speed
        )
        tools = [_make_tool("tip", rig.tracker.tip, 0x0A, 1)]
        if n_modules == 2 and rig.tracker.middle is not None:
            tools.append(_make_tool("middle", rig.tracker.middle, 0x0B, 2))
        try:
            self.tracker = self._make_tracker(t0, em, tools, physics, n_modules, rig)
        except BaseException:
            self.board.stop()  # release the board's pty if the tracker (its physics) cannot be set up
            raise
        self.started = False
        self.stopped = False
        for spec in em.faults:
            self.inject(*parse_fault(spec))

    def _make_tracker(
        self, t0: float, em: Any, tools: list[_Tool], physics: Physics, n_modules: int, rig: Any
    ) -> AuroraEmulator:
        return AuroraEmulator(
            t0,
            np.random.default_rng([em.seed, 2]),
            tools,
            self.board,
            physics,
            len(self.channels),
            rig.registration_matrix,
            em.sample_hz,
            em.noise_mm,
            em.speed,
            self.channels,
        )

    @property
    def board_port(self) -> str:
        return self.board.path

    @property
    def tracker_port(self) -> str:
        return self.tracker.path

    def start(self) -> RigEmulator:
        if not self.started:
            self.started = True
            self.board.start()
            self.tracker.start()
        return self

    def stop(self) -> None:
        """Stop both threads and close the ptys; the board 'loses power' (recorded as a vent)."""
        if self.stopped:
            return
        self.stopped = True
        self.tracker.stop()
        self.board.stop()
        self.board.power_off()

    def inject(self, fault: str, after_s: float = 0.0) -> None:
        """Activate `fault` (a FAULTS key) `after_s` wall seconds from now (0: at once)."""
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r} (known: {', '.join(FAULTS)})")
        device, short = fault.split(".", 1)
        target = self.board if device == "board" else self.tracker
        target.faults[short] = time.monotonic() + after_s

    def clear(self) -> None:
        self.board.faults.clear()
        self.tracker.faults.clear()

    def truth(self) -> dict[str, NDArray[np.float64] | None]:
        """Latest sampled true positions (experiment frame)."""
        with self.tracker.lock:
            return dict(self.tracker.truth)

    def __enter__(self) -> RigEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _make_tool(role: str, cfg: Any, default_handle: int, default_port: int) -> _Tool:
    handle = int(cfg.handle, 16) if cfg.handle is not None else default_handle
    port = cfg.port if cfg.port is not None else default_port
    return _Tool(role, handle, port, cfg.channel)


__all__ = [
    "FAULTS",
    "RigEmulator",
    "BoardEmulator",
    "AuroraEmulator",
    "linear_physics",
    "resolve_physics",
    "parse_fault",
    "Vent",
    "ReceivedCommand",
]
