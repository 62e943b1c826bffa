"""Top view of a design's cross-section (`softbot robot check --plot`): the triangulated section,
each chamber coloured by its actuator and named, passive chambers hatched; one panel per distinct
module layout. matplotlib's Agg canvas (no display needed); the format follows the file suffix."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from softbot_cli.mesh.section import CrossSection
from softbot_cli.robot.geometry import RobotGeometry
from softbot_cli.robot.layout import chamber_name

_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf", "#bcbd22")


def _panels(geom: RobotGeometry, section: CrossSection) -> list[list[int]]:
    """Modules grouped by their chamber sites (modules of one group look the same from the top)."""
    groups: dict[tuple[int, ...], list[int]] = {}
    for m, sites in enumerate(section.module_sites):
        groups.setdefault(sites, []).append(m)
    return list(groups.values())


def _modules_label(modules: list[int]) -> str:
    names = [f"m{m}" for m in modules]
    return ", ".join(names) if len(names) <= 4 else f"{names[0]} … {names[-1]}"


def _label(geom: RobotGeometry, modules: list[int], j: int, names: list[str]) -> str:
    """'m0.c1' and its actuator; for several modules of one layout 'c1' and each module's actuator."""
    acts = [geom.actuator_of_chamber(geom.chamber_index(m, j)) for m in modules]
    fed = "/".join(names[k] if k >= 0 else "passive" for k in acts[:3]) + ("/…" if len(acts) > 3 else "")
    return f"{chamber_name(modules[0], j) if len(modules) == 1 else f'c{j}'}\n{fed}"


def _draw(ax: Any, geom: RobotGeometry, section: CrossSection, modules: list[int], names: list[str]) -> None:
    m = modules[0]
    from matplotlib.collections import PolyCollection
    from matplotlib.patches import Circle, Polygon

    p, t = section.points, section.triangles
    own = set(section.module_sites[m])
    solid = ~np.isin(section.region, list(own))  # the material of this module's section
    ax.add_collection(PolyCollection(list(p[t[solid]]), facecolor="#e4e4e4", edgecolor="#a8a8a8", lw=0.3))
    for s, site in enumerate(section.sites):
        if s not in own:  # another module's chamber: solid in this one
            ax.add_patch(Circle(site.centre, site.inner_diameter / 2, fill=False, ls=":", lw=0.6, color="#808080"))
    for j, s in enumerate(section.module_sites[m]):
        c = geom.chamber_index(m, j)
        k = geom.actuator_of_chamber(c)
        site = geom.chamber(c)
        colour = "#ffffff" if k < 0 else _COLOURS[k % len(_COLOURS)]
        loop = p[section.loops[s]]
        ax.add_patch(Polygon(loop, closed=True, fc=colour, ec="k", lw=0.8, hatch="///" if k < 0 else None))
        ls = "-" if site.fibers else "--"
        ax.add_patch(Circle(site.centre, site.outer_diameter / 2, fill=False, ls=ls, lw=1.0, color="#303030"))
        label = _label(geom, modules, j, names)
        r = math.hypot(*site.centre) + site.outer_diameter / 2 + 2.1
        a = math.radians(site.angle_deg)
        ax.text(r * math.cos(a), r * math.sin(a), label, ha="center", va="center", fontsize=7)
    ax.set_aspect("equal")
    lim = geom.outer_diameter / 2 + 3.6
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")


def plot_section(
    path: Path, geom: RobotGeometry, section: CrossSection, title: str, actuator_names: list[str] | None = None
) -> None:
    """Write the top view of `section` to `path` (PNG, SVG, PDF … by suffix)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    names = actuator_names or [f"actuator {k}" for k in range(geom.n_actuators)]
    panels = _panels(geom, section)
    fig = Figure(figsize=(4.6 * len(panels), 4.9), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, modules in zip(axes, panels):
        _draw(ax, geom, section, modules, names)
        ax.set_title(
            f"modules {_modules_label(modules)}" if len(modules) > 1 else f"module {_modules_label(modules)}",
            fontsize=9,
        )
    fig.suptitle(f"{title}: cross-section from the tip (+z to the viewer)", fontsize=9)
    metadata = {".png": {"Software": None}, ".svg": {"Date": None}}.get(path.suffix.lower())
    fig.savefig(path, dpi=130, metadata=metadata)
