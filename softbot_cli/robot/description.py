"""Robot description files (YAML, docs/robots.md): a design -> `RobotGeometry`, material, fibers.

A file names the body (outer diameter, lumen, slots, clamp), a list of modules (length, caps,
frame spacing, chambers: count, positions, circle, cavity and fiber-wall diameters, fibers on or
off), the material, the fibers, the actuators (which chambers share one pressure line), the
passive chambers (in no actuator) and the trackers (named points on the axis: the tip, a module
junction, a height). Chambers are named `m<module>.c<chamber>`, both counted from 0, in the
order the module lists them. Shipped designs live in experiments/robots/ and are found by stem
(`paper-1module`, `three-chamber`, …).

`load_design(name_or_path)` reads a file through softbot_cli.config (unknown keys, wrong types
and bad values are a UserError naming the key) and then checks the design as a whole (the
layout rules of robot/layout.py, actuators, trackers), again naming the key, before anything
is meshed. A design that is the paper's robot yields exactly `RobotGeometry(n_modules=n)`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from softbot_cli import resources
from softbot_cli.config import ConfigValueError, check, from_dict, load, to_dict
from softbot_cli.errors import UserError
from softbot_cli.robot.geometry import RobotGeometry, paper_modules
from softbot_cli.robot.layout import Chamber, LayoutError, ModuleLayout, Tracker, chamber_name

MAX_MODULES = 20
MAX_CHAMBERS = 24  # per module


# --- the file's sections --------------------------------------------------------------------


@dataclass(frozen=True)
class SlotsSpec:
    """Actuation-pipe slots cut into the lumen wall (merged with the lumen into one hole)."""

    diameter_mm: float = 1.5  # D_s
    radius_mm: float = 2.6  # distance of the slot centres from the axis
    angles_deg: tuple[float, ...] = (60.0, 180.0, 300.0)  # positions about +z, from +x

    def __post_init__(self) -> None:
        check(self.diameter_mm > 0, "diameter_mm", f"must be > 0, got {self.diameter_mm}")
        check(self.radius_mm > 0, "radius_mm", f"must be > 0, got {self.radius_mm}")
        check(len(self.angles_deg) <= 12, "angles_deg", "at most 12 slots")


@dataclass(frozen=True)
class BodySpec:
    """The cross-section every module shares, and the clamp."""

    outer_diameter_mm: float = 11.5  # D_ro
    lumen_diameter_mm: float = 4.5  # D_ri: the central lumen, through the whole body
    clamp_length_mm: float = 5.0  # lowest part of module m0 held in the clamp (fixed)
    slots: SlotsSpec = field(default_factory=SlotsSpec)

    def __post_init__(self) -> None:
        check(self.outer_diameter_mm > 0, "outer_diameter_mm", f"must be > 0, got {self.outer_diameter_mm}")
        check(self.lumen_diameter_mm > 0, "lumen_diameter_mm", f"must be > 0, got {self.lumen_diameter_mm}")
        check(self.clamp_length_mm >= 0, "clamp_length_mm", f"must be ≥ 0, got {self.clamp_length_mm}")


@dataclass(frozen=True)
class ChambersSpec:
    """A module's chambers: all of one size, on one circle about the axis."""

    count: int
    angles_deg: tuple[float, ...] | None = None  # positions about +z from +x; default 360°·j / count
    circle_radius_mm: float = 4.0  # radius of the circle through the chamber centres (D_cp / 2)
    inner_diameter_mm: float = 1.5  # D_ci: the cavity
    outer_diameter_mm: float = 2.5  # D_co: the fiber-reinforced wall
    fibers: bool = True  # fiber rings on the cavity walls

    def __post_init__(self) -> None:
        check(1 <= self.count <= MAX_CHAMBERS, "count", f"must be 1 … {MAX_CHAMBERS}, got {self.count}")
        if self.angles_deg is not None:
            check(
                len(self.angles_deg) == self.count,
                "angles_deg",
                f"{len(self.angles_deg)} angles for {self.count} chambers",
            )
        check(self.circle_radius_mm > 0, "circle_radius_mm", f"must be > 0, got {self.circle_radius_mm}")
        check(self.inner_diameter_mm > 0, "inner_diameter_mm", f"must be > 0, got {self.inner_diameter_mm}")
        check(
            self.outer_diameter_mm > self.inner_diameter_mm,
            "outer_diameter_mm",
            f"must exceed inner_diameter_mm ({self.inner_diameter_mm:g}), got {self.outer_diameter_mm}",
        )

    def angles(self) -> tuple[float, ...]:
        if self.angles_deg is not None:
            return self.angles_deg
        return tuple(360.0 * j / self.count for j in range(self.count))


