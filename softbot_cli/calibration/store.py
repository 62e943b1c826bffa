"""Calibration files: what `softbot calibrate` and `softbot identify` write and every command reads.

A calibration file holds the reduced model's fitted Young's modulus (`young_kpa`), the fit's
errors, and `settings` (modules, mesh, the full model or the log it was fitted against). An
identified calibration (`softbot identify`, docs/identification.md) adds `material`, `pair_gains`
(a force-per-kPa factor per pair) and `mounting` (`rotation_deg` about +x and +y, `offset_mm`):
the controller's model then uses them (calibration/setup.py). A file is found by the search path
of `softbot_cli.resources` (the `--calibration` file, ./calibration/, the shipped one).

This module knows the files, not the fits: each fit makes the document of its result
(fit.write_calibration, identify.identification_document) and writes it with `write_document`.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import yaml

from softbot_cli.calibration.mounting import Mounting
from softbot_cli.config import check, from_dict, load_yaml
from softbot_cli.errors import UserError
from softbot_cli.mesh.presets import get_preset
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.outputs import write_text
from softbot_cli.resources import calibration_search

if TYPE_CHECKING:
    from softbot_cli.robot.description import Design

# the reduced model's cross-sections: rigid, or deformable (models/reduced/deformable.py)
KINEMATICS = ("rigid", "sections")
#: The cross-sections of the controller's and the reduced plant's model where a command, a rig, run
#: or sweep file does not say (every default of the package is this one). A calibration file
#: without the setting is rigid: that is the file format's, not this default.
DEFAULT_KINEMATICS: Final = "rigid"
IDENTIFIED_KEYS = ("material", "pair_gains", "mounting", "actuators", "provenance")
#: Keys every calibration file has (`write_calibration`, `identification_document`): a file
#: without them is cut short or not a calibration.
REQUIRED_KEYS = ("young_kpa", "settings")


@dataclass(frozen=True)
class Calibration:
    """A calibration file as read: the E it gives and what it was made on."""

    path: Path
    young_kpa: float
    n_modules: int | None
    mesh: str | None
    data: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    material: str = "linear"
    pair_gains: tuple[float, ...] = ()  # () = all 1
    mounting: Mounting | None = None  # None: the robot frame is the experiment frame
    kinematics: str = "rigid"  # the reduced model it was fitted for (settings.kinematics)
    basis: tuple[str, ...] = ()  # its section modes (settings.basis; () = the size's default)
    robot: str | None = None  # the design it was made for (settings.robot; None: the paper's robot)
    robot_hashes: tuple[str | None, str | None] = (None, None)  # settings.robot_content_sha256, robot_sha256
    sha256: str = ""  # of the file's bytes as read
    found: str = "--calibration"  # how it was chosen: --calibration | ./calibration/ | shipped

    @property
    def design(self) -> str | None:
        """The design it was made for, None for the paper's robot (no settings.robot, or the
        paper's design of its module count)."""
        return None if self.robot in (None, paper_name(self.n_modules or 0)) else self.robot

    def made_for(self, n_modules: int) -> str:
        """The name of the design it was made for."""
        return self.design or paper_name(self.n_modules or n_modules)

    def meta(self) -> dict[str, Any]:
        """What a run's /meta records of it: its absolute path, SHA-256 and how it was found."""
        keep = {k: v for k, v in self.data.items() if k in ("errors_after_mm", "settings", "created", *IDENTIFIED_KEYS)}
        return {
            "file": str(self.path),
            "sha256": self.sha256,
            "found": self.found,
            "source": str(self.path),
            "young_kpa": self.young_kpa,
            **keep,
        }

    def summary(self) -> dict[str, Any]:
        """What a run's summary says of it (file, sha256, found, young_kpa)."""
        return {"file": str(self.path), "sha256": self.sha256, "found": self.found, "young_kpa": self.young_kpa}

    def line(self) -> str:
        """One line naming the file a command uses and how it was chosen."""
        how = {
            "--calibration": "given with --calibration",
            "./calibration/": "found in ./calibration/, ahead of the shipped one",
            "shipped": "shipped with softbot",
        }.get(self.found, self.found)
        return f"calibration: {self.path} (E = {self.young_kpa:g} kPa; {how})"

    def mechanics(self) -> MechanicsConfig:
        """The controller model's mechanics this calibration gives: material, E, pair gains, and
        gravity along Rᵀ e_z in the robot frame of an identified mounting."""
        gravity = self.mounting.gravity_direction() if self.mounting is not None else (0.0, 0.0, 1.0)
        return MechanicsConfig(
            material=self.material,  # type: ignore[arg-type]
            young_kpa=self.young_kpa,
            pair_efficiency=self.pair_gains,
            gravity_direction=gravity,
        )


def paper_name(n_modules: int) -> str:
    """The shipped design of the paper's robot of `n_modules` modules (what a calibration of it records)."""
    return f"paper-{n_modules}module"


_HEX64 = re.compile(r"^[0-9a-f]{64}$")

