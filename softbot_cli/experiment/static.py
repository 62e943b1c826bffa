"""One static solve (`softbot simulate`): a model from its setup, loaded in steps to the given
pressures, and what the solve reports (tip, middle, iterations, det F, optional VTU export)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softbot_cli.calibration.setup import ModelSetup
from softbot_cli.mesh.io import export_vtu
from softbot_cli.mesh.resolve import resolve_mesh
from softbot_cli.models.base import solve_ramped
from softbot_cli.outputs import atomic_path
from softbot_cli.robot.geometry import RobotGeometry


def solve_static(
    setup: ModelSetup,
    pressures_kpa: NDArray[np.float64],
    solver: str = "auto",
    export: Path | None = None,
    progress: Callable[[str], None] | None = None,
    force: bool = False,
) -> dict[str, Any]:
    """Solve `setup`'s model at `pressures_kpa` from rest; the result as plain data."""
    n = setup.n_modules
    # the mesh gets a layer plane at every beam frame (so the reduced model's J has full rank)
    geometry = setup.geometry or RobotGeometry(n_modules=n)
    if setup.frame_spacing is not None:
        geometry = replace(geometry, frame_spacing=setup.frame_spacing)
    mesh = resolve_mesh(n, setup.mesh, geometry)
    model = setup.build(mesh, solver=solver)
    res = solve_ramped(model, pressures_kpa, progress=progress)
    J = model.system.jacobians(res.x)
    out: dict[str, Any] = {
        "model": setup.kind,
        "modules": n,
        "material": setup.mechanics.material,
        "young_kpa": setup.mechanics.young_kpa,
        "young_source": setup.young_source,
        "pressure_kpa": np.asarray(pressures_kpa, float).tolist(),
        "gravity": setup.mechanics.gravity,
        "mesh": setup.mesh,
        "nodes": mesh.n_nodes,
        "tetrahedra": len(mesh.tets),
        "tip": res.tip.tolist(),
        "tip_displacement_mm": float(np.linalg.norm(res.tip - [0, 0, mesh.geometry.tip_z])),
        "iterations": res.iterations,
        "residual": res.residual,
        "tolerance": res.tolerance,
        "seconds": res.seconds,
        "min_det_F": float(J.min()),
        "inverted_points": int(np.sum(J <= 0)),
    }
    if res.middle is not None:
        out["middle"] = res.middle.tolist()
    if setup.kind == "reduced":
        out["frames"] = len(model.frame_z)
        out["kinematics"] = setup.kinematics
    else:
        out["linear_solver"] = model.solver
    if export is not None:  # written under a temporary name, renamed into place
        with atomic_path(export, force=force) as tmp:
            export_vtu(mesh, tmp, displacement=res.x - mesh.nodes)
        out["export"] = str(export)
    return out
