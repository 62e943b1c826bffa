"""A trajectory of an experiment file (`protocol.trajectories[i]`): its keys, their checks, and
its samples (softbot_cli.experiment.paths generates them).

Kinds (`shape`), lengths in mm, angles in degrees:

    circle    size (diameter), z
    square    size (side), z
    figure8   size (width), z              the lemniscate of Gerono, crossing at the centre
    lissajous a, b (amplitudes), ratio [f_a, f_b], z, phase_deg (default 90)
    helix     size (diameter), z (of the start), rise (per lap)
    spiral    r_start, r_end, z, turns (default 1)            open: run once
    waypoints points: [[x, y, z(, t)], ...] or file: PATH.csv (columns x, y, z; t in s optional)

circle, square, figure8, lissajous, helix and spiral also take `centre: [x, y]`, `start_deg`
(where the lap starts: the parameter moved on by this fraction of 360°; a circle's start angle
from +x, a square's start moved along its perimeter from the corner) and `tilt_deg` (the
shape's plane turned about the x axis through its centre). Without them a circle and a square
are exactly the paper's: centred on the robot axis, in the plane z, starting at +x / the corner.

Sampling: `steps_per_lap` samples per lap (default 100; a spiral: per turn), or `speed_mm_s`
(the number of samples that runs the lap at that speed, one sample per control period), never
both. Waypoints without a `t` column are resampled by arc length to `steps_per_lap` samples or
to `speed_mm_s`; with neither each row is one control period; with a `t` column they are sampled
at the control period over their own times. `interpolation: spline` passes a cubic spline
through the waypoints instead of straight segments. A waypoint path is closed when its last row
repeats its first (or with `closed: true`); a path that is not closed is run once whatever
`laps` says, and so is a spiral. A helix repeats its lap, each lap `rise` higher.
"""

from __future__ import annotations

import csv
import functools
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from softbot_cli.config import ConfigValueError, check
from softbot_cli.experiment import paths

Array = NDArray[np.float64]

SHAPES = ("circle", "square", "figure8", "lissajous", "helix", "spiral", "waypoints")
MAX_COUNT = 100_000  # points, hold steps, steps per lap, lead-in steps
MAX_SIZE_MM = 1000.0  # a trajectory's diameter / side / amplitude / radius
DEFAULT_STEPS = 100
CLOSE_TOL_MM = 1e-6  # a waypoint path whose last row is this close to its first is closed

_PLACE = ("centre", "start_deg", "tilt_deg")
#: Keys each shape takes beyond name, shape, steps_per_lap and speed_mm_s; the required ones first.
KEYS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "circle": (("size", "z"), _PLACE),
    "square": (("size", "z"), _PLACE),
    "figure8": (("size", "z"), _PLACE),
    "lissajous": (("a", "b", "ratio", "z"), ("phase_deg", *_PLACE)),
    "helix": (("size", "z", "rise"), _PLACE),
    "spiral": (("r_start", "r_end", "z"), ("turns", *_PLACE)),
    "waypoints": ((), ("points", "file", "interpolation", "closed")),
}
_OPTIONAL: tuple[str, ...] = ("size", "z", "centre", "start_deg", "tilt_deg", "rise", "a", "b", "ratio")
_OPTIONAL += ("phase_deg", "r_start", "r_end", "turns", "points", "file", "closed")


def check_count(value: int, key: str, low: int, high: int) -> None:
    check(low <= value <= high, key, f"must be between {low} and {high}, got {value}")


def _finite(v: float | None, key: str, low: float = -MAX_SIZE_MM, high: float = MAX_SIZE_MM, unit: str = "mm") -> None:
    if v is not None:
        check(math.isfinite(v) and low <= v <= high, key, f"must be between {low:g} and {high:g} {unit}, got {v}")


def _positive(v: float | None, key: str, high: float = MAX_SIZE_MM) -> None:
    if v is not None:
        check(math.isfinite(v) and 0 < v <= high, key, f"must be > 0 and <= {high:g} mm, got {v}")