@dataclass(frozen=True)
class ModuleSpec:
    """One module along the axis."""

    chambers: ChambersSpec
    length_mm: float = 55.0  # L
    cap_lengths_mm: tuple[float, float] = (2.0, 2.0)  # closed chamber ends: [bottom, top]
    frame_spacing_mm: float = 5.0  # beam frames of the reduced model (approximate spacing)


@dataclass(frozen=True)
class MaterialSpec:
    """The silicone (the paper's Ecoflex 00-50, equivalent modulus of the full FEM)."""

    law: Literal["linear", "neohookean"] = "linear"  # linear: corotational; neohookean
    young_kpa: float = 100.0  # E
    poisson: float = 0.45  # ν
    density_kg_m3: float = 1070.0

    def __post_init__(self) -> None:
        check(0 < self.young_kpa, "young_kpa", f"must be > 0, got {self.young_kpa}")
        check(-1.0 < self.poisson < 0.5, "poisson", f"must be in (−1, 0.5), got {self.poisson}")
        check(self.density_kg_m3 >= 0, "density_kg_m3", f"must be ≥ 0, got {self.density_kg_m3}")


@dataclass(frozen=True)
class FiberSpec:
    """The fiber reinforcement: springs along the cavity wall's polygon in every mesh plane."""

    stiffness_n_per_mm: float = 100.0  # per spring segment; 0 turns every fiber off

    def __post_init__(self) -> None:
        check(self.stiffness_n_per_mm >= 0, "stiffness_n_per_mm", f"must be ≥ 0, got {self.stiffness_n_per_mm}")


@dataclass(frozen=True)
class ActuatorSpec:
    """One pressure line and the chambers it feeds."""

    name: str
    chambers: tuple[str, ...]  # chamber names, m<module>.c<chamber>

    def __post_init__(self) -> None:
        check(bool(self.name.strip()), "name", "must not be empty")
        check(len(self.chambers) > 0, "chambers", "needs at least one chamber")


@dataclass(frozen=True)
class TrackerSpec:
    """A named point on the axis: `at` tip | junction-<k> (the bottom of module m<k>), or `z_mm`."""

    name: str
    at: str | None = None
    z_mm: float | None = None  # rest height on the axis (0 = clamp face)

    def __post_init__(self) -> None:
        check(bool(self.name.strip()), "name", "must not be empty")
        check((self.at is None) != (self.z_mm is None), "at", "give exactly one of at or z_mm")


@dataclass(frozen=True)
class RobotDescription:
    """A robot description file."""

    name: str
    modules: tuple[ModuleSpec, ...]
    actuators: tuple[ActuatorSpec, ...]
    body: BodySpec = field(default_factory=BodySpec)
    material: MaterialSpec = field(default_factory=MaterialSpec)
    fibers: FiberSpec = field(default_factory=FiberSpec)
    passive: tuple[str, ...] = ()  # chambers in no actuator (hollow, never pressurised)
    trackers: tuple[TrackerSpec, ...] = (TrackerSpec("tip", at="tip"),)
    notes: str = ""  # free text

    def __post_init__(self) -> None:
        check(
            0 < len(self.modules) <= MAX_MODULES, "modules", f"needs 1 … {MAX_MODULES} modules, got {len(self.modules)}"
        )
        check(len(self.actuators) > 0, "actuators", "needs at least one actuator")
        check(len(self.trackers) > 0, "trackers", "needs at least one tracker")
        _unique([a.name for a in self.actuators], "actuators", "actuator")
        _unique([t.name for t in self.trackers], "trackers", "tracker")


