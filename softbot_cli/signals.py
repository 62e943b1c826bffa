"""Stopping on a signal: SIGTERM handled like Ctrl-C, a stop that a second signal cannot break,
and the exit code that says which signal it was.

- `sigterm_as_interrupt()`: within the block, SIGTERM raises `Terminated` (a KeyboardInterrupt),
  so a run or a sweep stopped by a job scheduler vents and closes its logs the same way as one
  stopped by hand.
- `shielded()`: within the block, SIGINT and SIGTERM are noted but do not interrupt — for the
  stop itself (venting the plant, closing the log, collecting the workers' results), which a
  second Ctrl-C must not cut short.
- `deferred()`: within the block, SIGINT and SIGTERM wait: the first of them is raised (as
  KeyboardInterrupt / `Terminated`) when the block ends — for a step that must not stop half-way
  (a message sent down a pipe, an index rewritten).
- `interrupt_exit_code()`: 143 (128 + SIGTERM) once this process received a SIGTERM, else 130
  (128 + SIGINT), the shell's convention for a process ended by that signal.

Outside the main thread, where signals cannot be handled, the blocks run unchanged.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

#: The signals received by this process that ended (or were held off during) a stop.
_received: set[int] = set()
_shields: list[int] = []  # one entry per `shielded` block in progress


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised as an interrupt in the main thread (tells it apart from Ctrl-C)."""


def note(signum: int) -> None:
    """Record that `signum` arrived (for `interrupt_exit_code`)."""
    _received.add(signum)


def received() -> bool:
    """Whether a SIGINT or SIGTERM was noted since the start (or the last `reset`)."""
    return bool(_received)


def reset() -> None:
    """Forget the signals noted (a command starting in a process that ran others)."""
    _received.clear()


def interrupt_exit_code() -> int:
    """143 when a SIGTERM was received, else 130."""
    return 128 + (signal.SIGTERM if signal.SIGTERM in _received else signal.SIGINT)


def interrupt_for(signum: int) -> KeyboardInterrupt:
    """The exception a stop by `signum` raises: Terminated for SIGTERM, KeyboardInterrupt else."""
    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


@contextmanager
def _handlers(handler: Any, signums: tuple[int, ...]) -> Iterator[bool]:
    """Install `handler` for `signums` within the block (yields False outside the main thread)."""
    try:
        old = {s: signal.signal(s, handler) for s in signums}
    except ValueError:  # not the main thread
        yield False
        return
    try:
        yield True
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises `Terminated` (a KeyboardInterrupt)."""

    def handler(signum: int, frame: Any) -> None:
        note(signum)
        raise Terminated()

    with _handlers(handler, (signal.SIGTERM,)):
        yield


@contextmanager
def shielded() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM are recorded and otherwise ignored."""

    def handler(signum: int, frame: Any) -> None:
        note(signum)

    _shields.append(1)
    try:
        with _handlers(handler, (signal.SIGINT, signal.SIGTERM)):
            yield
    finally:
        _shields.pop()


@contextmanager
def deferred() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM wait; the first is raised at the end of the block
    (only recorded within a `shielded` block)."""
    held: list[int] = []

    def handler(signum: int, frame: Any) -> None:
        note(signum)
        held.append(signum)

    with _handlers(handler, (signal.SIGINT, signal.SIGTERM)):
        yield
    if held and not _shields:
        raise interrupt_for(held[0])
