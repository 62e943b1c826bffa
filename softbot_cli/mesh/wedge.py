"""Cross-section of any chamber layout: one wedge of 360°/n triangulated by `triangle` and rotated
n times (n: the layout's rotational symmetry, mesh/sites.py), or the whole section when n = 1.

The wedge is bounded by two rays from the lumen to the outer wall at θa and θa + 360°/n, chosen
in the middle of the widest angular gap between the chambers' fiber walls and the slots (so a ray
crosses only solid material). Its outline runs out along ray a, along the outer wall, in along
ray b and back along the lumen and slot arcs; the rays carry the same radii, so copy k's ray b is
copy k+1's ray a node for node. Circles become polygons as in the paper's section (section.py):
at least `circle_segments` per full turn, no edge longer than h, chamber (D_ci) and fiber-wall
(D_co) polygons starting on the chamber's radial line. ``YY`` keeps every boundary and wall
polygon exactly as given.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from softbot_cli.mesh.presets import MeshPreset
from softbot_cli.mesh.sites import site_at, symmetry_order
from softbot_cli.robot.layout import Body, Chamber

Array = NDArray[np.float64]
_TWO_PI = 2 * math.pi


def arc(cx: float, cy: float, r: float, t0: float, t1: float, n: int) -> Array:
    """n+1 points on the circle (cx, cy, r) from angle t0 to t1 (radians), ends included."""
    t = np.linspace(t0, t1, n + 1)
    return np.stack([cx + r * np.cos(t), cy + r * np.sin(t)], axis=1)


def segments_for(radius: float, span: float, preset: MeshPreset, h: float) -> int:
    return max(1, math.ceil(max(preset.circle_segments * span / _TWO_PI, radius * span / h) - 1e-9))


def polygon_radius(radius: float, segments: int, preset: MeshPreset) -> float:
    """Vertex radius of the polygon of a full circle: the circle's (inscribed), or with
    `preset.equal_area` the radius whose regular polygon has the circle's area."""
    if not preset.equal_area:
        return radius
    theta = _TWO_PI / segments
    return radius * math.sqrt(theta / math.sin(theta))


def edge_length(preset: MeshPreset) -> float:
    """h: the edge of the equilateral triangle of area max_area."""
    return math.sqrt(4 * preset.max_area / math.sqrt(3))


# --- where the rays go ------------------------------------------------------------------------


def _blocked(body: Body, sites: tuple[Chamber, ...]) -> list[tuple[float, float]]:
    """Angular intervals (centre, half-width; radians) a ray from the axis would cross a fiber
    wall or a slot in."""
    out = []
    for c in sites:
        rho = c.circle_diameter / 2
        out.append((math.radians(c.angle_deg), math.asin(min(1.0, c.outer_diameter / 2 / rho))))
    for a in body.slot_angles_deg:
        out.append((math.radians(a), math.asin(min(1.0, body.slot_diameter / 2 / body.slot_radius))))
    return out


def free_ray(body: Body, sites: tuple[Chamber, ...]) -> tuple[float, float] | None:
    """(angle, width) of the middle of the widest free angular gap (radians), None if there is none."""
    spans = sorted(((t - w) % _TWO_PI, (t - w) % _TWO_PI + 2 * w) for t, w in _blocked(body, sites))
    if not spans:
        return 0.0, _TWO_PI
    merged: list[list[float]] = []
    for lo, hi in spans:  # merge overlapping intervals, then the wrap-around
        if merged and lo <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    best: tuple[float, float] | None = None
    for i, (_, hi) in enumerate(merged):
        nxt = merged[(i + 1) % len(merged)][0] + (_TWO_PI if i + 1 == len(merged) else 0.0)
        width = nxt - hi
        if width > 1e-6 and (best is None or width > best[1] + 1e-9):
            best = ((hi + 0.5 * width) % _TWO_PI, width)
    return best


# --- the outline of the lumen and its slots ---------------------------------------------------


def _slot_half_angle(body: Body) -> float:
    """Half-angle, seen from the axis, of the lumen arc a slot cuts away."""
    r_l, r_s, d_s = body.lumen_diameter / 2, body.slot_diameter / 2, body.slot_radius
    return math.acos((d_s**2 + r_l**2 - r_s**2) / (2 * d_s * r_l))


