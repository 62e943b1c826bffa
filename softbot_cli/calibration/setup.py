"""The one place that decides which model a command builds: kind, material, Young's modulus,
mesh and calibration.

- The controller's model (`controller_setup`; `softbot run`, the sweeps, `softbot identify`'s
  starting model, `softbot bench control`): the beam-reduced model, corotational linear material,
  the calibrated E, on the mesh its calibration was made on unless told otherwise;
  `controller_model` "hyper" (the hyper-reduced model, models/reduced/hyper.py, its fit shipped or
  cached under hyper.cache_dir()) or "plain" (every element); `kinematics` "rigid" (the beam's rigid
  cross-sections, the default) or "sections" (deformable cross-sections,
  models/reduced/deformable.py, hyper-reduced in deformable_hyper.py; its calibration
  reduced-sections-<n>module.yaml, its section modes and fits cached beside the hyper-reductions).
  The default model, for every caller, is `DEFAULT_CONTROLLER_MODEL`: hyper-reduced with rigid
  sections, plain with deformable ones (their hyper-reduced fit ships for one module only). An
  identified calibration (`softbot identify`) also gives the material, the pair gains and the
  mounting: gravity along Rᵀ e_z in the model, and its outputs mapped into the experiment frame
  (calibration/mounting.py MountedModel).
- A model for `simulate` and `bench` (`model_setup`): the full FEM at the paper's E = 100 kPa, or
  the reduced model at its calibrated E; `--young` overrides either.
- A simulated plant's robot (`plant_setup`): the full FEM (virtual rig) or the reduced model
  (reduced rig: the plain rigid-section model, or with the rig file's `reduced_kinematics:
  sections` the hyper-reduced deformable-section model) with the rig's mechanics; its E
  (`plant_young`) the rig file's, else the full FEM's 100 kPa for the virtual rig and the
  calibrated E of that kinematics for the reduced-model rig.

Every choice records where it came from (`young_source`), and `describe()` is what a run's /meta
keeps of it, the mesh's numeric resolution included.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal, cast

from softbot_cli.calibration.mounting import MountedModel, Mounting
from softbot_cli.calibration.store import DEFAULT_KINEMATICS, KINEMATICS, Calibration, find_calibration
from softbot_cli.config import to_dict
from softbot_cli.errors import UserError
from softbot_cli.mesh.presets import EXPERIMENT_MESH, get_preset, is_preset
from softbot_cli.mesh.resolve import resolve_mesh
from softbot_cli.mesh.tetmesh import TetMesh
from softbot_cli.models.base import FULL_YOUNG_KPA
from softbot_cli.models.full import FullModel
from softbot_cli.models.reduced.model import ReducedModel
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.robot.description import Design
from softbot_cli.robot.geometry import RobotGeometry

ModelKind = Literal["full", "reduced"]
ControllerModel = Literal["plain", "hyper"]
CONTROLLER_MODELS: tuple[str, ...] = ("plain", "hyper")
#: The controller's reduced model unless a command says otherwise, per kinematics.
DEFAULT_CONTROLLER_MODEL: dict[str, ControllerModel] = {"rigid": "hyper", "sections": "plain"}


@dataclass(frozen=True)
class ModelSetup:
    kind: ModelKind
    n_modules: int
    mesh: str  # a preset name or spec, or a mesh file
    mechanics: MechanicsConfig
    young_source: str
    calibration: Calibration | None = None
    frame_spacing: float | None = None
    mounting: Mounting | None = None  # identified: the model's outputs mapped into the experiment frame
    # reduced only: every element (a plant's, simulate's or bench's model) or hyper-reduced; the
    # controller's is chosen by controller_setup
    controller_model: ControllerModel = "plain"
    kinematics: str = DEFAULT_KINEMATICS  # reduced only: rigid or deformable ("sections") cross-sections
    basis: tuple[str, ...] = ()  # sections: the section modes (() = the robot size's default)
    geometry: RobotGeometry | None = None  # a robot design's (None: the paper's robot of n_modules)
    # sections, hyper-reduced: a simulated plant's model keeps every section coordinate
    # (deformable_hyper.py: the plant's accuracy); a controller's works in their subspace (subspace.py)
    plant: bool = False

    def __post_init__(self) -> None:
        if self.controller_model not in CONTROLLER_MODELS:
            raise UserError(
                f"controller model must be one of {', '.join(CONTROLLER_MODELS)}, got {self.controller_model!r}"
            )
        if self.kinematics not in KINEMATICS:
            raise UserError(f"reduced kinematics must be one of {', '.join(KINEMATICS)}, got {self.kinematics!r}")

    def build_mesh(self) -> TetMesh:
        return resolve_mesh(self.n_modules, self.mesh, self.geometry)

    def build(self, mesh: TetMesh | None = None, solver: str = "auto") -> Any:
        """The model (FullModel, ReducedModel, HyperReducedModel, SectionModel, SubspaceSectionModel
        or a plant's HyperSectionModel) on `mesh` (default: this setup's mesh). A hyper-reduced model's fit is
        read from (or, the first time, trained and written to) hyper.cache_dir()."""
        m = mesh if mesh is not None else self.build_mesh()
        if self.kind == "full":
            return FullModel(m, self.mechanics, solver=solver)
        if self.kinematics == "sections":
            from softbot_cli.models.reduced.deformable import SectionModel
            from softbot_cli.models.reduced.deformable_hyper import HyperSectionModel
            from softbot_cli.models.reduced.hyper import cache_dir
            from softbot_cli.models.reduced.subspace import SubspaceSectionModel

            cls: type = SectionModel
            if self.controller_model == "hyper":
                cls = HyperSectionModel if self.plant else SubspaceSectionModel
            sections = cls(m, self.mechanics, basis=self.basis or None, cache=cache_dir())
            return sections if self.mounting is None else MountedModel(sections, self.mounting)
        if self.controller_model == "hyper":
            from softbot_cli.models.reduced.hyper import HyperReducedModel, cache_dir

            model: ReducedModel = HyperReducedModel(
                m, self.mechanics, frame_spacing=self.frame_spacing, cache=cache_dir()
            )
        else:
            model = ReducedModel(m, self.mechanics, frame_spacing=self.frame_spacing)
        return model if self.mounting is None else MountedModel(model, self.mounting)

    def describe(self, mesh: TetMesh | None = None, model: Any = None) -> dict[str, Any]:
        """What a run's /meta keeps; with the built `model`, a hyper-reduced model's reduction
        (its size and training set) too."""
        d: dict[str, Any] = {
            "kind": self.kind,
            "material": self.mechanics.material,
            "young_kpa": self.mechanics.young_kpa,
            "young_source": self.young_source,
            "mesh": self.mesh,
            "mesh_spec": mesh_spec(self.mesh),
        }
        if mesh is not None:
            d.update(nodes=mesh.n_nodes, tetrahedra=int(len(mesh.tets)))
        if self.kind == "reduced":
            d["controller_model"] = self.controller_model
            d["kinematics"] = self.kinematics
            if model is not None and hasattr(model, "basis"):
                d["section_modes"] = model.describe()
            if model is not None and hasattr(model, "reduction"):
                d["reduction"] = model.describe()
        if self.calibration is not None:
            d["calibration"] = self.calibration.meta()
        if self.mounting is not None:
            d.update(pair_gains=list(self.mechanics.pair_efficiency), mounting=self.mounting.describe())
        return d


def mesh_spec(mesh: str) -> dict[str, Any] | str:
    """The numeric resolution of a preset (max_area, min_angle, dz, …), or the file name."""
    return to_dict(get_preset(mesh)) if is_preset(mesh) else str(mesh)


def controller_kind(controller_model: str | None, kinematics: str = DEFAULT_KINEMATICS) -> ControllerModel:
    """The controller's reduced model: `controller_model`, or (None) DEFAULT_CONTROLLER_MODEL."""
    if controller_model is None:
        return DEFAULT_CONTROLLER_MODEL.get(kinematics, "plain")  # an unknown kinematics: refused by ModelSetup
    return cast(ControllerModel, controller_model)  # checked in ModelSetup.__post_init__


