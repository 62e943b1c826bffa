"""A serial link: one place that imports pyserial and turns its exceptions into two kinds.

`LinkLost` (the port cannot be opened, or the device went away) and `LinkTimeout` (no complete
reply in time). Device clients (board.py, aurora.py) build their retry and fault logic on these.
"""

from __future__ import annotations

import time
from typing import Any

WRITE_TIMEOUT_S = 2.0


class LinkError(Exception):
    """Base class of serial-link failures."""


class LinkLost(LinkError):
    """The port could not be opened or the device disappeared (unplugged, pty closed)."""


class LinkTimeout(LinkError):
    """No terminator within the timeout; `partial` holds what did arrive."""

    def __init__(self, message: str, partial: bytes = b""):
        super().__init__(message)
        self.partial = partial


class SerialLink:
    """Thin wrapper over `serial.Serial` (imported here, only when a port is opened)."""

    def __init__(self, port: str, baud: int, timeout_s: float):
        import serial  # pyserial: imported only by the hardware modules

        try:
            import termios  # POSIX: tcflush on a vanished pty raises termios.error, not OSError

            self._errors: tuple[type[BaseException], ...] = (serial.SerialException, OSError, termios.error)
        except ImportError:  # pragma: no cover - Windows
            self._errors = (serial.SerialException, OSError)
        self.port = port
        self.timeout_s = timeout_s
        try:
            # A write the OS does not take within WRITE_TIMEOUT_S means the device is gone; shorter,
            # a host that is merely busy (pyserial checks the clock after the write) reads as a loss.
            write_timeout = max(WRITE_TIMEOUT_S, timeout_s)
            self._ser: Any = serial.Serial(port, baudrate=baud, timeout=timeout_s, write_timeout=write_timeout)
        except (*self._errors, ValueError) as e:
            raise LinkLost(f"cannot open {port}: {e}") from None
        self.closed = False

    def write(self, data: bytes) -> None:
        self._check_open()
        try:
            self._ser.write(data)
            self._ser.flush()
        except self._errors as e:
            raise LinkLost(f"{self.port}: port lost (write failed: {e})") from None

    def read_until(self, terminator: bytes, timeout_s: float | None = None, max_bytes: int = 4096) -> bytes:
        """Bytes up to and including `terminator`; LinkTimeout if it does not come in time."""
        self._check_open()
        timeout = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        buf = bytearray()
        try:
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise LinkTimeout(f"{self.port}: no reply within {timeout:g} s", bytes(buf))
                self._ser.timeout = remaining
                chunk = self._ser.read_until(terminator, max_bytes - len(buf))
                buf += chunk
                if buf.endswith(terminator):
                    return bytes(buf)
                if len(buf) >= max_bytes:
                    raise LinkTimeout(f"{self.port}: reply longer than {max_bytes} bytes", bytes(buf))
        except self._errors as e:
            raise LinkLost(f"{self.port}: port lost ({e})") from None

    def flush_input(self) -> None:
        """Drop stale bytes (late replies to an earlier, timed-out command)."""
        self._check_open()
        try:
            self._ser.reset_input_buffer()
        except self._errors as e:
            raise LinkLost(f"{self.port}: port lost ({e})") from None

    def set_baud(self, baud: int) -> None:
        self._check_open()
        try:
            self._ser.baudrate = baud
        except (*self._errors, ValueError) as e:  # type: ignore[misc]  # a tuple of exception classes
            raise LinkLost(f"{self.port}: cannot set {baud} baud ({e})") from None

    def send_break(self, duration_s: float = 0.25) -> None:
        self._check_open()
        try:
            self._ser.send_break(duration_s)
        except self._errors as e:
            raise LinkLost(f"{self.port}: cannot send break ({e})") from None

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self._ser.close()
            except Exception:  # closing a port that vanished: nothing left to release
                pass

    def _check_open(self) -> None:
        if self.closed:
            raise LinkLost(f"{self.port}: port is closed")


class ProtocolError(ValueError):
    """A reply that is not a valid frame of the device's protocol (bad CRC, garbled, wrong shape)."""
