"""`softbot robot check`: a robot description checked, meshed and described (docs/robots.md).

The design is read and checked first (robot/description.py: every broken rule is one UserError
naming the key), then meshed; the result lists the modules, chambers, actuators, passive chambers,
trackers, material and the mesh's size, and says which parts of the pipeline accept the design.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from softbot_cli.fem.elements import rest_data
from softbot_cli.mesh.presets import get_preset, is_preset
from softbot_cli.mesh.resolve import resolve_mesh
from softbot_cli.mesh.section import build_section
from softbot_cli.mesh.tetmesh import TetMesh, tet_quality
from softbot_cli.outputs import atomic_path, check_output_file
from softbot_cli.robot.description import Design, load_design

#: the most board channels a hardware rig has (the pressure board's firmware)
BOARD_CHANNELS = 8


def check_design(source: str, mesh: str = "coarse", plot: Path | None = None, force: bool = False) -> dict[str, Any]:
    """Check the design `source` (file or shipped stem), mesh it on `mesh`, optionally plot its
    cross-section to `plot`; the numbers `robot check` prints."""
    if plot is not None:  # before anything is built: a bad path fails at once
        check_output_file(plot, "--plot", force=force)
    design = load_design(source)
    geom = design.geometry
    t0 = time.perf_counter()
    tm = resolve_mesh(geom.n_modules, mesh, geom)
    seconds = time.perf_counter() - t0
    out = describe(design)
    out["mesh"] = _mesh_summary(tm, mesh, seconds)
    out["plot"] = None
    if plot is not None:
        from softbot_cli.mesh.sectionplot import plot_section

        preset = dataclasses.replace(get_preset(mesh if is_preset(mesh) else "coarse"), order=1)
        with atomic_path(plot, force=force) as tmp:
            plot_section(tmp, geom, build_section(geom, preset), design.name, design.actuator_names())
        out["plot"] = str(plot)
    return out


def describe(design: Design) -> dict[str, Any]:
    """The design as plain data (mm, degrees, kPa)."""
    g = design.geometry
    names = design.actuator_names()
    modules = []
    for m, lay in enumerate(g.module_layouts):
        chambers = []
        for j, c in enumerate(lay.chambers):
            k = g.actuator_of_chamber(g.chamber_index(m, j))
            chambers.append(
                {
                    "name": g.chamber_name(g.chamber_index(m, j)),
                    "index": g.chamber_index(m, j),
                    "angle_deg": c.angle_deg,
                    "circle_radius_mm": c.circle_diameter / 2,
                    "inner_diameter_mm": c.inner_diameter,
                    "outer_diameter_mm": c.outer_diameter,
                    "fibers": c.fibers,
                    "actuator": names[k] if k >= 0 else None,
                }
            )
        z0, z1 = g.module_z_range(m)
        frames = g.frame_z()
        modules.append(
            {
                "index": m,
                "z_mm": [z0, z1],
                "chamber_z_mm": list(g.chamber_z_range(m)),
                "frame_spacing_mm": g.module_frame_spacing(m),
                "frames": int(np.sum((frames > max(z0, 0.0) + 1e-9) & (frames <= z1 + 1e-9))),
                "chambers": chambers,
            }
        )
    actuators = [
        {
            "index": k,
            "name": names[k],
            "chambers": [g.chamber_name(c) for c in g.actuator_chambers(k)],
            "bend_direction_deg": _finite(g.actuator_bend_direction_deg(k)),
        }
        for k in range(g.n_actuators)
    ]
    paper = design.paper_modules
    return {
        "design": design.name,
        "file": str(design.path),
        "notes": design.spec.notes,
        "paper_robot": paper,
        "modules": modules,
        "actuators": actuators,
        "passive": [g.chamber_name(c) for c in g.passive_chambers],
        "trackers": [{"name": t.name, "z_mm": t.z} for t in g.tracker_points],
        "material": dataclasses.asdict(design.spec.material),
        "fibers": dataclasses.asdict(design.spec.fibers),
        "tip_z_mm": g.tip_z,
        "pipeline": pipeline(design),
    }


def pipeline(design: Design) -> dict[str, bool]:
    """Which parts of softbot run on `design` (docs/robots.md §5)."""
    g = design.geometry
    return {
        "full FEM": True,
        "reduced model and calibration": True,
        # every design has a protocol (exp1/exp2: one module; exp3: two or more, with the design's
        # own heights) and rig efficiencies (the rig's list repeats for more actuators)
        "control on the simulated plants (softbot run)": True,
        "sweeps and bench": True,
        # a rig file's `channels` map its actuators to the board's channels
        "hardware rig": g.n_modules in (1, 2) and g.n_actuators <= BOARD_CHANNELS,
    }


def _finite(x: float) -> float | None:
    return None if x != x else x


def _mesh_summary(tm: TetMesh, mesh: str, seconds: float) -> dict[str, Any]:
    quality = tet_quality(tm.nodes, tm.tets[:, :4])
    return {
        "spec": mesh,
        "order": tm.order,
        "nodes": tm.n_nodes,
        "tetrahedra": len(tm.tets),
        "cavities": len(tm.cavities),
        "fibers": len(tm.fibers),
        "fixed_nodes": len(tm.fixed),
        "frames": len(tm.geometry.frame_z()),
        "volume_mm3": float(np.sum(rest_data(tm.nodes, tm.tets).volume)),
        "quality_min": float(quality.min()),
        "tracker_nodes": {t.name: len(tm.tracker_nodes(t.name)) for t in tm.geometry.tracker_points},
        "seconds": seconds,
    }