@dataclass(frozen=True, eq=False)
class PathSamples:
    """The samples of a trajectory. points (n, 3) mm: one lap (a path run once: all of it);
    closed: the lap ends where it starts; repeats: laps apply (False: run once); lap_offset (3,)
    mm: how far each lap is moved from the one before (a helix's rise)."""

    points: Array
    closed: bool
    repeats: bool
    lap_offset: Array

    def lap(self, k: int) -> Array:
        """The points of lap k (k·lap_offset from the first)."""
        if k == 0 or not np.any(self.lap_offset):
            return self.points
        return self.points + k * self.lap_offset

    def laps(self, laps: int) -> int:
        """Laps run when the protocol asks for `laps`."""
        return laps if self.repeats else 1


@dataclass(frozen=True)
class TrajectorySpec:
    """A path of an experiment (module docstring: keys by shape). Lengths mm, angles degrees."""

    name: str
    shape: Literal["circle", "square", "figure8", "lissajous", "helix", "spiral", "waypoints"]
    size: float | None = None
    z: float | None = None
    steps_per_lap: int | None = None
    centre: tuple[float, float] | None = None
    start_deg: float | None = None
    tilt_deg: float | None = None
    rise: float | None = None
    a: float | None = None
    b: float | None = None
    ratio: tuple[int, int] | None = None
    phase_deg: float | None = None
    r_start: float | None = None
    r_end: float | None = None
    turns: float | None = None
    points: tuple[tuple[float, ...], ...] | None = None
    file: str | None = None
    speed_mm_s: float | None = None
    interpolation: Literal["linear", "spline"] = "linear"
    closed: bool | None = None

    def __post_init__(self) -> None:
        check(bool(self.name.strip()), "name", "must not be empty")
        check(self.shape in SHAPES, "shape", f"must be one of {', '.join(SHAPES)}, got {self.shape!r}")
        required, optional = KEYS[self.shape]
        for key in required:
            check(getattr(self, key) is not None, key, f"missing (required for shape {self.shape})")
        for key in _OPTIONAL:
            if key not in required and key not in optional:
                check(getattr(self, key) is None, key, f"does not apply to shape {self.shape}")
        if self.shape != "waypoints":
            check(self.interpolation == "linear", "interpolation", f"does not apply to shape {self.shape}")
        if self.steps_per_lap is not None:
            check_count(self.steps_per_lap, "steps_per_lap", 2 if self.shape in ("waypoints",) else 4, MAX_COUNT)
            check(self.speed_mm_s is None, "speed_mm_s", "give steps_per_lap or speed_mm_s, not both")
        _positive(self.speed_mm_s, "speed_mm_s", 1e4)
        for key in ("size", "a", "b"):
            _positive(getattr(self, key), key)
        for key in ("r_start", "r_end"):
            _finite(getattr(self, key), key, 0.0)
        if self.shape == "spiral":
            assert self.r_start is not None and self.r_end is not None
            check(self.r_start != self.r_end, "r_end", "must differ from r_start (equal radii: a circle)")
        _finite(self.z, "z", -1e6, 1e6)
        _finite(self.rise, "rise")
        for key in ("start_deg", "tilt_deg", "phase_deg"):
            _finite(getattr(self, key), key, -360.0, 360.0, "degrees")
        if self.turns is not None:
            check(
                math.isfinite(self.turns) and 0 < self.turns <= 100,
                "turns",
                f"must be > 0 and <= 100, got {self.turns}",
            )
        if self.ratio is not None:
            check(
                all(1 <= f <= 100 for f in self.ratio),
                "ratio",
                f"must be two whole numbers 1 to 100, got {list(self.ratio)}",
            )
        if self.centre is not None:
            for i, c in enumerate(self.centre):
                _finite(c, f"centre[{i}]")
        if self.shape == "waypoints":
            check((self.points is None) != (self.file is None), "points", "give points or file (one of them)")
            if self.points is not None:
                check(0 < len(self.points) <= MAX_COUNT, "points", f"needs 1 to {MAX_COUNT} rows")
                width = len(self.points[0])
                for i, row in enumerate(self.points):
                    check(
                        len(row) == width and width in (3, 4),
                        f"points[{i}]",
                        f"must be [x, y, z] or [x, y, z, t] like the first row, got {len(row)} values",
                    )
                    check(
                        all(math.isfinite(v) for v in row), f"points[{i}]", f"must be finite numbers, got {list(row)}"
                    )
            if self.file is not None:
                check(bool(self.file.strip()), "file", "must not be empty")

    def samples(self, dt: float) -> PathSamples:
        """The trajectory's samples at control period dt (s); ConfigValueError naming the key for
        a path that cannot be sampled (a file that does not read, too few points …)."""
        if self.file is not None:  # the file's own read is cached on its modification time
            return _sample(self, float(dt))
        return _cached(self, float(dt))

    def start(self, dt: float = 0.1) -> Array:
        return self.samples(dt).points[0]


