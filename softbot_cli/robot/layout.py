"""What one module holds (its chambers, caps, frames) and the rules a cross-section must keep.

Lengths in mm, angles in degrees from +x about +z. A chamber is a cavity of diameter D_ci (the part
that is pressurised) inside a fiber-reinforced wall of outer diameter D_co, centred on a circle of
diameter D_cp about the axis. The rules (`section_problem`):

- every cavity keeps a wall of at least MIN_WALL_MM of material to the outer surface, to the
  lumen and its slots, and to every other cavity of its module;
- the fiber walls (D_co) do not touch the outer surface, the lumen, the slots or each other (the
  mesh conforms to them);
- chambers of different modules share one cross-section in the mesh: their walls either coincide
  (the same chamber position and diameters) or do not touch.

`LayoutError` says which part of which module broke a rule, so that a description file can name
its own key and `RobotGeometry` its field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from softbot_cli.config import ConfigValueError

#: Thinnest wall (mm) of material around a cavity: to the outer surface, the lumen, a slot, another cavity.
MIN_WALL_MM = 0.3
_TOUCH = 1e-9  # walls closer than this (mm) touch


@dataclass(frozen=True)
class Chamber:
    """One chamber of a module (mm, degrees)."""

    angle_deg: float  # position of its centre about +z, from +x
    circle_diameter: float  # D_cp: diameter of the circle through its centre
    inner_diameter: float  # D_ci: the cavity
    outer_diameter: float  # D_co: the fiber-reinforced wall
    fibers: bool = True  # fiber rings on the cavity wall

    @property
    def centre(self) -> tuple[float, float]:
        r = self.circle_diameter / 2
        a = math.radians(self.angle_deg)
        return r * math.cos(a), r * math.sin(a)

    def same_place(self, other: Chamber) -> bool:
        """True when both are the same cylinder in the cross-section (position and diameters)."""
        (x0, y0), (x1, y1) = self.centre, other.centre
        return (
            math.hypot(x1 - x0, y1 - y0) < 1e-9
            and abs(self.inner_diameter - other.inner_diameter) < 1e-12
            and abs(self.outer_diameter - other.outer_diameter) < 1e-12
        )


@dataclass(frozen=True)
class ModuleLayout:
    """One module along the axis: its length, the closed chamber ends, its chambers, its frames."""

    length: float  # L
    cap_bottom: float  # closed chamber end at the module's bottom
    cap_top: float  # closed chamber end at the module's top
    chambers: tuple[Chamber, ...]
    frame_spacing: float | None = None  # beam frames of the reduced model; None: the geometry's


@dataclass(frozen=True)
class Tracker:
    """A named point on the robot axis, observed as the centre of the section at rest height z (mm)."""

    name: str
    z: float


@dataclass(frozen=True)
class Body:
    """The cross-section every module shares (mm, degrees)."""

    outer_diameter: float
    lumen_diameter: float
    slot_diameter: float
    slot_radius: float
    slot_angles_deg: tuple[float, ...]

    def slot_centres(self) -> list[tuple[float, float]]:
        return [
            (self.slot_radius * math.cos(math.radians(a)), self.slot_radius * math.sin(math.radians(a)))
            for a in self.slot_angles_deg
        ]


class LayoutError(ConfigValueError):
    """A broken layout rule. `part` is what is wrong (see PARTS); `module` the module (None for the
    body); `index` the chamber, tracker or actuator it concerns, when one."""

    def __init__(self, part: str, message: str, module: int | None = None, index: int | None = None):
        super().__init__(part, message)
        self.part, self.module, self.index = part, module, index


#: what a LayoutError.part names
PARTS = (
    "lumen",
    "angles",  # chamber positions (cavities too close to each other)
    "circle",  # chamber circle (cavity walls to the outer surface, the lumen, the slots)
    "inner",  # cavity diameter
    "outer",  # fiber-wall diameter
    "chambers",  # a conflict with another module's chambers in the shared section
    "caps",
    "length",
    "frame_spacing",
    "clamp",
    "slots",
    "modules",
    "trackers",
    "actuators",
)


def chamber_name(module: int, local: int) -> str:
    """The name of chamber `local` of module `module` in messages and description files: m0.c2."""
    return f"m{module}.c{local}"


def _gap(a: tuple[float, float], ra: float, b: tuple[float, float], rb: float) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1]) - ra - rb


def body_problem(body: Body) -> LayoutError | None:
    """The first broken rule of the body alone (diameters, slots through the lumen wall), or None."""
    r_o, r_l, r_s, d_s = body.outer_diameter / 2, body.lumen_diameter / 2, body.slot_diameter / 2, body.slot_radius
    if not 0 < r_l < r_o:
        return LayoutError(
            "lumen", f"the lumen ({2 * r_l:g} mm) must be > 0 and smaller than the body ({2 * r_o:g} mm)"
        )
    if body.slot_angles_deg:
        if not (r_s > 0 and abs(d_s - r_l) < r_s < d_s + r_l and d_s + r_s <= r_o - MIN_WALL_MM and d_s + r_s > r_l):
            return LayoutError(
                "slots",
                f"slots of {2 * r_s:g} mm at radius {d_s:g} mm must cut through the lumen wall "
                f"and stay {MIN_WALL_MM:g} mm inside the outer wall",
            )
        c = body.slot_centres()
        for i in range(len(c)):
            for j in range(i):
                if _gap(c[i], r_s, c[j], r_s) <= _TOUCH:
                    a, b = body.slot_angles_deg[j], body.slot_angles_deg[i]
                    return LayoutError("slots", f"the slots at {a:g}° and {b:g}° overlap")
    return None


def module_problem(body: Body, m: int, layout: ModuleLayout) -> LayoutError | None:
    """The first broken rule of module `m`'s chambers and caps in `body`, or None."""
    if not layout.cap_bottom > 0 or not layout.cap_top > 0:
        return LayoutError("caps", "caps must be longer than 0 mm", m)
    if layout.length <= layout.cap_bottom + layout.cap_top:
        return LayoutError(
            "caps",
            f"the caps ({layout.cap_bottom:g} + {layout.cap_top:g} mm) leave no chamber in {layout.length:g} mm",
            m,
        )
    if not layout.chambers:
        return LayoutError("chambers", "a module needs at least one chamber", m)
    r_o, r_l = body.outer_diameter / 2, body.lumen_diameter / 2
    slots = body.slot_centres()
    r_s = body.slot_diameter / 2
    for j, c in enumerate(layout.chambers):
        name = chamber_name(m, j)
        r_i, r_w, rho = c.inner_diameter / 2, c.outer_diameter / 2, c.circle_diameter / 2
        if not 0 < r_i < r_w:
            return LayoutError("inner", f"{name}: the cavity must be > 0 and smaller than its fiber wall", m, j)
        walls = [
            (r_o - rho - r_i, r_o - rho - r_w, "the outer surface"),
            (rho - r_i - r_l, rho - r_w - r_l, "the lumen"),
        ]
        walls += [
            (_gap(c.centre, r_i, s, r_s), _gap(c.centre, r_w, s, r_s), f"the slot at {a:g}°")
            for s, a in zip(slots, body.slot_angles_deg)
        ]
        for cavity_wall, fiber_gap, what in walls:
            if cavity_wall < MIN_WALL_MM - 1e-12:
                return LayoutError(
                    "circle", f"{name}: {cavity_wall:.3g} mm of wall to {what}, less than {MIN_WALL_MM:g} mm", m, j
                )
            if fiber_gap <= _TOUCH:
                return LayoutError("outer", f"{name}: the fiber wall reaches {what}", m, j)
        for k in range(j):
            other = layout.chambers[k]
            wall = _gap(c.centre, r_i, other.centre, other.inner_diameter / 2)
            if wall < MIN_WALL_MM - 1e-12:
                return LayoutError(
                    "angles",
                    f"{chamber_name(m, k)} and {name} overlap ({wall:.3g} mm of wall between them, at least {MIN_WALL_MM:g} mm)",
                    m,
                    j,
                )
            if _gap(c.centre, r_w, other.centre, other.outer_diameter / 2) <= _TOUCH:
                return LayoutError("outer", f"the fiber walls of {chamber_name(m, k)} and {name} touch", m, j)
    return None


def shared_section_problem(layouts: tuple[ModuleLayout, ...]) -> LayoutError | None:
    """A chamber whose wall crosses a different chamber of another module in the one shared
    cross-section, or None."""
    seen: list[tuple[int, int, Chamber]] = []
    for m, layout in enumerate(layouts):
        for j, c in enumerate(layout.chambers):
            for m0, j0, c0 in seen:
                if m0 == m or c.same_place(c0):
                    continue
                if _gap(c.centre, c.outer_diameter / 2, c0.centre, c0.outer_diameter / 2) <= _TOUCH:
                    return LayoutError(
                        "chambers",
                        f"{chamber_name(m, j)} crosses {chamber_name(m0, j0)} in the cross-section all modules share "
                        "(chambers of different modules must coincide or keep apart)",
                        m,
                        j,
                    )
            seen.append((m, j, c))
    return None