def _unique(names: list[str], key: str, what: str) -> None:
    for i, n in enumerate(names):
        check(n not in names[:i], f"{key}[{i}].name", f"{what} name {n!r} is used twice")


# --- a checked design ---------------------------------------------------------------------


@dataclass(frozen=True)
class Design:
    """A checked robot description: the file, what it says, and the geometry it yields."""

    path: Path
    spec: RobotDescription
    geometry: RobotGeometry
    text: str = ""  # the file as read

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def paper_modules(self) -> int | None:
        """n when the design is the paper's robot of n = 1 or 2 modules, else None."""
        return paper_modules(self.geometry)

    @property
    def is_paper(self) -> bool:
        """True for the paper's robot: its geometry and its silicone and fibers (its shipped
        calibrations, rig values and defaults apply)."""
        return self.paper_modules is not None and self.mechanics() == _mechanics(MaterialSpec(), FiberSpec())

    @property
    def sha256(self) -> str:
        """Of the file's text as read (what a run's /meta records with the text)."""
        return hashlib.sha256(self.text.encode()).hexdigest()

    @property
    def content_sha256(self) -> str:
        """Of the design's canonical content: every key with its value, defaults filled in, as
        sorted JSON, without `notes`. Comments, layout, key order and free text leave it unchanged;
        any value that changes the robot changes it (what a calibration is checked against)."""
        return content_sha256(self.spec)

    def meta(self) -> dict[str, Any]:
        """What a run's /meta and a calibration record of the design: name, file, hash, content."""
        return {"name": self.name, "file": str(self.path), "sha256": self.sha256, "content": self.text}

    def actuator_names(self) -> list[str]:
        return [a.name for a in self.spec.actuators]

    def mechanics(self) -> dict[str, Any]:
        """The MechanicsConfig fields the design sets (material and fibers)."""
        return _mechanics(self.spec.material, self.spec.fibers)


def _mechanics(m: MaterialSpec, fibers: FiberSpec) -> dict[str, Any]:
    return {
        "material": m.law,
        "young_kpa": m.young_kpa,
        "poisson": m.poisson,
        "density_kg_m3": m.density_kg_m3,
        "fiber_stiffness_n_per_mm": fibers.stiffness_n_per_mm,
    }


def content_sha256(spec: RobotDescription) -> str:
    """SHA-256 of a description's canonical content (Design.content_sha256)."""
    data = {k: v for k, v in to_dict(spec).items() if k != "notes"}
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def load_design(name_or_path: str | Path) -> Design:
    """The checked design of a description file or of a shipped design's stem (UserError naming
    the file and the key of the first problem)."""
    path = resources.find(resources.ROBOTS, name_or_path, "robot design")
    spec = load(RobotDescription, path)
    return Design(path, spec, design_geometry(spec, str(path)), path.read_text(encoding="utf-8"))


def design_from_dict(data: dict[str, Any], path: str | Path, where: str) -> Design:
    """The checked design of a description given as plain data (a design sweep's point), to be
    written to `path`; UserError naming `where` and the key of the first problem."""
    import yaml

    spec = from_dict(RobotDescription, data, where)
    geometry = design_geometry(spec, where)
    return Design(Path(path), spec, geometry, yaml.safe_dump(data, sort_keys=False))


def resolve_design(robot: str | Path | None, n_modules: int | None = None, option: str = "--robot") -> Design:
    """The design a command runs: `robot` (a file or a shipped stem), else the paper's robot of
    `n_modules` (default 1) modules. UserError when the design's module count is not `n_modules`."""
    if robot is None:
        return load_design(f"paper-{n_modules or 1}module")
    design = load_design(robot)
    n = design.geometry.n_modules
    if n_modules is not None and n != n_modules:
        raise UserError(
            f"{option}: {design.name} has {n} module{'s' if n != 1 else ''}, "
            f"but {n_modules} module{'s are' if n_modules != 1 else ' is'} asked for"
        )
    return design


