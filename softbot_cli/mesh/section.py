"""The robot's cross-section. The paper's kind (six equal chambers at 30° + 60°·k, slots at 60°,
180°, 300°): one 60° sector triangulated by `triangle`, mirrored and rotated (exact D3 symmetry).
Any other layout: mesh/wedge.py (one wedge of its rotational symmetry, rotated). See the package
docstring, step 1."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softbot_cli.errors import UserError
from softbot_cli.mesh.presets import MeshPreset, get_preset
from softbot_cli.mesh.sites import chamber_sites, paper_order
from softbot_cli.mesh.wedge import arc as _arc
from softbot_cli.mesh.wedge import polygon_radius as _polygon_radius
from softbot_cli.mesh.wedge import segments_for as _segments_for
from softbot_cli.mesh.wedge import wedge_section
from softbot_cli.robot.geometry import RobotGeometry
from softbot_cli.robot.layout import Body, Chamber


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
    """Triangulated section every module's layers are cut from (x-y, mm).

    points (P, 2); triangles (T, 3) counter-clockwise; region (T,) −1 solid, s = the chamber disk
    of site s (mesh/sites.py; for a geometry whose modules all have the same chambers, site s is
    local chamber s, the index into its chamber list); loops[s]: site s's cavity polygon's vertex
    indices counter-clockwise. sites[s] is the chamber of site s; module_sites[m][j] the site of
    module m's chamber j.
    """

    points: NDArray[np.float64]
    triangles: NDArray[np.int64]
    region: NDArray[np.int64]
    loops: tuple[NDArray[np.int64], ...]
    sites: tuple[Chamber, ...]
    module_sites: tuple[tuple[int, ...], ...]

    def areas(self) -> NDArray[np.float64]:
        p = self.points[self.triangles]
        d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        return 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])


def _sector(body: Body, site: Chamber, preset: MeshPreset) -> dict[str, Any]:
    """Triangulate the 0…60° sector (chamber at 30°, half slot at 60°); return sector data."""
    r_o = body.outer_diameter / 2
    r_l = body.lumen_diameter / 2
    r_s = body.slot_diameter / 2
    d_s = body.slot_radius
    r_ci = site.inner_diameter / 2
    r_co = site.outer_diameter / 2
    r_cp = site.circle_diameter / 2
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
    segs = np.concatenate(
        [
            seg_loop,
            np.stack([i_ch, np.roll(i_ch, -1)], axis=1),
            np.stack([i_wall, np.roll(i_wall, -1)], axis=1),
        ]
    )
    vertices = np.concatenate([loop, chamber, wall])
    ring_point = c_c * (1 + 0.5 * (r_ci + r_co) / r_cp)
    solid_point = c_c * (0.5 * (r_l + r_cp - r_co) / r_cp)  # between lumen and chamber wall, at 30°
    regions = np.array(
        [
            [solid_point[0], solid_point[1], 0.0, 0.0],
            [ring_point[0], ring_point[1], 0.0, 0.0],
            [c_c[0], c_c[1], 1.0, 0.0],
        ]
    )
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
        "points": pts,
        "triangles": tris,
        "chamber": np.rint(attr).astype(np.int64) == 1,
        "ray0": idx_ray0,
        "ray60": idx_ray60,
        "loop": i_ch,
    }


@functools.lru_cache(maxsize=16)
def section_of(geom: RobotGeometry, preset: MeshPreset) -> CrossSection:
    sites = chamber_sites(geom)
    slot_of = paper_order(geom.body, sites)
    if slot_of is None:
        points, triangles, region, loops = wedge_section(geom.body, sites.chambers, preset)
        return _frozen(CrossSection(points, triangles, region, loops, sites.chambers, sites.of_module))
    sec = _sector(geom.body, sites.chambers[0], preset)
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
    regions = np.concatenate(region)
    return _frozen(CrossSection(points, np.concatenate(tris), regions, tuple(loops), sites.chambers, sites.of_module))


def _frozen(section: CrossSection) -> CrossSection:
    """`section` with read-only arrays, after checking that no triangle is inverted."""
    for arr in (section.points, section.triangles, section.region, *section.loops):
        arr.setflags(write=False)
    if np.any(section.areas() <= 0):
        raise RuntimeError("cross-section has inverted triangles")
    return section


def build_section(geometry: RobotGeometry, preset: str | MeshPreset = "default") -> CrossSection:
    """Triangulated cross-section of the robot (exact symmetry; see the module docstring)."""
    return section_of(geometry, get_preset(preset))
