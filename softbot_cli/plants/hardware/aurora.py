"""NDI Aurora electromagnetic tracker: serial API framing, reply parsing and host client.

The subset of the NDI Combined API used here: INIT, COMM (baud change), VER, PHSR, PHF, PINIT,
PENA, PHINF (port location), TSTART, TX, TSTOP. (BX, the binary variant of TX, is not used:
TX text is fast enough at 115200 baud for two tools at the 10 Hz control rate.)

Commands are sent as `CMD:args<CRC>\\r` (the ':' form carries a CRC-16/ARC of `CMD:args`).
Replies are `<body><CRC>\\r`, the CRC over the body, which for TX contains '\\n' between handles.
Errors come back as `ERRORxx` (hex code). After a serial break the system answers `RESET` and
talks 9600 baud 8N1 until COMM changes it.

TX reply option 0001 (transforms and status), per handle:
  <handle:2 hex> then one of
    <q0 qx qy qz: 4 x 6 chars ±N.NNNN> <x y z: 3 x 7 chars ±NNNN.NN mm> <error: 6 chars ±N.NNNN>
    MISSING | DISABLED | UNOCCUPIED
  then <port status: 8 hex> <frame number: 8 hex> (may be absent after DISABLED/UNOCCUPIED)
  '\\n'; after the last handle <system status: 4 hex>.
Port status bits used: 0x01 occupied, 0x10 initialised, 0x20 enabled, 0x40 out of volume,
0x80 partially out of volume.
"""

from __future__ import annotations

import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from softbot_cli.errors import RuntimeFault
from softbot_cli.plants.hardware.crc import crc16_hex
from softbot_cli.plants.hardware.link import LinkLost, LinkTimeout, ProtocolError, SerialLink
from softbot_cli.plants.hardware.replies import ReplyAccounting, exchange

PORT_OCCUPIED = 0x01
PORT_INITIALIZED = 0x10
PORT_ENABLED = 0x20
PORT_OUT_OF_VOLUME = 0x40
PORT_PARTIALLY_OUT_OF_VOLUME = 0x80

BAUD_CODES = {9600: "0", 14400: "1", 19200: "2", 38400: "3", 57600: "4", 115200: "5", 921600: "6", 230400: "A"}
RESET_BAUD = 9600
SLOW_COMMANDS = ("INIT", "PINIT", "PENA", "TSTART", "TSTOP")  # may take seconds on a real system
SLOW_TIMEOUT_S = 3.0

ERROR_TEXT = {
    0x01: "invalid command",
    0x02: "command too long",
    0x03: "command too short",
    0x04: "invalid CRC calculated for command",
    0x05: "time-out on command execution",
    0x06: "unable to set up new communication parameters",
    0x07: "incorrect number of command parameters",
    0x08: "invalid port handle selected",
    0x09: "invalid mode selected",
    0x0C: "command invalid in the current operating mode",
    0x0D: "no tool assigned to the selected port handle",
    0x0E: "selected port handle not initialised",
    0x0F: "selected port handle not enabled",
    0x10: "system not initialised",
    0x11: "unable to stop tracking",
    0x12: "unable to start tracking",
}

_HEX = re.compile(r"[0-9A-Fa-f]+")
_SIGNED = re.compile(r"[+-][0-9]+")


class AuroraProtocolError(ProtocolError):
    """Not a valid reply of the NDI serial API (bad CRC, garbled, wrong shape)."""


class TrackerFault(RuntimeFault):
    """The tracker failed: port lost, no valid reply, or an ERROR reply."""


class AuroraErrorReply(Exception):
    def __init__(self, code: int):
        self.code = code
        super().__init__(f"ERROR{code:02X} ({ERROR_TEXT.get(code, 'see the NDI API guide')})")


# ----------------------------------------------------------------------------- framing
def command_bytes(command: str, args: str = "") -> bytes:
    """`TX`, `0001` -> b'TX:0001<CRC>\\r'."""
    text = f"{command}:{args}"
    return (text + crc16_hex(text) + "\r").encode("ascii")


def reply_bytes(body: str) -> bytes:
    """What the system sends for `body` (used by the emulator and tests)."""
    return (body + crc16_hex(body) + "\r").encode("ascii")


