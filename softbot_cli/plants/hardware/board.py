"""Pressure board (Arduino Due + proportional regulators): wire protocol and host client.

Protocol `SOFTBOT-PB/1` (ours; the firmware is in firmware/softbot_pb, described in docs/hardware.md).
Every line, both directions, is printable ASCII `<body>*<CRC>\\n`: CRC is CRC-16/ARC of the body
as 4 upper-case hex digits (the NDI checksum, so host and firmware share one routine with the
tracker client). An NMEA-style XOR byte was rejected: it cannot see two digits swapped
("120.5" -> "210.5") nor any even number of flips in one bit column; CRC-16 catches every
single-byte error, every burst up to 16 bits and every transposition on lines this short.
Pressures travel as kPa with one decimal (0.1 kPa; the 12-bit DAC step over 400 kPa is 0.098 kPa).

  host -> board                     board -> host
  V                                 SOFTBOT-PB <fw> <n_channels> <max_kpa>
  P <seq> <p0> ... <p(n-1)>         A <seq> <flags> <a0> ... <a(n-1)>
  X                                 OK X                      (vent all now)
  W <ms>                            OK W <ms>                 (watchdog 20..60000 ms)
  L <kpa>                           OK L <kpa>                (lower the firmware clamp)
  S                                 S <state> <limit> <watchdog_ms> <a0> ... <a(n-1)>
  (anything wrong)                  ERR <code> <NAME>

`P` takes exactly n_channels values; `seq` (0..65535) is echoed so a late reply to an earlier,
timed-out command is never taken for the current one (the client matches every reply to its
command, replies.py). `A` reports the set-points actually driven
(after the firmware clamp and 12-bit quantisation); flags: 1 = a value was clamped, 2 = the
watchdog vented pressurised chambers since the previous `P`. Only a valid `P` feeds the watchdog
(a dead-man: set-points expire unless refreshed). States: VENTED, ACTIVE, WATCHDOG.
Error codes: 1 BADCRC, 2 UNKNOWN, 3 ARGS, 4 NUMBER, 5 TOOLONG, 6 RANGE.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from softbot_cli.errors import RuntimeFault
from softbot_cli.plants.hardware.crc import crc16_hex
from softbot_cli.plants.hardware.link import LinkLost, LinkTimeout, ProtocolError, SerialLink
from softbot_cli.plants.hardware.replies import ReplyAccounting, Request, exchange

PROTOCOL_ID = "SOFTBOT-PB"
MAX_LINE = 96  # bytes including '*CRC' (firmware buffer size)
ERROR_NAMES = {1: "BADCRC", 2: "UNKNOWN", 3: "ARGS", 4: "NUMBER", 5: "TOOLONG", 6: "RANGE"}
FLAG_CLAMPED = 1
FLAG_WATCHDOG = 2
STATES = ("VENTED", "ACTIVE", "WATCHDOG")
WATCHDOG_RANGE_MS = (20, 60000)

_KPA = re.compile(r"[0-9]{1,4}(\.[0-9])?")
_UINT = re.compile(r"[0-9]{1,5}")
_HEX4 = re.compile(r"[0-9A-Fa-f]{4}")


class BoardProtocolError(ProtocolError):
    """Not a valid SOFTBOT-PB line."""


class BoardFault(RuntimeFault):
    """The pressure board failed: port lost, no valid reply, or it refused a command."""


# ----------------------------------------------------------------------------- framing
def frame(body: str) -> bytes:
    """`body` -> `body*CRC\\n` as bytes."""
    return f"{body}*{crc16_hex(body)}\n".encode("ascii")


def unframe(raw: bytes) -> str:
    """Check one received line (with or without its '\\n', optional '\\r') and return its body."""
    line = raw[:-1] if raw.endswith(b"\n") else raw
    if line.endswith(b"\r"):
        line = line[:-1]
    if not line:
        raise BoardProtocolError("empty line")
    if len(line) > MAX_LINE:
        raise BoardProtocolError(f"line longer than {MAX_LINE} bytes")
    if any(b < 0x20 or b > 0x7E for b in line):
        raise BoardProtocolError("non-printable bytes in line (garbled)")
    text = line.decode("ascii")
    star = text.rfind("*")
    if star < 0:
        raise BoardProtocolError("no checksum")
    body, crc = text[:star], text[star + 1 :]
    if not _HEX4.fullmatch(crc):
        raise BoardProtocolError(f"malformed checksum {crc!r}")
    if crc.upper() != crc16_hex(body):
        raise BoardProtocolError(f"bad CRC (got {crc.upper()}, expected {crc16_hex(body)})")
    return body


# ----------------------------------------------------------------------------- numbers
def format_tenths(tenths: int) -> str:
    """0.1-kPa integer -> wire text ('1234' -> '123.4')."""
    if tenths < 0:
        raise ValueError("pressures are never negative")
    return f"{tenths // 10}.{tenths % 10}"


def parse_tenths(token: str) -> int:
    """Wire text -> 0.1-kPa integer; strict: 1-4 digits, optional '.d', no sign."""
    if not _KPA.fullmatch(token):
        raise BoardProtocolError(f"malformed pressure {token!r}")
    whole, _, frac = token.partition(".")
    return int(whole) * 10 + (int(frac) if frac else 0)


def kpa_to_tenths(value_kpa: float) -> int:
    """A value already on the 0.1 kPa grid -> its integer tenths."""
    return int(round(float(value_kpa) * 10.0))


def _uint(token: str, what: str) -> int:
    if not _UINT.fullmatch(token):
        raise BoardProtocolError(f"malformed {what} {token!r}")
    return int(token)


# ----------------------------------------------------------------------------- replies
@dataclass(frozen=True)
class BoardVersion:
    firmware: str
    n_channels: int
    max_kpa: float


@dataclass(frozen=True)
class Applied:
    seq: int
    flags: int
    applied_kpa: tuple[float, ...]

    @property
    def clamped(self) -> bool:
        return bool(self.flags & FLAG_CLAMPED)

    @property
    def watchdog_tripped(self) -> bool:
        return bool(self.flags & FLAG_WATCHDOG)


@dataclass(frozen=True)
class Ok:
    what: str  # 'X', 'W' or 'L'
    arg: str


@dataclass(frozen=True)
class BoardStatus:
    state: str
    limit_kpa: float
    watchdog_ms: int
    applied_kpa: tuple[float, ...]


@dataclass(frozen=True)
class ErrorReply:
    code: int
    name: str


Reply = BoardVersion | Applied | Ok | BoardStatus | ErrorReply


def parse_reply(body: str) -> Reply:
    """Body of a board reply -> typed reply. Raises BoardProtocolError for anything else."""
    parts = body.split(" ")
    head = parts[0]
    if head == PROTOCOL_ID:
        if len(parts) != 4 or not parts[1]:
            raise BoardProtocolError(f"malformed version reply {body!r}")
        n = _uint(parts[2], "channel count")
        if not 1 <= n <= 16:
            raise BoardProtocolError(f"implausible channel count {n}")
        return BoardVersion(parts[1], n, parse_tenths(parts[3]) / 10.0)
    if head == "A":
        if len(parts) < 4:
            raise BoardProtocolError(f"malformed applied reply {body!r}")
        seq = _uint(parts[1], "sequence number")
        flags = _uint(parts[2], "flags")
        if seq > 65535 or flags > 3:
            raise BoardProtocolError(f"out-of-range field in {body!r}")
        return Applied(seq, flags, tuple(parse_tenths(p) / 10.0 for p in parts[3:]))
    if head == "OK":
        if len(parts) == 2 and parts[1] == "X":
            return Ok("X", "")
        if len(parts) == 3 and parts[1] == "W":
            return Ok("W", str(_uint(parts[2], "watchdog")))
        if len(parts) == 3 and parts[1] == "L":
            return Ok("L", format_tenths(parse_tenths(parts[2])))
        raise BoardProtocolError(f"malformed OK reply {body!r}")
    if head == "S":
        if len(parts) < 5 or parts[1] not in STATES:
            raise BoardProtocolError(f"malformed status reply {body!r}")
        return BoardStatus(
            parts[1],
            parse_tenths(parts[2]) / 10.0,
            _uint(parts[3], "watchdog"),
            tuple(parse_tenths(p) / 10.0 for p in parts[4:]),
        )
    if head == "ERR":
        if len(parts) != 3:
            raise BoardProtocolError(f"malformed error reply {body!r}")
        code = _uint(parts[1], "error code")
        if ERROR_NAMES.get(code) != parts[2]:
            raise BoardProtocolError(f"unknown error reply {body!r}")
        return ErrorReply(code, parts[2])
    raise BoardProtocolError(f"unknown reply {head[:16]!r}")


def decode_line(raw: bytes) -> Reply:
    """One received line -> typed reply (CRC checked)."""
    return parse_reply(unframe(raw))


# ----------------------------------------------------------------------------- client
R = TypeVar("R")


def reply_seq(raw: bytes) -> int | None:
    """The sequence number an `A <seq> …` line echoes (None for any other line, even a garbled one)."""
    if not raw.startswith(b"A "):
        return None
    token = raw[2:].split(b" ", 1)[0]
    return int(token) if token.isdigit() and len(token) <= 5 else None


class BoardClient(ReplyAccounting):
    """Host side of SOFTBOT-PB over a SerialLink, with timeouts, retries and a bad-reply counter.

    Each command is tried up to 1 + `retries` times (a retry of `P` re-sends the same line, same
    seq: the firmware applies it again, idempotently). Every reply is matched to the command it
    answers (replies.Pending; `A` replies by their seq), so a late reply to an earlier, timed-out
    command is discarded, never taken for the current one. Every timeout, garbled line, bad CRC or
    mismatched reply is a bad reply: `bad_replies` counts them all, `consecutive_bad` since the
    last good one; more than `max_bad_replies` in a row, a command that never gets a valid reply,
    or more than `max_late_replies` timeouts among the last replies.LATE_WINDOW commands raises
    BoardFault naming the failure. Board error replies other than BADCRC / TOOLONG (which mean our
    line was damaged in transit) raise BoardFault at once.
    """

    name = "pressure board"
    fault = BoardFault

    def __init__(self, link: SerialLink, *, retries: int = 2, max_bad_replies: int = 3, max_late_replies: int = 5):
        self.link = link
        self.retries = retries
        self._init_accounting(max_bad_replies, max_late_replies)
        self.last_request: Request | None = None  # the request of the last accepted reply
        self.last_reply_s = 0.0  # its round trip, s
        self.seq = 0
        self.n_channels: int | None = None
        self.max_kpa: float | None = None  # client-side refusal threshold (set by the plant)

    @classmethod
    def open(
        cls,
        port: str,
        baud: int,
        timeout_s: float,
        *,
        retries: int = 2,
        max_bad_replies: int = 3,
        max_late_replies: int = 5,
    ) -> BoardClient:
        try:
            link = SerialLink(port, baud, timeout_s)
        except LinkLost as e:
            raise BoardFault(f"{cls.name}: {e}") from None
        return cls(link, retries=retries, max_bad_replies=max_bad_replies, max_late_replies=max_late_replies)

    # -- commands
    def version(self) -> BoardVersion:
        v = self._transact("V", lambda r: r if isinstance(r, BoardVersion) else None)
        self.n_channels = v.n_channels
        return v

    def set_watchdog(self, ms: int) -> None:
        self._transact(
            f"W {int(ms)}", lambda r: r if isinstance(r, Ok) and r.what == "W" and r.arg == str(int(ms)) else None
        )

    def set_limit(self, kpa: float) -> None:
        text = format_tenths(kpa_to_tenths(kpa))
        self._transact(f"L {text}", lambda r: r if isinstance(r, Ok) and r.what == "L" and r.arg == text else None)

    def vent(self) -> None:
        self._transact("X", lambda r: r if isinstance(r, Ok) and r.what == "X" else None)

    def status(self) -> BoardStatus:
        return self._transact("S", lambda r: r if isinstance(r, BoardStatus) else None)

    def set_pressures(self, values_kpa: Sequence[float] | NDArray[np.float64]) -> Applied:
        """Send one set-point per channel (values on the 0.1 kPa grid); returns the board's reply."""
        tenths = [kpa_to_tenths(v) for v in values_kpa]
        if self.n_channels is not None and len(tenths) != self.n_channels:
            raise BoardFault(f"{self.name}: {len(tenths)} values for {self.n_channels} channels")
        if any(t < 0 for t in tenths):
            raise BoardFault(f"{self.name}: refusing a negative pressure")
        if self.max_kpa is not None and any(t > kpa_to_tenths(self.max_kpa) for t in tenths):
            raise BoardFault(f"{self.name}: refusing {max(tenths) / 10:g} kPa above the limit {self.max_kpa:g} kPa")
        self.seq = (self.seq + 1) % 65536
        seq = self.seq
        body = f"P {seq} " + " ".join(format_tenths(t) for t in tenths)

        def accept(r: Reply) -> Applied | None:
            if isinstance(r, Applied) and r.seq == seq and len(r.applied_kpa) == len(tenths):
                return r
            return None

        return self._transact(body, accept, tag=seq)

    def close(self) -> None:
        self.link.close()

    # -- machinery
    def _transact(self, body: str, accept: Callable[[Reply], R | None], tag: int | None = None) -> R:
        line = frame(body)
        command = body.split(" ")[0]
        for _attempt in range(1 + self.retries):
            try:
                raw, req = exchange(self.link, self.pending, line, b"\n", self.link.timeout_s, command, tag, reply_seq)
            except LinkLost as e:
                raise BoardFault(f"{self.name}: {e}") from None
            except LinkTimeout as e:
                self._timeout(f"timeout: {e}" if not e.partial else f"timeout with partial line {e.partial[:24]!r}")
                continue
            self.pending.on_time()
            got = self._decode(raw, body, accept)
            if got is not None:
                self.consecutive_bad = 0
                self.last_request, self.last_reply_s = req, time.monotonic() - req.sent_at
                return got
        raise self._no_valid_reply(f"'{command}'", 1 + self.retries)

    def _decode(self, raw: bytes, body: str, accept: Callable[[Reply], R | None]) -> R | None:
        """The accepted reply in `raw`, or None after counting a bad reply."""
        try:
            reply = decode_line(raw)
        except BoardProtocolError as e:
            self._bad(f"garbled reply: {e}" if "CRC" not in str(e) else str(e))
            return None
        if isinstance(reply, ErrorReply):
            if reply.name in ("BADCRC", "TOOLONG"):
                self._bad(f"board reported ERR {reply.code} {reply.name} (command damaged in transit)")
                return None
            raise BoardFault(f"{self.name}: refused '{body}': ERR {reply.code} {reply.name}")
        got = accept(reply)
        if got is None:
            self._bad(f"unexpected reply {type(reply).__name__}")
        return got