# --------------------------------------------------------------------------------------------
# sampling
# --------------------------------------------------------------------------------------------


def _n(spec: TrajectorySpec, length: float, dt: float, closed: bool = True) -> int:
    """Samples of a lap of `length` mm: steps_per_lap, or the count that runs it at speed_mm_s."""
    if spec.speed_mm_s is None:
        return spec.steps_per_lap or DEFAULT_STEPS
    steps = int(round(length / (spec.speed_mm_s * dt)))
    n = max(steps, 4) if closed else max(steps + 1, 2)
    check(n <= MAX_COUNT, "speed_mm_s", f"gives {n} samples per lap, more than {MAX_COUNT}")
    return n


def _rad(deg: float | None) -> float | None:
    return None if deg is None else math.radians(deg)


def _frac(deg: float | None) -> float:
    return 0.0 if deg is None else deg / 360.0


@functools.lru_cache(maxsize=64)
def _cached(spec: TrajectorySpec, dt: float) -> PathSamples:
    return _sample(spec, dt)


def _sample(spec: TrajectorySpec, dt: float) -> PathSamples:
    closed, repeats, offset = True, True, np.zeros(3)
    tilt = _rad(spec.tilt_deg)
    height = None
    if spec.shape == "waypoints":
        return _waypoint_samples(spec, dt)
    assert spec.z is not None
    if spec.shape == "circle":
        assert spec.size is not None
        xy = paths.circle_xy(spec.size, _n(spec, math.pi * spec.size, dt), _rad(spec.start_deg))
    elif spec.shape == "square":
        assert spec.size is not None
        xy = paths.square_xy(
            spec.size, _n(spec, 4.0 * spec.size, dt), None if spec.start_deg is None else _frac(spec.start_deg)
        )
    elif spec.shape == "helix":
        assert spec.size is not None and spec.rise is not None
        n = _n(spec, math.hypot(math.pi * spec.size, spec.rise), dt)
        xy = paths.circle_xy(spec.size, n, _rad(spec.start_deg))
        height = spec.rise * np.arange(n) / n
        offset = np.array([0.0, 0.0, spec.rise])
        offset = paths.tilt_x(offset[None, :], tilt)[0] if tilt is not None else offset
        closed = False
    else:
        closed = spec.shape != "spiral"
        repeats = closed
        steps = spec.steps_per_lap or DEFAULT_STEPS
        u = paths.dense_parameter(steps if spec.shape != "spiral" else int(steps * (spec.turns or 1.0)), closed)
        if spec.shape == "figure8":
            assert spec.size is not None
            dense = paths.gerono_xy(spec.size, u + _frac(spec.start_deg))
        elif spec.shape == "lissajous":
            assert spec.a is not None and spec.b is not None and spec.ratio is not None
            phase = math.radians(90.0 if spec.phase_deg is None else spec.phase_deg)
            dense = paths.lissajous_xy(spec.a, spec.b, spec.ratio[0], spec.ratio[1], phase, u + _frac(spec.start_deg))
        else:
            assert spec.r_start is not None and spec.r_end is not None
            dense = paths.spiral_xy(spec.r_start, spec.r_end, spec.turns or 1.0, u, _rad(spec.start_deg) or 0.0)
        length = float(paths.arc_lengths(dense, closed)[-1])
        if spec.shape == "spiral" and spec.speed_mm_s is None:
            n = int(round(steps * (spec.turns or 1.0))) + 1
        else:
            n = _n(spec, length, dt, closed)
        xy = paths.resample_arc(dense, n, closed)
    pts = paths.place(xy, spec.z, spec.centre, tilt, height)
    return _frozen(pts, closed, repeats, offset)


