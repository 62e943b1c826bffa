"""Foxglove's well-known message types, JSON-encoded: the official schemas and message builders.

The schemas (`foxglove.FrameTransforms`, `foxglove.PosesInFrame`, `foxglove.SceneUpdate`) are
Foxglove's own JSON schemas, shipped unchanged in `foxglove_schemas/` (where they come from: its
README). The builders below make JSON-ready dicts (Python floats, ints, strings; no NaN) with every field
those schemas require, so each message validates as it is; they know nothing of softbot (experiment/scene.py decides what a step
shows). Scene units are the log's: mm (Foxglove's 3D panel reads them as its length unit).
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

SCHEMA_DIR = Path(__file__).with_name("foxglove_schemas")
SCHEMA_NAMES = ("foxglove.FrameTransforms", "foxglove.PosesInFrame", "foxglove.SceneUpdate")

LINE_STRIP, LINE_LOOP, LINE_LIST = 0, 1, 2

Msg = dict[str, Any]
Color = tuple[float, float, float, float]
Point = Sequence[float] | NDArray[np.float64]  # one point (3,) or quaternion (4,)


@functools.cache
def schema(name: str) -> dict[str, Any]:
    """The official JSON schema of `name` (e.g. "foxglove.SceneUpdate"), as shipped."""
    if name not in SCHEMA_NAMES:
        raise KeyError(f"no shipped Foxglove schema {name!r} (shipped: {', '.join(SCHEMA_NAMES)})")
    loaded: dict[str, Any] = json.loads((SCHEMA_DIR / f"{name.split('.', 1)[1]}.json").read_text())
    return loaded


def stamp(t: float) -> Msg:
    """Run time t (s) as a Foxglove time {sec, nsec}."""
    ns = max(0, round(float(t) * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


MM_DIGITS, UNIT_DIGITS = 3, 6  # positions rounded to 1 µm, quaternions to 1e-6: short messages


def _rows(a: ArrayLike, width: int, digits: int) -> list[list[float]]:
    """Rows of `a` as Python floats, rounded (non-finite values become 0: JSON has no NaN)."""
    arr = np.asarray(a, float).reshape(-1, width)
    rounded: list[list[float]] = np.round(np.where(np.isfinite(arr), arr, 0.0), digits).tolist()
    return rounded


def _f(v: float, digits: int) -> float:
    f = round(float(v), digits)
    return f if math.isfinite(f) else 0.0


def points(P: ArrayLike) -> list[Msg]:
    """Vector3 / Point3 {x, y, z} per row of `P` (n, 3), mm."""
    return [{"x": x, "y": y, "z": z} for x, y, z in _rows(P, 3, MM_DIGITS)]


def quaternions(wxyz: ArrayLike) -> list[Msg]:
    """Quaternion {x, y, z, w} per row (w, x, y, z) of `wxyz` (n, 4)."""
    return [{"x": x, "y": y, "z": z, "w": w} for w, x, y, z in _rows(wxyz, 4, UNIT_DIGITS)]


def vec(p: Point) -> Msg:
    """One Vector3 {x, y, z}, mm."""
    return {"x": _f(p[0], MM_DIGITS), "y": _f(p[1], MM_DIGITS), "z": _f(p[2], MM_DIGITS)}


def quat(wxyz: Point) -> Msg:
    """One Quaternion {x, y, z, w} from (w, x, y, z)."""
    w, x, y, z = (_f(v, UNIT_DIGITS) for v in wxyz[:4])
    return {"x": x, "y": y, "z": z, "w": w}


IDENTITY = (1.0, 0.0, 0.0, 0.0)
_IDENTITY_QUAT = quat(IDENTITY)


def pose(position: Point, wxyz: Point | None = None) -> Msg:
    return {"position": vec(position), "orientation": dict(_IDENTITY_QUAT) if wxyz is None else quat(wxyz)}


@functools.lru_cache(maxsize=4096)
def _color(r: float, g: float, b: float, a: float) -> tuple[tuple[str, float], ...]:
    return tuple(zip("rgba", (_f(r, 3), _f(g, 3), _f(b, 3), _f(a, 3))))


def color(c: Sequence[float]) -> Msg:
    """A Color {r, g, b, a} (0 … 1; a = 1 when `c` has three values)."""
    return dict(_color(float(c[0]), float(c[1]), float(c[2]), float(c[3]) if len(c) > 3 else 1.0))


def frame_transform(t: float, parent: str, child: str, translation: Point, wxyz: Point) -> Msg:
    """The pose of frame `child` in frame `parent` (a point p_child maps to R p_child + translation)."""
    return {
        "timestamp": stamp(t),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": vec(translation),
        "rotation": quat(wxyz),
    }


def frame_transforms(transforms: Iterable[Msg]) -> Msg:
    return {"transforms": list(transforms)}


def poses_in_frame(t: float, frame: str, positions: ArrayLike, wxyz: ArrayLike) -> Msg:
    """One pose per row of `positions` (n, 3) and `wxyz` (n, 4)."""
    poses = [{"position": p, "orientation": q} for p, q in zip(points(positions), quaternions(wxyz))]
    return {"timestamp": stamp(t), "frame_id": frame, "poses": poses}


def line(
    vertices: ArrayLike,
    rgba: Color,
    thickness: float,
    kind: int = LINE_STRIP,
    colors: Iterable[Color] | None = None,
    scale_invariant: bool = False,
) -> Msg:
    """A LinePrimitive through `vertices` (n, 3); `colors` (one per vertex) override `rgba`."""
    return {
        "type": kind,
        "pose": pose((0.0, 0.0, 0.0)),  # vertices are in the entity's frame
        "thickness": float(thickness),
        "scale_invariant": scale_invariant,
        "points": points(vertices),
        "color": color(rgba),
        "colors": [color(c) for c in colors] if colors is not None else [],
        "indices": [],
    }


def sphere(center: Point, diameter: float, rgba: Color) -> Msg:
    d = float(diameter)
    return {"pose": pose(center), "size": {"x": d, "y": d, "z": d}, "color": color(rgba)}


def text(position: Point, value: str, rgba: Color, font_px: float = 14.0) -> Msg:
    """A billboard label of constant size on screen (`font_px` pixels)."""
    return {
        "pose": pose(position),
        "billboard": True,
        "font_size": float(font_px),
        "scale_invariant": True,
        "color": color(rgba),
        "text": value,
    }


_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


def entity(t: float, frame: str, id: str, metadata: dict[str, str] | None = None, **primitives: list[Msg]) -> Msg:
    """A SceneEntity in `frame`: lifetime 0 (until replaced by the next entity with the same id)."""
    unknown = set(primitives) - set(_PRIMITIVES)
    if unknown:
        raise ValueError(f"unknown SceneEntity primitive list(s): {', '.join(sorted(unknown))}")
    return {
        "timestamp": stamp(t),
        "frame_id": frame,
        "id": id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": k, "value": v} for k, v in (metadata or {}).items()],
        **{name: list(primitives.get(name, [])) for name in _PRIMITIVES},
    }


def scene_update(entities: Iterable[Msg]) -> Msg:
    return {"deletions": [], "entities": list(entities)}
