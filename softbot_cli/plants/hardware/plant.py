"""HardwarePlant: the real rig (pressure board + NDI Aurora) behind the Plant interface, with safety.

The control loop runs at a fixed rate in wall time (plants/schedule.py): `step` sends the command
at once, then waits for the end of the period on the schedule set by the first step (period k
ends at its start + k·dt on the monotonic clock), reads the tracker and returns; the controller
computes inside the next period. Each step logs the period's wall time, how late the step's work
finished and whether it missed the deadline (`period_ms`, `lateness_ms`, `deadline_missed` in
Measurement.timing_ms → /solver); a missed deadline re-synchronises the schedule rather than
drifting it or running short periods to catch up.

Safety, in the order it acts:
- every set-point is limited on the host (`limit_setpoints`): into [0, ceiling] where the ceiling
  is board.max_kpa, ramped from 0 over safety.ramp_s after start; then by the rate limit
  (rate_limit_kpa_per_s · dt) from the previous set-point; then quantised to 0.1 kPa towards the
  previous value, so neither bound is ever exceeded, not even by rounding;
- the client refuses to send anything above max_kpa, and the firmware clamps too (`L` command);
- the firmware watchdog vents when no valid `P` arrives for board.watchdog_ms. A slow controller
  step does not trip it: a keep-alive thread re-sends the last set-points every watchdog_ms / 4,
  but only up to safety.max_step_gap_s after the last step (then it stops, the watchdog vents and
  the next step faults), and never after a vent. If the process dies or the USB link is cut, the
  keep-alive dies with it and the firmware vents within watchdog_ms;
- every reply is matched to the request it answers (replies.py: a late reply to an earlier
  request is discarded, never taken for the current one), and every position handed to the
  controller carries its age: the time since its TX request was written (Measurement.timing_ms
  `tracker_age_ms`, logged per step in /solver). A position older than safety.max_position_age_s,
  or more than safety.max_late_replies late replies among a device's last 50, is a fault;
- any fault (port lost, too many bad replies, tracker tool missing longer than
  safety.tracker_missing_timeout_s, a stale position, late replies too often, board watchdog trip)
  vents, releases the ports and raises RuntimeFault naming the fault; `close()` (the run loop's
  `finally:`) vents again, idempotently.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np
from numpy.typing import NDArray

from softbot_cli.config import to_dict
from softbot_cli.errors import RuntimeFault, UserError
from softbot_cli.plants.base import Measurement
from softbot_cli.plants.hardware.aurora import AuroraClient, ToolHandle, TrackerFault, TxFrame
from softbot_cli.plants.hardware.board import BoardClient, BoardFault, BoardVersion
from softbot_cli.plants.hardware.emulators import Physics, RigEmulator
from softbot_cli.plants.hardware.registration import apply_transform
from softbot_cli.plants.hardware.rig import EMULATED, RigConfig, actuator_channels
from softbot_cli.plants.schedule import FixedRate, Tick

if TYPE_CHECKING:
    from softbot_cli.robot.description import Design


def limit_setpoints(
    command_kpa: NDArray[np.float64],
    last_kpa: NDArray[np.float64],
    dt: float,
    ceiling_kpa: float,
    rate_kpa_per_s: float,
) -> NDArray[np.float64]:
    """Safe set-points on the 0.1 kPa grid: 0 <= p <= ceiling and |p - last| <= rate * dt.

    `last_kpa` must itself be on the grid and within [0, ceiling] (the plant guarantees it).
    """
    max_t = math.floor(ceiling_kpa * 10.0 + 1e-9)
    step_t = math.floor(rate_kpa_per_s * dt * 10.0 + 1e-9)
    last_t = np.rint(np.asarray(last_kpa, dtype=float) * 10.0)
    want = np.clip(np.asarray(command_kpa, dtype=float) * 10.0, 0.0, max_t)
    delta = np.clip(want - last_t, -step_t, step_t)
    q = last_t + np.trunc(delta)  # towards the previous value: never past either bound
    return np.clip(q, 0.0, max_t) / 10.0


class HardwarePlant:
    """Plant over the serial devices of a rig file (or over in-process emulators for 'emulated' ports)."""

    def __init__(
        self,
        rig: RigConfig,
        n_modules: int,
        *,
        rig_path: str = "",
        physics: Physics | None = None,
        emulator: RigEmulator | None = None,
        robot: Design | None = None,
    ):
        """`robot`: the robot design on the rig (None: the paper's robot of `n_modules`); the rig
        file's `channels` map its actuators to board channels (rig.actuator_channels)."""
        if n_modules not in (1, 2):
            raise UserError(f"hardware plant: n_modules must be 1 or 2, got {n_modules}")
        where = rig_path or "rig"
        if robot is None and rig.board.n_channels < 3 * n_modules:
            raise UserError(
                f"{where}: board.n_channels: {rig.board.n_channels} channels cannot drive "
                f"{3 * n_modules} chamber pairs ({n_modules} module(s))"
            )
        if n_modules == 2 and rig.tracker.middle is None:
            raise UserError(f"{where}: tracker.middle: a two-module robot needs the middle tool configured")
        self.robot = robot
        names = (robot or _paper_design(n_modules)).actuator_names()
        self.actuators = names
        self.channels = actuator_channels(rig, names, (robot or _paper_design(n_modules)).name, where)
        self.rig = rig
        self.rig_path = rig_path
        self.n_modules = n_modules
        self.n_pairs = len(names)
        self.roles = ["tip"] + (["middle"] if n_modules == 2 else [])
        self._physics = physics
        self.emulator = emulator
        self._owns_emulator = False
        self.board: BoardClient | None = None
        self.tracker: AuroraClient | None = None
        self.board_info: BoardVersion | None = None
        self.tools: dict[str, ToolHandle] = {}
        self.t = 0.0
        self.last_sent = np.zeros(self.n_pairs)
        self.vent_confirmed: bool | None = None
        self._last_seen: dict[str, float] = {}
        self._started = False
        self._closed = False
        self._vent_reported = False
        self.speed = rig.emulator.speed if rig.board.port == EMULATED else 1.0
        # keep-alive state (shared with its thread; board transactions hold _lock)
        self._lock = threading.Lock()
        self._ka_thread: threading.Thread | None = None
        self._ka_stop = threading.Event()
        self._ka_values: NDArray[np.float64] | None = None  # what to re-send (None: nothing, e.g. vented)
        self._ka_error: str | None = None
        self._ka_gap: float | None = None
        self._pending_trip = False
        self._last_step_wall = 0.0
        self._last_cmd_wall = 0.0
        self.keepalive_sent = 0
        self._schedule: FixedRate | None = None  # the control periods' schedule, from the first step

    # ------------------------------------------------------------------ Plant
    def start(self) -> Measurement:
        if self._started:
            raise RuntimeFault("hardware plant: start() called twice")
        if self._closed:
            raise RuntimeFault("hardware plant: start() after close()")
        self._started = True
        rig = self.rig
        try:
            if rig.emulated and self.emulator is None:
                self.emulator = RigEmulator(
                    rig, self.n_modules, self._physics, channels=self.channels, robot=self.robot
                ).start()
                self._owns_emulator = True
            self._connect_board()
            self._connect_tracker()
            frame = self._read_frame()
        except RuntimeFault as e:
            self._fault(str(e))
        self.t = 0.0
        self.last_sent = np.zeros(self.n_pairs)
        self._last_seen = {role: 0.0 for role in self.roles}
        tip, middle, events = self._positions(frame)
        timing = self._timing(frame)
        self._start_keepalive()
        return Measurement(0.0, tip, np.zeros(self.n_pairs), middle, events=events, timing_ms=timing)

    def step(self, command_kpa: NDArray[np.float64], dt: float) -> Measurement:
        if not self._started or self._closed or self.board is None:
            raise RuntimeFault("hardware plant: step() needs start() first and no close() or fault since")
        cmd = np.asarray(command_kpa, dtype=float)
        if cmd.shape != (self.n_pairs,) or not np.all(np.isfinite(cmd)) or not (dt > 0 and math.isfinite(dt)):
            self._fault(
                f"hardware plant: invalid step (command shape {cmd.shape}, expected ({self.n_pairs},), "
                f"finite values, dt > 0; got dt={dt})"
            )
        problem = self._keepalive_problem()
        if problem:
            self._fault(problem)
        wall0 = time.monotonic()
        ramp = self.rig.safety.ramp_s
        ceiling = self.rig.board.max_kpa * (min(1.0, (self.t + dt) / ramp) if ramp > 0 else 1.0)
        base = self.last_sent
        if self._last_cmd_wall and wall0 - self._last_cmd_wall >= self.rig.board.watchdog_ms / 1000.0:
            base = np.zeros(self.n_pairs)  # the firmware watchdog has vented: ramp up again from 0
        target = limit_setpoints(cmd, base, dt, ceiling, self.rig.board.rate_limit_kpa_per_s)
        values = np.zeros(self.rig.board.n_channels)
        values[list(self.channels)] = target  # each actuator's set-point on its board channel
        events: list[dict[str, Any]] = []
        error = None
        with self._lock:
            try:
                applied = self.board.set_pressures(values)
                self._ka_values, self._last_cmd_wall = values, time.monotonic()
            except BoardFault as e:
                error = str(e)
            tripped, self._pending_trip = self._pending_trip, False
        if error is not None:
            self._fault(error)
        self.last_sent = target
        if applied.watchdog_tripped or tripped:
            text = (
                f"pressure board watchdog vented the chambers: no command for "
                f"{self.rig.board.watchdog_ms} ms (host too slow?)"
            )
            if self.rig.safety.fault_on_watchdog:
                self._fault(text)
            events.append({"event": "board_watchdog", "message": text})
        if applied.clamped:
            events.append({"event": "board_clamped", "message": "the firmware clamped a set-point"})
        tick = self._tick(dt)
        frame = self._read_frame()
        self.t += dt
        tip, middle, ev = self._positions(frame)
        timing = {**self._timing(frame), **tick.as_dict()}
        self._last_step_wall = time.monotonic()
        return Measurement(
            self.t,
            tip,
            np.asarray(applied.applied_kpa, dtype=float)[list(self.channels)],
            middle,
            events=events + ev,
            timing_ms=timing,
        )

    def vent(self) -> None:
        """All set-points to zero now (X). RuntimeFault if the board does not confirm."""
        if self.board is None:
            raise RuntimeFault("pressure board: not connected, cannot vent (the board watchdog vents on its own)")
        with self._lock:
            self._ka_values = None  # the keep-alive must never re-pressurise after a vent
            self.board.consecutive_bad = 0  # a vent always gets its full set of attempts
            try:
                self.board.vent()
            except BoardFault as e:
                self.vent_confirmed = False
                raise RuntimeFault(f"could not confirm vent: {e}; {self._watchdog_note()}") from None
        self.vent_confirmed = True
        self.last_sent = np.zeros(self.n_pairs)

    def close(self) -> None:
        """Vent, stop tracking, release the ports (and in-process emulators). Never raises; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._shutdown()
        if self.vent_confirmed is False and not self._vent_reported:
            self._vent_reported = True
            sys.stderr.write(f"softbot: warning: pressure board did not confirm the vent; {self._watchdog_note()}\n")
        if self._owns_emulator and self.emulator is not None:
            self.emulator.stop()

    def describe(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "kind": "hardware",
            "plant": "hardware",
            "rig_file": self.rig_path,
            "n_modules": self.n_modules,
            "n_pairs": self.n_pairs,
            **({} if self.robot is None else {"robot": self.robot.name}),
            "channels": dict(zip(self.actuators, self.channels)),
            "rig": to_dict(self.rig),
            "emulated": self.rig.emulated,
        }
        if self.emulator is not None:
            d["emulator"] = {
                "board_port": self.emulator.board_port,
                "tracker_port": self.emulator.tracker_port,
                "physics": self.emulator.physics_name,
            }
        if self.board_info is not None:
            d["board"] = {
                "firmware": self.board_info.firmware,
                "n_channels": self.board_info.n_channels,
                "firmware_max_kpa": self.board_info.max_kpa,
            }
        if self.tracker is not None:
            d["tracker"] = {
                "version": self.tracker.info.version,
                "baud": self.tracker.info.baud,
                "tools": {r: _tool_dict(t) for r, t in self.tools.items()},
            }
        return d

    # ------------------------------------------------------------------ extras for `hw check`
    def board_status(self) -> dict[str, Any]:
        assert self.board is not None
        try:
            s = self.board.status()
        except BoardFault as e:
            self._fault(str(e))
        return {
            "state": s.state,
            "limit_kpa": s.limit_kpa,
            "watchdog_ms": s.watchdog_ms,
            "applied_kpa": list(s.applied_kpa),
        }

    def read_positions(self) -> dict[str, Any]:
        """One tracker frame: frame numbers and positions (experiment frame) of the configured tools."""
        frame = self._read_frame()
        out: dict[str, Any] = {"system_status": f"{frame.system_status:04X}", **self._timing(frame)}
        for role, tool in self.tools.items():
            h = frame.handles.get(tool.handle)
            rec: dict[str, Any] = {"state": h.state if h else "not reported"}
            if h is not None:
                rec["frame"] = h.frame
                rec["port_status"] = f"{h.port_status:08X}"
                rec["out_of_volume"] = h.out_of_volume
                if h.position_mm is not None:
                    rec["tracker_mm"] = list(h.position_mm)
                    rec["experiment_mm"] = apply_transform(
                        self.rig.registration_matrix, np.array(h.position_mm)
                    ).tolist()
            out[role] = rec
        return out

    # ------------------------------------------------------------------ internals
    def _port(self, configured: str, emulated_path: str | None) -> str:
        if configured == EMULATED:
            assert emulated_path is not None
            return emulated_path
        return configured

    def _connect_board(self) -> None:
        cfg = self.rig.board
        port = self._port(cfg.port, self.emulator.board_port if self.emulator else None)
        safety = self.rig.safety
        self.board = BoardClient.open(
            port,
            cfg.baud,
            cfg.timeout_s,
            retries=cfg.retries,
            max_bad_replies=safety.max_bad_replies,
            max_late_replies=safety.max_late_replies,
        )
        v = self.board.version()
        self.board_info = v
        if v.n_channels != cfg.n_channels:
            raise BoardFault(
                f"pressure board on {port} reports {v.n_channels} channels, the rig file says "
                f"board.n_channels = {cfg.n_channels}"
            )
        if v.max_kpa < cfg.max_kpa:
            raise BoardFault(
                f"pressure board firmware clamps at {v.max_kpa:g} kPa, below board.max_kpa = {cfg.max_kpa:g}"
            )
        self.board.set_watchdog(cfg.watchdog_ms)
        self.board.set_limit(cfg.max_kpa)
        self.board.max_kpa = cfg.max_kpa
        self.board.vent()
        self.vent_confirmed = True

    def _connect_tracker(self) -> None:
        cfg = self.rig.tracker
        port = self._port(cfg.port, self.emulator.tracker_port if self.emulator else None)
        safety = self.rig.safety
        self.tracker = AuroraClient.open(
            port,
            cfg.timeout_s,
            retries=cfg.retries,
            max_bad_replies=safety.max_bad_replies,
            max_late_replies=safety.max_late_replies,
        )
        self.tracker.initialise(cfg.baud)
        self.tracker.setup_tools()
        for role in self.roles:
            tool = cfg.tip if role == "tip" else cfg.middle
            assert tool is not None
            self.tools[role] = self.tracker.find_handle(role, tool.handle, tool.port, tool.channel)
        self.tracker.start_tracking()

    def _read_frame(self) -> TxFrame:
        if self.tracker is None:
            raise RuntimeFault("tracker: not connected")
        try:
            return self.tracker.read_frame()
        except TrackerFault as e:
            self._fault(str(e))

    def _tick(self, dt: float) -> Tick:
        """Wait for the end of this control period on the fixed-rate schedule (plants/schedule.py):
        period k ends at the first step's start + k·dt of wall time (dt / emulator speed), whatever
        the controller took inside it; an overrun is logged and re-synchronises the schedule."""
        period = dt / self.speed
        if self._schedule is None or abs(self._schedule.period_s - period) > 1e-12:
            self._schedule = FixedRate(period)
            self._schedule.start()
        return self._schedule.wait()

    def _timing(self, frame: TxFrame) -> dict[str, float]:
        """How old the frame's positions are now (since its TX request was written) and the board's
        last reply time, ms; faults when the positions are older than safety.max_position_age_s."""
        age = time.monotonic() - (frame.requested_at if frame.requested_at is not None else time.monotonic())
        limit = self.rig.safety.max_position_age_s
        if age > limit:
            self._fault(
                f"tracker: position {age:.3f} s old when handed to the controller, older than "
                f"safety.max_position_age_s = {limit:g} s (a slow or late tracker)"
            )
        timing = {"tracker_age_ms": round(1e3 * age, 3)}
        if self.board is not None and self.board.last_request is not None:
            timing["board_reply_ms"] = round(1e3 * self.board.last_reply_s, 3)
        return timing

    def _positions(
        self, frame: TxFrame
    ) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None, list[dict[str, Any]]]:
        events: list[dict[str, Any]] = []
        pos: dict[str, NDArray[np.float64] | None] = {}
        for role in self.roles:
            h = frame.handles.get(self.tools[role].handle)
            if h is not None and h.state == "ok" and h.position_mm is not None and not h.out_of_volume:
                pos[role] = apply_transform(self.rig.registration_matrix, np.array(h.position_mm))
                self._last_seen[role] = self.t
                if h.partially_out_of_volume:
                    events.append({"event": "tracker_partially_out_of_volume", "tool": role})
                continue
            reason = "not reported" if h is None else ("out_of_volume" if h.out_of_volume else h.state)
            since = self.t - self._last_seen.get(role, 0.0)
            pos[role] = None
            events.append({"event": "tracker_missing", "tool": role, "reason": reason, "since_s": round(since, 6)})
            limit = self.rig.safety.tracker_missing_timeout_s
            if since > limit + 1e-9:
                self._fault(
                    f"tracker: {role} tool missing ({reason}) for {since:.2f} s, longer than "
                    f"safety.tracker_missing_timeout_s = {limit:g} s"
                )
        return pos["tip"], pos.get("middle"), events

    def _watchdog_note(self) -> str:
        return f"the board watchdog vents within {self.rig.board.watchdog_ms} ms of the last command"

    def _start_keepalive(self) -> None:
        gap = self.rig.safety.max_step_gap_s
        if gap <= 0:
            return
        period = max(0.01, self.rig.board.watchdog_ms / 4000.0)
        self._last_step_wall = time.monotonic()
        self._ka_thread = threading.Thread(
            target=self._keepalive, args=(period, gap), name="softbot-keepalive", daemon=True
        )
        self._ka_thread.start()

    def _keepalive(self, period: float, gap: float) -> None:
        while not self._ka_stop.wait(period):
            with self._lock:
                if self.board is None or self._ka_values is None:
                    continue
                now = time.monotonic()
                if now - self._last_step_wall > gap:
                    self._ka_gap = now - self._last_step_wall
                    return  # stop refreshing: the firmware watchdog vents
                if now - self._last_cmd_wall < period:
                    continue
                try:
                    applied = self.board.set_pressures(self._ka_values)
                except BoardFault as e:
                    self._ka_error = str(e)
                    return
                self._last_cmd_wall = now
                self.keepalive_sent += 1
                self._pending_trip = self._pending_trip or applied.watchdog_tripped

    def _keepalive_problem(self) -> str | None:
        if self._ka_error is not None:
            return f"{self._ka_error} (during keep-alive between steps)"
        if self._ka_gap is not None:
            return (
                f"host paused {self._ka_gap:.1f} s between steps, longer than safety.max_step_gap_s = "
                f"{self.rig.safety.max_step_gap_s:g} s: keep-alive stopped, the board watchdog vented"
            )
        return None

    def _stop_keepalive(self) -> None:
        self._ka_stop.set()
        if self._ka_thread is not None and self._ka_thread is not threading.current_thread():
            self._ka_thread.join(timeout=10.0)
        self._ka_thread = None

    def _shutdown(self) -> None:
        """Best-effort vent, TSTOP and port release (never raises)."""
        self._stop_keepalive()
        if self.board is not None:
            try:
                self.vent()
            except RuntimeFault:
                pass
            self.board.close()
            self.board = None
        if self.tracker is not None:
            self.tracker.stop()
            self.tracker.close()
            self.tracker = None

    def _fault(self, message: str) -> NoReturn:
        """Vent and release everything, then raise RuntimeFault(message)."""
        self._shutdown()
        if self.vent_confirmed is False:  # (a confirmed vent is the normal case: the caller says so)
            self._vent_reported = True
            message += f" (vent not confirmed: {self._watchdog_note()})"
        raise RuntimeFault(message)


def _paper_design(n_modules: int) -> Design:
    """The paper's robot's description (its actuators' names: pair-0 … pair-5)."""
    from softbot_cli.robot.description import load_design

    return load_design(f"paper-{n_modules}module")


def _tool_dict(t: ToolHandle) -> dict[str, Any]:
    return {"handle": f"{t.handle:02X}", "port": t.port, "channel": t.channel}


def default_modules(rig: RigConfig) -> int:
    """2 when the rig has a middle tool and six channels, else 1 (for `hw check` / `hw emulate`)."""
    return 2 if rig.tracker.middle is not None and rig.board.n_channels >= 6 else 1


def check_rig(
    rig: RigConfig,
    *,
    rig_path: str = "",
    n_modules: int | None = None,
    frames: int = 5,
    physics: Physics | None = None,
    robot: Design | None = None,
) -> dict[str, Any]:
    """Connect, handshake both devices, read a few frames, vent, report (RuntimeFault on any fault).
    `robot`: the design on the rig (None: the paper's robot), mapped by the rig's channels."""
    n = default_modules(rig) if n_modules is None else n_modules
    plant = HardwarePlant(rig, n, rig_path=rig_path, physics=physics, robot=robot)
    try:
        plant.start()
        status = plant.board_status()
        samples = []
        period = 1.0 / (rig.emulator.sample_hz * plant.speed) if rig.tracker.port == EMULATED else 0.05
        for _ in range(frames):
            samples.append(plant.read_positions())
            time.sleep(period)
        desc = plant.describe()
        plant.vent()
        for role in plant.tools:
            states = [s[role]["state"] for s in samples]
            if "ok" not in states or all(s[role].get("out_of_volume") for s in samples):
                raise RuntimeFault(
                    f"tracker: {role} tool not tracked in any of {frames} frames "
                    f"({', '.join(sorted(set(states)))}); pressures vented"
                )
    finally:
        plant.close()
    assert plant.board_info is not None
    return {
        "rig": rig_path,
        "emulated": rig.emulated,
        "n_modules": n,
        **({} if robot is None else {"robot": robot.name}),
        "channels": desc["channels"],
        "board": {
            "port": desc.get("emulator", {}).get("board_port", rig.board.port),
            "firmware": plant.board_info.firmware,
            "n_channels": plant.board_info.n_channels,
            "firmware_max_kpa": plant.board_info.max_kpa,
            **status,
        },
        "tracker": {"port": desc.get("emulator", {}).get("tracker_port", rig.tracker.port), **desc.get("tracker", {})},
        "frames": samples,
        "vented": bool(plant.vent_confirmed),
    }
