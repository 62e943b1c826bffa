"""Fiber springs: linear springs along the chamber boundary loops (full FEM only).

W = ½ k (l − l0)²; f_j = k (l − l0) n = −f_i; tangent block k n nᵀ + T/l (I − n nᵀ).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass
class Springs:
    rest_length: NDArray[np.float64]  # (E,)
    stiffness: float | NDArray[np.float64]  # N/mm per segment (one value, or one per segment)

    def force(self, x_elem: NDArray[np.float64], with_stiffness: bool = True):
        """x_elem (E, 2, 3) -> forces (E, 2, 3), tangents (E, 6, 6)."""
        d = x_elem[:, 1] - x_elem[:, 0]
        length = np.linalg.norm(d, axis=1)
        n = d / length[:, None]
        T = self.stiffness * (length - self.rest_length)
        f = np.stack([-T[:, None] * n, T[:, None] * n], axis=1)
        if not with_stiffness:
            return f, None
        nn = np.einsum("ei,ej->eij", n, n)
        k = np.broadcast_to(np.asarray(self.stiffness, dtype=float), T.shape)
        B = k[:, None, None] * nn + (T / length)[:, None, None] * (np.eye(3) - nn)
        K = np.empty((len(T), 2, 3, 2, 3))
        K[:, 0, :, 0] = B
        K[:, 1, :, 1] = B
        K[:, 0, :, 1] = -B
        K[:, 1, :, 0] = -B
        return f, K.reshape(len(T), 6, 6)