def _frozen(points: Array, closed: bool, repeats: bool, offset: Array) -> PathSamples:
    points = np.ascontiguousarray(points, dtype=float)
    points.setflags(write=False)
    offset = np.asarray(offset, float)
    offset.setflags(write=False)
    return PathSamples(points, closed, repeats, offset)


def _waypoint_samples(spec: TrajectorySpec, dt: float) -> PathSamples:
    if spec.file is not None:
        key = "file"
        xyz, t = read_waypoints(spec.file)
    else:
        assert spec.points is not None
        key = "points"
        rows = np.asarray(spec.points, float)
        xyz, t = rows[:, :3], (rows[:, 3] if rows.shape[1] == 4 else None)
    src = f"{spec.file}: " if spec.file is not None else ""
    check(len(xyz) >= 2, key, f"{src}needs at least 2 points, got {len(xyz)}")
    ends_on_start = len(xyz) > 2 and float(np.linalg.norm(xyz[-1] - xyz[0])) <= CLOSE_TOL_MM
    closed = ends_on_start if spec.closed is None else spec.closed
    spline = spec.interpolation == "spline"
    if t is not None:
        for k in ("steps_per_lap", "speed_mm_s"):
            check(
                getattr(spec, k) is None,
                k,
                "a path with times (t) runs at them: leave steps_per_lap and speed_mm_s out",
            )
        bad = np.flatnonzero(np.diff(t) <= 0.0)
        check(
            len(bad) == 0, key, f"{src}t must increase from row to row (row {bad[0] + 2 if len(bad) else 0} does not)"
        )
        check(not closed or ends_on_start, "closed", "a closed path with times must end on its first point")
        if closed:
            xyz = np.vstack([xyz[:-1], xyz[:1]])
        check((t[-1] - t[0]) >= dt, key, f"{src}spans {t[-1] - t[0]:g} s, less than one control period ({dt:g} s)")
        pts = paths.resample_time(xyz, t, dt, spline, closed)
    else:
        base = xyz[:-1] if ends_on_start else xyz
        if spec.steps_per_lap is None and spec.speed_mm_s is None:
            check(not spline, "interpolation", "spline needs resampling: give steps_per_lap, speed_mm_s or a t column")
            pts = base
        else:
            base = paths.drop_repeats(base)
            check(len(base) >= 2, key, f"{src}needs at least 2 distinct points")
            n_guess = spec.steps_per_lap or DEFAULT_STEPS
            dense = paths.spline_dense(base, closed, n_guess) if spline else base
            length = float(paths.arc_lengths(dense, closed)[-1])
            n = _n(spec, length, dt, closed)
            if spline and spec.steps_per_lap is None:
                dense = paths.spline_dense(base, closed, n)
            pts = paths.resample_arc(dense, n, closed)
    check(len(pts) <= MAX_COUNT, key, f"gives {len(pts)} samples, more than {MAX_COUNT}")
    return _frozen(pts, closed, closed, np.zeros(3))


