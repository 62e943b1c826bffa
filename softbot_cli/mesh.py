"""Tetrahedral mesh of the robot (SPEC §3).

`TetMesh` is the data every model works on. Generation (cross-section triangulation with
`triangle`, layered extrusion, cavity surfaces, fiber loops) and meshio import/export live here.
Lengths in mm.

Licence note: the `triangle` package bundles J. R. Shewchuk's Triangle library, which is free for
research and non-commercial use but NOT for commercial use without the author's permission.

Generation, step by step
------------------------
1. Cross-section (`build_section`). One 60° sector (angle 0…60°: chamber 0 at 30°, half of the
   slot at 60°) is triangulated with Triangle (switches ``p q<min_angle> a<max_area> A YY``); it is
   mirrored about the 60° line and the pair is rotated by 120° and 240°, so the section node set has
   the exact D3 symmetry of the design (3-fold rotation and mirror lines through the slots).
   Boundaries are polygons: a circle of radius r gets at least ``circle_segments`` segments over
   its full turn and no segment longer than the edge ``h`` of an equilateral triangle of area
   ``max_area``; arcs get their proportional share. ``YY`` forbids Triangle from splitting any
   segment, so every chamber (D_ci) and fiber-wall (D_co) polygon keeps exactly its vertices and
   the sector rays match the neighbouring copies. The lumen and the three slots form ONE hole whose
   outline is lumen arcs and slot arcs meeting at the shared intersection points. The D_co circles
   are internal segments (the mesh conforms to the fiber-reinforced wall); the chamber disks
   (D_ci) are regions with their own marker.
2. Layers (`layer_planes`): every `RobotGeometry.breakpoints_z()` value is a plane, and each gap
   between breakpoints is split uniformly into ceil(gap / dz) layers.
3. Extrusion (`build_mesh`): each layer holds prisms over the solid triangles, and over the chamber
   triangles only when the layer lies outside its module's chamber z-range (the 2 mm caps). Nodes
   are numbered layer by layer (index = layer · n_section + section index), so a node is always
   numbered below the node above it. Each lateral quad face is split by the diagonal through its
   smallest global index (bottom node of the smaller section index → top node of the other);
   with the triangle's section indices sorted i < j < k the prism splits into
   [i_b j_b k_b k_t], [i_b j_b k_t j_t], [i_b j_t k_t i_t], which uses exactly those diagonals,
   so neighbouring prisms match (conforming mesh). Tets are reordered to positive volume, nodes no
   tet uses are dropped, the rest renumbered in order (which keeps the diagonal rule valid).
4. Cavities: lateral wall quads on the chamber polygon over the chamber z-range, split with the
   same diagonals (so the triangles are tet faces), plus the chamber triangles of the two end
   planes. Normals (right-hand rule) point out of the cavity, into the solid.
5. Fibers: the edges of every chamber polygon in every plane from the chamber's bottom end to its
   top end, inclusive. Fixed nodes: z ≤ 0 (the clamp holds the lowest 5 mm of module 1).

Meshes are cached in-process (`functools.lru_cache` on the frozen geometry and preset); the
arrays of a `TetMesh` returned by `build_mesh` are read-only so the cached copy cannot be altered.

File import (`load_mesh`) accepts any tetrahedral mesh meshio reads; see its docstring for the
tagging of cavity surfaces. `export_vtu` writes exactly that format, so export → load round-trips.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .config import ConfigValueError, check
from .errors import UserError
from .geometry import RobotGeometry, chamber_centres, slot_centres


@dataclass(frozen=True)
class Cavity:
    """One chamber's closed cavity surface."""

    chamber: int  # global chamber index (module m: 6m … 6m+5)
    pair: int  # global pair index (module m: 3m … 3m+2)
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
        """Nodes of the top face; the tip point is their mean (SPEC: centre of the top face)."""
        return self.layer_nodes(self.geometry.tip_z)

    def middle_nodes(self) -> NDArray[np.int64] | None:
        z = self.geometry.middle_z
        return None if z is None else self.layer_nodes(z)


# --- presets --------------------------------------------------------------------------------


