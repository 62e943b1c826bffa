"""Effector points observed on the mesh: the tip (centre of the top face) and the middle tracker.

y(x) = y_rest + mean_{n ∈ face} (x_n − X_n): linear in x, so its Jacobian H_e is a constant
averaging matrix, used by both models and by the inverse problem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from softbot_cli.mesh.tetmesh import TetMesh


@dataclass(frozen=True)
class PointObserver:
    nodes: NDArray[np.int64]
    rest_point: NDArray[np.float64]  # (3,)
    rest_nodes: NDArray[np.float64]  # (n, 3)

    def __call__(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.rest_point + (x[self.nodes] - self.rest_nodes).mean(axis=0)

    def matrix(self, n_nodes: int) -> sp.csr_matrix:
        """H_e (3 × 3N): y − y_rest = H_e (x − X)."""
        n = len(self.nodes)
        rows = np.repeat(np.arange(3), n)
        cols = (3 * self.nodes[None, :] + np.arange(3)[:, None]).ravel()
        return sp.csr_matrix((np.full(3 * n, 1.0 / n), (rows, cols)), shape=(3, 3 * n_nodes))


def observers(mesh: TetMesh) -> dict[str, PointObserver]:
    """'tip' always; 'middle' for two-module robots."""
    out = {}
    tip = mesh.tip_nodes()
    out["tip"] = PointObserver(tip, np.array([0.0, 0.0, mesh.geometry.tip_z]), mesh.nodes[tip])
    mid = mesh.middle_nodes()
    if mid is not None:
        out["middle"] = PointObserver(mid, np.array([0.0, 0.0, mesh.geometry.middle_z]), mesh.nodes[mid])
    return out
