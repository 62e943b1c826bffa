"""A serial link stand-in for the device clients' tests (board.py, aurora.py)."""

from __future__ import annotations

from softbot_cli.plants.hardware.link import LinkTimeout


class ScriptedLink:
    """A SerialLink stand-in: replies from a script, one entry per read (bytes, or an exception)."""

    def __init__(self, script: list[object]):
        self.script = list(script)
        self.written: list[bytes] = []
        self.port = "scripted"
        self.timeout_s = 0.1
        self.closed = False

    def write(self, data: bytes) -> None:
        self.written.append(data)

    def flush_input(self) -> None:
        pass

    def read_until(self, terminator: bytes, timeout_s: float | None = None) -> bytes:
        if not self.script:
            raise LinkTimeout("scripted: no reply")
        item = self.script.pop(0)
        if callable(item):
            item = item(self.written[-1])
        if isinstance(item, Exception):
            raise item
        assert isinstance(item, bytes)
        return item

    def close(self) -> None:
        self.closed = True
