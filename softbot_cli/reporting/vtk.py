"""`softbot export-vtk`: a run log's 3D scene as a ParaView time series (one .vtu per control step
and one .pvd that lists them with their run times).

Each step's .vtu (written with meshio) holds, in the experiment frame (mm): the controller model's
backbone and, for simulated plants, the plant's as polylines ("line" cells), and the tip points
as "vertex" cells; the cell data ``part`` says which is which (`PARTS`). Open the .pvd in
ParaView and colour by ``part``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from numpy.typing import NDArray

from softbot_cli.errors import UserError
from softbot_cli.experiment.scene import SceneStep, scene_steps
from softbot_cli.logs.mcap import read_log
from softbot_cli.outputs import check_output_folder

PARTS = {"model": 0, "plant": 1, "desired": 2, "measured": 3, "simulated": 4, "truth": 5}


@dataclass
class VtkExport:
    pvd: Path  # the time series; one .vtu per step beside it
    steps: int
    warnings: list[str] = field(default_factory=list)  # e.g. a log cut short: exported up to there


def step_mesh(scene: SceneStep):
    """The meshio.Mesh of one step: polylines of the backbones, vertices of the points."""
    import meshio

    points: list[NDArray[np.float64]] = []
    cells: list[tuple[str, NDArray[np.int64]]] = []
    part: list[NDArray[np.int64]] = []
    n = 0
    for name, line in (("model", scene.model), ("plant", scene.plant)):
        if line is None or len(line) < 2:
            continue
        idx = n + np.arange(len(line))
        points.append(line)
        cells.append(("line", np.column_stack([idx[:-1], idx[1:]])))
        part.append(np.full(len(line) - 1, PARTS[name]))
        n += len(line)
    for name, pts in scene.points.items():
        if name not in PARTS or not len(pts):
            continue
        points.append(pts)
        cells.append(("vertex", (n + np.arange(len(pts)))[:, None]))
        part.append(np.full(len(pts), PARTS[name]))
        n += len(pts)
    if not cells:
        raise UserError(f"step {scene.step} has no backbone or point to export")
    return meshio.Mesh(np.concatenate(points), cells, cell_data={"part": part})


def _pvd(entries: list[tuple[float, str]]) -> str:
    rows = "\n".join(f'    <DataSet timestep="{t!r}" group="" part="0" file={quoteattr(name)}/>' for t, name in entries)
    return (
        '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
        f"  <Collection>\n{rows}\n  </Collection>\n</VTKFile>\n"
    )


def export_vtk(log_path: str | Path, out_dir: str | Path, force: bool = False) -> VtkExport:
    """Write ``out_dir/<log stem>_<step>.vtu`` for every control step and ``out_dir/<log stem>.pvd``.
    The output folder is checked before the log is read; a log cut short (no MCAP footer) is
    exported up to its last step, with a warning in the result."""
    import meshio

    out = check_output_folder(Path(out_dir), "--out")
    stem = Path(log_path).stem
    pvd = out / f"{stem}.pvd"
    if pvd.exists() and not force:
        raise UserError(f"{pvd}: exists (use --force to overwrite)")
    log = read_log(log_path)
    steps = scene_steps(log)
    if not steps:
        raise UserError(f"{log_path}: no 3D scene in this log (/scene/robot); it was written before softbot logged one")
    warnings = []
    if log.truncated:
        warnings.append(
            f"{Path(log_path).name}: cut short at t = {log.last_time:.2f} s (step {steps[-1].step}); exported up to there"
        )
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    for scene in steps:
        name = f"{stem}_{scene.step:06d}.vtu"
        meshio.write(out / name, step_mesh(scene), file_format="vtu")
        entries.append((scene.t, name))
    pvd.write_text(_pvd(entries))
    return VtkExport(pvd, len(entries), warnings)