def unframe_reply(raw: bytes) -> str:
    """One reply (with or without its '\\r') -> body, CRC checked."""
    line = raw[:-1] if raw.endswith(b"\r") else raw
    if len(line) < 5:
        raise AuroraProtocolError("reply too short")
    if any((b < 0x20 or b > 0x7E) and b != 0x0A for b in line):
        raise AuroraProtocolError("non-printable bytes in reply (garbled)")
    text = line.decode("ascii")
    body, crc = text[:-4], text[-4:]
    if not _HEX.fullmatch(crc):
        raise AuroraProtocolError(f"malformed CRC {crc!r}")
    if crc.upper() != crc16_hex(body):
        raise AuroraProtocolError(f"bad CRC (got {crc.upper()}, expected {crc16_hex(body)})")
    return body


def error_code(body: str) -> int | None:
    """`ERRORxx` -> xx; None for any other body."""
    if body.startswith("ERROR"):
        code = body[5:]
        if len(code) != 2 or not _HEX.fullmatch(code):
            raise AuroraProtocolError(f"malformed error reply {body!r}")
        return int(code, 16)
    return None


# ----------------------------------------------------------------------------- fixed-point text
def _hex(text: str, what: str) -> int:
    if not _HEX.fullmatch(text):
        raise AuroraProtocolError(f"malformed {what} {text!r}")
    return int(text, 16)


def _signed(text: str, scale: float, what: str) -> float:
    if not _SIGNED.fullmatch(text):
        raise AuroraProtocolError(f"malformed {what} {text!r}")
    return int(text) * scale


def format_signed(value: float, digits: int, decimals: int) -> str:
    """Aurora fixed point: sign + `digits` digits with an implied decimal point."""
    n = int(round(abs(value) * 10**decimals))
    if n >= 10**digits:
        raise ValueError(f"{value} does not fit {digits} digits")
    return ("-" if value < 0 and n else "+") + f"{n:0{digits}d}"


def format_transform(quaternion: Sequence[float], position_mm: Sequence[float], error: float) -> str:
    """51 characters: q0 qx qy qz (±N.NNNN), x y z (±NNNN.NN mm), error (±N.NNNN)."""
    return (
        "".join(format_signed(q, 5, 4) for q in quaternion)
        + "".join(format_signed(p, 6, 2) for p in position_mm)
        + format_signed(error, 5, 4)
    )


# ----------------------------------------------------------------------------- TX
@dataclass(frozen=True)
class HandleData:
    handle: int
    state: str  # 'ok', 'missing', 'disabled', 'unoccupied'
    port_status: int = 0
    frame: int = 0
    quaternion: tuple[float, float, float, float] | None = None  # q0, qx, qy, qz
    position_mm: tuple[float, float, float] | None = None  # tracker frame
    error: float | None = None

    @property
    def out_of_volume(self) -> bool:
        return bool(self.port_status & PORT_OUT_OF_VOLUME)

    @property
    def partially_out_of_volume(self) -> bool:
        return bool(self.port_status & PORT_PARTIALLY_OUT_OF_VOLUME)


@dataclass(frozen=True)
class TxFrame:
    handles: dict[int, HandleData]
    system_status: int
    requested_at: float | None = None  # time.monotonic() when the TX this frame answers was written

    @property
    def frame_number(self) -> int | None:
        """The tracker's frame number of this reply (the largest of its tools'), None without tools."""
        numbers = [h.frame for h in self.handles.values() if h.state in ("ok", "missing")]
        return max(numbers) if numbers else None


def _parse_handle(segment: str) -> HandleData:
    if len(segment) < 2:
        raise AuroraProtocolError("truncated handle record")
    handle = _hex(segment[:2], "port handle")
    rest = segment[2:]
    for word, state in (("MISSING", "missing"), ("DISABLED", "disabled"), ("UNOCCUPIED", "unoccupied")):
        if rest.startswith(word):
            tail = rest[len(word) :]
            if tail == "" and state != "missing":
                return HandleData(handle, state)
            if len(tail) != 16:
                raise AuroraProtocolError(f"handle {handle:02X}: malformed {word} record")
            return HandleData(handle, state, _hex(tail[:8], "port status"), _hex(tail[8:], "frame number"))
    if len(rest) != 51 + 16:
        raise AuroraProtocolError(f"handle {handle:02X}: transform record of {len(rest)} characters, expected 67")
    q = tuple(_signed(rest[6 * i : 6 * i + 6], 1e-4, "quaternion") for i in range(4))
    p = tuple(_signed(rest[24 + 7 * i : 31 + 7 * i], 1e-2, "position") for i in range(3))
    err = _signed(rest[45:51], 1e-4, "error")
    return HandleData(handle, "ok", _hex(rest[51:59], "port status"), _hex(rest[59:67], "frame number"), q, p, err)  # type: ignore[arg-type]


