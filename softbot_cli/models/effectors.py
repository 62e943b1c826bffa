"""Effector points observed on the mesh: the tip (centre of the top face) and every other tracker
the robot names (the middle of the paper's two modules, the junctions of three).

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
    """'tip' first, then every other tracker of the robot by name, in its order (the paper's two
    modules: 'middle'; one module: the tip only). Each is the centre of its rest section."""
    out = {}
    tip = mesh.tip_nodes()
    out["tip"] = PointObserver(tip, np.array([0.0, 0.0, mesh.geometry.tip_z]), mesh.nodes[tip])
    for tracker in mesh.geometry.tracker_points:
        if tracker.name != "tip":
            nodes = mesh.tracker_nodes(tracker.name)
            out[tracker.name] = PointObserver(nodes, np.array([0.0, 0.0, tracker.z]), mesh.nodes[nodes])
    return out
