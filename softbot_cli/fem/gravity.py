"""Gravity: lumped nodal masses (a quarter of each tet's mass to each of its nodes)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

STANDARD_GRAVITY = 9810.0  # mm/s²


def lumped_masses(tets: NDArray[np.int64], volume: NDArray[np.float64], n_nodes: int,
                  density: float) -> NDArray[np.float64]:
    """Nodal masses (N,) in tonnes from tet volumes (mm³) and density (t/mm³)."""
    return np.bincount(tets.ravel(), weights=np.repeat(density * volume / 4.0, 4), minlength=n_nodes)


def gravity_load(masses: NDArray[np.float64], direction: NDArray[np.float64],
                 g: float = STANDARD_GRAVITY) -> NDArray[np.float64]:
    """Nodal weights (N, 3) in N along `direction` (unit vector)."""
    return masses[:, None] * (g * np.asarray(direction, dtype=float))[None, :]
