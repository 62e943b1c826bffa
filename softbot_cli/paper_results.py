"""Numbers reported in the paper, for the "paper" columns of `softbot report` and `softbot bench` —
never outputs.

Taken from the paper (§IV-C, Table II and Figs. 6–10). Units: mm, steps/s.
"""

from __future__ import annotations

from typing import Any

PAPER: dict[str, Any] = {
    "experiment_1": {
        "points": [
            [0, 0, 50],
            [5, 5, 55],
            [10, 10, 55],
            [10, 5, 55],
            [10, 0, 55],
            [10, -5, 55],
            [10, -10, 55],
            [5, -10, 55],
            [5, -5, 55],
            [5, 0, 55],
            [0, 0, 55],
            [0, 0, 60],
            [-5, 5, 60],
            [-10, 10, 60],
            [-10, 5, 60],
            [-10, -10, 60],
            [-5, -10, 60],
            [-5, -5, 60],
            [-5, 0, 60],
            [0, 0, 60],
        ],
        "hold_steps": 20,
        "repetitions": 10,
        # The paper's sentence swaps the two; its figures and text make clear open loop is larger.
        "mean_error_mm": {"open": 3.4, "closed": 0.9},
        "max_error_mm": {"open": 10.2, "closed": 1.4},
        "open_loop_worst_point": [-10, 10, 60],
    },
    "experiment_2": {
        "median_error_mm": {
            "closed": {"R20": 0.8, "R30": 1.2, "C30": 0.7, "C40": 0.8},
            "open": {"R20": 4.5, "R30": 2.4, "C30": 3.0, "C40": 4.8},
        },
        "max_non_outlier_mm": {"open": {"C30": 5.5, "C40": 8.7}},
    },
    "experiment_3": {
        "median_error_mm": {"closed": {"C80": 1.6, "R60": 1.9}, "open": {"C80": 6.9, "R60": 7.9}},
    },
    # Table II: open-loop C40 (two modules C80) for `steps` control steps; mean of 4 runs (std).
    "table_ii": {
        "steps": 1000,
        "one_module": {
            "full": {"seconds": 179.69, "seconds_std": 0.83, "fps": 5.56, "fps_std": 0.02},
            "reduced": {"seconds": 38.32, "seconds_std": 2.28, "fps": 26.16, "fps_std": 1.48},
        },
        "two_modules": {
            "full": {"seconds": 607.01, "seconds_std": 0.90, "fps": 1.64, "fps_std": 0.01},
            "reduced": {"seconds": 71.76, "seconds_std": 0.71, "fps": 13.93, "fps_std": 0.14},
        },
    },
}

_KEY = {"exp1": "experiment_1", "exp2": "experiment_2", "exp3": "experiment_3"}


def paper_median(experiment: str, trajectory: str, loop: str) -> float | None:
    """The paper's median tip error (mm) for a trajectory and loop, or None if it reports none."""
    table = PAPER.get(_KEY.get(experiment, ""), {}).get("median_error_mm", {})
    value = table.get(loop, {}).get(trajectory)
    return float(value) if value is not None else None


def paper_max_non_outlier(experiment: str, trajectory: str, loop: str) -> float | None:
    """The paper's maximum non-outlier error (mm), reported for exp2 C30/C40 open loop only."""
    table = PAPER.get(_KEY.get(experiment, ""), {}).get("max_non_outlier_mm", {})
    value = table.get(loop, {}).get(trajectory)
    return float(value) if value is not None else None