def hole_path(body: Body, t_from: float, t_to: float, preset: MeshPreset, h: float) -> Array:
    """Points of the lumen-and-slots outline from lumen angle t_from down to t_to < t_from
    (radians, ends included), through every slot whose centre lies between."""
    r_l, r_s, d_s = body.lumen_diameter / 2, body.slot_diameter / 2, body.slot_radius
    phi = _slot_half_angle(body) if body.slot_angles_deg else 0.0
    slots = []
    for a in body.slot_angles_deg:
        t = math.radians(a)
        t = t_to + (t - t_to) % _TWO_PI
        if t_to < t < t_from:
            slots.append(t)
    pieces = []
    cur = t_from
    for t in sorted(slots, reverse=True):
        pieces.append(arc(0, 0, r_l, cur, t + phi, segments_for(r_l, cur - t - phi, preset, h)))
        sx, sy = d_s * math.cos(t), d_s * math.sin(t)
        hi = r_l * np.array([math.cos(t + phi), math.sin(t + phi)])
        lo = r_l * np.array([math.cos(t - phi), math.sin(t - phi)])
        psi = math.atan2(hi[1] - sy, hi[0] - sx)
        psi = t + (psi - t) % _TWO_PI  # on the slot circle, counter-clockwise of its far point
        slot = arc(sx, sy, r_s, psi, 2 * t - psi, segments_for(r_s, 2 * (psi - t), preset, h))
        slot[0], slot[-1] = hi, lo
        pieces[-1][-1] = hi
        pieces.append(slot[1:])
        cur = t - phi
    last = arc(0, 0, r_l, cur, t_to, segments_for(r_l, cur - t_to, preset, h))
    if pieces:
        last[0] = pieces[-1][-1]
        pieces.append(last[1:])
    else:
        pieces.append(last)
    return np.concatenate(pieces)


# --- triangulation ----------------------------------------------------------------------------


def _closed(idx: NDArray[np.int64]) -> NDArray[np.int64]:
    return np.stack([idx, np.roll(idx, -1)], axis=1)


def _triangulate(
    outline: list[Array], sites: list[Chamber], preset: MeshPreset, h: float, hole: bool
) -> tuple[Array, NDArray[np.int64], NDArray[np.int64], list[NDArray[np.int64]], int]:
    """Triangulate closed `outline` loops with the chamber and wall polygons of `sites` inside.
    Returns points, triangles, region (−1 solid, j = sites[j]'s cavity), the cavity loops and the
    number of input vertices."""
    vertices, segments, n = [], [], 0
    for loop in outline:
        vertices.append(loop)
        segments.append(n + _closed(np.arange(len(loop))))
        n += len(loop)
    loops, seeds = [], []
    for j, c in enumerate(sites):
        cx, cy = c.centre
        t0 = math.radians(c.angle_deg)
        for r, is_cavity in ((c.inner_diameter / 2, True), (c.outer_diameter / 2, False)):
            k = segments_for(r, _TWO_PI, preset, h)
            ring = arc(cx, cy, polygon_radius(r, k, preset), t0, t0 + _TWO_PI, k)[:-1]
            idx = n + np.arange(k)
            vertices.append(ring)
            segments.append(_closed(idx))
            n += k
            if is_cavity:
                loops.append(idx)
        seeds.append([cx, cy, float(j + 1), 0.0])
    data = {"vertices": np.concatenate(vertices), "segments": np.concatenate(segments), "regions": np.array(seeds)}
    if hole:
        data["holes"] = np.array([[0.0, 0.0]])
    import triangle  # noqa: PLC0415  (compiled extension, imported where used)

    out = triangle.triangulate(data, f"pq{preset.min_angle:g}a{preset.max_area:.12g}AYYQ")
    pts = np.asarray(out["vertices"], dtype=np.float64)
    if not np.array_equal(pts[:n], data["vertices"]):
        raise RuntimeError("triangle reordered the input vertices")
    region = np.rint(np.asarray(out["triangle_attributes"]).ravel()).astype(np.int64) - 1
    return pts, np.asarray(out["triangles"], dtype=np.int64), region, loops, n