def design_geometry(spec: RobotDescription, where: str) -> RobotGeometry:
    """The RobotGeometry of `spec`: the paper's fields where they describe it (so the paper's robot
    is exactly RobotGeometry(n_modules=n)), explicit layouts, actuators and trackers otherwise."""
    layouts = tuple(_layout(m) for m in spec.modules)
    spacings = {m.frame_spacing_mm for m in spec.modules}
    common = spacings.pop() if len(spacings) == 1 else None
    if common is not None:
        layouts = tuple(dataclasses.replace(lay, frame_spacing=None) for lay in layouts)
    b = spec.body
    fields: dict[str, Any] = {
        "n_modules": len(layouts),
        "outer_diameter": b.outer_diameter_mm,
        "lumen_diameter": b.lumen_diameter_mm,
        "slot_diameter": b.slots.diameter_mm,
        "slot_radius": b.slots.radius_mm,
        "slot_angles_deg": b.slots.angles_deg,
        "clamp_length": b.clamp_length_mm,
        "frame_spacing": 5.0 if common is None else common,
    }
    geom = _checked(where, lambda: RobotGeometry(**fields, layouts=layouts))
    geom = _paper_form(fields, layouts) or geom
    trackers = tuple(_tracker(geom, t, i, where) for i, t in enumerate(spec.trackers))
    actuators = _actuators(spec, geom, where)
    return _checked(where, lambda: _with(geom, actuators=actuators, trackers=trackers))


def _layout(m: ModuleSpec) -> ModuleLayout:
    c = m.chambers
    chambers = tuple(
        Chamber(a, 2 * c.circle_radius_mm, c.inner_diameter_mm, c.outer_diameter_mm, c.fibers) for a in c.angles()
    )
    return ModuleLayout(m.length_mm, m.cap_lengths_mm[0], m.cap_lengths_mm[1], chambers, m.frame_spacing_mm)


def _paper_fields(layouts: tuple[ModuleLayout, ...]) -> dict[str, Any]:
    """RobotGeometry's per-module fields from module m0 when it can say it in them (else {})."""
    lay = layouts[0]
    first = lay.chambers[0]
    if lay.cap_bottom != lay.cap_top or not all(
        (c.circle_diameter, c.inner_diameter, c.outer_diameter, c.fibers)
        == (first.circle_diameter, first.inner_diameter, first.outer_diameter, True)
        for c in lay.chambers
    ):
        return {}
    return {
        "chamber_inner_diameter": first.inner_diameter,
        "chamber_outer_diameter": first.outer_diameter,
        "chamber_circle_diameter": first.circle_diameter,
        "chamber_angles_deg": tuple(c.angle_deg for c in lay.chambers),
        "module_length": lay.length,
        "cap_length": lay.cap_bottom,
    }


def _paper_form(fields: dict[str, Any], layouts: tuple[ModuleLayout, ...]) -> RobotGeometry | None:
    """The geometry of `layouts` said in RobotGeometry's per-module fields, when they can say it."""
    paper = _paper_fields(layouts)
    if not paper:
        return None
    try:
        geom = RobotGeometry(**fields, **paper)
    except ConfigValueError:
        return None
    return geom if geom.module_layouts == layouts else None


def _with(geom: RobotGeometry, **explicit: Any) -> RobotGeometry:
    """`geom` with the explicit actuators and trackers that differ from its defaults."""
    defaults = {"actuators": geom.actuator_sets, "trackers": geom.tracker_points}
    changes = {k: v for k, v in explicit.items() if v != defaults[k]}
    return dataclasses.replace(geom, **changes) if changes else geom


