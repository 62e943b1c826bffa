"""What `softbot build` reports of a mesh: counts, volume, element quality, generation time."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from softbot_cli.fem.elements import rest_data
from softbot_cli.mesh.io import export_vtu
from softbot_cli.mesh.presets import get_preset, is_preset
from softbot_cli.mesh.resolve import resolve_mesh
from softbot_cli.mesh.tetmesh import tet_quality
from softbot_cli.outputs import atomic_path, check_output_file
from softbot_cli.robot.geometry import RobotGeometry


def build_summary(
    modules: int, mesh: str, export: Path | None, force: bool = False, geometry: RobotGeometry | None = None
) -> dict[str, Any]:
    """Build (or load) the mesh of `geometry` (None: the paper's robot of `modules` modules),
    optionally export it, and collect the numbers `build` prints."""
    if export is not None:  # before the mesh is built: a bad path fails at once
        check_output_file(export, "--export", force=force, create_folders=False)
    t0 = time.perf_counter()
    tm = resolve_mesh(modules, mesh, geometry)
    seconds = time.perf_counter() - t0
    quality = tet_quality(tm.nodes, tm.tets[:, :4])  # of the corner tets
    result: dict[str, Any] = {
        "modules": modules,
        "mesh": mesh,
        "source": "preset" if is_preset(mesh) else "file",
        "preset": dataclasses.asdict(get_preset(mesh)) if is_preset(mesh) else None,
        "nodes": tm.n_nodes,
        "tetrahedra": len(tm.tets),
        "cavities": len(tm.cavities),
        "pairs": len({c.pair for c in tm.cavities}),
        "frames": len(tm.geometry.frame_z()),
        "fibers": len(tm.fibers),
        "fixed_nodes": len(tm.fixed),
        "order": tm.order,
        "volume_mm3": float(np.sum(rest_data(tm.nodes, tm.tets).volume)),
        "quality_min": float(quality.min()),
        "quality_max": float(quality.max()),
        "seconds": seconds,
        "export": None,
    }
    if export is not None:
        with atomic_path(export, force=force) as tmp:
            export_vtu(tm, tmp)
        result["export"] = str(export)
    return result
