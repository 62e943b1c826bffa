"""The pressure-board firmware's protocol logic, in Python, byte for byte (firmware/softbot_pb/protocol.cpp).

The board emulator runs this model; tests replay firmware/test_vectors.txt against both this model
and the real C++ unit (compiled on the host with g++), so the two cannot drift apart unnoticed.
Integer arithmetic only, as on the Due: pressures in 0.1 kPa, outputs in ideal 12-bit DAC counts
on the regulators' 0-10 V (= 0-400 kPa) scale.
"""

from __future__ import annotations

from dataclasses import dataclass

from softbot_cli.plants.hardware.crc import crc16_hex

FW_VERSION = "1.0.0"
FULL_SCALE_TENTHS = 4000  # 400.0 kPa at 10 V
DAC_MAX = 4095
MAX_LINE = 96
MAX_TOKENS = 12
DEFAULT_WATCHDOG_MS = 500

ERR_BADCRC, ERR_UNKNOWN, ERR_ARGS, ERR_NUMBER, ERR_TOOLONG, ERR_RANGE = 1, 2, 3, 4, 5, 6
_ERR_NAMES = {1: "BADCRC", 2: "UNKNOWN", 3: "ARGS", 4: "NUMBER", 5: "TOOLONG", 6: "RANGE"}


