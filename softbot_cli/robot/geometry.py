"""Robot design (paper Fig. 3, docs/design.md §2, docs/robots.md): cross-section, modules, chambers,
actuators, trackers, frames.

All lengths in mm, angles in degrees. Experiment frame: origin on the axis at the top face of the
base clamp, +z from base to tip (the robot hangs; gravity is +z).

`RobotGeometry(n_modules=n)` is the paper's robot of n modules: its fields are the paper's
dimensions. Any other design sets `layouts` (one `ModuleLayout` per module: length, caps, chambers,
frame spacing), `actuators` (which chambers share one pressure line) and `trackers` (named points on
the axis); a robot description file (robot/description.py) builds them. Left at None they are the
paper's: n modules of the fields' dimensions, the pairs, the tip (and the middle of two modules).

Chambers are numbered globally, module after module (module m's local chamber j is
`chamber_index(m, j)`); actuators are numbered in their given order. The paper's pair k of
module m is actuator 3m + k, the chambers at 120°·k ± 30°; `n_pairs`, `pairs_per_module`,
`pair_of_chamber` and `pair_bend_direction_deg` are the actuator methods under the paper's names.
A chamber in no actuator is passive: hollow and never pressurised.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass

import numpy as np

from softbot_cli.config import check
from softbot_cli.robot.layout import (
    Body,
    Chamber,
    LayoutError,
    ModuleLayout,
    Tracker,
    body_problem,
    chamber_name,
    module_problem,
    shared_section_problem,
)

PAPER_PAIR_ANGLES_DEG = (30.0, 90.0, 150.0, 210.0, 270.0, 330.0)
MIN_FRAME_SPACING_MM = 0.5

# the RobotGeometry field a LayoutError part names when the paper's fields describe the modules
#: a tracker's name: one segment of its log topics (/measured/<name>)
_TRACKER_NAME = re.compile(r"^[A-Za-z0-9_-]+$")

_FIELD_OF_PART = {
    "lumen": "lumen_diameter",
    "angles": "chamber_angles_deg",
    "circle": "chamber_circle_diameter",
    "inner": "chamber_inner_diameter",
    "outer": "chamber_outer_diameter",
    "chambers": "chamber_angles_deg",
    "caps": "cap_length",
    "length": "module_length",
    "frame_spacing": "frame_spacing",
    "clamp": "clamp_length",
    "slots": "slot_radius",
    "modules": "n_modules",
    "trackers": "trackers",
    "actuators": "actuators",
}
_BODY_PARTS = {"lumen", "slots", "clamp", "modules", "trackers", "actuators"}


@dataclass(frozen=True)
class RobotGeometry:
    n_modules: int = 1
    outer_diameter: float = 11.5  # D_ro
    lumen_diameter: float = 4.5  # D_ri
    chamber_inner_diameter: float = 1.5  # D_ci (the cavity)
    chamber_outer_diameter: float = 2.5  # D_co (fiber-reinforced wall)
    chamber_circle_diameter: float = 8.0  # D_cp
    slot_diameter: float = 1.5  # D_s
    slot_radius: float = 2.6  # slot centres (merged into the lumen wall)
    chamber_angles_deg: tuple[float, ...] = PAPER_PAIR_ANGLES_DEG
    slot_angles_deg: tuple[float, ...] = (60.0, 180.0, 300.0)
    module_length: float = 55.0  # L
    cap_length: float = 2.0  # closed chamber ends
    clamp_length: float = 5.0  # lowest part of module 1, fixed in the clamp
    frame_spacing: float = 5.0  # beam frames of the reduced model (approximate spacing)
    # any design: one layout per module (None: n_modules modules of the fields above)
    layouts: tuple[ModuleLayout, ...] | None = None
    # global chamber indices of each actuator (None: the paper's pairs, or one actuator per chamber
    # in a module that does not have the paper's six chambers)
    actuators: tuple[tuple[int, ...], ...] | None = None
    # named points on the axis (None: tip, the middle of two modules, junction-k of more)
    trackers: tuple[Tracker, ...] | None = None

    def __post_init__(self) -> None:
        check(self.n_modules >= 1, "n_modules", f"needs at least one module, got {self.n_modules}")
        if self.layouts is not None:
            check(
                len(self.layouts) == self.n_modules,
                "layouts",
                f"{len(self.layouts)} layouts for {self.n_modules} module(s)",
            )
        problem = body_problem(self.body) or self._clamp_problem()
        for m in range(self.n_modules):
            problem = problem or module_problem(self.body, m, self.module(m)) or self._frames_problem(m)
        problem = (
            problem or shared_section_problem(self._layouts) or self._actuator_problem() or self._tracker_problem()
        )
        if problem is not None:
            problem.key = self._field_of(problem)
            raise problem

    def _field_of(self, e: LayoutError) -> str:
        if e.part in _BODY_PARTS or e.module is None:
            return _FIELD_OF_PART[e.part]
        if self.layouts is None or (e.part == "frame_spacing" and self.module(e.module).frame_spacing is None):
            return _FIELD_OF_PART[e.part]
        return f"layouts[{e.module}]"

    def _clamp_problem(self) -> LayoutError | None:
        length = self.module(0).length
        if not 0 <= self.clamp_length < length:
            return LayoutError("clamp", f"must be in 0 … {length:g} mm (module 0's length), got {self.clamp_length:g}")
        return None

    def _frames_problem(self, m: int) -> LayoutError | None:
        s = self.module_frame_spacing(m)
        a, b = max(self.module_z_range(m)[0], 0.0), self.module_z_range(m)[1]
        length = self.module(m).length
        if not s >= MIN_FRAME_SPACING_MM:
            return LayoutError("frame_spacing", f"must be at least {MIN_FRAME_SPACING_MM:g} mm, got {s:g}", m)
        if s > length or round((b - a) / s) < 1:
            return LayoutError(
                "frame_spacing",
                f"{s:g} mm leaves module {m} ({length:g} mm) without a frame of its own (at most its length)",
                m,
            )
        return None

    def _actuator_problem(self) -> LayoutError | None:
        if self.actuators is None:
            return None
        if not self.actuators:
            return LayoutError("actuators", "needs at least one actuator")
        seen: dict[int, int] = {}
        for k, chambers in enumerate(self.actuators):
            if not chambers:
                return LayoutError("actuators", f"actuator {k} has no chamber", index=k)
            for c in chambers:
                if not 0 <= c < self.n_chambers:
                    return LayoutError(
                        "actuators", f"actuator {k}: no chamber {c} (0 … {self.n_chambers - 1})", index=k
                    )
                if c in seen:
                    return LayoutError(
                        "actuators", f"chamber {c} is in actuator {seen[c]} and in actuator {k}", index=k
                    )
                seen[c] = k
        return None

    def _tracker_problem(self) -> LayoutError | None:
        names: set[str] = set()
        for i, t in enumerate(self.tracker_points):
            if t.name in names or not t.name.strip():
                return LayoutError("trackers", f"tracker name {t.name!r} is empty or used twice", index=i)
            names.add(t.name)
            if not _TRACKER_NAME.match(t.name):
                return LayoutError(
                    "trackers",
                    f"tracker name {t.name[:40]!r}: letters, digits, '-' and '_' only (it names the log topics "
                    "/measured/<name>, /simulated/<name>, /truth/<name>)",
                    index=i,
                )
            if t.name == "tip" and abs(t.z - self.tip_z) > 1e-9:
                return LayoutError(
                    "trackers", f"tracker 'tip' at z = {t.z:g} mm: the tip is at z = {self.tip_z:g} mm", index=i
                )
            if not 0 < t.z <= self.tip_z:
                where = "in the clamp (z ≤ 0)" if self.z_bottom <= t.z <= 0 else "outside the body"
                return LayoutError(
                    "trackers",
                    f"tracker {t.name!r} at z = {t.z:g} mm is {where}: the free body is 0 < z ≤ {self.tip_z:g} mm",
                    index=i,
                )
        return None

    # --- the modules and their chambers ---------------------------------------------------
    @property
    def body(self) -> Body:
        return Body(
            self.outer_diameter, self.lumen_diameter, self.slot_diameter, self.slot_radius, self.slot_angles_deg
        )

    @functools.cached_property
    def _layouts(self) -> tuple[ModuleLayout, ...]:
        if self.layouts is not None:
            return self.layouts
        chambers = tuple(
            Chamber(a, self.chamber_circle_diameter, self.chamber_inner_diameter, self.chamber_outer_diameter)
            for a in self.chamber_angles_deg
        )
        one = ModuleLayout(self.module_length, self.cap_length, self.cap_length, chambers)
        return (one,) * self.n_modules

    @property
    def module_layouts(self) -> tuple[ModuleLayout, ...]:
        """Every module's layout, base to tip."""
        return self._layouts

    def module(self, m: int) -> ModuleLayout:
        """Module m's layout (length, caps, chambers, frame spacing)."""
        return self._layouts[m]

    def module_chambers(self, m: int) -> tuple[Chamber, ...]:
        return self._layouts[m].chambers

    @functools.cached_property
    def _chamber_offsets(self) -> tuple[int, ...]:
        return tuple(int(x) for x in np.cumsum([0] + [len(lay.chambers) for lay in self._layouts]))

    @property
    def chambers_per_module(self) -> int:
        """Chambers of each module; ValueError when the modules differ (use module_chambers)."""
        counts = {len(lay.chambers) for lay in self._layouts}
        if len(counts) != 1:
            raise ValueError("the modules have different numbers of chambers")
        return counts.pop()

    @property
    def n_chambers(self) -> int:
        return self._chamber_offsets[-1]

    def chamber_index(self, module: int, local: int) -> int:
        """Global index of module `module`'s chamber `local`."""
        return self._chamber_offsets[module] + local

    def chamber_module(self, chamber: int) -> tuple[int, int]:
        """(module, local index) of global chamber `chamber`."""
        if not 0 <= chamber < self.n_chambers:
            raise IndexError(f"no chamber {chamber} (0 … {self.n_chambers - 1})")
        m = int(np.searchsorted(self._chamber_offsets, chamber, side="right")) - 1
        return m, chamber - self._chamber_offsets[m]

    def chamber(self, chamber: int) -> Chamber:
        m, local = self.chamber_module(chamber)
        return self._layouts[m].chambers[local]

    def chamber_name(self, chamber: int) -> str:
        return chamber_name(*self.chamber_module(chamber))

    def chamber_angle(self, chamber: int) -> float:
        """Angle (deg, from +x about +z) of global chamber index `chamber`."""
        return self.chamber(chamber).angle_deg

    # --- actuators (the paper's pairs) ------------------------------------------------------
    @functools.cached_property
    def actuator_sets(self) -> tuple[tuple[int, ...], ...]:
        """Global chamber indices of every actuator, in actuator order."""
        if self.actuators is not None:
            return self.actuators
        out: list[tuple[int, ...]] = []
        for m, lay in enumerate(self._layouts):
            angles = [a % 360.0 for a in (c.angle_deg for c in lay.chambers)]
            if sorted(angles) == list(PAPER_PAIR_ANGLES_DEG):  # the pairs at 120°·k ± 30°
                pairs: list[list[int]] = [[], [], []]
                for j, a in enumerate(angles):
                    pairs[int(round(a / 120.0)) % 3].append(self.chamber_index(m, j))
                out.extend(tuple(p) for p in pairs)
            else:
                out.extend((self.chamber_index(m, j),) for j in range(len(lay.chambers)))
        return tuple(out)

    @functools.cached_property
    def _actuator_of(self) -> tuple[int, ...]:
        of = [-1] * self.n_chambers
        for k, chambers in enumerate(self.actuator_sets):
            for c in chambers:
                of[c] = k
        return tuple(of)

    @property
    def n_actuators(self) -> int:
        return len(self.actuator_sets)

    def actuator_of_chamber(self, chamber: int) -> int:
        """The actuator feeding global chamber `chamber`; −1 for a passive chamber."""
        return self._actuator_of[chamber]

    def actuator_chambers(self, actuator: int) -> tuple[int, ...]:
        return self.actuator_sets[actuator]

    @property
    def passive_chambers(self) -> tuple[int, ...]:
        return tuple(c for c, k in enumerate(self._actuator_of) if k < 0)

    def actuator_module(self, actuator: int) -> int | None:
        """The module all of the actuator's chambers are in (None when they span several)."""
        modules = {self.chamber_module(c)[0] for c in self.actuator_sets[actuator]}
        return modules.pop() if len(modules) == 1 else None

    def actuator_bend_direction_deg(self, actuator: int) -> float:
        """Direction (deg) the tip moves in x-y when actuator `actuator` alone is pressurised: away
        from the centroid of its chambers (NaN when that centroid is on the axis)."""
        xy = np.array([self.chamber(c).centre for c in self.actuator_sets[actuator]]).mean(axis=0)
        if np.hypot(*xy) < 1e-9:
            return math.nan
        return round(math.degrees(math.atan2(-xy[1], -xy[0])), 9) % 360.0

    # the paper's names: a pair is an actuator
    @property
    def n_pairs(self) -> int:
        return self.n_actuators

    @property
    def pairs_per_module(self) -> int:
        """Actuators per module; ValueError when an actuator spans modules or the counts differ."""
        modules = [self.actuator_module(k) for k in range(self.n_actuators)]
        counts = {modules.count(m) for m in range(self.n_modules)}
        if None in modules or len(counts) != 1:
            raise ValueError("the actuators are not the same number in every module")
        return counts.pop()

    def pair_of_chamber(self, chamber: int) -> int:
        """Global pair (actuator) index of global chamber `chamber` (−1: passive); the paper's pair k
        of module m holds the chambers at 120°·k ± 30° of that module."""
        return self.actuator_of_chamber(chamber)

    def pair_bend_direction_deg(self, pair: int) -> float:
        """Direction the tip moves in x-y when pair `pair` is pressurised (away from the pair)."""
        return self.actuator_bend_direction_deg(pair)

    # --- axial layout (z along the robot) ------------------------------------------------
    def module_z_range(self, module: int) -> tuple[float, float]:
        if self.layouts is None:
            z0 = -self.clamp_length + module * self.module_length
            return z0, z0 + self.module_length
        z0 = -self.clamp_length + sum(lay.length for lay in self.layouts[:module])
        return z0, z0 + self.layouts[module].length

    def chamber_z_range(self, module: int) -> tuple[float, float]:
        z0, z1 = self.module_z_range(module)
        lay = self.module(module)
        return z0 + lay.cap_bottom, z1 - lay.cap_top

    def module_frame_spacing(self, module: int) -> float:
        s = self.module(module).frame_spacing
        return self.frame_spacing if s is None else s

    @property
    def z_bottom(self) -> float:
        return -self.clamp_length

    @property
    def tip_z(self) -> float:
        """Rest height of the tip (centre of the top face)."""
        return self.module_z_range(self.n_modules - 1)[1]

    @functools.cached_property
    def tracker_points(self) -> tuple[Tracker, ...]:
        """The named points on the axis: `trackers`, or the paper's (tip; middle of two modules;
        junction-1 … of more)."""
        if self.trackers is not None:
            return self.trackers
        out = [Tracker("tip", self.tip_z)]
        if self.n_modules == 2:
            out.append(Tracker("middle", self.module_z_range(0)[1]))
        else:
            out.extend(Tracker(f"junction-{m}", self.module_z_range(m)[0]) for m in range(1, self.n_modules))
        return tuple(out)

    def tracker_z(self, name: str) -> float | None:
        """Rest height of the tracker `name` (None when there is none of that name)."""
        return next((t.z for t in self.tracker_points if t.name == name), None)

    @property
    def middle_z(self) -> float | None:
        """Rest height of the middle tracker (the module junction of a two-module robot), if any."""
        return self.tracker_z("middle")

    def frame_z(self) -> np.ndarray:
        """Rest heights of the beam frames: frame 0 at the clamp (z = 0) to the tip, evenly spaced
        within each module, with a frame at every module junction."""
        zs = [0.0]
        for m in range(self.n_modules):
            a = max(self.module_z_range(m)[0], 0.0)
            b = self.module_z_range(m)[1]
            n = max(1, int(round((b - a) / self.module_frame_spacing(m))))
            zs.extend(np.linspace(a, b, n + 1)[1:].tolist())
        return np.asarray(zs)

    def breakpoints_z(self) -> list[float]:
        """z values the mesh layers must contain: bottom, clamp face, chamber ends, junctions, tip,
        every tracker and every beam frame (so each frame carries a rigid layer of nodes and the
        reduced model's Jacobian has full column rank)."""
        zs = {self.z_bottom, 0.0, self.tip_z, *self.frame_z().tolist(), *(t.z for t in self.tracker_points)}
        for m in range(self.n_modules):
            zs.update(self.module_z_range(m))
            zs.update(self.chamber_z_range(m))
        return sorted(zs)


def paper_modules(geom: RobotGeometry) -> int | None:
    """n when `geom` is the paper's robot of n = 1 or 2 modules (what the shipped calibrations,
    hyper-reduction fits and rig values are made for), else None."""
    return next((n for n in (1, 2) if geom == RobotGeometry(n_modules=n)), None)


def chamber_centres(geom: RobotGeometry, module: int = 0) -> np.ndarray:
    """(C, 2) x-y centres of module `module`'s chambers (in its chamber order)."""
    chambers = geom.module_chambers(module)
    r = np.array([c.circle_diameter / 2 for c in chambers])
    a = np.deg2rad(np.array([c.angle_deg for c in chambers]))
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def slot_centres(geom: RobotGeometry) -> np.ndarray:
    """(S, 2) x-y centres of the actuation-pipe slots."""
    a = np.deg2rad(np.asarray(geom.slot_angles_deg))
    return np.stack([geom.slot_radius * np.cos(a), geom.slot_radius * np.sin(a)], axis=1).reshape(-1, 2)
