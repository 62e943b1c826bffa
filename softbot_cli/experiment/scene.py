"""The 3D scene of a run, in Foxglove's well-known message types: what each control step shows.

Frames (`/tf`, foxglove.FrameTransforms, every step so that a viewer that joins late or seeks finds
them), rooted in the experiment frame (origin on the axis at the clamp's top face, +z from base to
tip; docs/design.md §3):

- ``robot_base``: the mounting the controller's model assumes — identity: the nominal model is
  built in the experiment frame. The model's backbone is drawn in it.
- ``plant_base`` (simulated plants): the rig's real mounting, its tilt (docs/design.md §13), the
  difference the controller does not know.
- ``tracker`` (hardware plants): the tracker's pose, from the rig file's registration.

Topics (all in mm; colours follow the report's figures: desired red, model green, measured blue):

- ``/backbone/model`` (foxglove.PosesInFrame): one pose per beam frame of the controller's model.
- ``/scene/robot`` (SceneUpdate): entity ``model`` — the model's backbone as a line whose colour
  shows the applied pressures of its module (red, green, blue brighten with pairs 0, 1, 2; the
  second module with pairs 3, 4, 5) and a label per module in kPa; entity ``plant`` — simulated
  plants: the plant's deformed axis (`Measurement.backbone`).
- ``/scene/points`` (SceneUpdate): entities ``desired``, ``simulated``, ``measured``, ``truth`` —
  a sphere at the tip and a smaller one at each other tracker (the middle of two modules, the
  junctions of three), in the robot's order.
- ``/scene/path`` (SceneUpdate): entity ``desired_path`` — the current trajectory's lap (a closed
  line when the path closes, else an open one: a path run once, a helix's lap at its height) or
  Exp 1's point table, written when a lap starts only.
- ``/scene/trail`` (SceneUpdate): entity ``measured_trail`` — the last `TRAIL_POINTS` measured tips.

Every entity carries metadata ``step`` (the control step), which `scene_at` reads back.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softbot_cli.experiment.protocol import Exp1Config, ExperimentFile
from softbot_cli.experiment.steplog import StepRecord
from softbot_cli.logs import foxglove as fg
from softbot_cli.logs.mcap import RunLog
from softbot_cli.models.reduced.rotations import exp_so3, rotation_to_quaternion

Vec = NDArray[np.float64]
ROOT = "experiment"
TRAIL_POINTS = 100  # one Exp 2 lap

RED = (0.95, 0.25, 0.2, 1.0)
GREEN = (0.25, 0.8, 0.3, 1.0)
BLUE = (0.2, 0.5, 1.0, 1.0)
WHITE = (0.9, 0.9, 0.85, 1.0)
GREY = (0.6, 0.6, 0.6, 0.9)
POINT_COLORS = {"desired": RED, "simulated": GREEN, "measured": BLUE, "truth": WHITE}
TIP_MM, MIDDLE_MM = 2.0, 1.4  # sphere diameters


@dataclass(frozen=True)
class Mount:
    """Frame `child`'s pose in the experiment frame: p_exp = R p_child + t."""

    child: str
    R: Vec
    t: Vec


def mounts(plant: dict[str, Any]) -> list[Mount]:
    """The frames of a run, from its plant's description (the log's /meta plant)."""
    out = [Mount("robot_base", np.eye(3), np.zeros(3))]
    if "tilt_deg" in plant and "tilt_axis" in plant:
        axis = np.asarray(plant["tilt_axis"], float)
        out.append(
            Mount(
                "plant_base", exp_so3(np.deg2rad(float(plant["tilt_deg"])) * axis / np.linalg.norm(axis)), np.zeros(3)
            )
        )
    rig = plant.get("rig")
    registration = rig.get("registration") if isinstance(rig, dict) else None
    if registration is not None:
        m = np.asarray(registration, float)
        out.append(Mount("tracker", m[:3, :3], m[:3, 3]))
    return out


Paths = Callable[[str, int], tuple[Vec, bool] | None]