# --------------------------------------------------------------------------------------------
# waypoint files
# --------------------------------------------------------------------------------------------

COLUMNS = ("x", "y", "z", "t")


def read_waypoints(path: str | Path) -> tuple[Array, Array | None]:
    """(xyz (m, 3) mm, t (m,) s or None) of a waypoint CSV file: a header naming the columns x,
    y, z (and t), one row per point; empty lines and lines starting with # are skipped.
    ConfigValueError('file', …) naming the file, the line and the column otherwise."""
    p = Path(path)
    try:
        st = os.stat(p)
    except OSError:
        raise ConfigValueError("file", f"{p}: no such file") from None
    return _read_waypoints(str(p), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=16)
def _read_waypoints(path: str, mtime_ns: int, size: int) -> tuple[Array, Array | None]:
    def fail(message: str) -> ConfigValueError:
        return ConfigValueError("file", f"{path}: {message}")

    if size > 64 * 1024 * 1024:
        raise fail("larger than 64 MiB: not a waypoint file")
    try:
        with open(path, newline="", encoding="utf-8") as f:
            lines = [(i + 1, row) for i, row in enumerate(csv.reader(f)) if row and not row[0].lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise fail(f"cannot read ({e})") from None
    if not lines:
        raise fail("empty (expected a header x,y,z[,t] and one row per point)")
    header = [h.strip().lower() for h in lines[0][1]]
    unknown = [h for h in header if h not in COLUMNS]
    if unknown:
        raise fail(f"unknown column {unknown[0]!r} (columns: x, y, z in mm, t in s optional)")
    missing = [c for c in COLUMNS[:3] if c not in header]
    if missing:
        raise fail(
            f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} (columns: x, y, z in mm, t in s optional)"
        )
    if len(set(header)) != len(header):
        raise fail("a column is named twice")
    cols = [c for c in COLUMNS if c in header]
    index = [header.index(c) for c in cols]
    rows = lines[1:]
    if len(rows) > MAX_COUNT:
        raise fail(f"more than {MAX_COUNT} rows")
    data = np.empty((len(rows), len(cols)))
    for r, (line, row) in enumerate(rows):
        if len(row) != len(header):
            raise fail(f"line {line}: {len(row)} values, the header has {len(header)}")
        for c, (name, i) in enumerate(zip(cols, index)):
            text = row[i].strip()
            try:
                v = float(text)
            except ValueError:
                raise fail(f"line {line}, column {name}: {text[:40]!r} is not a number") from None
            if not math.isfinite(v) or abs(v) > 1e9:
                raise fail(f"line {line}, column {name}: {text[:40]!r} is not a finite number")
            data[r, c] = v
    xyz = np.ascontiguousarray(data[:, :3])
    t = np.ascontiguousarray(data[:, 3]) if "t" in cols else None
    for a in (xyz, t):
        if a is not None:
            a.setflags(write=False)
    return xyz, t


def resolve_files(protocol: Any, base_dir: Path | None) -> Any:
    """The raw `protocol` mapping with each waypoint trajectory's relative `file` made absolute:
    the file beside the experiment file (`base_dir`), else in the current directory, else among
    the shipped experiments; a file found nowhere is left as written (its read names it)."""
    trajectories = protocol.get("trajectories") if isinstance(protocol, dict) else None
    if not isinstance(trajectories, list):
        return protocol
    from softbot_cli import resources

    out = []
    for tr in trajectories:
        name = tr.get("file") if isinstance(tr, dict) else None
        if isinstance(name, str) and name.strip() and not Path(name).is_absolute():
            roots = [base_dir] if base_dir is not None else []
            roots += [Path.cwd(), resources.data_dir(resources.EXPERIMENTS)]
            found = next((r / name for r in roots if (r / name).is_file()), None)
            if found is not None:
                tr = {**tr, "file": str(found.resolve())}
        out.append(tr)
    return {**protocol, "trajectories": out}