def counts_from_tenths(t: int) -> int:
    return min((t * DAC_MAX + FULL_SCALE_TENTHS // 2) // FULL_SCALE_TENTHS, DAC_MAX)


def tenths_from_counts(c: int) -> int:
    return (c * FULL_SCALE_TENTHS + DAC_MAX // 2) // DAC_MAX


def _fmt(t: int) -> str:
    return f"{t // 10}.{t % 10}"


def _parse_uint(tok: bytes) -> int | None:
    if not 1 <= len(tok) <= 5 or not all(0x30 <= b <= 0x39 for b in tok):
        return None
    return int(tok)


def _parse_tenths(tok: bytes) -> int | None:
    whole, dot, frac = tok.partition(b".")
    if not 1 <= len(whole) <= 4 or not all(0x30 <= b <= 0x39 for b in whole):
        return None
    if dot and (len(frac) != 1 or not 0x30 <= frac[0] <= 0x39):
        return None
    return int(whole) * 10 + (frac[0] - 0x30 if dot else 0)


def _is_hex(b: int) -> bool:
    return 0x30 <= b <= 0x39 or 0x41 <= b <= 0x46 or 0x61 <= b <= 0x66


@dataclass
class FirmwareEvent:
    kind: str  # 'vent' (X command) or 'watchdog'
    now_ms: int
    had_pressure: bool


class FirmwareModel:
    def __init__(self, n_channels: int = 6, hard_max_kpa: float = 400.0):
        self.n = n_channels
        self.hard_max_t = int(round(hard_max_kpa * 10))
        self.limit_t = self.hard_max_t
        self.watchdog_ms = DEFAULT_WATCHDOG_MS
        self.counts = [0] * n_channels
        self.state = "VENTED"
        self.last_cmd_ms = 0
        self.tripped = False
        self._buf = bytearray()
        self._overflow = False
        self.events: list[FirmwareEvent] = []

    # -- byte stream in, reply lines out (what loop() does with SerialUSB)
    def feed(self, data: bytes, now_ms: int) -> list[bytes]:
        out = []
        for b in data:
            if b == 0x0A:
                if self._overflow:
                    out.append(self._error(ERR_TOOLONG))
                elif self._buf:
                    out.append(self.handle_line(bytes(self._buf), now_ms))
                self._buf.clear()
                self._overflow = False
            elif b == 0x0D:
                continue
            elif len(self._buf) >= MAX_LINE:
                self._overflow = True
            else:
                self._buf.append(b)
        return out

    def tick(self, now_ms: int) -> bool:
        """Watchdog: vent if ACTIVE and no valid P for watchdog_ms. True when it vented."""
        if self.state == "ACTIVE" and (now_ms - self.last_cmd_ms) % (1 << 32) >= self.watchdog_ms:
            had = any(self.counts)
            self._vent()
            self.state = "WATCHDOG"
            if had:
                self.tripped = True
            self.events.append(FirmwareEvent("watchdog", now_ms, had))
            return True
        return False

    @property
    def applied_tenths(self) -> list[int]:
        return [tenths_from_counts(c) for c in self.counts]

    # -- one line (without '\n' and '\r')
    def handle_line(self, line: bytes, now_ms: int) -> bytes:
        star = line.rfind(b"*")
        if star < 0 or len(line) - star - 1 != 4 or not all(_is_hex(b) for b in line[star + 1 :]):
            return self._error(ERR_BADCRC)
        body = line[:star]
        if line[star + 1 :].upper().decode("ascii") != crc16_hex(bytes(body)):
            return self._error(ERR_BADCRC)
        tokens = body.split(b" ")
        if len(tokens) > MAX_TOKENS:
            return self._error(ERR_ARGS)
        cmd, args = tokens[0], tokens[1:]
        if cmd == b"V":
            if args:
                return self._error(ERR_ARGS)
            return self._reply(f"SOFTBOT-PB {FW_VERSION} {self.n} {_fmt(self.hard_max_t)}")
        if cmd == b"P":
            if len(args) != 1 + self.n:
                return self._error(ERR_ARGS)
            seq = _parse_uint(args[0])
            if seq is None:
                return self._error(ERR_NUMBER)
            values = [_parse_tenths(a) for a in args[1:]]
            if any(v is None for v in values):
                return self._error(ERR_NUMBER)
            if seq > 65535:
                return self._error(ERR_RANGE)
            limit_c = self.limit_t * DAC_MAX // FULL_SCALE_TENTHS
            flags = 0
            for i, v in enumerate(values):
                assert v is not None
                if v > self.limit_t:
                    flags |= 1
                    v = self.limit_t
                self.counts[i] = min(counts_from_tenths(v), limit_c)
            if self.tripped:
                flags |= 2
                self.tripped = False
            self.state = "ACTIVE"
            self.last_cmd_ms = now_ms
            return self._reply(f"A {seq} {flags} " + " ".join(_fmt(t) for t in self.applied_tenths))
        if cmd == b"X":
            if args:
                return self._error(ERR_ARGS)
            self.events.append(FirmwareEvent("vent", now_ms, any(self.counts)))
            self._vent()
            self.state = "VENTED"
            return self._reply("OK X")
        if cmd == b"W":
            if len(args) != 1:
                return self._error(ERR_ARGS)
            ms = _parse_uint(args[0])
            if ms is None:
                return self._error(ERR_NUMBER)
            if not 20 <= ms <= 60000:
                return self._error(ERR_RANGE)
            self.watchdog_ms = ms
            return self._reply(f"OK W {ms}")
        if cmd == b"L":
            if len(args) != 1:
                return self._error(ERR_ARGS)
            t = _parse_tenths(args[0])
            if t is None:
                return self._error(ERR_NUMBER)
            if t > self.hard_max_t:
                return self._error(ERR_RANGE)
            self.limit_t = t
            limit_c = t * DAC_MAX // FULL_SCALE_TENTHS
            self.counts = [min(c, limit_c) for c in self.counts]
            return self._reply(f"OK L {_fmt(t)}")
        if cmd == b"S":
            if args:
                return self._error(ERR_ARGS)
            return self._reply(
                f"S {self.state} {_fmt(self.limit_t)} {self.watchdog_ms} "
                + " ".join(_fmt(t) for t in self.applied_tenths)
            )
        return self._error(ERR_UNKNOWN)

    def _vent(self) -> None:
        self.counts = [0] * self.n

    def _reply(self, body: str) -> bytes:
        return f"{body}*{crc16_hex(body)}\n".encode("ascii")

    def _error(self, code: int) -> bytes:
        return self._reply(f"ERR {code} {_ERR_NAMES[code]}")
