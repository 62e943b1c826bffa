"""Rig file (YAML): the real rig's ports, limits, tool handles, registration and safety settings.

Loaded with `softbot_cli.config.load(RigConfig, path)`; every range check names its key. A port
named `emulated` makes the plant start the in-process emulators (softbot_cli.plants.hardware.
emulators) on pseudo-terminals instead of opening a device; `experiments/rig-emulated.yaml` does
that for both devices. See `experiments/rig-example.yaml` for a commented real-lab template.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from softbot_cli.config import check, load
from softbot_cli.errors import UserError
from softbot_cli.plants.hardware.aurora import BAUD_CODES
from softbot_cli.plants.hardware.faults import parse_fault
from softbot_cli.plants.hardware.replies import LATE_WINDOW
from softbot_cli.resources import EXPERIMENTS, find

EMULATED = "emulated"
REGULATOR_RANGE_KPA = 400.0  # Camozzi K8P 0-4 bar full scale at 10 V (docs/design.md §13)


@dataclass
class BoardConfig:
    port: str  # e.g. /dev/ttyACM0 (Due native USB), or 'emulated'
    baud: int = 115200  # ignored by the Due's native USB CDC port, used by the programming port
    timeout_s: float = 0.2  # per reply
    retries: int = 2  # re-sends of one command after a bad reply
    n_channels: int = 6  # regulators wired (one per chamber pair)
    max_kpa: float = 250.0  # never commanded above this (<= regulator range, 400 kPa)
    rate_limit_kpa_per_s: float = 1000.0  # max change of any set-point per second
    watchdog_ms: int = 500  # firmware vents when no valid P command arrives for this long

    def __post_init__(self) -> None:
        check(bool(self.port), "port", "must name a serial device or 'emulated'")
        check(0 < self.baud <= 10_000_000, "baud", "must be between 1 and 10000000")
        # opening the Due's native USB port at 1200 baud is the bootloader's "erase flash" signal
        check(self.baud != 1200, "baud", "1200 baud erases the Arduino Due's firmware; use e.g. 115200")
        check(0.005 <= self.timeout_s <= 10.0, "timeout_s", "must be between 0.005 and 10 s")
        check(0 <= self.retries <= 10, "retries", "must be between 0 and 10")
        check(1 <= self.n_channels <= 8, "n_channels", "must be between 1 and 8 (firmware limit)")
        check(
            0.0 < self.max_kpa <= REGULATOR_RANGE_KPA,
            "max_kpa",
            f"must be > 0 and <= the regulator range ({REGULATOR_RANGE_KPA:g} kPa)",
        )
        check(
            0.0 < self.rate_limit_kpa_per_s <= 1e6,
            "rate_limit_kpa_per_s",
            "must be a finite number > 0 and <= 1e6 kPa/s",
        )
        check(20 <= self.watchdog_ms <= 60000, "watchdog_ms", "must be between 20 and 60000 ms")


@dataclass
class ToolConfig:
    """Which Aurora port handle is this tool: a physical port (1-based, and sensor channel for
    5-DOF splitters), resolved at start with PHINF, or a fixed 2-hex-digit handle."""

    port: int | None = None
    channel: int = 0
    handle: str | None = None

    def __post_init__(self) -> None:
        check((self.port is None) != (self.handle is None), "port", "give exactly one of port or handle")
        if self.port is not None:
            check(1 <= self.port <= 12, "port", "must be between 1 and 12")
        check(0 <= self.channel <= 255, "channel", "must be between 0 and 255")
        if self.handle is not None:
            ok = len(self.handle) == 2 and all(c in "0123456789abcdefABCDEF" for c in self.handle)
            check(ok, "handle", "must be two hex digits, e.g. '0A'")


@dataclass
class TrackerConfig:
    port: str  # e.g. /dev/ttyUSB0, or 'emulated'
    tip: ToolConfig
    middle: ToolConfig | None = None  # two-module robots
    baud: int = 115200  # switched to with COMM after INIT (the Aurora starts at 9600)
    timeout_s: float = 0.5
    retries: int = 2

    def __post_init__(self) -> None:
        check(bool(self.port), "port", "must name a serial device or 'emulated'")
        allowed = ", ".join(str(b) for b in sorted(BAUD_CODES))
        check(self.baud in BAUD_CODES, "baud", f"must be one of {allowed}")
        check(0.005 <= self.timeout_s <= 10.0, "timeout_s", "must be between 0.005 and 10 s")
        check(0 <= self.retries <= 10, "retries", "must be between 0 and 10")


@dataclass
class SafetyConfig:
    max_bad_replies: int = 3  # consecutive bad replies (either device) before a fault
    tracker_missing_timeout_s: float = 0.5  # plant time a tool may stay missing
    ramp_s: float = 2.0  # after start, the pressure ceiling rises from 0 to max_kpa over this
    fault_on_watchdog: bool = True  # a board watchdog trip during a run is a fault (else an event)
    # Keep-alive: while the host computes the next step, the plant re-sends the last set-points
    # every watchdog_ms / 4, for at most this long after a step; then it stops, the firmware
    # watchdog vents and the next step faults. 0 = no keep-alive (steps must come within watchdog_ms).
    max_step_gap_s: float = 10.0
    # A position handed to the controller older than this (wall time since its TX request was
    # written) is a fault: the controller never acts on an old position.
    max_position_age_s: float = 0.25
    # More than this many requests to one device without a reply in time (timeout), among its
    # last 50 (replies.LATE_WINDOW), is a fault: a device that is late too often.
    max_late_replies: int = 5

    def __post_init__(self) -> None:
        check(0 <= self.max_bad_replies <= 100, "max_bad_replies", "must be between 0 and 100")
        check(0.0 <= self.max_step_gap_s <= 3600.0, "max_step_gap_s", "must be between 0 and 3600 s")
        check(
            0.0 <= self.tracker_missing_timeout_s <= 3600.0,
            "tracker_missing_timeout_s",
            "must be between 0 and 3600 s",
        )
        check(0.0 <= self.ramp_s <= 3600.0, "ramp_s", "must be between 0 and 3600 s")
        check(0.01 <= self.max_position_age_s <= 10.0, "max_position_age_s", "must be between 0.01 and 10 s")
        check(
            0 <= self.max_late_replies < LATE_WINDOW,
            "max_late_replies",
            f"must be between 0 and {LATE_WINDOW - 1} (of the last {LATE_WINDOW} requests)",
        )


@dataclass
class EmulatorConfig:
    """Used only for devices whose port is 'emulated' (and by `softbot hw emulate`)."""

    physics: Literal["auto", "linear"] = "auto"  # auto: softbot_cli.plants.emulator_physics if present
    tau_s: float = 0.15  # regulator first-order lag (docs/design.md §13)
    sample_hz: float = 40.0  # tracker update rate (Aurora: 40 Hz)
    noise_mm: float = 0.0  # tracker noise per axis
    seed: int = 0
    speed: float = 1.0  # robot seconds per wall second (>1 runs emulated experiments faster)
    firmware_max_kpa: float = REGULATOR_RANGE_KPA  # the emulated firmware's hard clamp
    faults: list[str] = field(default_factory=list)  # e.g. ['board.disconnect:2.0'] (see emulators.FAULTS)

    def __post_init__(self) -> None:
        check(0.0 <= self.tau_s <= 100.0, "tau_s", "must be between 0 and 100 s")
        check(1.0 <= self.sample_hz <= 1000.0, "sample_hz", "must be between 1 and 1000 Hz")
        check(0.0 <= self.noise_mm <= 100.0, "noise_mm", "must be between 0 and 100 mm")
        check(0 <= self.seed <= 2**53, "seed", "must be an integer between 0 and 2**53")
        check(0.01 <= self.speed <= 1000.0, "speed", "must be between 0.01 and 1000")
        check(0.0 < self.firmware_max_kpa <= REGULATOR_RANGE_KPA, "firmware_max_kpa", "must be in (0, 400] kPa")

        for i, spec in enumerate(self.faults):
            try:
                parse_fault(spec)
            except ValueError as e:
                check(False, f"faults[{i}]", str(e))


IDENTITY = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]


@dataclass
class RigConfig:
    board: BoardConfig
    tracker: TrackerConfig
    # 4x4 homogeneous transform tracker frame -> experiment frame (mm): p_exp = R p_trk + t.
    registration: list[list[float]] = field(default_factory=lambda: [row[:] for row in IDENTITY])
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    emulator: EmulatorConfig = field(default_factory=EmulatorConfig)
    name: str = ""
    # The board channel (0-based) of each actuator of the robot, by the actuator's name (its robot
    # description file; the paper's robot: pair-0 … pair-5). Empty: actuator k on channel k.
    channels: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.board.n_channels
        owner: dict[int, str] = {}
        for name, ch in self.channels.items():
            key = f"channels.{name}"
            check(type(ch) is int, key, f"must be a board channel number, got {ch!r}")
            check(0 <= ch < n, key, f"channel {ch} is out of range: the board has channels 0 … {n - 1}")
            check(ch not in owner, key, f"channel {ch} is already {owner.get(ch)}'s")
            owner[ch] = name
        m = self.registration
        check(len(m) == 4 and all(len(r) == 4 for r in m), "registration", "must be a 4x4 matrix (4 rows of 4 numbers)")
        a = np.array(m, dtype=float)
        check(bool(np.all(np.isfinite(a))), "registration", "must be finite")
        check(np.allclose(a[3], [0, 0, 0, 1], atol=1e-9), "registration", "last row must be [0, 0, 0, 1]")
        r = a[:3, :3]
        check(
            bool(np.allclose(r.T @ r, np.eye(3), atol=1e-4)) and np.linalg.det(r) > 0,
            "registration",
            "upper-left 3x3 must be a rotation (orthonormal, det +1)",
        )

    @property
    def registration_matrix(self) -> np.ndarray:
        return np.array(self.registration, dtype=float)

    @property
    def emulated(self) -> bool:
        return self.board.port == EMULATED or self.tracker.port == EMULATED


def actuator_channels(rig: RigConfig, actuators: list[str], robot: str, where: str = "rig") -> tuple[int, ...]:
    """The board channel of each of the robot's `actuators` (in their order): the rig's `channels`
    map, else the board's order (actuator k on channel k). UserError naming the rig file's key when
    the board has too few channels, the map names an actuator the robot does not have, or leaves one
    of its actuators without a channel."""
    n = rig.board.n_channels
    if len(actuators) > n:
        raise UserError(
            f"{where}: board.n_channels: {n} channels cannot drive the {len(actuators)} actuators of the robot {robot}"
        )
    if not rig.channels:
        return tuple(range(len(actuators)))
    for name in rig.channels:
        if name not in actuators:
            raise UserError(
                f"{where}: channels.{name}: the robot {robot} has no actuator {name!r} (its actuators: {', '.join(actuators)})"
            )
    missing = [a for a in actuators if a not in rig.channels]
    if missing:
        raise UserError(
            f"{where}: channels: actuator {missing[0]!r} of the robot {robot} has no board channel "
            "(map every actuator, or leave channels out for the board's order)"
        )
    return tuple(rig.channels[a] for a in actuators)


def load_rig(path: str | Path) -> RigConfig:
    """Read and validate a rig file, a path or a shipped rig's name (UserError naming the file and
    key on any problem)."""
    return load(RigConfig, find(EXPERIMENTS, path, "rig file", prefix="rig-"))