def controller_setup(
    n_modules: int,
    mesh: str | None = None,
    calibration: str | None = None,
    controller_model: str | None = None,
    kinematics: str = DEFAULT_KINEMATICS,
    young_kpa: float | None = None,
    robot: Design | None = None,
) -> ModelSetup:
    """The controller's model: reduced (`controller_kind`: hyper-reduced or plain), calibrated E
    (the calibration of that kinematics is required); linear unless an identified calibration
    gives the material, its pair gains and mounting. `young_kpa` replaces the calibration's E by
    one resolved elsewhere (a sweep reads the calibration where it is planned, not on the worker).
    `robot`: a robot design (None: the paper's robot), its geometry and its own calibration."""
    cal = find_calibration(n_modules, calibration, kinematics, robot)
    chosen = mesh or cal.mesh or EXPERIMENT_MESH
    source = str(cal.path) if chosen == (cal.mesh or chosen) else f"{cal.path} (made on {cal.mesh}, used on {chosen})"
    mech = cal.mechanics()
    if young_kpa is not None and young_kpa != mech.young_kpa:
        mech, source = replace(mech, young_kpa=young_kpa), f"given ({cal.path} gives {cal.young_kpa:g} kPa)"
    return ModelSetup(
        "reduced",
        n_modules,
        chosen,
        mech,
        source,
        cal,
        mounting=cal.mounting,
        controller_model=controller_kind(controller_model, kinematics),
        kinematics=kinematics,
        basis=cal.basis,
        geometry=_geometry(robot),
    )


