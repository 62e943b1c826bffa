"""Tetrahedral mesh of the robot (SPEC §3).

`TetMesh` is the data every model works on. Generation (cross-section triangulation with
`triangle`, layered extrusion, cavity surfaces, fiber loops) and meshio import/export live here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .geometry import RobotGeometry


@dataclass(frozen=True)
class Cavity:
    """One chamber's closed cavity surface."""

    chamber: int  # global chamber index (module m: 6m … 6m+5)
    pair: int  # global pair index (module m: 3m … 3m+2)
    triangles: NDArray[np.int64]  # (T, 3) node indices; normals (right-hand rule) point out of the cavity


@dataclass(frozen=True)
class TetMesh:
    nodes: NDArray[np.float64]  # (N, 3) rest positions, mm
    tets: NDArray[np.int64]  # (M, 4), positive volume
    cavities: tuple[Cavity, ...]
    fibers: NDArray[np.int64]  # (E, 2) node pairs: fiber spring segments
    fixed: NDArray[np.int64]  # node indices held fixed (in the clamp)
    geometry: RobotGeometry

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    @property
    def n_dofs(self) -> int:
        return 3 * len(self.nodes)

    @property
    def n_pairs(self) -> int:
        return self.geometry.n_pairs

    def layer_nodes(self, z: float, tol: float = 1e-6) -> NDArray[np.int64]:
        """Indices of the nodes on the rest plane z."""
        return np.flatnonzero(np.abs(self.nodes[:, 2] - z) < tol)

    def tip_nodes(self) -> NDArray[np.int64]:
        """Nodes of the top face; the tip point is their mean (SPEC: centre of the top face)."""
        return self.layer_nodes(self.geometry.tip_z)

    def middle_nodes(self) -> NDArray[np.int64] | None:
        z = self.geometry.middle_z
        return None if z is None else self.layer_nodes(z)
