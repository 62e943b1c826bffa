"""What `softbot bench` measures against: the project's performance targets, in one table.

Targets are this project's aims on its reference machine (2 cores, the `medium` mesh), not the
paper's numbers (those are `softbot_cli.paper_results.PAPER["table_ii"]`). Every benchmark copies
its row into its JSON output (`targets`), so a saved result carries the targets it was read against.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class TableIITargets:
    """Table II on one module count: the reduced model's steps/s, its speedup over the full FEM,
    and the reduced control step's p99 (ms)."""

    reduced_fps: float
    speedup: float
    control_step_p99_ms: float


@dataclass(frozen=True)
class ControlStepTargets:
    """`softbot bench control` on one module count: the closed-loop control step's median and p99
    (ms), and the hyper-reduced model's open-loop (Table II) steps/s."""

    control_step_median_ms: float
    control_step_p99_ms: float
    hyper_table_ii_fps: float


@dataclass(frozen=True)
class RigTargets:
    """The loop on the emulated rig: missed deadlines, and how far the period's p99 may be from dt (ms)."""

    deadline_missed: int
    period_p99_within_ms: float


@dataclass(frozen=True)
class ScalingTargets:
    """The mesh-scaling study: the largest exponent b of the reduced model's cost ~ tets^b."""

    reduced_exponent_max: float


@dataclass(frozen=True)
class BenchTargets:
    """Every benchmark's targets (per module count where they differ)."""

    table_ii: dict[int, TableIITargets]
    control_step: dict[int, ControlStepTargets]
    rig: RigTargets
    scaling: ScalingTargets
    #: the deformable-section model's median step against the rigid model's (and hyper against hyper)
    sections_step_ratio: float


TABLE_II = {
    1: TableIITargets(reduced_fps=260.0, speedup=20.0, control_step_p99_ms=10.0),
    2: TableIITargets(reduced_fps=140.0, speedup=40.0, control_step_p99_ms=10.0),
}

TARGETS = BenchTargets(
    table_ii=TABLE_II,
    control_step={
        1: ControlStepTargets(2.0, 5.0, hyper_table_ii_fps=TABLE_II[1].reduced_fps),
        2: ControlStepTargets(4.0, 10.0, hyper_table_ii_fps=TABLE_II[2].reduced_fps),
    },
    rig=RigTargets(deadline_missed=0, period_p99_within_ms=5.0),
    scaling=ScalingTargets(reduced_exponent_max=1.1),
    sections_step_ratio=2.0,
)


def as_dict(targets: Any) -> dict[str, Any]:
    """One row of targets as the JSON output carries it."""
    return asdict(targets)
