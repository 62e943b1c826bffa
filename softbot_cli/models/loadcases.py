"""The paper's three static load cases (calibration tests; also the hyper-reduction's training
anchors)."""

from __future__ import annotations

import numpy as np


def calibration_cases(n_modules: int, n_actuators: int | None = None) -> dict[str, np.ndarray]:
    """The paper's three static tests (kPa per pair), read literally for two modules too: 100 kPa in
    every pair; 200 kPa in one pair (pair 0); 150 kPa in two pairs (pairs 0 and 1), the others at 0.
    (The same pattern in both modules would bend a two-module robot past 180°.) Any other design
    reads them for its `n_actuators` actuators (default: the paper's three per module)."""
    n = 3 * n_modules if n_actuators is None else n_actuators
    one, two = np.zeros(n), np.zeros(n)
    one[0] = 200.0
    two[: min(2, n)] = 150.0
    return {"elongation_all_pairs_100kpa": np.full(n, 100.0), "one_pair_200kpa": one, "two_pairs_150kpa": two}
