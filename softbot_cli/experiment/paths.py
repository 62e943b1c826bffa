"""Path generation: pure array functions from a shape's parameters to its samples (mm).

Every function returns points in order along the path; the thin dataclass over them is
`softbot_cli.experiment.trajectory.TrajectorySpec`. Shapes are generated in a local plane (x, y,
height 0 at the shape's centre) and then placed (`place`): turned by the tilt about x, moved to
the centre (cx, cy) and height z.

* circle of diameter d: (d/2)(cos θ, sin θ), θ = 2π j/N (+ the start angle), starting at +x;
* square of side a: from the corner (+a/2, −a/2) along the perimeter at constant speed, first
  towards (+a/2, +a/2) (a start offset moves the start along the perimeter);
* figure8: the lemniscate of Gerono of width w, (w/2)(cos t, sin t cos t), from its +x end,
  first towards +y; its crossing is at the centre;
* lissajous: (a sin(f_a t + φ), b sin(f_b t));
* helix: a circle whose height rises by `rise` per lap;
* spiral: an Archimedean spiral from radius r_start to r_end over `turns` turns (open).

Each counter-clockwise about +z. The circle and the square are evaluated in closed form, at
constant speed; the curves whose parameter does not run at constant speed (figure8, lissajous,
spiral) are sampled densely and resampled by arc length (`resample_arc`), so every kind runs at
constant speed along its path. Waypoints (`waypoints`) are resampled by arc length, by time, or
taken one row per control period.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Dense samples per output sample when a curve is resampled by arc length (and at least DENSE_MIN).
DENSE_FACTOR = 64
DENSE_MIN = 4096


def circle_xy(diameter: float, n: int, start_rad: float | None = None) -> Array:
    """(n, 2) points of a circle of `diameter`, θ = 2π j/n (+ start_rad)."""
    r = 0.5 * diameter
    th = 2.0 * np.pi * np.arange(n) / n
    if start_rad is not None:
        th = th + start_rad
    return np.stack([r * np.cos(th), r * np.sin(th)], axis=1)


def square_xy(side: float, n: int, start_frac: float | None = None) -> Array:
    """(n, 2) points along the perimeter of a square of `side` from its corner (+a/2, −a/2), at
    constant speed (arc length 4a·j/n, moved on by start_frac of a lap)."""
    a = side
    h = 0.5 * a
    j = np.arange(n)
    corners = np.array([[h, -h], [h, h], [-h, h], [-h, -h]])
    dirs = np.roll(corners, -1, axis=0) - corners  # unit side vectors × a
    arc = 4.0 * a * j / n
    if start_frac is not None:
        arc = np.mod(arc + 4.0 * a * start_frac, 4.0 * a)
    side_index = np.minimum((arc // a).astype(int), 3)
    u = (arc - side_index * a) / a
    return corners[side_index] + u[:, None] * dirs[side_index]


def gerono_xy(width: float, u: Array) -> Array:
    """The lemniscate of Gerono of `width` at parameter u (one lap per unit): (w/2)(cos t, sin t cos t)."""
    t = 2.0 * np.pi * u
    h = 0.5 * width
    return np.stack([h * np.cos(t), h * np.sin(t) * np.cos(t)], axis=1)


def lissajous_xy(a: float, b: float, fa: int, fb: int, phase_rad: float, u: Array) -> Array:
    """The Lissajous curve (a sin(f_a t + φ), b sin(f_b t)), t = 2π u."""
    t = 2.0 * np.pi * u
    return np.stack([a * np.sin(fa * t + phase_rad), b * np.sin(fb * t)], axis=1)


def spiral_xy(r_start: float, r_end: float, turns: float, u: Array, start_rad: float = 0.0) -> Array:
    """The Archimedean spiral r = r_start + (r_end − r_start) u, θ = 2π·turns·u + start, u in [0, 1]."""
    r = r_start + (r_end - r_start) * u
    th = 2.0 * np.pi * turns * u + start_rad
    return np.stack([r * np.cos(th), r * np.sin(th)], axis=1)


def dense_parameter(n: int, closed: bool) -> Array:
    """The dense parameter grid on [0, 1) (closed) or [0, 1] (open) for `n` output samples."""
    m = max(DENSE_FACTOR * n, DENSE_MIN)
    return np.arange(m) / m if closed else np.linspace(0.0, 1.0, m + 1)


def arc_lengths(points: Array, closed: bool) -> Array:
    """Cumulative arc length at each point of a polyline (closed: one more entry, the whole loop)."""
    pts = np.vstack([points, points[:1]]) if closed else points
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])


def resample_arc(points: Array, n: int, closed: bool) -> Array:
    """`n` points equally spaced by arc length along the polyline `points` (m, k): a closed one
    from its first point round to (not including) the first again, an open one from the first
    point to the last, both included."""
    pts = np.vstack([points, points[:1]]) if closed else points
    s = arc_lengths(points, closed)
    total = s[-1]
    targets = total * np.arange(n) / n if closed else np.linspace(0.0, total, n)
    return np.stack([np.interp(targets, s, pts[:, k]) for k in range(pts.shape[1])], axis=1)


def tilt_x(points: Array, tilt_rad: float) -> Array:
    """Points (n, 3) turned by tilt_rad about the x axis."""
    c, s = math.cos(tilt_rad), math.sin(tilt_rad)
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    return np.stack([x, c * y - s * z, s * y + c * z], axis=1)


def place(
    xy: Array,
    z: float,
    centre: tuple[float, float] | None = None,
    tilt_rad: float | None = None,
    height: Array | None = None,
) -> Array:
    """Local plane points (n, 2) (with an optional local height (n,)) -> (n, 3) in the
    experiment frame: turned by tilt_rad about x, then moved to (cx, cy, z). Without centre,
    tilt and height the result is exactly [x, y, z] per row."""
    n = len(xy)
    if height is None and tilt_rad is None:
        out = np.column_stack([xy, np.full(n, z)])
    else:
        local = np.column_stack([xy, np.zeros(n) if height is None else height])
        if tilt_rad is not None:
            local = tilt_x(local, tilt_rad)
        out = local + np.array([0.0, 0.0, z])
    if centre is not None:
        out = out + np.array([centre[0], centre[1], 0.0])
    return out


def drop_repeats(points: Array, tol: float = 1e-9) -> Array:
    """`points` without rows that repeat the row before (within tol mm)."""
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > tol])
    return points[keep]


def spline_dense(points: Array, closed: bool, n: int) -> Array:
    """A cubic spline through `points` over their chord length (periodic when closed), sampled
    densely (for `resample_arc`)."""
    from scipy.interpolate import CubicSpline

    pts = np.vstack([points, points[:1]]) if closed else points
    s = arc_lengths(points, closed)
    spline = CubicSpline(s, pts, bc_type="periodic" if closed else "not-a-knot")
    u = dense_parameter(n, closed) * s[-1]
    return np.asarray(spline(u), float)


def resample_time(points: Array, t: Array, dt: float, spline: bool, closed: bool) -> Array:
    """Time-stamped points (m, 3) at times t (m,) sampled every `dt` from t[0]: up to t[-1]
    (open) or over one period t[-1] − t[0], the last row repeating the first (closed)."""
    span = t[-1] - t[0]
    if closed:
        k = max(int(round(span / dt)), 1)
        times = t[0] + span * np.arange(k) / k
    else:
        times = t[0] + dt * np.arange(int(math.floor(span / dt + 1e-9)) + 1)
    if spline:
        from scipy.interpolate import CubicSpline

        return np.asarray(CubicSpline(t, points, bc_type="periodic" if closed else "not-a-knot")(times), float)
    return np.stack([np.interp(times, t, points[:, k]) for k in range(3)], axis=1)
