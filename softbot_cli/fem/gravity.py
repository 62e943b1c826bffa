"""Gravity: nodal weights from the nodal masses ρ ∫ N_a dV (fem.tet.TetRest.nodal_volumes)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

STANDARD_GRAVITY = 9810.0  # mm/s²


def gravity_load(
    masses: NDArray[np.float64], direction: NDArray[np.float64], g: float = STANDARD_GRAVITY
) -> NDArray[np.float64]:
    """Nodal weights (N, 3) in N along `direction` (unit vector)."""
    return masses[:, None] * (g * np.asarray(direction, dtype=float))[None, :]
