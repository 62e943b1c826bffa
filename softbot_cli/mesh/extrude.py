"""Layered extrusion of the cross-section into linear tetrahedra, cavity surfaces and fiber
edges. See the package docstring, steps 2–5."""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import NDArray

from softbot_cli.mesh.presets import MeshPreset
from softbot_cli.mesh.section import section_of
from softbot_cli.mesh.tetmesh import Cavity, TetMesh, tet_volumes
from softbot_cli.robot.geometry import RobotGeometry

# --- extrusion -------------------------------------------------------------------------------


def layer_planes(geometry: RobotGeometry, dz: float) -> NDArray[np.float64]:
    """Layer planes z (mm): every breakpoint, gaps split uniformly into ceil(gap/dz) layers."""
    bps = geometry.breakpoints_z()
    zs = [bps[0]]
    for a, b in zip(bps[:-1], bps[1:]):
        n = max(1, math.ceil((b - a) / dz - 1e-9))
        zs.extend(np.linspace(a, b, n + 1)[1:].tolist())
        zs[-1] = b
    return np.asarray(zs)


def _split_prisms(bottom: NDArray[np.int64], top: NDArray[np.int64]) -> NDArray[np.int64]:
    """Tets of prisms whose columns are sorted by section index (bottom i<j<k, top i'<j'<k')."""
    i, j, k = bottom.T
    it, jt, kt = top.T
    return np.concatenate(
        [
            np.stack([i, j, k, kt], axis=1),
            np.stack([i, j, kt, jt], axis=1),
            np.stack([i, jt, kt, it], axis=1),
        ]
    )


def _quad_split(
    a_b: NDArray[np.int64],
    b_b: NDArray[np.int64],
    a_t: NDArray[np.int64],
    b_t: NDArray[np.int64],
    a_lt_b: NDArray[np.bool_],
) -> NDArray[np.int64]:
    """Triangles of lateral quads over edges a→b (oriented: normal = (b−a) × ẑ), with the diagonal
    through the smaller index: a_b–b_t when a < b, else b_b–a_t."""
    t1 = np.where(a_lt_b[:, None], np.stack([a_b, b_b, b_t], 1), np.stack([a_b, b_b, a_t], 1))
    t2 = np.where(a_lt_b[:, None], np.stack([a_b, b_t, a_t], 1), np.stack([b_b, b_t, a_t], 1))
    return np.concatenate([t1, t2])


@functools.lru_cache(maxsize=16)
def extrude(geometry: RobotGeometry, preset: MeshPreset) -> TetMesh:
    """Linear tetrahedral mesh of `geometry` at `preset` (cached; read-only arrays)."""
    assert preset.order == 1, "extrude builds linear tetrahedra; resolve.build_mesh elevates them"
    sec = section_of(geometry, preset)
    ns = len(sec.points)
    zs = layer_planes(geometry, preset.dz)
    n_layers = len(zs) - 1
    z_mid = 0.5 * (zs[:-1] + zs[1:])
    ch_ranges = [geometry.chamber_z_range(m) for m in range(geometry.n_modules)]
    hollow = np.zeros((len(sec.sites), n_layers), dtype=bool)  # site s is a cavity in layer l
    for m, (z0, z1) in enumerate(ch_ranges):
        hollow[list(sec.module_sites[m])] |= (z_mid > z0) & (z_mid < z1)

    tri_sorted = np.sort(sec.triangles, axis=1)
    solid = tri_sorted[sec.region < 0]
    filled = tri_sorted[sec.region >= 0]
    layers_all = np.arange(n_layers)

    def prisms(tris: NDArray[np.int64], layers: NDArray[np.int64]) -> NDArray[np.int64]:
        off = (layers * ns)[:, None, None]
        b = (tris[None] + off).reshape(-1, 3)
        return _split_prisms(b, b + ns)

    # chamber disks are solid where their site is no cavity: layer by layer, in section order
    layer, tri = np.nonzero(~hollow[sec.region[sec.region >= 0]].T)
    b = filled[tri] + (layer * ns)[:, None]
    tets = np.concatenate([prisms(solid, layers_all), _split_prisms(b, b + ns)])
    xy = np.tile(sec.points, (n_layers + 1, 1))
    nodes = np.column_stack([xy, np.repeat(zs, ns)])
    vol = tet_volumes(nodes, tets)
    neg = vol < 0
    tets[neg] = tets[neg][:, [0, 1, 3, 2]]
    used = np.zeros(len(nodes), dtype=bool)
    used[tets.ravel()] = True
    new_index = np.cumsum(used) - 1
    nodes = nodes[used]
    tets = new_index[tets]

    cavities: list[Cavity] = []
    fibers: list[NDArray[np.int64]] = []
    z_index = {float(z): i for i, z in enumerate(zs)}
    for m, (z0, z1) in enumerate(ch_ranges):
        l0, l1 = z_index[float(z0)], z_index[float(z1)]
        for local, site in enumerate(sec.module_sites[m]):
            loop = sec.loops[site]
            a, b = loop, np.roll(loop, -1)  # counter-clockwise edges a→b
            chamber = geometry.chamber_index(m, local)
            actuator = geometry.actuator_of_chamber(chamber)
            if actuator >= 0:  # a passive chamber is hollow but has no pressurised surface
                lay = np.arange(l0, l1)[:, None] * ns
                a_b, b_b = (a[None] + lay).ravel(), (b[None] + lay).ravel()
                lateral = _quad_split(a_b, b_b, a_b + ns, b_b + ns, np.tile(a < b, l1 - l0))
                cap = sec.triangles[sec.region == site]
                bottom_cap = cap[:, [0, 2, 1]] + l0 * ns  # normal −z: out of the cavity, into the cap below
                top_cap = cap + l1 * ns
                tris = new_index[np.concatenate([lateral, bottom_cap, top_cap])]
                cavities.append(Cavity(chamber, actuator, tris))
            if geometry.chamber(chamber).fibers:
                planes = np.arange(l0, l1 + 1)[:, None] * ns
                fibers.append(np.stack([(a[None] + planes).ravel(), (b[None] + planes).ravel()], axis=1))
    fib = canonical_edges(new_index[np.concatenate(fibers)]) if fibers else np.empty((0, 2), dtype=np.int64)
    fixed = np.flatnonzero(nodes[:, 2] <= 1e-9)
    mesh = TetMesh(nodes, tets, tuple(cavities), fib, fixed, geometry)
    for arr in (mesh.nodes, mesh.tets, mesh.fibers, mesh.fixed, *(c.triangles for c in mesh.cavities)):
        arr.setflags(write=False)
    return mesh


def canonical_edges(edges: NDArray[np.int64]) -> NDArray[np.int64]:
    """Edges as sorted (min, max) rows, unique, in lexicographic order."""
    if len(edges) == 0:
        return np.empty((0, 2), dtype=np.int64)
    return np.unique(np.sort(edges, axis=1), axis=0).astype(np.int64)