@dataclass(frozen=True)
class MeshPreset:
    """Mesh resolution. Lengths mm, areas mm², angles degrees.

    max_area: largest cross-section triangle (Triangle ``a``); also sets the boundary edge length
        h = sqrt(4·max_area/√3) (edge of the equilateral triangle of that area).
    min_angle: smallest triangle angle Triangle aims for (``q``; ≤ 34° to be sure it terminates).
    circle_segments: fewest segments on a full circle (chamber D_ci, fiber wall D_co, slots);
        larger circles get more so that no boundary edge exceeds h.
    dz: largest layer thickness along z (gaps between breakpoints are split uniformly).
    equal_area: the chamber (D_ci) and fiber-wall (D_co) polygons get the area of their circles
        (vertices at r·sqrt(θ / sin θ), θ = 2π / segments) instead of being inscribed in them, so
        the cavity volume and the cap force p·A are exact on every mesh (off by default: the
        presets' measured results are for inscribed polygons; docs/convergence.md §4).
    order: 1 linear tetrahedra (SPEC §4), 2 quadratic 10-node tetrahedra with curved walls and
        fiber rings at every node plane (quadratic_mesh.py; full model only; off by default).
    """

    max_area: float
    min_angle: float
    circle_segments: int
    dz: float
    equal_area: bool = False
    order: int = 1

    def __post_init__(self) -> None:
        check(self.max_area > 0, "max_area", f"must be positive, got {self.max_area}")
        check(0 < self.min_angle <= 34, "min_angle", f"must be in (0, 34] degrees, got {self.min_angle}")
        check(self.circle_segments >= 4, "circle_segments", f"must be at least 4, got {self.circle_segments}")
        check(self.dz > 0, "dz", f"must be positive, got {self.dz}")
        check(self.order in (1, 2), "order", f"must be 1 or 2, got {self.order}")
        check(not (self.order == 2 and self.equal_area), "equal_area",
              "not with order=2 (its curved walls have the circles' areas)")


# Tuned for the paper geometry; see the final numbers with `softbot build --mesh NAME`.
PRESETS: dict[str, MeshPreset] = {
    # tests: ~7k tets per module. Its floor: ~200 section triangles (six chambers with D_ci/D_co
    # hexagon rings, the 0.18 mm gaps between slots and chamber walls) x 13 layers (the layer
    # planes include every beam frame, 5 mm apart), so dz does not matter below 5 mm here.
    "coarse": MeshPreset(max_area=2.0, min_angle=25.0, circle_segments=6, dz=5.0),
    # ~36k tets per module: the experiments' mesh (virtual rig, calibration, benchmarks), 11 % stiffer
    # than `default` at 200 kPa (docs/convergence.md)
    "medium": MeshPreset(max_area=0.25, min_angle=28.0, circle_segments=12, dz=3.0),
    # ~180k tets per module: the full FEM's mesh (tip at 200 kPa in pair 0 within 2 % of fine: 1.73 %)
    "default": MeshPreset(max_area=0.1, min_angle=28.0, circle_segments=18, dz=1.5),
    # convergence check: default's section, half its layer thickness (~1.7x the tets)
    "fine": MeshPreset(max_area=0.1, min_angle=28.0, circle_segments=18, dz=0.75),
}

# The mesh of the experiment pipeline: the shipped calibrations (calibration/*.yaml), the virtual rig
# (experiments/rig-virtual.yaml), sweeps and `softbot bench`. `default` is 5x the tets: every control
# step of the full-FEM virtual rig and every reduced-model assembly would cost 5x, and every measured
# result of the README is on this mesh.
EXPERIMENT_MESH = "medium"


def _flag(text: str) -> bool:
    flags = {"0": False, "1": True, "false": False, "true": True}
    if text.lower() not in flags:
        raise ValueError(text)
    return flags[text.lower()]


# preset-spec value parsers (and what a bad value is not) for the fields that are not floats
_SPEC_PARSERS: dict[str, tuple[Any, str]] = {"circle_segments": (int, "a number"), "order": (int, "1 or 2"),
                                             "equal_area": (_flag, "0, 1, true or false")}


def get_preset(preset: str | MeshPreset) -> MeshPreset:
    """A MeshPreset from a MeshPreset, a preset name, or a spec 'NAME:key=value,…'.

    The spec form overrides fields of a named preset, e.g. 'default:dz=1.5,circle_segments=16'
    (NAME may be omitted: ':dz=1.5' means 'default:dz=1.5'). UserError for an unknown name, an
    unknown key or a bad value."""
    if isinstance(preset, MeshPreset):
        return preset
    name, sep, spec = preset.partition(":")
    name = name.strip() or ("default" if sep else name)
    if name not in PRESETS:
        raise UserError(f"unknown mesh preset '{preset}' (choose {', '.join(PRESETS)}, or give a mesh file)")
    if not sep:
        return PRESETS[name]
    fields = {f.name: f.type for f in dataclasses.fields(MeshPreset)}
    changes: dict[str, Any] = {}
    for item in filter(None, (x.strip() for x in spec.split(","))):
        key, eq, value = (t.strip() for t in item.partition("="))
        if not eq or key not in fields:
            raise UserError(f"mesh preset '{preset}': '{item}' is not key=value with key in {', '.join(fields)}")
        parse, kind = _SPEC_PARSERS.get(key, (float, "a number"))
        try:
            changes[key] = parse(value)
        except ValueError:
            raise UserError(f"mesh preset '{preset}': {key}: '{value}' is not {kind}") from None
    try:
        return dataclasses.replace(PRESETS[name], **changes)
    except ConfigValueError as e:
        raise UserError(f"mesh preset '{preset}': {e.key}: {e.message}") from None


def is_preset(text: str) -> bool:
    """True if `text` names a preset or a preset spec (not a file)."""
    name = text.partition(":")[0].strip()
    return text in PRESETS or (":" in text and (name in PRESETS or name == "") and "=" in text)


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


def _rot(deg: float) -> NDArray[np.float64]:
    t = math.radians(deg)
    return np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])