def model_setup(
    kind: ModelKind,
    n_modules: int,
    young_kpa: float | None = None,
    material: str = "linear",
    gravity: bool = True,
    mesh: str | None = None,
    calibration: str | None = None,
    frame_spacing: float | None = None,
    kinematics: str = DEFAULT_KINEMATICS,
    robot: Design | None = None,
    **mechanics: Any,
) -> ModelSetup:
    """A model for one static solve or a benchmark. The full model defaults to the `default` mesh
    and E = 100 kPa (a robot design's: its material); the reduced model (rigid or deformable
    sections, `kinematics`) to its calibration's E and mesh. `young_kpa` overrides E."""
    cal = None
    if kind == "reduced" and (young_kpa is None or mesh is None):
        cal = find_calibration(n_modules, calibration, kinematics, robot)
    design = _design(robot)
    E, source = _young(kind, young_kpa, "command line", cal, design)
    chosen = mesh or ("default" if kind == "full" else (cal.mesh if cal and cal.mesh else EXPERIMENT_MESH))
    mech = MechanicsConfig(material=material, young_kpa=E, gravity=gravity)  # type: ignore[arg-type]
    if design is not None:  # the design's silicone and fibers (its law where `material` does not say)
        own = {k: v for k, v in design.mechanics().items() if k not in ("young_kpa", "material")}
        mech = replace(mech, **own)
    if mechanics:
        mech = replace(mech, **mechanics)
    basis = cal.basis if cal is not None else ()
    setup = ModelSetup(kind, n_modules, chosen, mech, source, cal, frame_spacing, kinematics=kinematics, basis=basis)
    return replace(setup, geometry=_geometry(robot))


def plant_setup(
    kind: Literal["virtual", "reduced"],
    n_modules: int,
    mesh: str,
    rig_young_kpa: float | None,
    calibration: str | None = None,
    robot: Design | None = None,
    kinematics: str = DEFAULT_KINEMATICS,
    **mechanics: Any,
) -> ModelSetup:
    """A simulated plant's robot: the full FEM (virtual rig) or the reduced model (reduced rig:
    `kinematics` rigid, every element, or deformable sections, hyper-reduced) on `mesh`, with the
    rig's `mechanics` (MechanicsConfig fields) and E as `plant_young` gives it; `robot`: a robot
    design (None: the paper's robot)."""
    sections = kind == "reduced" and kinematics == "sections"
    cal = _plant_calibration(kind, n_modules, rig_young_kpa, calibration, robot, kinematics, need=sections)
    E, source = _young(_plant_model(kind), rig_young_kpa, "rig file", cal, _design(robot))
    mech = MechanicsConfig(young_kpa=E, **mechanics)
    setup = ModelSetup(_plant_model(kind), n_modules, mesh, mech, source, geometry=_geometry(robot))
    if sections:
        assert cal is not None
        setup = replace(setup, kinematics=kinematics, basis=cal.basis, controller_model="hyper", plant=True)
    return setup


def plant_young(
    kind: str,
    n_modules: int,
    rig_young_kpa: float | None,
    calibration: str | None = None,
    robot: Design | None = None,
    kinematics: str = DEFAULT_KINEMATICS,
) -> tuple[float, str]:
    """(E, source) of a simulated plant's robot (`kind` virtual or reduced; `robot`: a design,
    None: the paper's; `kinematics`: the reduced plant's cross-sections, whose calibration gives E)."""
    cal = _plant_calibration(kind, n_modules, rig_young_kpa, calibration, robot, kinematics)
    return _young(_plant_model(kind), rig_young_kpa, "rig file", cal, _design(robot))


def _plant_calibration(
    kind: str,
    n_modules: int,
    rig_young_kpa: float | None,
    calibration: str | None,
    robot: Design | None,
    kinematics: str,
    need: bool = False,
) -> Calibration | None:
    """The calibration a reduced plant takes E from (None when the rig file gives E, or for the
    full FEM); `need`: found all the same (the deformable sections' basis is the calibration's)."""
    if _plant_model(kind) != "reduced" or (rig_young_kpa is not None and not need):
        return None
    return find_calibration(n_modules, calibration, kinematics, robot)


def _plant_model(kind: str) -> ModelKind:
    return "full" if kind == "virtual" else "reduced"


def _young(
    kind: ModelKind, young_kpa: float | None, given_by: str, cal: Calibration | None, design: Design | None = None
) -> tuple[float, str]:
    """(E, source) of a model: `young_kpa` (given by `given_by`), else the full FEM's: the design's
    material, or the paper's value; else the calibration's."""
    if young_kpa is not None:
        return young_kpa, given_by
    if kind == "full" and design is not None:
        return design.spec.material.young_kpa, f"robot file {design.path}"
    if kind == "full":
        return FULL_YOUNG_KPA, "paper (full FEM)"
    assert cal is not None
    return cal.young_kpa, str(cal.path)


def _design(robot: Design | None) -> Design | None:
    """`robot` unless it is the paper's robot (whose defaults, calibrations and fits are today's)."""
    return None if robot is None or robot.is_paper else robot


def _geometry(robot: Design | None) -> RobotGeometry | None:
    """The geometry a setup carries: a design's, None for the paper's robot (built from n_modules)."""
    design = _design(robot)
    return None if design is None else design.geometry