def desired_paths(exp: ExperimentFile) -> Paths:
    """(trajectory name, lap) -> (that lap's points, closed) — Exp 1: the point table, open."""
    proto = exp.protocol
    if isinstance(proto, Exp1Config):
        table = np.asarray(proto.points, float)

        def points(name: str, lap: int = 0) -> tuple[Vec, bool] | None:
            return table, False

        return points
    names = {s.name for s in proto.trajectories}

    def path(name: str, lap: int = 0) -> tuple[Vec, bool] | None:
        if name not in names:
            return None
        samples = proto.samples(name)
        return samples.lap(max(lap, 0)), samples.closed

    return path


def _per_module(n_actuators: int, n_modules: int) -> int:
    """Actuators per module of the colours and labels: an equal share, else all on one module."""
    return n_actuators // n_modules if n_modules > 0 and n_actuators % n_modules == 0 else max(n_actuators, 1)


def _module_colors(kpa: Vec, p_max: float, n_modules: int | None = None) -> list[fg.Color]:
    """One colour per module: its actuators' pressures on the red, green and blue channels (the
    paper's three pairs one each; actuator j of a module on channel j mod 3, averaged)."""
    p = np.clip(np.asarray(kpa, float) / p_max, 0.0, 1.0)
    k = _per_module(len(p), n_modules if n_modules is not None else max(len(p) // 3, 1))
    rows = p.reshape(-1, k)
    rgb = [[float(row[c::3].mean()) if len(row[c::3]) else 0.0 for c in range(3)] for row in rows]
    return [(0.3 + 0.7 * r, 0.3 + 0.7 * g, 0.3 + 0.7 * b, 1.0) for r, g, b in rgb]


class Scene:
    """Turns each StepRecord into the scene's messages (topic, Foxglove schema name, message)."""

    topics = {
        "/tf": "foxglove.FrameTransforms",
        "/backbone/model": "foxglove.PosesInFrame",
        "/scene/robot": "foxglove.SceneUpdate",
        "/scene/points": "foxglove.SceneUpdate",
        "/scene/path": "foxglove.SceneUpdate",
        "/scene/trail": "foxglove.SceneUpdate",
    }

    def __init__(
        self,
        plant: dict[str, Any],
        paths: Paths,
        frame_module: NDArray[np.int64] | None = None,
        p_max_kpa: float = 250.0,
        trail_points: int = TRAIL_POINTS,
    ):
        self.mounts = [(m, rotation_to_quaternion(m.R)) for m in mounts(plant)]
        self.paths = paths
        self.frame_module = None if frame_module is None else np.asarray(frame_module, int)
        self.p_max = float(p_max_kpa)
        self.trail: deque[dict[str, float]] = deque(maxlen=trail_points)
        self._lap: tuple[str, int] | None = None

    @classmethod
    def for_run(cls, exp: ExperimentFile, plant: dict[str, Any], model: Any) -> Scene:
        """The scene of a run of `exp` on a plant described by `plant` with the controller `model`."""
        return cls(plant, desired_paths(exp), frame_modules(model), exp.controller.qp.p_max_kpa)

    def messages(self, rec: StepRecord) -> Iterator[tuple[str, str, dict[str, Any]]]:
        t, meta = rec.t, {"step": str(rec.step)}
        tfs = (fg.frame_transform(t, ROOT, m.child, m.t, q) for m, q in self.mounts)
        yield "/tf", "foxglove.FrameTransforms", fg.frame_transforms(tfs)
        if rec.model_backbone is not None and rec.model_rotations is not None:
            q = rotation_to_quaternion(rec.model_rotations)
            yield "/backbone/model", "foxglove.PosesInFrame", fg.poses_in_frame(t, "robot_base", rec.model_backbone, q)
        yield "/scene/robot", "foxglove.SceneUpdate", fg.scene_update(self._robot(rec, meta))
        yield "/scene/points", "foxglove.SceneUpdate", fg.scene_update(self._points(rec, meta))
        path = self._new_lap(rec, meta)
        if path is not None:
            yield "/scene/path", "foxglove.SceneUpdate", fg.scene_update([path])
        yield "/scene/trail", "foxglove.SceneUpdate", fg.scene_update([self._trail(rec, meta)])

    def _new_lap(self, rec: StepRecord, meta: dict[str, str]) -> dict[str, Any] | None:
        """The desired path's entity on the first step of a lap (a new trajectory also clears the trail)."""
        key = (rec.target.trajectory, rec.target.lap)
        if key == self._lap:
            return None
        if self._lap is not None and key[0] != self._lap[0]:
            self.trail.clear()
        self._lap = key
        path = self.paths(key[0], key[1])
        if path is None:
            return None
        pts, closed = path
        line = fg.line(pts, RED, 0.4, fg.LINE_LOOP if closed else fg.LINE_STRIP)
        return fg.entity(rec.t, ROOT, "desired_path", {**meta, "trajectory": key[0], "lap": str(key[1])}, lines=[line])

    def _trail(self, rec: StepRecord, meta: dict[str, str]) -> dict[str, Any]:
        """The last `trail_points` measured tips (kept as built, so a step costs one new point)."""
        if rec.measured is not None and np.all(np.isfinite(rec.measured)):
            self.trail.append(fg.vec(rec.measured))
        line = {**fg.line(np.zeros((0, 3)), BLUE, 0.4), "points": list(self.trail)}
        return fg.entity(rec.t, ROOT, "measured_trail", meta, lines=[line])

    def _robot(self, rec: StepRecord, meta: dict[str, str]) -> list[dict[str, Any]]:
        """The model's backbone coloured and labelled by its modules' pressures; the plant's axis."""
        out = []
        if rec.model_backbone is not None:
            pts = np.asarray(rec.model_backbone, float)
            n_modules = None if self.frame_module is None else int(np.max(self.frame_module, initial=0)) + 1
            colors = _module_colors(rec.applied_kpa, self.p_max, n_modules)
            k = _per_module(len(rec.applied_kpa), len(colors))
            module = self.frame_module
            if module is None or len(module) != len(pts):
                module = np.zeros(len(pts), int)
            module = np.minimum(module, len(colors) - 1)
            texts = []
            for m, c in enumerate(colors):
                top = pts[np.flatnonzero(module == m)[-1]] if np.any(module == m) else pts[-1]
                kpa = " / ".join(f"{p:.0f}" for p in rec.applied_kpa[k * m : k * m + k])
                texts.append(fg.text(top + (8.0, 0.0, 0.0), f"M{m + 1}: {kpa} kPa", c))
            if len(colors) == 1:  # one module: one colour for the whole line
                line = fg.line(pts, colors[0], 1.5)
            else:
                line = fg.line(pts, GREEN, 1.5, colors=[colors[m] for m in module])
            out.append(fg.entity(rec.t, "robot_base", "model", meta, lines=[line], texts=texts))
        if rec.plant_backbone is not None:
            out.append(fg.entity(rec.t, ROOT, "plant", meta, lines=[fg.line(rec.plant_backbone, GREY, 0.8)]))
        return out

    def _points(self, rec: StepRecord, meta: dict[str, str]) -> list[dict[str, Any]]:
        kinds: dict[str, tuple[Vec | None, dict[str, Vec]]] = {
            "desired": (rec.target.desired, {}),
            "simulated": (rec.simulated, rec.simulated_trackers),
            "measured": (rec.measured, rec.measured_trackers),
            "truth": (rec.truth, rec.truth_trackers),
        }
        out = []
        for name, (tip, trackers) in kinds.items():
            spheres = [
                fg.sphere(p, d, POINT_COLORS[name])
                for p, d in ((tip, TIP_MM), *((q, MIDDLE_MM) for q in trackers.values()))
                if p is not None and np.all(np.isfinite(p))
            ]
            if spheres:
                out.append(fg.entity(rec.t, ROOT, name, meta, spheres=spheres))
        return out


def frame_modules(model: Any) -> NDArray[np.int64] | None:
    """Module index (0, 1) of each beam frame of a reduced `model` (None for other models)."""
    frame_z = getattr(model, "frame_z", None)
    geometry = getattr(getattr(model, "mesh", None), "geometry", None)
    if frame_z is None or geometry is None:
        return None
    tops = [geometry.module_z_range(m)[1] for m in range(geometry.n_modules)]
    return np.searchsorted(np.asarray(tops) + 1e-9, np.asarray(frame_z, float))


# --- reading the scene back from a log ------------------------------------------------------------


@dataclass
class SceneStep:
    """The scene of one control step read from a log: backbones (n, 3), points by kind (the tip's
    row, then one per other tracker), the desired path in force and the trail, all in the experiment frame."""

    step: int
    t: float
    model: Vec | None
    plant: Vec | None
    points: dict[str, Vec]
    path: Vec | None
    path_closed: bool
    trail: Vec
    model_colors: Vec | None = None  # (n, 4) the backbone's colour at each vertex (the pressures)
    labels: list[tuple[Vec, str]] = field(default_factory=list)  # the model's pressure labels


def _entities(log: RunLog, topic: str) -> dict[int, dict[str, dict[str, Any]]]:
    """step -> entity id -> entity, for a SceneUpdate topic."""
    out: dict[int, dict[str, dict[str, Any]]] = {}
    for msg in log.messages.get(topic, []):
        for ent in msg.get("entities", []):
            meta = {kv["key"]: kv["value"] for kv in ent.get("metadata", [])}
            if "step" in meta:
                out.setdefault(int(meta["step"]), {})[ent["id"]] = ent
    return out


def _points(prim: dict[str, Any]) -> Vec:
    return np.array([[p["x"], p["y"], p["z"]] for p in prim["points"]], float).reshape(-1, 3)


def _line(ent: dict[str, Any] | None) -> Vec | None:
    return _points(ent["lines"][0]) if ent and ent.get("lines") else None


def _colors(ent: dict[str, Any] | None) -> Vec | None:
    """(n, 4) vertex colours of an entity's first line (its one colour repeated when it has no list)."""
    if not ent or not ent.get("lines"):
        return None
    line = ent["lines"][0]
    cs = line["colors"] or [line["color"]] * len(line["points"])
    return np.array([[c[k] for k in "rgba"] for c in cs], float).reshape(-1, 4)


def _labels(ent: dict[str, Any] | None) -> list[tuple[Vec, str]]:
    texts = ent.get("texts", []) if ent else []
    return [(np.array([tx["pose"]["position"][a] for a in "xyz"], float), tx["text"]) for tx in texts]


def scene_steps(log: RunLog) -> list[SceneStep]:
    """Every control step's scene, in step order (steps without a /scene/robot message are left out)."""
    robot, points = _entities(log, "/scene/robot"), _entities(log, "/scene/points")
    trail, paths = _entities(log, "/scene/trail"), _entities(log, "/scene/path")
    out, path, closed = [], None, False
    for step in sorted(set(robot) | set(paths)):
        if step in paths:
            ent = paths[step]["desired_path"]
            path, closed = _line(ent), ent["lines"][0]["type"] == fg.LINE_LOOP
        if step not in robot:
            continue
        pts = {
            name: np.array([[s["pose"]["position"][a] for a in "xyz"] for s in ent["spheres"]], float)
            for name, ent in points.get(step, {}).items()
        }
        tr = _line(trail.get(step, {}).get("measured_trail"))
        stamp = next(iter(robot[step].values()))["timestamp"]
        out.append(
            SceneStep(
                step,
                stamp["sec"] + 1e-9 * stamp["nsec"],
                _line(robot[step].get("model")),
                _line(robot[step].get("plant")),
                pts,
                path,
                closed,
                tr if tr is not None else np.zeros((0, 3)),
                _colors(robot[step].get("model")),
                _labels(robot[step].get("model")),
            )
        )
    return out
