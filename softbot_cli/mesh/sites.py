"""The chamber sites of the one cross-section every module's layers are cut from.

All modules share one triangulated section (so the layers conform at the junctions). A site is a
distinct chamber position and size in it: chambers of different modules at the same place share a
site; a module's layers are hollow over the sites of its own chambers only (the others are solid
there). `symmetry_order` is the largest n for which a rotation by 360°/n maps the section onto
itself; the mesher triangulates 1/n of it and rotates the copies (exact symmetry).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from softbot_cli.robot.geometry import RobotGeometry
from softbot_cli.robot.layout import Body, Chamber

MAX_SYMMETRY = 12
_TOL = 1e-9


@dataclass(frozen=True)
class Sites:
    chambers: tuple[Chamber, ...]  # one per site, in the order of first use (module 0's first)
    of_module: tuple[tuple[int, ...], ...]  # the site of each module's chambers, in chamber order


def chamber_sites(geom: RobotGeometry) -> Sites:
    sites: list[Chamber] = []
    of_module = []
    for lay in geom.module_layouts:
        idx = []
        for c in lay.chambers:
            s = next((i for i, x in enumerate(sites) if x.same_place(c)), None)
            if s is None:
                s = len(sites)
                sites.append(c)
            idx.append(s)
        of_module.append(tuple(idx))
    return Sites(tuple(sites), tuple(of_module))


def site_centres(chambers: tuple[Chamber, ...]) -> np.ndarray:
    """(S, 2) x-y centres of `chambers`, computed as robot.geometry.chamber_centres does."""
    r = np.array([c.circle_diameter / 2 for c in chambers])
    a = np.deg2rad(np.array([c.angle_deg for c in chambers]))
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1).reshape(-1, 2)


def _angle_close(a: float, b: float) -> bool:
    return abs((a - b + 180.0) % 360.0 - 180.0) < _TOL


def paper_order(body: Body, sites: Sites) -> list[int] | None:
    """The site at 30° + 60°·k for k = 0 … 5 when the section is the paper's kind (six equal
    chambers at 30°, 90°, …, 330° and slots at 60°, 180°, 300°), else None."""
    cs = sites.chambers
    if len(cs) != 6 or len(body.slot_angles_deg) != 3:
        return None
    first = cs[0]
    if any(
        (c.circle_diameter, c.inner_diameter, c.outer_diameter)
        != (first.circle_diameter, first.inner_diameter, first.outer_diameter)
        for c in cs
    ):
        return None
    order = []
    for k in range(6):
        hits = [i for i, c in enumerate(cs) if _angle_close(c.angle_deg, 30.0 + 60.0 * k)]
        if len(hits) != 1:
            return None
        order.append(hits[0])
    slots = sorted(a % 360.0 for a in body.slot_angles_deg)
    if any(abs(a - b) > _TOL for a, b in zip(slots, (60.0, 180.0, 300.0))):
        return None
    return order


def rotate(xy: tuple[float, float], deg: float) -> tuple[float, float]:
    t = math.radians(deg)
    return xy[0] * math.cos(t) - xy[1] * math.sin(t), xy[0] * math.sin(t) + xy[1] * math.cos(t)


def site_at(sites: tuple[Chamber, ...], c: Chamber, deg: float) -> int | None:
    """The site that chamber `c` rotated by `deg` lands on (None when there is none)."""
    x, y = rotate(c.centre, deg)
    for i, s in enumerate(sites):
        sx, sy = s.centre
        if (
            math.hypot(sx - x, sy - y) < _TOL
            and abs(s.inner_diameter - c.inner_diameter) < 1e-12
            and abs(s.outer_diameter - c.outer_diameter) < 1e-12
        ):
            return i
    return None


def symmetry_order(body: Body, sites: tuple[Chamber, ...]) -> int:
    """Largest n ≤ MAX_SYMMETRY such that rotating by 360°/n maps every site and slot onto one."""
    for n in range(MAX_SYMMETRY, 1, -1):
        d = 360.0 / n
        if all(site_at(sites, c, d) is not None for c in sites) and all(
            any(_angle_close(a + d, b) for b in body.slot_angles_deg) for a in body.slot_angles_deg
        ):
            return n
    return 1