def wedge_section(body: Body, sites: tuple[Chamber, ...], preset: MeshPreset):
    """(points, triangles, region, loops) of the whole section; region s and loops[s] are site s."""
    h = edge_length(preset)
    n = symmetry_order(body, sites)
    ray = free_ray(body, sites)
    if ray is None:  # no ray clears the chambers: the whole section at once
        n, ray = 1, (0.0, 0.0)
    ta = ray[0]
    r_o, r_l = body.outer_diameter / 2, body.lumen_diameter / 2
    if n == 1:
        k = segments_for(r_o, _TWO_PI, preset, h)
        outer = arc(0, 0, r_o, ta, ta + _TWO_PI, k)[:-1]
        hole = hole_path(body, ta + _TWO_PI, ta, preset, h)[:-1]
        pts, tris, region, loops, _ = _triangulate([outer, hole], list(sites), preset, h, hole=True)
        return pts, tris, region, tuple(loops)
    return _rotated(body, sites, preset, h, n, ta, r_o, r_l)


def _rotated(
    body: Body, sites: tuple[Chamber, ...], preset: MeshPreset, h: float, n: int, ta: float, r_o: float, r_l: float
):
    span = _TWO_PI / n
    tb = ta + span
    n_ray = max(1, math.ceil((r_o - r_l) / h - 1e-9))
    radii = np.linspace(r_l, r_o, n_ray + 1)
    ray_a = np.stack([radii * math.cos(ta), radii * math.sin(ta)], axis=1)
    ray_b = np.stack([radii * math.cos(tb), radii * math.sin(tb)], axis=1)
    outer = arc(0, 0, r_o, ta, tb, segments_for(r_o, span, preset, h))
    outer[0], outer[-1] = ray_a[-1], ray_b[-1]
    hole = hole_path(body, tb, ta, preset, h)
    hole[0], hole[-1] = ray_b[0], ray_a[0]
    loop = np.concatenate([ray_a, outer[1:], ray_b[::-1][1:], hole[1:-1]])
    idx_a = np.arange(n_ray + 1)
    start_b = n_ray + len(outer) - 1
    idx_b = np.arange(start_b, start_b + n_ray + 1)[::-1]  # by increasing radius
    inside = [c for c in sites if ta < ta + (math.radians(c.angle_deg) - ta) % _TWO_PI < tb]
    pts, tris, region, loops, _ = _triangulate([loop], inside, preset, h, hole=False)
    if _on_rays(pts, ta, tb, r_l) != 2 * (n_ray + 1):
        raise RuntimeError("triangle inserted points on the wedge's rays")
    gid = np.full((n, len(pts)), -1, dtype=np.int64)
    coords, n_next = [], 0
    for k in range(n):
        own = np.ones(len(pts), dtype=bool)
        if k > 0:
            gid[k, idx_a] = gid[k - 1, idx_b]
            own[idx_a] = False
        if k == n - 1:
            gid[k, idx_b] = gid[0, idx_a]
            own[idx_b] = False
        gid[k, own] = np.arange(n_next, n_next + int(own.sum()))
        n_next += int(own.sum())
        t = k * span
        rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
        coords.append(pts[own] @ rot.T)
    all_tris, all_region = [], []
    all_loops: list[NDArray[np.int64]] = [np.empty(0, np.int64)] * len(sites)
    for k in range(n):
        site_of = np.array([site_at(sites, c, math.degrees(k * span)) for c in inside] + [-1], dtype=np.int64)
        all_tris.append(gid[k][tris])
        all_region.append(np.where(region >= 0, site_of[region], -1))
        for j, lp in enumerate(loops):
            all_loops[int(site_of[j])] = gid[k][lp]
    if any(len(lp) == 0 for lp in all_loops):
        raise RuntimeError("a chamber site is in no copy of the wedge")
    return np.concatenate(coords), np.concatenate(all_tris), np.concatenate(all_region), tuple(all_loops)


def _on_rays(pts: Array, ta: float, tb: float, r_l: float) -> int:
    """Points on the two rays (within 1e-12)."""
    count = 0
    for t in (ta, tb):
        d = np.abs(pts[:, 1] * math.cos(t) - pts[:, 0] * math.sin(t))
        along = pts[:, 0] * math.cos(t) + pts[:, 1] * math.sin(t)
        count += int(np.sum((d < 1e-12) & (along >= r_l - 1e-12)))
    return count