#: Largest Young's modulus a calibration may give (1 GPa; the robot's silicone is ~100 kPa).
MAX_YOUNG_KPA = 1e6


@dataclass(frozen=True)
class CalibrationFile:
    """The schema of a calibration file (what fit.write_calibration writes). Only young_kpa and
    settings.modules / settings.mesh are used; the rest is the fit's record."""

    young_kpa: float
    initial_young_kpa: float | None = None
    iterations: int | None = None
    converged: bool | None = None
    errors_before_mm: dict[str, Any] = field(default_factory=dict)
    errors_after_mm: dict[str, Any] = field(default_factory=dict)
    targets_mm: Any = None
    history: Any = None
    settings: dict[str, Any] = field(default_factory=dict)
    software: Any = None
    created: Any = None
    # an identification's fields (softbot identify; read by Calibration)
    material: Any = None
    pair_gains: Any = None
    mounting: Any = None
    identification: Any = None
    actuators: Any = None
    provenance: Any = None

    def __post_init__(self) -> None:
        check(
            0.0 < self.young_kpa <= MAX_YOUNG_KPA,
            "young_kpa",
            f"must be a finite number in (0, {MAX_YOUNG_KPA:g}] kPa, got {self.young_kpa!r}",
        )
        modules = self.settings.get("modules")
        check(
            modules is None or (type(modules) is int and 1 <= modules <= 20),
            "settings.modules",
            f"must be a number of modules, 1 … 20, got {modules!r}",
        )
        robot = self.settings.get("robot")
        check(robot is None or isinstance(robot, str), "settings.robot", f"must be a design name, got {robot!r}")
        for key in ("robot_content_sha256", "robot_sha256"):
            digest = self.settings.get(key)
            check(
                digest is None or (isinstance(digest, str) and _HEX64.match(digest) is not None),
                f"settings.{key}",
                f"must be a SHA-256 (64 hex digits), got {digest!r}",
            )
        actuators = self.settings.get("actuators")
        check(
            actuators is None or (type(actuators) is int and actuators >= 1),
            "settings.actuators",
            f"must be a number of actuators, got {actuators!r}",
        )
        mesh = self.settings.get("mesh")
        check(mesh is None or isinstance(mesh, str), "settings.mesh", f"must be a mesh name, got {mesh!r}")
        kin = self.settings.get("kinematics", "rigid")
        check(kin in KINEMATICS, "settings.kinematics", f"must be one of {', '.join(KINEMATICS)}, got {kin!r}")
        basis = self.settings.get("basis", [])
        check(
            isinstance(basis, list) and all(isinstance(b, str) for b in basis),
            "settings.basis",
            f"must be a list of section mode sets, got {basis!r}",
        )


def read_calibration(path: str | Path) -> Calibration:
    """Read a calibration file; UserError naming the file and the key when it is not one."""
    p = Path(path).absolute()
    if not p.is_file():
        raise UserError(f"{path}: no such calibration file")
    data = load_yaml(p)
    if not data:
        raise UserError(f"{p}: empty (not a softbot calibration file; it needs young_kpa)")
    cal = from_dict(CalibrationFile, data, str(p))
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise UserError(f"{p}: missing {', '.join(missing)} (cut short, or not a softbot calibration file)")
    _check_mesh(p, cal.settings.get("mesh"))
    modules = cal.settings.get("modules")
    mesh = cal.settings.get("mesh")
    return Calibration(
        p,
        cal.young_kpa,
        modules,
        mesh,
        data,
        _material(p, data.get("material", "linear")),
        _gains(p, data.get("pair_gains"), cal.settings.get("actuators") or (3 * modules if modules else None)),
        _mounting(p, data.get("mounting")),
        cal.settings.get("kinematics", "rigid"),
        tuple(cal.settings.get("basis", [])),
        robot=cal.settings.get("robot"),
        robot_hashes=(cal.settings.get("robot_content_sha256"), cal.settings.get("robot_sha256")),
        sha256=hashlib.sha256(p.read_bytes()).hexdigest(),
    )


def _check_mesh(p: Path, mesh: str | None) -> None:
    """settings.mesh names a preset (or a preset spec), else a mesh file: a name that is neither
    is an error naming the file and the key."""
    if mesh is None or Path(mesh).suffix:
        return  # a mesh file: read (and checked) when a model is built on it
    try:
        get_preset(mesh)
    except UserError as e:
        raise UserError(f"{p}: settings.mesh: {e}") from None


def _material(p: Path, value: Any) -> str:
    if value not in ("linear", "neohookean"):
        raise UserError(f"{p}: material: must be 'linear' or 'neohookean', got {value!r}")
    return str(value)


def _numbers(p: Path, key: str, value: Any, n: int | None) -> tuple[float, ...]:
    ok = isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    if not ok or (n is not None and len(value) != n) or not all(abs(float(v)) < float("inf") for v in value):
        count = f"{n} " if n is not None else ""
        raise UserError(f"{p}: {key}: expected a list of {count}finite numbers, got {value!r}")
    return tuple(float(v) for v in value)


