"""The one-line progress display of a run on stderr."""

from __future__ import annotations

import sys
import time


class ProgressLine:
    """One status line on stderr, refreshed at most 4× per second."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled = total, enabled and sys.stderr is not None
        self.t0 = time.perf_counter()
        self.last = 0.0

    def update(self, k: int, traj: str, lap: int, err: float | None, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self.last < 0.25:
            return
        self.last = now
        rate = (k + 1) / max(now - self.t0, 1e-9)
        frac = (k + 1) / max(self.total, 1)
        bar = "#" * int(24 * frac)
        eta = (self.total - k - 1) / rate if rate > 0 else 0
        err_s = f"{err:5.2f} mm" if err is not None else "   -   "
        lap_s = "lead-in" if lap < 0 else f"lap {lap + 1}"
        sys.stderr.write(
            f"\r[{bar:<24}] {k + 1}/{self.total} {traj} {lap_s:<7} median err {err_s} "
            f"{rate:6.1f} steps/s eta {eta:5.0f} s "
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()
