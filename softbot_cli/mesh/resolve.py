"""A `--mesh` argument to a TetMesh: a preset (linear or quadratic) or a mesh file."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

from softbot_cli.errors import UserError
from softbot_cli.mesh.extrude import extrude
from softbot_cli.mesh.io import load_mesh
from softbot_cli.mesh.presets import MeshPreset, get_preset, is_preset
from softbot_cli.mesh.quadratic import elevate
from softbot_cli.mesh.section import section_of
from softbot_cli.mesh.tetmesh import TetMesh
from softbot_cli.robot.geometry import RobotGeometry


def build_mesh(geometry: RobotGeometry, preset: str | MeshPreset = "default") -> TetMesh:
    """Tetrahedral mesh of the robot `geometry` at resolution `preset` (name or MeshPreset).

    Cached in-process; the returned arrays are read-only (copy before modifying)."""
    return _build(geometry, get_preset(preset))


@functools.lru_cache(maxsize=16)
def _build(geometry: RobotGeometry, preset: MeshPreset) -> TetMesh:
    if preset.order == 2:
        linear = dataclasses.replace(preset, order=1)
        return elevate(extrude(geometry, linear), section_of(geometry, linear))
    return extrude(geometry, preset)


def resolve_mesh(modules: int, mesh: str, geometry: RobotGeometry | None = None) -> TetMesh:
    """The mesh for a `--mesh` argument: a preset name or spec (see `get_preset`), or a file that
    meshio reads (a preset name wins over a file of the same name).

    `geometry` defaults to the paper robot with `modules` (1 or 2) modules. UserError for an
    unknown preset, a missing or bad file, or a geometry whose module count differs from `modules`."""
    if geometry is None:
        if modules not in (1, 2):
            raise UserError(f"--modules must be 1 or 2, got {modules}")
        geometry = RobotGeometry(n_modules=modules)
    elif geometry.n_modules != modules:
        raise UserError(f"geometry has {geometry.n_modules} module(s) but {modules} were asked for")
    if is_preset(mesh):
        return build_mesh(geometry, mesh)
    path = Path(mesh)
    if not path.suffix and not path.exists():
        get_preset(mesh)  # raises the 'unknown preset' message
    return load_mesh(path, geometry)
