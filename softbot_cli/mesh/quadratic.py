"""Second-order mesh: the linear mesh of a preset with a node on every edge (MeshPreset.order = 2).

Isoparametric: the mid-edge node of an edge whose two ends are neighbours on one of the
cross-section's circles (chamber D_ci and wall D_co, outer wall, lumen, slots) sits on that circle,
at the arc's midpoint (and halfway in z), so the cavity and the outer wall are curved and the
cavity volume converges with the fourth power of the segment length instead of the second —
except where that would fold an element: such arcs stay straight (_straighten_distorted; on
coarse, all of the chamber circles', none on default or fine).

Fibers: every fiber segment a–b of the linear mesh becomes two springs a–m–b through its mid
node, and a ring at half height joins, in every lateral cavity triangle, the mid nodes of its two
non-horizontal edges. So every node of the cavity wall is on a fiber ring: without the half-height
rings the wall between two rings (now quadratic in z) balloons, and the robot bends ≈ 27 % less
(measured on the default section, docs/convergence.md §5). With the same stiffness per segment (100 N/mm) the ring
pitch halves and each ring has twice the segments: the hoop stiffness per length stays within
cos(π/2n) of the linear mesh's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softbot_cli.fem.quadratic import TET10_EDGES, TRI6_EDGES, jacobian_ratio_bound
from softbot_cli.mesh.section import CrossSection
from softbot_cli.mesh.sites import site_centres
from softbot_cli.mesh.tetmesh import Cavity, TetMesh
from softbot_cli.robot.geometry import RobotGeometry, slot_centres


def _circles(section: CrossSection, geom: RobotGeometry) -> list[tuple[float, float, float]]:
    """(cx, cy, r) of every circle the cross-section's boundaries and walls are polygons of."""
    out = [(0.0, 0.0, geom.outer_diameter / 2), (0.0, 0.0, geom.lumen_diameter / 2)]
    for site, c in zip(section.sites, site_centres(section.sites)):
        out += [(c[0], c[1], site.inner_diameter / 2), (c[0], c[1], site.outer_diameter / 2)]
    out += [(c[0], c[1], geom.slot_diameter / 2) for c in slot_centres(geom)]
    return out


def _arc_midpoints(section: CrossSection, geom: RobotGeometry) -> dict[tuple[int, int], NDArray[np.float64]]:
    """Section edges (i < j) joining neighbours on a circle -> x-y of the arc's midpoint."""
    p = section.points
    tri = section.triangles
    edges = {
        tuple(e) for e in np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1).tolist()
    }
    out: dict[tuple[int, int], NDArray[np.float64]] = {}
    for cx, cy, r in _circles(section, geom):
        d = p - (cx, cy)
        on = np.flatnonzero(np.abs(np.hypot(d[:, 0], d[:, 1]) - r) < 1e-9 * max(r, 1.0))
        if len(on) < 2:
            continue
        ang = np.arctan2(d[on, 1], d[on, 0])
        order = np.argsort(ang)
        idx, a = on[order], ang[order]
        for k in range(len(idx)):  # neighbours in angle, the last one with the first
            i, j = int(idx[k]), int(idx[(k + 1) % len(idx)])
            key = (min(i, j), max(i, j))
            if key not in edges:
                continue
            t0, t1 = a[k], a[(k + 1) % len(idx)] + (2 * np.pi if k + 1 == len(idx) else 0.0)
            t = 0.5 * (t0 + t1)
            out[key] = np.array([cx + r * np.cos(t), cy + r * np.sin(t)])
    return out


