"""Tracker -> experiment frame registration: a rigid fit (Kabsch / Horn) by least squares.

Collect pairs of the same physical points measured by the tracker and known in the experiment
frame (e.g. a tracked pointer touched to marks on the base clamp), then
`softbot hw register --rig RIG --points POINTS.yaml [--write]` fits T (4x4) with
p_exp ≈ R p_trk + t and reports the RMS residual. POINTS.yaml:

    points:
      - {tracker: [x, y, z], experiment: [x, y, z]}
      - ...                                   # at least 3, not all on one line
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softbot_cli.config import check, from_dict, load_yaml
from softbot_cli.errors import UserError
from softbot_cli.outputs import write_text


@dataclass(frozen=True)
class Registration:
    matrix: NDArray[np.float64]  # 4x4, tracker -> experiment
    rms_mm: float
    max_mm: float
    residuals_mm: NDArray[np.float64]  # per point

    def apply(self, tracker_points: NDArray[np.float64]) -> NDArray[np.float64]:
        return apply_transform(self.matrix, tracker_points)


def apply_transform(matrix: NDArray[np.float64], points: NDArray[np.float64]) -> NDArray[np.float64]:
    """p -> R p + t for one point (3,) or many (n, 3)."""
    m = np.asarray(matrix, dtype=float)
    p = np.asarray(points, dtype=float)
    return p @ m[:3, :3].T + m[:3, 3]


def invert_transform(matrix: NDArray[np.float64]) -> NDArray[np.float64]:
    m = np.asarray(matrix, dtype=float)
    inv = np.eye(4)
    inv[:3, :3] = m[:3, :3].T
    inv[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return inv


def fit_registration(tracker_points: Any, experiment_points: Any) -> Registration:
    """Least-squares rigid transform (rotation + translation, no scale) mapping tracker points
    onto experiment points. Raises ValueError for fewer than 3 pairs or collinear points."""
    a = np.asarray(tracker_points, dtype=float)
    b = np.asarray(experiment_points, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise ValueError(f"need two (n, 3) point sets of the same size, got {a.shape} and {b.shape}")
    if len(a) < 3:
        raise ValueError(f"need at least 3 point pairs, got {len(a)}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("points must be finite")
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    da, db = a - ca, b - cb
    for d, name in ((da, "tracker"), (db, "experiment")):
        s = np.linalg.svd(d, compute_uv=False)
        if s[1] <= 1e-9 * max(s[0], 1.0):
            raise ValueError(f"{name} points are (nearly) collinear: the rotation is not determined")
    h = np.einsum("ni,nj->ij", da, db)  # cross-covariance
    u, _, vt = np.linalg.svd(h)
    sign = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, sign]) @ u.T  # proper rotation (no reflection)
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = cb - r @ ca
    res = np.linalg.norm(apply_transform(m, a) - b, axis=1)
    return Registration(m, float(np.sqrt(np.mean(res**2))), float(res.max()), res)


@dataclass(frozen=True)
class PointPair:
    """One physical point: where the tracker measured it and where it is in the experiment frame (mm)."""

    tracker: tuple[float, float, float]
    experiment: tuple[float, float, float]


@dataclass(frozen=True)
class PointsFile:
    """The schema of POINTS.yaml."""

    points: tuple[PointPair, ...]

    def __post_init__(self) -> None:
        check(len(self.points) > 0, "points", "needs at least one {tracker: [x, y, z], experiment: [x, y, z]}")


def load_points(path: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """POINTS.yaml -> (tracker (n,3), experiment (n,3)); UserError naming the file and the bad entry."""
    data = load_yaml(path)
    if not data:
        raise UserError(f"{path}: empty (expected points: [{{tracker: [x, y, z], experiment: [x, y, z]}}, ...])")
    pts = from_dict(PointsFile, data, path).points
    return np.array([p.tracker for p in pts], dtype=float), np.array([p.experiment for p in pts], dtype=float)


# the key line, then its indented (or '- ' list) lines
_REG_BLOCK = re.compile(r"^registration:[^\n]*(?:\n|$)(?:(?:[ \t]+[^\n]*|-[^\n]*)(?:\n|$))*", re.MULTILINE)


def write_registration(rig_path: str, reg: Registration, n_points: int) -> None:
    """Replace the top-level `registration:` block of a rig file (comments elsewhere are kept)."""
    p = Path(rig_path)
    text = p.read_text()
    rows = "\n".join("  - [" + ", ".join(f"{v:.6f}" for v in row) + "]" for row in reg.matrix)
    block = (
        f"registration:  # fitted by 'softbot hw register' from {n_points} points, "
        f"RMS {reg.rms_mm:.3f} mm, max {reg.max_mm:.3f} mm\n{rows}\n"
    )
    if _REG_BLOCK.search(text):
        text = _REG_BLOCK.sub(lambda _m: block, text, count=1)
    else:
        text = text.rstrip("\n") + "\n" + block
    write_text(p, text, force=True)  # a temporary file renamed into place: never half a rig file
