"""The tetrahedral mesh every model works on (`TetMesh`, its cavities) and measures of it.
Lengths in mm."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softbot_cli.robot.geometry import RobotGeometry


@dataclass(frozen=True)
class Cavity:
    """One chamber's closed cavity surface."""

    chamber: int  # global chamber index (RobotGeometry.chamber_index; the paper's module m: 6m … 6m+5)
    pair: int  # global actuator (pair) index (the paper's module m: 3m … 3m+2); passive chambers have no cavity
    triangles: NDArray[np.int64]  # (T, 3) node indices (T, 6 for order 2); normals (right-hand rule) out of the cavity


@dataclass(frozen=True)
class TetMesh:
    nodes: NDArray[np.float64]  # (N, 3) rest positions, mm
    tets: NDArray[np.int64]  # (M, 4), positive volume; (M, 10) for order 2 (VTK 'tetra10' order)
    cavities: tuple[Cavity, ...]
    fibers: NDArray[np.int64]  # (E, 2) node pairs: fiber spring segments
    fixed: NDArray[np.int64]  # node indices held fixed (in the clamp)
    geometry: RobotGeometry

    @property
    def order(self) -> int:
        """1 for linear tetrahedra, 2 for 10-node ones."""
        return 2 if self.tets.shape[1] == 10 else 1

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
        """Nodes of the top face; the tip point is their mean (the centre of the top face)."""
        return self.layer_nodes(self.geometry.tip_z)

    def middle_nodes(self) -> NDArray[np.int64] | None:
        z = self.geometry.middle_z
        return None if z is None else self.layer_nodes(z)

    def tracker_nodes(self, name: str) -> NDArray[np.int64]:
        """Nodes of the rest plane of tracker `name` (KeyError when the geometry has none of that name);
        the tracker is their mean, the centre of the section there."""
        z = self.geometry.tracker_z(name)
        if z is None:
            raise KeyError(name)
        return self.layer_nodes(z)


def mesh_digest(mesh: TetMesh, extra: tuple[NDArray, ...], text: str) -> str:
    """A cache key: sha256 of the nodes, the tets, the `extra` arrays, the cavities' triangles and
    pairs, then `text` (what else the cached thing depends on), 20 hex digits."""
    h = hashlib.sha256()
    for a in (mesh.nodes, mesh.tets, *extra):
        h.update(np.ascontiguousarray(a).tobytes())
    for c in mesh.cavities:
        h.update(np.ascontiguousarray(c.triangles).tobytes())
        h.update(str(c.pair).encode())
    h.update(text.encode())
    return h.hexdigest()[:20]


# --- geometric kernels ----------------------------------------------------------------------


def tet_volumes(nodes: NDArray[np.float64], tets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Signed volumes (mm³) of tets [a, b, c, d]: ((b−a) × (c−a)) · (d−a) / 6."""
    a = nodes[tets[:, 0]]
    return np.einsum("ij,ij->i", np.cross(nodes[tets[:, 1]] - a, nodes[tets[:, 2]] - a), nodes[tets[:, 3]] - a) / 6.0


def tet_quality(nodes: NDArray[np.float64], tets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Mean-ratio quality 12·(3|V|)^(2/3) / Σ edge², 1 for the regular tet, → 0 when degenerate."""
    p = nodes[tets]
    pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    l2 = sum(np.einsum("ij,ij->i", p[:, i] - p[:, j], p[:, i] - p[:, j]) for i, j in pairs)
    return 12.0 * np.cbrt(3.0 * np.abs(tet_volumes(nodes, tets))) ** 2 / l2


def enclosed_volume(nodes: NDArray[np.float64], triangles: NDArray[np.int64]) -> float:
    """⅓ Σ c·n·A over a closed triangulated surface (positive when normals point outward), mm³."""
    a, b, c = (nodes[triangles[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)
