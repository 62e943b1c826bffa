"""A still picture of a logged 3D scene (matplotlib): what Foxglove's 3D panel shows at one step —
the model's and the plant's backbones, the desired path, the measured trail and the tip points —
drawn from the log's scene messages (experiment/scene.py), for documents and headless machines.
The model's beam frames are filled with the backbone's logged colour (its pressures: pairs 0, 1, 2
on red, green, blue) and labelled with the applied pressures, as in Foxglove."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from softbot_cli.errors import UserError
from softbot_cli.experiment.scene import POINT_COLORS, SceneStep, scene_steps
from softbot_cli.logs.mcap import read_log
from softbot_cli.reporting.render import new_figure

LABELS = {"desired": "desired", "simulated": "model (simulated)", "measured": "measured", "truth": "noise-free truth"}


def pick_step(steps: list[SceneStep], step: int | None) -> SceneStep:
    """The scene of control step `step` (None: the last one)."""
    if not steps:
        raise UserError("no 3D scene in this log (/scene/robot)")
    if step is None:
        return steps[-1]
    for s in steps:
        if s.step == step:
            return s
    raise UserError(f"no scene at step {step} (the log has steps {steps[0].step} … {steps[-1].step})")


def draw_scene(scene: SceneStep, title: str = ""):
    """A matplotlib Figure of one step's scene (experiment frame, mm; the robot hangs: z down)."""
    fig = new_figure(6.4, 6.0)
    ax = fig.add_subplot(projection="3d")
    if scene.path is not None:
        path = np.vstack([scene.path, scene.path[:1]]) if scene.path_closed else scene.path
        ax.plot(*path.T, color="tab:red", lw=1.0, label="desired path")
    if len(scene.trail) > 1:
        ax.plot(*scene.trail.T, color="tab:blue", lw=0.8, alpha=0.8, label="measured trail")
    if scene.plant is not None:
        ax.plot(*scene.plant.T, color="0.45", lw=3.0, alpha=0.7, label="plant backbone")
    if scene.model is not None:
        ax.plot(*scene.model.T, "-", color="tab:green", lw=1.2, label="model backbone (beam frames)")
        rgba = (
            scene.model_colors
            if scene.model_colors is not None
            else np.tile((0.17, 0.63, 0.17, 1.0), (len(scene.model), 1))
        )
        ax.scatter(*scene.model.T, s=14, color=rgba[:, :3], edgecolors="tab:green", depthshade=False)
        for pos, label in scene.labels:
            ax.text(*pos, label, fontsize=7, color="0.15")
    for name, pts in scene.points.items():
        rgb = POINT_COLORS.get(name, (0.0, 0.0, 0.0, 1.0))[:3]
        style = {"facecolors": "none", "edgecolors": "0.2", "s": 60} if name == "truth" else {"color": [rgb], "s": 30}
        ax.scatter(*pts.T, depthshade=False, label=LABELS.get(name, name), **style)
    _frame(ax, scene)
    ax.legend(loc="upper left", fontsize=7, frameon=False)
    ax.set_title(title or f"step {scene.step}, t = {scene.t:.1f} s", fontsize=9)
    return fig


def _frame(ax, scene: SceneStep) -> None:  # noqa: ANN001
    """Equal axes around everything drawn, z pointing down (gravity, docs/design.md §3)."""
    parts = [p for p in (scene.model, scene.plant, scene.path, scene.trail, *scene.points.values()) if p is not None]
    pts = np.vstack([p for p in parts if len(p)] + [np.zeros((1, 3))])
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    half = 0.5 * float(np.max(pts.max(axis=0) - pts.min(axis=0))) + 2.0
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] + half, centre[2] - half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.view_init(elev=18, azim=-55)


def render_scene(log_path: str | Path, out: str | Path, step: int | None = None, dpi: int = 120) -> Path:
    """Draw the scene of `step` (default: the last) of a log into the PNG `out`."""
    log = read_log(log_path)
    scene = pick_step(scene_steps(log), step)
    title = f"{log.experiment} {log.loop} loop, {log.plant} plant: step {scene.step}, t = {scene.t:.1f} s"
    fig = draw_scene(scene, title)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return out
