"""A fixed-rate schedule on the monotonic clock, for the plants that run in wall time.

Tick k falls at origin + k·period. `wait()` is called when a step's work is done (the command
sent); it sleeps until the next tick and returns what the tick was like: how late the work
finished (0 when on time), whether it missed the deadline, and the wall time since the previous
tick. A missed deadline re-synchronises the schedule (the late tick becomes the new origin)
instead of running the following steps short to catch up, so one overrun never drifts the loop
and never compresses the periods after it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Tick:
    period_ms: float  # wall time since the previous tick (the first: since start())
    lateness_ms: float  # how far past the deadline the work finished; 0 when on time
    deadline_missed: bool
    target_ms: float  # the schedule's period

    def as_dict(self) -> dict[str, float | bool]:
        return {
            "period_ms": round(self.period_ms, 3),
            "period_target_ms": round(self.target_ms, 3),
            "lateness_ms": round(self.lateness_ms, 3),
            "deadline_missed": self.deadline_missed,
        }


class FixedRate:
    """Ticks every `period_s` seconds of `clock` (see the module docstring)."""

    def __init__(
        self,
        period_s: float,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ):
        if not period_s > 0:
            raise ValueError(f"period must be > 0, got {period_s}")
        self.period_s = period_s
        self._clock, self._sleep = clock, sleep
        self._next = self._last = 0.0
        self.started = False
        self.missed = 0

    def start(self) -> None:
        """Tick 0 is now; the first deadline one period later."""
        self._last = self._clock()
        self._next = self._last + self.period_s
        self.started = True

    def wait(self) -> Tick:
        """Sleep until the next tick (or, past it, re-synchronise at once); the tick's figures."""
        now = self._clock()
        late = now - self._next
        if late > 0:
            self.missed += 1
            tick = now
        else:
            self._sleep(-late)
            tick = self._clock()
        period = tick - self._last
        self._last = tick
        self._next = (tick if late > 0 else self._next) + self.period_s
        return Tick(1e3 * period, 1e3 * max(late, 0.0), late > 0, 1e3 * self.period_s)