def _mirror(deg: float) -> NDArray[np.float64]:
    """Reflection about the line through the origin at angle `deg`."""
    t = math.radians(2 * deg)
    return np.array([[math.cos(t), math.sin(t)], [math.sin(t), -math.cos(t)]])


# --- cross-section --------------------------------------------------------------------------


@dataclass(frozen=True)
class CrossSection:
    """Triangulated section of one module (x-y, mm).

    points (P, 2); triangles (T, 3) counter-clockwise; region (T,) −1 solid, c = chamber disk c
    (local chamber index 0…5, the index into geometry.chamber_angles_deg); loops[c]: the chamber
    polygon's vertex indices counter-clockwise.
    """

    points: NDArray[np.float64]
    triangles: NDArray[np.int64]
    region: NDArray[np.int64]
    loops: tuple[NDArray[np.int64], ...]

    def areas(self) -> NDArray[np.float64]:
        p = self.points[self.triangles]
        d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        return 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])


def _arc(cx: float, cy: float, r: float, t0: float, t1: float, n: int) -> NDArray[np.float64]:
    """n+1 points on the circle (cx, cy, r) from angle t0 to t1 (radians), ends included."""
    t = np.linspace(t0, t1, n + 1)
    return np.stack([cx + r * np.cos(t), cy + r * np.sin(t)], axis=1)


def _segments_for(radius: float, span: float, preset: MeshPreset, h: float) -> int:
    return max(1, math.ceil(max(preset.circle_segments * span / (2 * math.pi), radius * span / h) - 1e-9))


def _polygon_radius(radius: float, segments: int, preset: MeshPreset) -> float:
    """Vertex radius of the polygon of a full circle: the circle's (inscribed), or with
    `preset.equal_area` the radius whose regular polygon has the circle's area."""
    if not preset.equal_area:
        return radius
    theta = 2 * math.pi / segments
    return radius * math.sqrt(theta / math.sin(theta))


def _sector(geom: RobotGeometry, preset: MeshPreset) -> dict[str, Any]:
    """Triangulate the 0…60° sector (chamber at 30°, half slot at 60°); return sector data."""
    r_o = geom.outer_diameter / 2
    r_l = geom.lumen_diameter / 2
    r_s = geom.slot_diameter / 2
    d_s = geom.slot_radius
    r_ci = geom.chamber_inner_diameter / 2
    r_co = geom.chamber_outer_diameter / 2
    r_cp = geom.chamber_circle_diameter / 2
    h = math.sqrt(4 * preset.max_area / math.sqrt(3))
    sixty = math.pi / 3
    # lumen ∩ slot (slot centred on the 60° ray): half-angle φ seen from the axis, ψ seen from the slot
    cos_phi = (d_s**2 + r_l**2 - r_s**2) / (2 * d_s * r_l)
    if not (abs(d_s - r_l) < r_s < d_s + r_l) or not (-1 < cos_phi < 1) or d_s + r_s <= r_l:
        raise UserError("geometry: the slots must cut through the lumen wall (check slot_radius, slot_diameter)")
    phi = math.acos(cos_phi)
    p_int = r_l * np.array([math.cos(sixty - phi), math.sin(sixty - phi)])
    s_c = d_s * np.array([math.cos(sixty), math.sin(sixty)])
    psi_int = math.atan2(p_int[1] - s_c[1], p_int[0] - s_c[0])  # angle of the intersection on the slot circle
    c_c = r_cp * np.array([math.cos(sixty / 2), math.sin(sixty / 2)])
    if r_cp * math.sin(sixty / 2) <= r_co + 1e-9 or r_cp + r_co >= r_o or r_cp - r_co <= r_l:
        raise UserError("geometry: chamber walls must lie between lumen and outer wall and clear of each other")
    if np.hypot(*(c_c - s_c)) <= r_co + r_s:
        raise UserError("geometry: chamber walls overlap the slots")

    # outer loop, counter-clockwise: ray 0 out, outer arc, ray 60 in, slot arc, lumen arc back
    n_ray0 = max(1, math.ceil((r_o - r_l) / h - 1e-9))
    n_ray60 = max(1, math.ceil((r_o - d_s - r_s) / h - 1e-9))
    ray0 = np.stack([np.linspace(r_l, r_o, n_ray0 + 1), np.zeros(n_ray0 + 1)], axis=1)
    outer = _arc(0, 0, r_o, 0, sixty, _segments_for(r_o, sixty, preset, h))
    rr = np.linspace(r_o, d_s + r_s, n_ray60 + 1)
    ray60 = np.stack([rr * math.cos(sixty), rr * math.sin(sixty)], axis=1)
    slot_span = sixty - psi_int
    slot = _arc(s_c[0], s_c[1], r_s, sixty, psi_int, _segments_for(r_s, slot_span, preset, h))
    lum_span = sixty - phi
    lumen = _arc(0, 0, r_l, lum_span, 0, _segments_for(r_l, lum_span, preset, h))
    ray60[0] = outer[-1]
    slot[-1] = p_int
    lumen[0] = p_int
    loop = np.concatenate([ray0, outer[1:], ray60[1:], slot[1:], lumen[1:-1]])
    n_loop = len(loop)
    idx_ray0 = np.arange(n_ray0 + 1)  # by increasing radius
    start60 = n_ray0 + len(outer) - 1
    idx_ray60 = np.arange(start60, start60 + n_ray60 + 1)[::-1]  # by increasing radius
    seg_loop = np.stack([np.arange(n_loop), (np.arange(n_loop) + 1) % n_loop], axis=1)

    n_ci = _segments_for(r_ci, 2 * math.pi, preset, h)
    n_co = _segments_for(r_co, 2 * math.pi, preset, h)
    t0 = sixty / 2
    chamber = _arc(c_c[0], c_c[1], _polygon_radius(r_ci, n_ci, preset), t0, t0 + 2 * math.pi, n_ci)[:-1]
    wall = _arc(c_c[0], c_c[1], _polygon_radius(r_co, n_co, preset), t0, t0 + 2 * math.pi, n_co)[:-1]
    i_ch = n_loop + np.arange(n_ci)
    i_wall = n_loop + n_ci + np.arange(n_co)
    segs = np.concatenate([
        seg_loop,
        np.stack([i_ch, np.roll(i_ch, -1)], axis=1),
        np.stack([i_wall, np.roll(i_wall, -1)], axis=1),
    ])
    vertices = np.concatenate([loop, chamber, wall])
    ring_point = c_c * (1 + 0.5 * (r_ci + r_co) / r_cp)
    solid_point = c_c * (0.5 * (r_l + r_cp - r_co) / r_cp)  # between lumen and chamber wall, at 30°
    regions = np.array([
        [solid_point[0], solid_point[1], 0.0, 0.0],
        [ring_point[0], ring_point[1], 0.0, 0.0],
        [c_c[0], c_c[1], 1.0, 0.0],
    ])
    import triangle  # noqa: PLC0415  (compiled extension, imported where used)

    opts = f"pq{preset.min_angle:g}a{preset.max_area:.12g}AYYQ"
    out = triangle.triangulate({"vertices": vertices, "segments": segs, "regions": regions}, opts)
    pts = np.asarray(out["vertices"], dtype=np.float64)
    tris = np.asarray(out["triangles"], dtype=np.int64)
    attr = np.asarray(out["triangle_attributes"]).ravel()
    if not np.array_equal(pts[: len(vertices)], vertices):
        raise RuntimeError("triangle reordered the input vertices")
    on_rays = (np.abs(pts[:, 1]) < 1e-12) | (np.abs(pts[:, 1] * math.cos(sixty) - pts[:, 0] * math.sin(sixty)) < 1e-12)
    if on_rays.sum() != len(idx_ray0) + len(idx_ray60):
        raise RuntimeError("triangle inserted points on the sector boundary")
    return {
        "points": pts, "triangles": tris, "chamber": np.rint(attr).astype(np.int64) == 1,
        "ray0": idx_ray0, "ray60": idx_ray60, "loop": i_ch,
    }