def parse_tx(body: str) -> TxFrame:
    """Body of a `TX 0001` reply -> TxFrame. Raises AuroraProtocolError for anything malformed."""
    if error_code(body) is not None:
        raise AuroraProtocolError(f"error reply {body!r} where a TX frame was expected")
    if len(body) < 6:
        raise AuroraProtocolError("TX reply too short")
    n = _hex(body[:2], "handle count")
    segments = body[2:].split("\n")
    if len(segments) != max(n, 1) + (1 if n else 0):
        raise AuroraProtocolError(f"TX reply announces {n} handles, has {len(segments) - 1}")
    status_text = segments[-1] if n else segments[0]
    if len(status_text) != 4:
        raise AuroraProtocolError(f"malformed system status {status_text[:8]!r}")
    handles: dict[int, HandleData] = {}
    for seg in segments[:n]:
        h = _parse_handle(seg)
        if h.handle in handles:
            raise AuroraProtocolError(f"handle {h.handle:02X} reported twice")
        handles[h.handle] = h
    return TxFrame(handles, _hex(status_text, "system status"))


def format_tx(handles: Sequence[HandleData], system_status: int = 0) -> str:
    """Inverse of parse_tx (the emulator's TX body)."""
    parts = [f"{len(handles):02X}"]
    for h in handles:
        if h.state == "ok":
            assert h.quaternion is not None and h.position_mm is not None
            rec = format_transform(h.quaternion, h.position_mm, h.error or 0.0)
        else:
            rec = h.state.upper()
        tail = "" if h.state in ("disabled", "unoccupied") else f"{h.port_status:08X}{h.frame:08X}"
        parts.append(f"{h.handle:02X}{rec}{tail}\n")
    text = "".join(parts)
    return text + f"{system_status:04X}"


# ----------------------------------------------------------------------------- PHSR / PHINF
def parse_phsr(body: str) -> list[tuple[int, int]]:
    """`PHSR` reply -> [(handle, status bits)]."""
    if len(body) < 2:
        raise AuroraProtocolError("PHSR reply too short")
    n = _hex(body[:2], "handle count")
    if len(body) != 2 + 5 * n:
        raise AuroraProtocolError(f"PHSR reply length {len(body)} does not match {n} handles")
    return [
        (_hex(body[2 + 5 * i : 4 + 5 * i], "port handle"), _hex(body[4 + 5 * i : 7 + 5 * i], "handle status"))
        for i in range(n)
    ]


@dataclass(frozen=True)
class PortLocation:
    device: str  # 8 characters
    system: str  # '0' POLARIS/TIU, '1' AURORA SCU
    wireless: bool
    port: int  # 1-based physical port
    channel: int  # sensor channel on that port (5-DOF splitters have 0 and 1)


def parse_port_location(body: str) -> PortLocation:
    """`PHINF <h>0020` reply (14 characters) -> PortLocation."""
    if len(body) != 14:
        raise AuroraProtocolError(f"port location of {len(body)} characters, expected 14")
    port_text = body[10:12]
    if not port_text.isdigit():
        raise AuroraProtocolError(f"port location {body!r} is not a wired port")
    return PortLocation(body[:8], body[8], body[9] == "1", int(port_text), _hex(body[12:14], "channel"))


def format_port_location(port: int, channel: int = 0) -> str:
    return f"{'':0>8}10{port:02d}{channel:02X}"


def quaternion_to_matrix(q: Sequence[float]) -> np.ndarray:
    w, x, y, z = q
    n = np.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """Rotation matrix -> unit quaternion (q0 >= 0)."""
    m = np.asarray(r, dtype=float)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        v = [0.0, 0.0, 0.0]
        v[i] = 0.25 * s
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = ((m[k, j] - m[j, k]) / s, v[0], v[1], v[2])
    if q[0] < 0:
        q = tuple(-c for c in q)  # type: ignore[assignment]
    return tuple(float(c) for c in q)  # type: ignore[return-value]


