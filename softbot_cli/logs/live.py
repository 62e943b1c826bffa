"""Live view: a run's log messages streamed to the Foxglove app over Foxglove's WebSocket protocol.

`LiveServer` is a `LogTap`: the log writer hands it every message it writes (the same topics,
schemas and bytes as the log) and every flush. It keeps a step's messages until the step's flush
and then hands them to the `foxglove-sdk` package's server, which puts each in a bounded queue
per connected viewer (`BACKLOG_MESSAGES`; when a viewer falls behind, its oldest messages are
dropped) and sends them from threads of its own that never take Python's interpreter lock. So the
control loop never waits for a viewer: handing a step over costs microseconds, and no Python
thread competes with the loop for the interpreter lock (a publisher thread of softbot's own did,
measured +3.5 ms median per step on a loaded 2-core machine; docs/performance.md §8). The server
listens on localhost unless told otherwise. The run's topics (`channels`) exist before the server
starts: the SDK can refuse a subscription that a viewer sends at once on a channel created while
it is connected ("Unknown channel ID"), and that viewer then never gets the topic. Needs the
optional extra ``softbot[live]``.
"""

from __future__ import annotations

from collections.abc import Iterable
from contextlib import suppress
from types import ModuleType
from typing import Any

from softbot_cli.errors import UserError

DEFAULT_PORT = 8765
BACKLOG_MESSAGES = 4096  # per viewer, ≈ 250 control steps of a run's messages
Message = tuple[str, str, bytes, int, bytes]  # topic, schema name, schema, log time (ns), data


def _foxglove() -> ModuleType:
    try:
        import foxglove
    except ImportError:
        raise UserError("--live needs the foxglove-sdk package: pip install 'softbot[live]'") from None
    return foxglove


class LiveServer:
    """A Foxglove WebSocket server that publishes each flushed step of a log."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        backlog: int = BACKLOG_MESSAGES,
        channels: Iterable[tuple[str, str, bytes]] = (),
    ):
        if not 0 <= port <= 65535:
            raise UserError(f"--port must be in 0 … 65535, got {port}")
        fox = _foxglove()
        self._fox = fox
        self._context = fox.Context()
        self._channels: dict[str, Any] = {}
        for topic, schema_name, schema in channels:
            self._channel(topic, schema_name, schema)
        try:
            self._server = fox.start_server(
                name="softbot", host=host, port=port, context=self._context, message_backlog_size=backlog
            )
        except Exception as e:  # the SDK raises its own error types (e.g. address in use)
            raise UserError(f"--live: cannot serve on {host}:{port} ({' '.join(str(e).split())})") from None
        self.host, self.port = host, int(self._server.port)
        self.published = 0
        self._step: list[Message] = []
        self._closed = False

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def message(self, topic: str, schema_name: str, schema: bytes, log_time_ns: int, data: bytes) -> None:
        """The log tap's message: kept until the flush."""
        self._step.append((topic, schema_name, schema, log_time_ns, data))

    def flush(self) -> None:
        """The log tap's flush: hand the step's messages to the server's viewer queues (never blocks)."""
        step, self._step = self._step, []
        if self._closed:
            return
        for topic, schema_name, schema, ns, data in step:
            with suppress(Exception):  # a viewer's trouble must never end the run
                self._channel(topic, schema_name, schema).log(data, log_time=ns)
                self.published += 1

    def _channel(self, topic: str, schema_name: str, schema: bytes) -> Any:
        ch = self._channels.get(topic)
        if ch is None:
            sch = self._fox.Schema(name=schema_name, encoding="jsonschema", data=schema)
            ch = self._fox.Channel(topic, schema=sch, message_encoding="json", context=self._context)
            self._channels[topic] = ch
        return ch

    def close(self) -> None:
        """Publish what is held, then stop the server (its viewers are disconnected). Idempotent."""
        if self._closed:
            return
        self.flush()
        self._closed = True
        with suppress(Exception):
            self._server.stop()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