def _chamber_slot(geom: RobotGeometry) -> list[int]:
    """Index into geom.chamber_angles_deg of the chamber at 30° + 60°·k, k = 0…5 (checks the layout)."""
    angles = [a % 360.0 for a in geom.chamber_angles_deg]
    out = []
    for k in range(6):
        hits = [i for i, a in enumerate(angles) if abs(((a - (30.0 + 60.0 * k)) + 180) % 360 - 180) < 1e-9]
        if len(hits) != 1:
            raise UserError("geometry: mesh generation supports chambers at 30°, 90°, …, 330° only")
        out.append(hits[0])
    slots = sorted(a % 360.0 for a in geom.slot_angles_deg)
    if len(slots) != 3 or any(abs(a - b) > 1e-9 for a, b in zip(slots, (60.0, 180.0, 300.0))):
        raise UserError("geometry: mesh generation supports slots at 60°, 180°, 300° only")
    return out


@functools.lru_cache(maxsize=16)
def _section_cached(geom: RobotGeometry, preset: MeshPreset) -> CrossSection:
    slot_of = _chamber_slot(geom)
    sec = _sector(geom, preset)
    p_s, t_s = sec["points"], sec["triangles"]
    n_s = len(p_s)
    a_idx, b_idx = sec["ray0"], sec["ray60"]
    gid = np.full((6, n_s), -1, dtype=np.int64)
    coords: list[NDArray[np.float64]] = []
    n_next = 0
    for k in range(6):
        own = np.ones(n_s, dtype=bool)
        if k % 2 == 1:  # mirrored copy shares the 60° ray (its mirror line) with copy k-1
            gid[k, b_idx] = gid[k - 1, b_idx]
            own[b_idx] = False
        if k % 2 == 0 and k > 0:  # shares ray 0's image with the previous (mirrored) copy
            gid[k, a_idx] = gid[k - 1, a_idx]
            own[a_idx] = False
        if k == 5:  # closes the turn onto copy 0's ray 0
            gid[k, a_idx] = gid[0, a_idx]
            own[a_idx] = False
        transform = _rot(120.0 * (k // 2)) @ (_mirror(60.0) if k % 2 else np.eye(2))
        n_own = int(own.sum())
        gid[k, own] = np.arange(n_next, n_next + n_own)
        n_next += n_own
        coords.append(p_s[own] @ transform.T)
    points = np.concatenate(coords)
    tris, region, loops = [], [], [np.empty(0, np.int64)] * 6
    for k in range(6):
        t = gid[k][t_s]
        loop = gid[k][sec["loop"]]
        if k % 2:  # a reflection reverses orientation
            t = t[:, [0, 2, 1]]
            loop = loop[::-1]
        tris.append(t)
        region.append(np.where(sec["chamber"], slot_of[k], -1))
        loops[slot_of[k]] = loop
    section = CrossSection(points, np.concatenate(tris), np.concatenate(region), tuple(loops))
    for arr in (section.points, section.triangles, section.region, *section.loops):
        arr.setflags(write=False)
    if np.any(section.areas() <= 0):
        raise RuntimeError("cross-section has inverted triangles")
    return section


def build_section(geometry: RobotGeometry, preset: str | MeshPreset = "default") -> CrossSection:
    """Triangulated cross-section of one module (exact D3 symmetry; see the module docstring)."""
    return _section_cached(geometry, get_preset(preset))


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
    return np.concatenate([
        np.stack([i, j, k, kt], axis=1),
        np.stack([i, j, kt, jt], axis=1),
        np.stack([i, jt, kt, it], axis=1),
    ])


def _quad_split(a_b: NDArray[np.int64], b_b: NDArray[np.int64], a_t: NDArray[np.int64], b_t: NDArray[np.int64],
                a_lt_b: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Triangles of lateral quads over edges a→b (oriented: normal = (b−a) × ẑ), with the diagonal
    through the smaller index: a_b–b_t when a < b, else b_b–a_t."""
    t1 = np.where(a_lt_b[:, None], np.stack([a_b, b_b, b_t], 1), np.stack([a_b, b_b, a_t], 1))
    t2 = np.where(a_lt_b[:, None], np.stack([a_b, b_t, a_t], 1), np.stack([b_b, b_t, a_t], 1))
    return np.concatenate([t1, t2])


@functools.lru_cache(maxsize=16)
def _build_cached(geometry: RobotGeometry, preset: MeshPreset) -> TetMesh:
    if preset.order == 2:
        from .quadratic_mesh import elevate  # noqa: PLC0415  (it imports this module)

        linear = dataclasses.replace(preset, order=1)
        return elevate(_build_cached(geometry, linear), _section_cached(geometry, linear))
    sec = _section_cached(geometry, preset)
    ns = len(sec.points)
    zs = layer_planes(geometry, preset.dz)
    n_layers = len(zs) - 1
    z_mid = 0.5 * (zs[:-1] + zs[1:])
    ch_ranges = [geometry.chamber_z_range(m) for m in range(geometry.n_modules)]
    hollow = np.zeros(n_layers, dtype=bool)
    for z0, z1 in ch_ranges:
        hollow |= (z_mid > z0) & (z_mid < z1)

    tri_sorted = np.sort(sec.triangles, axis=1)
    solid = tri_sorted[sec.region < 0]
    filled = tri_sorted[sec.region >= 0]
    layers_all = np.arange(n_layers)
    layers_cap = np.flatnonzero(~hollow)

    def prisms(tris: NDArray[np.int64], layers: NDArray[np.int64]) -> NDArray[np.int64]:
        off = (layers * ns)[:, None, None]
        b = (tris[None] + off).reshape(-1, 3)
        return _split_prisms(b, b + ns)

    tets = np.concatenate([prisms(solid, layers_all), prisms(filled, layers_cap)])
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
        for local in range(geometry.chambers_per_module):
            loop = sec.loops[local]
            a, b = loop, np.roll(loop, -1)  # counter-clockwise edges a→b
            lay = np.arange(l0, l1)[:, None] * ns
            a_b, b_b = (a[None] + lay).ravel(), (b[None] + lay).ravel()
            lateral = _quad_split(a_b, b_b, a_b + ns, b_b + ns, np.tile(a < b, l1 - l0))
            cap = sec.triangles[sec.region == local]
            bottom_cap = cap[:, [0, 2, 1]] + l0 * ns  # normal −z: out of the cavity, into the cap below
            top_cap = cap + l1 * ns
            tris = new_index[np.concatenate([lateral, bottom_cap, top_cap])]
            chamber = m * geometry.chambers_per_module + local
            cavities.append(Cavity(chamber, geometry.pair_of_chamber(chamber), tris))
            planes = np.arange(l0, l1 + 1)[:, None] * ns
            fibers.append(np.stack([(a[None] + planes).ravel(), (b[None] + planes).ravel()], axis=1))
    fib = _canonical_edges(new_index[np.concatenate(fibers)])
    fixed = np.flatnonzero(nodes[:, 2] <= 1e-9)
    mesh = TetMesh(nodes, tets, tuple(cavities), fib, fixed, geometry)
    for arr in (mesh.nodes, mesh.tets, mesh.fibers, mesh.fixed, *(c.triangles for c in mesh.cavities)):
        arr.setflags(write=False)
    return mesh


def _canonical_edges(edges: NDArray[np.int64]) -> NDArray[np.int64]:
    """Edges as sorted (min, max) rows, unique, in lexicographic order."""
    if len(edges) == 0:
        return np.empty((0, 2), dtype=np.int64)
    return np.unique(np.sort(edges, axis=1), axis=0).astype(np.int64)


def build_mesh(geometry: RobotGeometry, preset: str | MeshPreset = "default") -> TetMesh:
    """Tetrahedral mesh of the robot `geometry` at resolution `preset` (name or MeshPreset).

    Cached in-process; the returned arrays are read-only (copy before modifying)."""
    return _build_cached(geometry, get_preset(preset))


def resolve_mesh(modules: int, mesh: str, geometry: RobotGeometry | None = None) -> TetMesh:
    """The mesh for a `--mesh` argument: a preset name or spec (see `get_preset`), or a file that
    meshio reads (a preset name wins over a file of the same name).

    `geometry` defaults to the paper robot with `modules` modules. UserError for an unknown preset,
    a missing or bad file, or a geometry whose module count differs from `modules`."""
    if modules not in (1, 2):
        raise UserError(f"--modules must be 1 or 2, got {modules}")
    if geometry is None:
        geometry = RobotGeometry(n_modules=modules)
    elif geometry.n_modules != modules:
        raise UserError(f"geometry has {geometry.n_modules} module(s) but {modules} were asked for")
    if is_preset(mesh):
        return build_mesh(geometry, mesh)
    path = Path(mesh)
    if not path.suffix and not path.exists():
        get_preset(mesh)  # raises the 'unknown preset' message
    return load_mesh(path, geometry)


# --- meshio I/O ------------------------------------------------------------------------------


def export_vtu(
    mesh: TetMesh,
    path: str | Path,
    displacement: NDArray[np.float64] | None = None,
    point_data: dict[str, NDArray[Any]] | None = None,
) -> Path:
    """Write the mesh for ParaView (format from the suffix; VTU intended).

    Points are the rest nodes, or rest + displacement (then also point data "displacement").
    Cell blocks: "tetra" (all tets) and "triangle" (all cavity triangles, cavity after cavity);
    "tetra10" and "triangle6" for a quadratic mesh (which `load_mesh` does not read back).
    Cell data "chamber" and "pair": the cavity's global chamber and pair index on triangles, −1 on
    tets. Point data "fixed": 1 on clamped nodes. `point_data` adds further (N, …) arrays.
    UserError when the file cannot be written."""
    import meshio  # noqa: PLC0415

    path = Path(path)
    points = np.array(mesh.nodes, dtype=np.float64)
    pdata: dict[str, NDArray[Any]] = {}
    fixed = np.zeros(mesh.n_nodes, dtype=np.int8)
    fixed[mesh.fixed] = 1
    pdata["fixed"] = fixed
    if displacement is not None:
        u = np.asarray(displacement, dtype=np.float64)
        if u.shape != points.shape:
            raise ValueError(f"displacement must have shape {points.shape}, got {u.shape}")
        points = points + u
        pdata["displacement"] = u
    for name, arr in (point_data or {}).items():
        arr = np.asarray(arr)
        if arr.shape[0] != mesh.n_nodes:
            raise ValueError(f"point data '{name}' has {arr.shape[0]} rows, expected {mesh.n_nodes}")
        pdata[name] = arr
    tris = [c.triangles for c in mesh.cavities]
    tri = np.concatenate(tris) if tris else np.empty((0, 3 * mesh.order), np.int64)
    ch = np.concatenate([np.full(len(c.triangles), c.chamber, np.int64) for c in mesh.cavities] or [np.empty(0, np.int64)])
    pr = np.concatenate([np.full(len(c.triangles), c.pair, np.int64) for c in mesh.cavities] or [np.empty(0, np.int64)])
    minus = np.full(len(mesh.tets), -1, np.int64)
    out = meshio.Mesh(
        points,
        [("tetra10", np.asarray(mesh.tets)), ("triangle6", tri)] if mesh.order == 2
        else [("tetra", np.asarray(mesh.tets)), ("triangle", tri)],
        point_data=pdata,
        cell_data={"chamber": [minus, ch], "pair": [minus, pr]},
    )
    if not path.parent.is_dir():
        raise UserError(f"{path}: cannot write mesh: directory {path.parent} does not exist")
    captured = io.StringIO()  # keep meshio's messages off stdout (--json)
    try:
        with contextlib.redirect_stdout(captured):
            out.write(path)
    except (Exception, SystemExit) as e:  # meshio raises assorted types (WriteError, OSError, KeyError)
        raise UserError(f"{path}: cannot write mesh: {_one_line(e)}") from None
    return path


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text[:200]


_CHAMBER_SET = re.compile(r"^chamber[_\- ]?(\d+)$", re.IGNORECASE)


def _cavity_tags(m: Any, tri_blocks: list[int]) -> list[NDArray[np.int64] | None]:
    """Per triangle block: chamber tag per triangle (−1 untagged), or None when nothing tags it.

    Sources, first found wins: cell data "chamber"; cell sets named chamber_<N>; gmsh physical
    groups named chamber_<N> (cell data "gmsh:physical" + field data)."""
    tags: list[NDArray[np.int64] | None] = [None] * len(tri_blocks)
    if "chamber" in m.cell_data:
        for t, b in enumerate(tri_blocks):
            tags[t] = np.rint(np.asarray(m.cell_data["chamber"][b], dtype=np.float64)).astype(np.int64).ravel()
        return tags
    sets = {int(mt.group(1)): v for k, v in (m.cell_sets or {}).items() if (mt := _CHAMBER_SET.match(str(k)))}
    if sets:
        for t, b in enumerate(tri_blocks):
            tag = np.full(len(m.cells[b].data), -1, np.int64)
            for ch, blocks in sets.items():
                sel = blocks[b] if b < len(blocks) else None
                if sel is not None and len(sel):
                    tag[np.asarray(sel, dtype=np.int64)] = ch
            tags[t] = tag
        return tags
    if "gmsh:physical" in m.cell_data and m.field_data:
        phys = {int(v[0]): int(mt.group(1)) for k, v in m.field_data.items() if (mt := _CHAMBER_SET.match(str(k)))}
        if phys:
            for t, b in enumerate(tri_blocks):
                p = np.asarray(m.cell_data["gmsh:physical"][b]).astype(np.int64).ravel()
                tags[t] = np.array([phys.get(int(x), -1) for x in p], dtype=np.int64)
    return tags


def load_mesh(path: str | Path, geometry: RobotGeometry) -> TetMesh:
    """Import a tetrahedral mesh (any format meshio reads) of the robot `geometry`.

    Expected content (mm, experiment frame): cells of type "tetra" (linear; several blocks are
    joined) and the cavity surfaces as "triangle" cells tagged with their global chamber index by
    cell data "chamber" (−1 or absent for other triangles), or by cell sets / gmsh physical
    groups named chamber_<N>. Cell data "pair" gives the pair; without it the pair is
    geometry.pair_of_chamber(chamber). This is what `export_vtu` writes.

    Repairs: tets with negative volume are reordered; nodes no tet uses are dropped and the rest
    renumbered in order; a cavity whose normals all point inwards is flipped.
    Derived: fibers are the edges of each cavity's non-horizontal triangles whose two nodes lie at
    the same z (the chamber loops in planes of constant z, for a generated mesh exactly the
    generated fibers); fixed nodes are those with z ≤ 0.
    UserError (one line naming the file) for: missing or unreadable file, no tetra cells, indices
    out of range, degenerate tets, no tagged cavity triangles, a chamber or pair index the geometry
    does not have, a pair without cavity, a cavity that is not closed or not consistently oriented,
    cavity triangles that are not faces of the tets, no node at z ≤ 0."""
    import meshio  # noqa: PLC0415

    path = Path(path)
    where = str(path)

    def fail(msg: str) -> UserError:
        return UserError(f"mesh file {where}: {msg}")

    if not path.exists():
        raise fail("not found")
    if not path.is_file():
        raise fail("not a file")
    # meshio prints reader errors to stdout/stderr and calls sys.exit(1) when no reader succeeds:
    # capture both (stdout must stay clean for --json) and turn every failure into one line.
    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured), contextlib.redirect_stderr(captured):
            m = meshio.read(path)
    except (Exception, SystemExit) as e:  # ReadError, ParseError, ValueError, SystemExit …
        detail = _one_line(e) if not isinstance(e, SystemExit) else ""
        said = " ".join(captured.getvalue().replace(str(path), "").replace("Error:", "").split()).strip(" :")
        raise fail(f"cannot read: {detail or said or 'unknown format'}"[:240]) from None

    points = np.asarray(m.points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise fail(f"points must be 3D, got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise fail("non-finite point coordinates")
    tet_blocks = [i for i, c in enumerate(m.cells) if c.type == "tetra"]
    tri_blocks = [i for i, c in enumerate(m.cells) if c.type == "triangle"]
    if not tet_blocks:
        kinds = sorted({c.type for c in m.cells})
        raise fail(f"no linear tetra cells (found: {', '.join(kinds) or 'no cells'})")
    tets = np.concatenate([np.asarray(m.cells[i].data, dtype=np.int64).reshape(-1, 4) for i in tet_blocks])
    if len(tets) == 0:
        raise fail("no tetra cells (the tetra blocks are empty)")
    n = len(points)
    if tets.min() < 0 or tets.max() >= n:
        raise fail(f"tetra node index out of range (0…{n - 1})")

    tags = _cavity_tags(m, tri_blocks)
    tri_list, ch_list, pair_list = [], [], []
    for t, b in enumerate(tri_blocks):
        tag = tags[t]
        if tag is None:
            continue
        data = np.asarray(m.cells[b].data, dtype=np.int64).reshape(-1, 3)
        if len(tag) != len(data):
            raise fail("cell data 'chamber' does not match the triangle cells")
        keep = tag >= 0
        if "pair" in m.cell_data:
            pr = np.rint(np.asarray(m.cell_data["pair"][b], dtype=np.float64)).astype(np.int64).ravel()
        else:
            pr = np.array([geometry.pair_of_chamber(int(c)) if 0 <= c < geometry.n_chambers else -1 for c in tag])
        tri_list.append(data[keep])
        ch_list.append(tag[keep])
        pair_list.append(pr[keep])
    if not tri_list or sum(len(x) for x in tri_list) == 0:
        raise fail("no cavity triangles (triangle cells tagged by cell data 'chamber')")
    tris = np.concatenate(tri_list)
    chambers = np.concatenate(ch_list)
    pairs = np.concatenate(pair_list)
    if tris.min() < 0 or tris.max() >= n:
        raise fail(f"cavity triangle node index out of range (0…{n - 1})")

    vol = tet_volumes(points, tets)
    scale = max(float(np.ptp(points, axis=0).max()), 1e-300) ** 3
    if np.any(np.abs(vol) <= 1e-14 * scale):
        raise fail(f"{int(np.sum(np.abs(vol) <= 1e-14 * scale))} degenerate (zero-volume) tetrahedra")
    neg = vol < 0
    tets[neg] = tets[neg][:, [0, 1, 3, 2]]

    used = np.zeros(n, dtype=bool)
    used[tets.ravel()] = True
    if not np.all(used[tris]):
        raise fail("cavity triangles use nodes that belong to no tetrahedron")
    new_index = np.cumsum(used) - 1
    points = points[used]
    tets = new_index[tets]
    tris = new_index[tris]

    faces = np.sort(_face_keys(np.sort(np.concatenate([tets[:, [0, 1, 2]], tets[:, [0, 1, 3]], tets[:, [0, 2, 3]], tets[:, [1, 2, 3]]]), axis=1), len(points)))
    cavities: list[Cavity] = []
    for ch in np.unique(chambers):
        sel = chambers == ch
        if not 0 <= ch < geometry.n_chambers:
            raise fail(f"chamber {ch} does not exist in a {geometry.n_modules}-module robot (0…{geometry.n_chambers - 1})")
        pr = np.unique(pairs[sel])
        if len(pr) != 1 or not 0 <= pr[0] < geometry.n_pairs:
            raise fail(f"chamber {ch}: pair must be one index in 0…{geometry.n_pairs - 1}, got {pr.tolist()}")
        ct = tris[sel]
        problem = _closed_surface_problem(ct)
        if problem:
            raise fail(f"cavity of chamber {ch} is {problem}")
        keys = _face_keys(np.sort(ct, axis=1), len(points))
        pos = np.minimum(np.searchsorted(faces, keys), len(faces) - 1)
        if not np.all(faces[pos] == keys):
            raise fail(f"cavity of chamber {ch}: triangles are not faces of the tetrahedra")
        if enclosed_volume(points, ct) < 0:
            ct = ct[:, [0, 2, 1]]
        cavities.append(Cavity(int(ch), int(pr[0]), np.ascontiguousarray(ct)))
    missing = sorted(set(range(geometry.n_pairs)) - {c.pair for c in cavities})
    if missing:
        raise fail(f"no cavity for pair(s) {missing}")

    fibers = _canonical_edges(np.concatenate([_horizontal_edges(points, c.triangles) for c in cavities]))
    fixed = np.flatnonzero(points[:, 2] <= 1e-9)
    if len(fixed) == 0:
        raise fail("no node at z ≤ 0 to clamp")
    return TetMesh(points, tets, tuple(cavities), fibers, fixed, geometry)


def _face_keys(sorted_faces: NDArray[np.int64], n: int) -> NDArray[np.int64]:
    """One integer per sorted node triple (exact while n³ < 2⁶³)."""
    f = sorted_faces.astype(np.int64)
    return (f[:, 0] * n + f[:, 1]) * n + f[:, 2]


def _closed_surface_problem(tris: NDArray[np.int64]) -> str | None:
    """None if every edge is used exactly twice, once in each direction; else what is wrong."""
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    und, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    if np.any(counts != 2):
        return "not closed (edges not shared by exactly two triangles)"
    d_unique = np.unique(directed, axis=0)
    if len(d_unique) != len(directed):
        return "not consistently oriented"
    return None


def _horizontal_edges(points: NDArray[np.float64], tris: NDArray[np.int64], tol: float = 1e-6) -> NDArray[np.int64]:
    """Edges (node pairs at equal z) of the triangles that are not in a constant-z plane."""
    z = points[tris, 2]
    flat = (np.ptp(z, axis=1) <= tol)
    t = tris[~flat]
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    return e[np.abs(points[e[:, 0], 2] - points[e[:, 1], 2]) <= tol]