# ----------------------------------------------------------------------------- client
@dataclass
class ToolHandle:
    role: str  # 'tip' or 'middle'
    handle: int
    port: int | None = None
    channel: int | None = None


@dataclass
class AuroraInfo:
    version: str = ""
    baud: int = RESET_BAUD
    handles: list[tuple[int, int]] = field(default_factory=list)
    locations: dict[int, PortLocation] = field(default_factory=dict)


class AuroraClient(ReplyAccounting):
    """Host side of the NDI serial API over a SerialLink, with retries and a bad-reply counter
    (same policy as BoardClient: more than `max_bad_replies` consecutive bad replies, a command
    without a valid reply after 1 + `retries` attempts, or more than `max_late_replies` timeouts
    among the last replies.LATE_WINDOW requests raises TrackerFault).

    Every reply is matched to the request it answers (replies.Pending: the system answers in
    order), so the late reply to a timed-out TX is discarded, never taken for the current frame;
    a TX frame whose frame number is older than the last one accepted is discarded too. Every TX
    frame carries the time its request was written (`TxFrame.requested_at`), so its age is known."""

    name = "tracker"
    fault = TrackerFault

    def __init__(self, link: SerialLink, *, retries: int = 2, max_bad_replies: int = 3, max_late_replies: int = 5):
        self.link = link
        self.retries = retries
        self._init_accounting(max_bad_replies, max_late_replies)
        self.last_frame: int | None = None  # frame number of the last TX frame accepted
        self.info = AuroraInfo()
        self.tracking = False

    @classmethod
    def open(
        cls, port: str, timeout_s: float, *, retries: int = 2, max_bad_replies: int = 3, max_late_replies: int = 5
    ) -> AuroraClient:
        try:
            link = SerialLink(port, RESET_BAUD, timeout_s)
        except LinkLost as e:
            raise TrackerFault(f"{cls.name}: {e}") from None
        return cls(link, retries=retries, max_bad_replies=max_bad_replies, max_late_replies=max_late_replies)

    # -- session
    def initialise(self, baud: int) -> None:
        """INIT (after a serial break if the system does not answer), then COMM to `baud`."""
        try:
            self.command("INIT", retries=0)
        except TrackerFault:
            self._reset_by_break()
            self.command("INIT")
        if baud != self.info.baud:
            if baud not in BAUD_CODES:
                raise TrackerFault(f"{self.name}: unsupported baud rate {baud}")
            self.command("COMM", f"{BAUD_CODES[baud]}0000")
            time.sleep(0.05)
            try:
                self.link.set_baud(baud)
            except LinkLost as e:
                raise TrackerFault(f"{self.name}: {e}") from None
            self.info.baud = baud
        try:
            self.info.version = self.command("VER", "4").replace("\n", " ").strip()
        except TrackerFault:
            self.info.version = "unknown"

    def setup_tools(self) -> None:
        """Free stale handles, initialise and enable (dynamic) every occupied one, learn ports."""
        for h, _ in parse_phsr(self.command("PHSR", "01")):
            self.command("PHF", f"{h:02X}")
        for h, _ in parse_phsr(self.command("PHSR", "02")):
            self.command("PINIT", f"{h:02X}")
        for h, _ in parse_phsr(self.command("PHSR", "03")):
            self.command("PENA", f"{h:02X}D")
        self.info.handles = parse_phsr(self.command("PHSR", "00"))
        for h, _ in self.info.handles:
            try:
                self.info.locations[h] = parse_port_location(self.command("PHINF", f"{h:02X}0020"))
            except (AuroraProtocolError, TrackerFault):
                continue

    def find_handle(self, role: str, handle: str | None, port: int | None, channel: int) -> ToolHandle:
        known = {h for h, _ in self.info.handles}
        if handle is not None:
            h = int(handle, 16)
            if h not in known:
                raise TrackerFault(
                    f"{self.name}: {role} tool handle {handle} not present (handles: {self._handles_text()})"
                )
            loc = self.info.locations.get(h)
            return ToolHandle(role, h, loc.port if loc else None, loc.channel if loc else None)
        for h, loc in self.info.locations.items():
            if loc.port == port and loc.channel == channel:
                return ToolHandle(role, h, port, channel)
        raise TrackerFault(
            f"{self.name}: no {role} tool on port {port} channel {channel} (handles: {self._handles_text()})"
        )

    def start_tracking(self) -> None:
        self.command("TSTART")
        self.tracking = True
        self.last_frame = None

    def read_frame(self) -> TxFrame:
        """The current TX frame, stamped with the time its request was written."""
        frame, req = self._command_parsed("TX", "0001", self._parse_current_tx)
        self.last_frame = frame.frame_number if frame.frame_number is not None else self.last_frame
        return replace(frame, requested_at=req.sent_at)

    def _parse_current_tx(self, body: str) -> TxFrame:
        frame = parse_tx(body)
        number = frame.frame_number
        if number is not None and self.last_frame is not None and number < self.last_frame:
            raise AuroraProtocolError(f"stale frame {number} (after frame {self.last_frame})")
        return frame

    def stop(self) -> None:
        """TSTOP and back to 9600 baud (so the next session starts without a reset); best effort."""
        try:
            if self.tracking:
                self.command("TSTOP", retries=0, timeout_s=self.link.timeout_s)
                self.tracking = False
            if self.info.baud != RESET_BAUD:
                self.command("COMM", "00000", retries=0)
                self.info.baud = RESET_BAUD
        except TrackerFault:
            pass

    def close(self) -> None:
        self.link.close()

    # -- machinery
    def command(self, command: str, args: str = "", retries: int | None = None, timeout_s: float | None = None) -> str:
        return self._command_parsed(command, args, lambda body: body, retries, timeout_s)[0]

    def _command_parsed(self, command, args, parse, retries=None, timeout_s=None):  # type: ignore[no-untyped-def]
        """(parse(body), request) of the first valid reply to `command args`; TrackerFault otherwise."""
        line = command_bytes(command, args)
        attempts = 1 + (self.retries if retries is None else retries)
        timeout = timeout_s
        if timeout is None:
            slow = command in SLOW_COMMANDS
            timeout = max(self.link.timeout_s, SLOW_TIMEOUT_S) if slow else self.link.timeout_s
        for _ in range(attempts):
            try:
                raw, req = exchange(self.link, self.pending, line, b"\r", timeout, command)
            except LinkLost as e:
                raise TrackerFault(f"{self.name}: {e}") from None
            except LinkTimeout as e:
                self._timeout(f"timeout: {e}")
                continue
            self.pending.on_time()
            try:
                body = unframe_reply(raw)
                code = error_code(body)
                if code is not None:
                    if code == 0x04:  # our command was damaged in transit: retry
                        self._bad("tracker reported ERROR04 (command CRC)")
                        continue
                    raise TrackerFault(f"{self.name}: {command} {args}".rstrip() + f" failed: {AuroraErrorReply(code)}")
                result = parse(body)
            except AuroraProtocolError as e:
                text = str(e)
                self._bad(text if "CRC" in text or text.startswith("stale") else f"garbled reply: {text}")
                continue
            self.consecutive_bad = 0
            return result, req
        raise self._no_valid_reply(command, attempts)

    def _reset_by_break(self) -> None:
        self.pending.clear()  # the reset drops whatever the system still owed
        try:
            self.link.set_baud(RESET_BAUD)
            self.link.flush_input()
            self.link.send_break(0.25)
            raw = self.link.read_until(b"\r", timeout_s=max(3.0, self.link.timeout_s))
        except LinkLost as e:
            raise TrackerFault(f"{self.name}: {e}") from None
        except LinkTimeout:
            raise TrackerFault(f"{self.name}: no answer to INIT nor to a serial break on {self.link.port}") from None
        try:
            body = unframe_reply(raw)
        except AuroraProtocolError as e:
            raise TrackerFault(f"{self.name}: bad reply to a serial break: {e}") from None
        if body != "RESET":
            raise TrackerFault(f"{self.name}: unexpected reply to a serial break: {body[:16]!r}")
        self.info.baud = RESET_BAUD

    def _handles_text(self) -> str:
        parts = []
        for h, _ in self.info.handles:
            loc = self.info.locations.get(h)
            parts.append(f"{h:02X}" + (f"=port {loc.port}/ch {loc.channel}" if loc else ""))
        return ", ".join(parts) or "none"