def _gains(p: Path, value: Any, n_actuators: int | None) -> tuple[float, ...]:
    if value is None:
        return ()
    gains = _numbers(p, "pair_gains", value, n_actuators)
    if not all(g > 0 for g in gains):
        raise UserError(f"{p}: pair_gains: must all be > 0, got {list(gains)}")
    return gains


def _mounting(p: Path, value: Any) -> Mounting | None:
    if value is None:
        return None
    if not isinstance(value, dict) or set(value) - {"rotation_deg", "offset_mm"}:
        raise UserError(f"{p}: mounting: expected a mapping with rotation_deg and offset_mm, got {value!r}")
    rot = _numbers(p, "mounting.rotation_deg", value.get("rotation_deg", [0.0, 0.0]), 2)
    off = _numbers(p, "mounting.offset_mm", value.get("offset_mm", [0.0, 0.0, 0.0]), 3)
    if not all(abs(a) < 45 for a in rot):
        raise UserError(f"{p}: mounting.rotation_deg: must be below 45°, got {list(rot)}")
    return Mounting((rot[0], rot[1]), (off[0], off[1], off[2]))


def find_calibration(
    n_modules: int,
    path: str | Path | None = None,
    kinematics: str = DEFAULT_KINEMATICS,
    robot: Design | None = None,
) -> Calibration:
    """The calibration of the `kinematics` reduced model for an `n_modules` robot (the design
    `robot`; None: the paper's): `path`, else the first file of the search path. UserError when
    there is none, or when the file was made for another robot, module count or kinematics."""
    design = None if robot is None or robot.is_paper else robot.name
    if path is not None:
        cal = read_calibration(path)
    else:
        search = calibration_search(n_modules, kinematics, design)
        found = next((p for p in search if p.is_file()), None)
        if found is None:
            flag = "" if kinematics == DEFAULT_KINEMATICS else f" --reduced-kinematics {kinematics}"
            which = f"--robot {design}" if design else f"--modules {n_modules}"
            raise UserError(
                f"no calibration for {design or f'{n_modules} module(s)'} (looked in {', '.join(map(str, search))}); "
                f"run `softbot calibrate {which}{flag}` or pass --calibration FILE"
            )
        shipped = search[-1]  # in a checkout, ./calibration/ may be the shipped folder itself
        is_shipped = found == shipped or (shipped.is_file() and found.samefile(shipped))
        cal = replace(read_calibration(found), found="shipped" if is_shipped else "./calibration/")
    made, wanted = cal.made_for(n_modules), design or paper_name(n_modules)
    if cal.design != design and made != wanted:
        raise UserError(
            f"{cal.path}: a calibration for the robot {made}, not {wanted}; "
            f"run `softbot calibrate --robot {wanted}` or pass --calibration with a calibration of {wanted}"
        )
    if robot is not None and design is not None and not _same_version(cal, robot):
        raise UserError(
            f"{cal.path}: made for a different version of the design {wanted} ({robot.path} has changed "
            f"since); run `softbot calibrate --robot {robot.path} --force` to recalibrate it"
        )
    if cal.n_modules is not None and cal.n_modules != n_modules:
        raise UserError(
            f"{cal.path}: calibrated for {cal.n_modules} module(s), not {n_modules}; "
            f"pass --calibration with a {n_modules}-module file"
        )
    if cal.kinematics != kinematics:
        raise UserError(
            f"{cal.path}: a calibration of the {cal.kinematics} reduced model, not the {kinematics} one "
            f"(--reduced-kinematics {cal.kinematics}, or a calibration made with --reduced-kinematics {kinematics})"
        )
    return cal


def robot_record(robot: Design, n_actuators: int) -> dict[str, Any]:
    """What a calibration's settings record of a design other than the paper's: its name, the
    SHA-256 of its canonical content and of its file, its actuators (find_calibration checks them)."""
    return {
        "robot": robot.name,
        "robot_content_sha256": robot.content_sha256,
        "robot_sha256": robot.sha256,
        "actuators": n_actuators,
    }


def _same_version(cal: Calibration, robot: Design) -> bool:
    """Whether `cal` was made for this version of the design of its name: the recorded canonical
    content hash is the design's; without one (a calibration made before content hashes), the
    recorded file hash, if any. A calibration of the paper's robot is not one of a changed paper
    design (it records no design, and an unchanged paper design is the paper's robot)."""
    if cal.design is None:
        return False
    content, text = cal.robot_hashes
    if content is not None:
        return content == robot.content_sha256
    return text is None or text == robot.sha256


def write_document(doc: dict[str, Any], path: Path, force: bool = True) -> None:
    """Write a calibration document: to a temporary name, then renamed, so a reader never sees half
    a file. Without `force` an existing file is refused (UserError)."""
    write_text(path, yaml.safe_dump(doc, sort_keys=False), force=force)