@dataclass(frozen=True)
class EdgeNodes:
    """The mid-edge nodes added to a linear mesh of n_corner nodes: node n_corner + i is on edge i."""

    n_corner: int
    keys: NDArray[np.int64]  # sorted a·n_corner + b of each edge (a < b)

    @property
    def ends(self) -> NDArray[np.int64]:
        return np.stack([self.keys // self.n_corner, self.keys % self.n_corner], axis=1)

    def of(self, a: NDArray[np.int64], b: NDArray[np.int64]) -> NDArray[np.int64]:
        """Mid nodes of the edges a–b (either order); ValueError if one is not an edge."""
        k = np.minimum(a, b) * self.n_corner + np.maximum(a, b)
        pos = np.minimum(np.searchsorted(self.keys, k), len(self.keys) - 1)
        if np.any(self.keys[pos] != k):
            raise ValueError("edge not in the mesh")
        return self.n_corner + pos


def straight_tet10(nodes: NDArray[np.float64], tets: NDArray[np.int64]):
    """(nodes + edge midpoints, tets (M, 10) in VTK order, EdgeNodes) of a linear mesh."""
    N = len(nodes)
    e = np.sort(tets[:, list(TET10_EDGES)].reshape(-1, 2), axis=1)
    keys, inverse = np.unique(e[:, 0] * N + e[:, 1], return_inverse=True)
    edges = EdgeNodes(N, keys)
    ends = edges.ends
    tets10 = np.concatenate([tets, N + inverse.reshape(-1, 6)], axis=1)
    return np.vstack([nodes, 0.5 * (nodes[ends[:, 0]] + nodes[ends[:, 1]])]), tets10, edges


MIN_JACOBIAN_RATIO = 0.2


def _straighten_distorted(
    nodes: NDArray[np.float64], tets10: NDArray[np.int64], curved: NDArray[np.int64], edges: EdgeNodes
) -> None:
    """Move curved mid nodes back to their edge's midpoint, element by element, until every
    element's Jacobian stays above MIN_JACOBIAN_RATIO of its straight tet's (jacobian_ratio_bound):
    an arc midpoint can fold a small element next to a coarse circle (coarse: 6 segments per
    chamber circle; without this, 1404 of its 6930 tets have det J ≤ 0 somewhere). In place; each
    round straightens the most curved mid node of every bad element and re-checks the elements
    that share one of those nodes (straight elements have ratio 1, so it terminates)."""
    ends = edges.ends
    offset = np.zeros(len(nodes))  # how far each curved mid node sits from its chord's midpoint
    a, b = ends[curved - edges.n_corner].T
    offset[curved] = np.linalg.norm(nodes[curved] - 0.5 * (nodes[a] + nodes[b]), axis=1)
    check = np.arange(len(tets10))
    while True:
        bad = check[jacobian_ratio_bound(nodes[tets10[check]]) < MIN_JACOBIAN_RATIO]
        if len(bad) == 0:
            return
        mids = tets10[bad, 4:]
        undo = np.unique(mids[np.arange(len(bad)), np.argmax(offset[mids], axis=1)])  # the most curved
        undo = undo[offset[undo] > 0]
        if len(undo) == 0:
            raise ValueError(f"{len(bad)} tetrahedra of the linear mesh are degenerate")
        a, b = ends[undo - edges.n_corner].T
        nodes[undo] = 0.5 * (nodes[a] + nodes[b])
        offset[undo] = 0.0
        check = np.flatnonzero(np.isin(tets10[:, 4:], undo).any(axis=1))


def elevate(mesh: TetMesh, section: CrossSection) -> TetMesh:
    """The 10-node tetrahedral mesh over the linear extruded `mesh` of `section` (module docstring)."""
    nodes = mesh.nodes
    all_nodes, tets10, edges = straight_tet10(nodes, mesh.tets)
    # section vertex of every node: the nodes' x-y are exact copies of the section's points
    lookup = {tuple(q): i for i, q in enumerate(section.points.tolist())}
    sid = np.array([lookup[tuple(q)] for q in nodes[:, :2].tolist()])
    arcs = _arc_midpoints(section, mesh.geometry)
    s0, s1 = np.sort(sid[edges.ends], axis=1).T
    curved = []
    for e in np.flatnonzero(s0 != s1):
        xy = arcs.get((int(s0[e]), int(s1[e])))
        if xy is not None:
            all_nodes[edges.n_corner + e, :2] = xy
            curved.append(edges.n_corner + e)
    _straighten_distorted(all_nodes, tets10, np.array(curved, dtype=np.int64), edges)
    mid = edges.of

    cavities = []
    ring = [
        np.stack([mesh.fibers[:, 0], mid(mesh.fibers[:, 0], mesh.fibers[:, 1])], axis=1),
        np.stack([mid(mesh.fibers[:, 0], mesh.fibers[:, 1]), mesh.fibers[:, 1]], axis=1),
    ]
    for c in mesh.cavities:
        t = c.triangles
        t6 = np.concatenate([t] + [mid(t[:, i], t[:, j])[:, None] for i, j in TRI6_EDGES], axis=1)
        cavities.append(Cavity(c.chamber, c.pair, t6))
        z = nodes[t, 2]
        slanted = np.stack([np.abs(z[:, i] - z[:, j]) > 1e-9 for i, j in TRI6_EDGES], axis=1)
        lateral = slanted.any(axis=1)  # a lateral triangle has one horizontal and two slanted edges
        ring.append(t6[lateral, 3:][slanted[lateral]].reshape(-1, 2))
    fibers = np.unique(np.sort(np.concatenate(ring), axis=1), axis=0)
    fixed = np.flatnonzero(all_nodes[:, 2] <= 1e-9)
    out = TetMesh(all_nodes, tets10, tuple(cavities), fibers, fixed, mesh.geometry)
    for arr in (out.nodes, out.tets, out.fibers, out.fixed, *(c.triangles for c in out.cavities)):
        arr.setflags(write=False)
    return out