_YAML_KEY = {
    "lumen": "body.lumen_diameter_mm",
    "slots": "body.slots",
    "clamp": "body.clamp_length_mm",
    "angles": "chambers.angles_deg",
    "circle": "chambers.circle_radius_mm",
    "inner": "chambers.inner_diameter_mm",
    "outer": "chambers.outer_diameter_mm",
    "chambers": "chambers",
    "caps": "cap_lengths_mm",
    "length": "length_mm",
    "frame_spacing": "frame_spacing_mm",
}


def _checked(where: str, build: Any) -> RobotGeometry:
    """build(), with a broken layout rule reported under the description file's key."""
    try:
        return build()
    except LayoutError as e:
        raise UserError(f"{where}: {_key_of(e)}: {e.message}") from None
    except ConfigValueError as e:
        raise UserError(f"{where}: {e.key}: {e.message}") from None


def _key_of(e: LayoutError) -> str:
    if e.part in ("trackers", "actuators"):
        return e.part if e.index is None else f"{e.part}[{e.index}]"
    key = _YAML_KEY[e.part]
    return key if key.startswith("body.") or e.module is None else f"modules[{e.module}].{key}"


# --- names: trackers and chambers ------------------------------------------------------------

_JUNCTION = re.compile(r"^junction-(\d+)$")
_CHAMBER = re.compile(r"^m(\d+)\.c(\d+)$")


def _tracker(geom: RobotGeometry, t: TrackerSpec, i: int, where: str) -> Tracker:
    if t.z_mm is not None:
        return Tracker(t.name, t.z_mm)
    at = (t.at or "").strip()
    if at == "tip":
        return Tracker(t.name, geom.tip_z)
    mt = _JUNCTION.match(at)
    if mt and 1 <= int(mt.group(1)) < geom.n_modules:
        return Tracker(t.name, geom.module_z_range(int(mt.group(1)))[0])
    junctions = f"junction-1 … junction-{geom.n_modules - 1}" if geom.n_modules > 1 else "no junction: one module"
    raise UserError(f"{where}: trackers[{i}].at: {at[:40]!r} is not tip or a module junction ({junctions})")


def _chamber(geom: RobotGeometry, text: str, key: str, where: str) -> int:
    mt = _CHAMBER.match(text.strip())
    if not mt:
        raise UserError(f"{where}: {key}: {text[:40]!r} is not a chamber name like m0.c1")
    m, j = int(mt.group(1)), int(mt.group(2))
    if m >= geom.n_modules:
        raise UserError(f"{where}: {key}: {text} names module m{m}, but the robot has m0 … m{geom.n_modules - 1}")
    count = len(geom.module_chambers(m))
    if j >= count:
        raise UserError(
            f"{where}: {key}: no chamber {text} (module m{m} has {count}: {chamber_name(m, 0)} … {chamber_name(m, count - 1)})"
        )
    return geom.chamber_index(m, j)


def _actuators(spec: RobotDescription, geom: RobotGeometry, where: str) -> tuple[tuple[int, ...], ...]:
    """Global chamber indices of every actuator; every chamber is in exactly one actuator or passive."""
    owner: dict[int, str] = {}
    out = []
    for i, a in enumerate(spec.actuators):
        chambers = []
        for j, text in enumerate(a.chambers):
            key = f"actuators[{i}].chambers[{j}]"
            c = _chamber(geom, text, key, where)
            if c in owner:
                raise UserError(f"{where}: {key}: {text} is already fed by {owner[c]}")
            owner[c] = f"actuator {a.name!r}"
            chambers.append(c)
        out.append(tuple(chambers))
    for j, text in enumerate(spec.passive):
        key = f"passive[{j}]"
        c = _chamber(geom, text, key, where)
        if c in owner:
            raise UserError(f"{where}: {key}: {text} is fed by {owner[c]}, so it is not passive")
        owner[c] = "passive"
    for c in range(geom.n_chambers):
        if c not in owner:
            raise UserError(
                f"{where}: actuators: chamber {geom.chamber_name(c)} is in no actuator "
                "(add it to one, or list it under passive to leave it unpressurised)"
            )
    return tuple(out)
