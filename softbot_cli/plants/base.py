"""The Plant interface shared by the virtual, reduced and hardware rigs (docs/design.md §13).

A plant receives pressure commands (kPa, one per pair) once per control period and returns a
Measurement in the experiment frame (mm). The run loop (softbot_cli.experiment.runner) only talks to this
interface; every plant vents (all pressures to zero) in `close()`, which the run loop calls in a
`finally:` so that pressures are vented on normal end, on Ctrl-C and on any fault.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from softbot_cli.models.base import with_middle


@dataclass
class Measurement:
    t: float  # plant time, s
    tip: NDArray[np.float64] | None  # measured tip [x, y, z] mm; None when the tracker missed it
    applied_kpa: NDArray[np.float64]  # pressures actually in the chambers (one per pair)
    middle: NDArray[np.float64] | None = None  # two-module robots: middle tracker
    truth_tip: NDArray[np.float64] | None = None  # noiseless tip (virtual plants only)
    truth_middle: NDArray[np.float64] | None = None
    events: list[dict[str, Any]] = field(default_factory=list)  # e.g. {"event": "tracker_missing"}
    solver: dict[str, Any] | None = None  # simulated plants: their static solve ({"newton_iterations": n})
    backbone: NDArray[np.float64] | None = None  # simulated plants: (F, 3) robot axis at the beam-frame heights
    # hardware plants: how old the position is when handed over (tracker_age_ms, since its tracker
    # request was written), the pressure board's last reply time (board_reply_ms), ms; and the
    # fixed-rate schedule's period_ms, lateness_ms and deadline_missed (plants/schedule.py)
    timing_ms: dict[str, float | bool] | None = None
    # every tracked point but the tip, by tracker name in the robot's order, measured and noiseless
    # (a plant that fills only `middle` / `truth_middle` finds them here under "middle")
    trackers: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    truth_trackers: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        with_middle(self.trackers, self.middle)
        with_middle(self.truth_trackers, self.truth_middle)


@runtime_checkable
class Plant(Protocol):
    n_pairs: int
    n_modules: int

    def start(self) -> Measurement:
        """Prepare (hardware: handshake, vent, ramp) and return the first measurement at rest."""
        ...

    def step(self, command_kpa: NDArray[np.float64], dt: float) -> Measurement:
        """Apply `command_kpa` for `dt` seconds, return the measurement at the end of the period."""
        ...

    def vent(self) -> None:
        """All pressures to zero now."""
        ...

    def close(self) -> None:
        """Vent and release resources. Idempotent."""
        ...

    def describe(self) -> dict[str, Any]:
        """Everything needed to reproduce this plant (goes into the log's /meta)."""
        ...
