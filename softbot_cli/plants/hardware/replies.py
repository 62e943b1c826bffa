"""Which request a reply answers, how old it is, and how often replies come late.

Both devices answer every request line with exactly one reply line, in order: the pressure board's
firmware (firmware/softbot_pb, `firmware_model.py`) and the NDI API. `Pending` holds the requests
written and not answered yet, oldest first, and a line read is the reply to the oldest of them
(the board's `A <seq>` replies name their request, see board.py). A request whose reply did not
come within its timeout stays pending, so that reply, when it does come, is recognised as the late
answer to an earlier request and discarded — never taken for the answer to the current one. A
device that loses a reply altogether therefore gets every later reply discarded, and the client
faults after 1 + retries attempts: it never acts on an answer it cannot place.

Each request records when it was written (`Request.sent_at`, time.monotonic()), so the age of
what a reply reports is known: at most the time since its request was written. `Pending` also
keeps the outcome of a device's last LATE_WINDOW requests (on time or timed out):
`late_problem()` names the fault when more than `max_late` of them timed out.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from softbot_cli.errors import RuntimeFault
from softbot_cli.plants.hardware.link import LinkTimeout

#: Requests over which a device's late replies are counted (safety.max_late_replies).
LATE_WINDOW = 50


@dataclass(frozen=True)
class Request:
    seq: int  # the client's count of requests written to this device
    command: str  # e.g. 'TX', 'P'
    sent_at: float  # time.monotonic() when it was written
    tag: int | None = None  # what the reply echoes, when the protocol has a sequence field (board P)


class _Link(Protocol):
    port: str

    def write(self, data: bytes) -> None: ...

    def read_until(self, terminator: bytes, timeout_s: float | None = None) -> bytes: ...

    def flush_input(self) -> None: ...


class Pending:
    """The requests written to one device and not yet answered, oldest first, and its late replies."""

    def __init__(self, max_late: int, window: int = LATE_WINDOW):
        self.max_late = max_late
        self._queue: deque[Request] = deque()
        self._outcomes: deque[bool] = deque(maxlen=window)  # True: the reply did not come in time
        self._seq = 0
        self.timeouts = 0  # requests whose reply did not come within the timeout
        self.discarded = 0  # late replies recognised (and discarded) since the start

    @property
    def waiting(self) -> int:
        return len(self._queue)

    def sent(self, command: str, tag: int | None = None) -> Request:
        self._seq += 1
        req = Request(self._seq, command, time.monotonic(), tag)
        self._queue.append(req)
        return req

    def answer(self, tag: int | None) -> Request | None:
        """The request a line answers: the oldest pending one; for a line that echoes `tag`, the
        pending request carrying that tag (older ones lost their replies); None when no pending
        request carries it (the reply to a request already given up)."""
        if tag is not None and any(r.tag is not None for r in self._queue):
            if not any(r.tag == tag for r in self._queue):
                return None
            while self._queue[0].tag != tag:
                self._queue.popleft()
            return self._queue.popleft()
        return self._queue.popleft() if self._queue else None

    def clear(self) -> None:
        """The device was reset (serial break, reconnect): no reply to anything pending will come."""
        self._queue.clear()

    def on_time(self) -> None:
        self._outcomes.append(False)

    def timed_out(self) -> None:
        self._outcomes.append(True)
        self.timeouts += 1

    @property
    def late_count(self) -> int:
        """Timed-out requests among the last LATE_WINDOW."""
        return sum(self._outcomes)

    def late_problem(self, device: str) -> str | None:
        n = self.late_count
        if n > self.max_late:
            return (
                f"{device}: {n} of its last {len(self._outcomes)} replies came late or not at all "
                f"(limit safety.max_late_replies = {self.max_late})"
            )
        return None


def exchange(
    link: _Link,
    pending: Pending,
    line: bytes,
    terminator: bytes,
    timeout_s: float,
    command: str,
    tag: int | None = None,
    tag_of: Callable[[bytes], int | None] | None = None,
) -> tuple[bytes, Request]:
    """Write `line` and return (the line that answers it, its request). Lines that answer earlier
    requests are read and discarded (`pending.discarded`). LinkTimeout when no answer comes
    within `timeout_s` of the write (the request stays pending: its late reply is recognised).
    `tag_of(raw)`: the tag a received line echoes, if any (see Pending.answer)."""
    if not pending.waiting:
        link.flush_input()  # nothing is owed: bytes waiting are noise
    req = pending.sent(command, tag)
    link.write(line)
    deadline = req.sent_at + timeout_s
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise LinkTimeout(f"{link.port}: no reply within {timeout_s:g} s")
        try:
            raw = link.read_until(terminator, timeout_s=remaining)
        except LinkTimeout as e:
            raise LinkTimeout(f"{link.port}: no reply within {timeout_s:g} s", e.partial) from None
        owner = pending.answer(tag_of(raw) if tag_of is not None else None)
        if owner is req:
            return raw, req
        pending.discarded += 1


class ReplyAccounting:
    """The bad-reply and late-reply accounting both device clients share: `bad_replies` counts every
    bad reply (timeout, garbled, bad CRC, unexpected), `consecutive_bad` those since the last good
    one; more than `max_bad_replies` in a row, or more than `pending.max_late` timeouts among the
    last LATE_WINDOW requests, raises the client's `fault` naming the last failure."""

    name = "device"
    fault: type[RuntimeFault] = RuntimeFault

    def _init_accounting(self, max_bad_replies: int, max_late_replies: int) -> None:
        self.max_bad_replies = max_bad_replies
        self.bad_replies = 0
        self.consecutive_bad = 0
        self.last_bad_reason = ""
        self.pending = Pending(max_late_replies)

    def _bad(self, reason: str) -> None:
        self.bad_replies += 1
        self.consecutive_bad += 1
        self.last_bad_reason = reason
        if self.consecutive_bad > self.max_bad_replies:
            raise self.fault(
                f"{self.name}: {self.consecutive_bad} bad replies in a row (limit {self.max_bad_replies}); last: {reason}"
            )

    def _timeout(self, reason: str) -> None:
        """A reply that did not come in time: a bad reply, and a late one."""
        self.pending.timed_out()
        problem = self.pending.late_problem(self.name)
        if problem is not None:
            raise self.fault(f"{problem}; last: {reason}")
        self._bad(reason)

    def _no_valid_reply(self, command: str, attempts: int) -> RuntimeFault:
        """The fault of a request that got no valid reply in `attempts` attempts."""
        late = self.pending.discarded
        note = f"; late replies to earlier requests discarded: {late}" if late else ""
        return self.fault(
            f"{self.name}: no valid reply to {command} after {attempts} attempts (last: {self.last_bad_reason}{note})"
        )
