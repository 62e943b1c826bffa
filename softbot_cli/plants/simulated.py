"""Simulated rigs (docs/design.md §13): `virtual` (the full FEM robot) and `reduced` (the reduced model), both
with the same deliberate, frozen differences from the controller's model:

- Neo-Hookean material (the controller uses the corotational linear one);
- pair efficiencies (force per kPa) ×[1.05, 0.95, 1.00], module 2 ×[0.97, 1.03, 1.00] (a robot with
  more actuators than listed takes the list again from its start: `actuator_efficiencies`);
- mounting tilt 1.0° about +x (the robot's base frame is rotated in the experiment frame, so gravity
  acts slightly sideways in the robot and every position is seen rotated);
- pressure regulator: 12-bit command resolution over 0–400 kPa, first-order lag τ = 0.15 s;
- tracker: Gaussian noise σ = 0.25 mm per axis, seeded; the noiseless truth is recorded too.

Those numbers are the frozen defaults in `VirtualRigConfig` and `experiments/rig-virtual.yaml`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from softbot_cli.calibration.setup import plant_setup
from softbot_cli.calibration.store import DEFAULT_KINEMATICS
from softbot_cli.config import check, to_dict
from softbot_cli.mesh.presets import EXPERIMENT_MESH
from softbot_cli.mesh.resolve import resolve_mesh
from softbot_cli.models.full import FullModel
from softbot_cli.models.reduced.rotations import exp_so3
from softbot_cli.plants.base import Measurement
from softbot_cli.robot.description import resolve_design

_REDUCED_PLANT = {"rigid": "reduced FEM", "sections": "reduced FEM, deformable sections, hyper-reduced"}


@dataclass(frozen=True)
class VirtualRigConfig:
    material: Literal["linear", "neohookean"] = "neohookean"
    young_kpa: float | None = None  # None: 100 kPa (virtual, full FEM) / calibrated E (reduced plant)
    poisson: float = 0.45
    fiber_stiffness_n_per_mm: float = 100.0
    gravity: bool = True
    # force per kPa of each actuator, in order: pair_efficiency then pair_efficiency_module2 (the
    # paper's module 1 pairs 0, 1, 2, then module 2's 3, 4, 5); either list may be of any length,
    # and an actuator beyond the listed ones takes the list again from its start
    # (`actuator_efficiencies`: module 3 of three-pair modules repeats module 1's values)
    pair_efficiency: tuple[float, ...] = (1.05, 0.95, 1.00)
    pair_efficiency_module2: tuple[float, ...] = (0.97, 1.03, 1.00)
    tilt_deg: float = 1.0
    tilt_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    regulator_tau_s: float = 0.15
    regulator_max_kpa: float = 400.0
    regulator_bits: int = 12
    tracker_noise_mm: float = 0.25
    mesh: str = EXPERIMENT_MESH
    # the reduced plant's cross-sections: rigid (the plain beam-reduced model) or deformable
    # (`sections`: the hyper-reduced deformable-section model at its calibration's E, fitted with
    # this rig's material and efficiencies on first use); the virtual rig ignores it
    reduced_kinematics: Literal["rigid", "sections"] = DEFAULT_KINEMATICS

    def __post_init__(self) -> None:
        check(self.young_kpa is None or 0 < self.young_kpa <= 1e6, "young_kpa", "must be in (0, 1e6] kPa")
        check(-1.0 < self.poisson < 0.5, "poisson", f"must be in (-1, 0.5), got {self.poisson}")
        check(0 <= self.fiber_stiffness_n_per_mm <= 1e6, "fiber_stiffness_n_per_mm", "must be in [0, 1e6] N/mm")
        listed = self.pair_efficiency + self.pair_efficiency_module2
        check(len(listed) > 0, "pair_efficiency", "needs at least one factor (with pair_efficiency_module2)")
        check(all(0 < e <= 10 for e in listed), "pair_efficiency", "factors must be in (0, 10]")
        check(abs(self.tilt_deg) < 45, "tilt_deg", "must be below 45°")
        check(bool(np.linalg.norm(self.tilt_axis) > 0), "tilt_axis", "must be non-zero")
        check(0 <= self.regulator_tau_s <= 100, "regulator_tau_s", "must be in [0, 100] s")
        check(0 < self.regulator_max_kpa <= 1000, "regulator_max_kpa", "must be in (0, 1000]")
        check(1 <= self.regulator_bits <= 24, "regulator_bits", "must be in 1 … 24")
        check(0 <= self.tracker_noise_mm <= 100, "tracker_noise_mm", "must be in [0, 100] mm")

    def actuator_efficiencies(self, n_actuators: int) -> tuple[float, ...]:
        """The efficiency of each of `n_actuators` actuators in order: pair_efficiency then
        pair_efficiency_module2, repeated from the start for actuators beyond the listed ones (the
        shipped six values: the paper's one module takes the first three, two modules all six, three
        modules of three pairs module 1's values again for module 3)."""
        listed = self.pair_efficiency + self.pair_efficiency_module2
        return tuple(listed[k % len(listed)] for k in range(n_actuators))

    def tilt_matrix(self) -> NDArray[np.float64]:
        axis = np.asarray(self.tilt_axis, float)
        return exp_so3(np.deg2rad(self.tilt_deg) * axis / np.linalg.norm(axis))


class Regulator:
    """Proportional pressure regulators: 12-bit command quantisation over 0 … max, first-order lag."""

    def __init__(self, n: int, tau: float, max_kpa: float, bits: int):
        self.tau, self.max_kpa, self.levels = tau, max_kpa, 2**bits - 1
        self.applied = np.zeros(n)

    def quantise(self, command_kpa: NDArray[np.float64]) -> NDArray[np.float64]:
        c = np.clip(np.asarray(command_kpa, float), 0.0, self.max_kpa)
        return np.round(c / self.max_kpa * self.levels) * self.max_kpa / self.levels

    def step(self, command_kpa: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
        target = self.quantise(command_kpa)
        decay = np.exp(-dt / self.tau) if self.tau > 0 else 0.0
        self.applied = target + (self.applied - target) * decay
        return self.applied.copy()


def backbone_layers(rest_nodes: NDArray[np.float64], frame_z: NDArray[np.float64]) -> list[NDArray[np.int64]]:
    """The node layer at each beam-frame height (the meshes have one at every frame, docs/design.md §2)."""
    z = rest_nodes[:, 2]
    layers = [np.flatnonzero(np.abs(z - zf) < 1e-6) for zf in frame_z]
    return [idx for idx in layers if len(idx)]


def backbone_points(x: NDArray[np.float64], layers: list[NDArray[np.int64]]) -> NDArray[np.float64]:
    """(F, 3) the mean of each layer's nodes at positions `x`: the robot's deformed axis."""
    return np.stack([x[idx].mean(axis=0) for idx in layers])


class SimulatedPlant:
    """A Plant whose robot is a static model (full FEM or reduced), quasi-static at each period's end."""

    def __init__(
        self,
        kind: Literal["virtual", "reduced"],
        n_modules: int,
        seed: int = 0,
        config: VirtualRigConfig = VirtualRigConfig(),
        mesh: str | None = None,
        calibration: str | None = None,
        robot: str | None = None,
    ):
        self.kind, self.n_modules, self.seed, self.config = kind, n_modules, seed, config
        # a robot design (a file or shipped stem; None: the paper's robot of n_modules)
        self.design = None if robot is None else resolve_design(robot, n_modules)
        own = None if self.design is None or self.design.is_paper else self.design
        geometry = None if own is None else own.geometry
        self.n_pairs = 3 * n_modules if own is None else own.geometry.n_actuators
        self.mesh_name = mesh or config.mesh
        self.mesh = resolve_mesh(n_modules, self.mesh_name, geometry)
        self.R_tilt = config.tilt_matrix()
        setup = plant_setup(
            kind,
            n_modules,
            self.mesh_name,
            config.young_kpa,
            calibration,
            robot=self.design,
            material=config.material,
            poisson=config.poisson,
            fiber_stiffness_n_per_mm=config.fiber_stiffness_n_per_mm,
            gravity=config.gravity,
            gravity_direction=tuple(self.R_tilt.T @ np.array([0.0, 0.0, 1.0])),
            pair_efficiency=config.actuator_efficiencies(self.n_pairs),
            kinematics=config.reduced_kinematics,
        )
        self.young_source = setup.young_source
        self.model = setup.build(self.mesh)
        if isinstance(self.model, FullModel):  # the fast path (FullModel.configure_plant)
            self.model.configure_plant()
        self.regulator = Regulator(
            self.n_pairs, config.regulator_tau_s, config.regulator_max_kpa, config.regulator_bits
        )
        self.rng = np.random.default_rng(seed)
        self.t = 0.0
        self.last_solve = None
        self._layers = backbone_layers(self.mesh.nodes, self.mesh.geometry.frame_z())

    def _measure(self, events: list[dict[str, Any]] | None = None) -> Measurement:
        res = self.model.solve(self.regulator.applied)  # falls back to load steps if Newton fails
        self.last_solve = res
        tip = self.R_tilt @ res.tip
        truth = {key: self.R_tilt @ p for key, p in res.trackers.items()}
        sigma = self.config.tracker_noise_mm
        noisy = lambda p: p + sigma * self.rng.standard_normal(3)  # noqa: E731
        measured_tip = noisy(tip)  # the tip's noise first, then each tracker's in the robot's order
        measured = {key: noisy(p) for key, p in truth.items()}
        solver = {"newton_iterations": int(res.iterations)}
        backbone = backbone_points(res.x, self._layers) @ self.R_tilt.T
        return Measurement(
            self.t,
            measured_tip,
            self.regulator.applied.copy(),
            measured.get("middle"),
            tip,
            truth.get("middle"),
            events or [],
            solver,
            backbone,
            trackers=measured,
            truth_trackers=truth,
        )

    def start(self) -> Measurement:
        self.regulator.applied[:] = 0.0
        self.model.reset()
        self.t = 0.0
        return self._measure()

    def step(self, command_kpa: NDArray[np.float64], dt: float) -> Measurement:
        self.regulator.step(command_kpa, dt)
        self.t += dt
        return self._measure()

    def vent(self) -> None:
        self.regulator.applied[:] = 0.0

    def close(self) -> None:
        self.vent()

    def describe(self) -> dict[str, Any]:
        """The rig file's fields, then what the plant was built with (its mesh, E, model)."""
        return {
            **to_dict(self.config),
            "kind": self.kind,
            **({} if self.design is None else {"robot": self.design.name}),
            "n_modules": self.n_modules,
            "seed": self.seed,
            "mesh": self.mesh_name,
            "nodes": self.mesh.n_nodes,
            "tetrahedra": int(len(self.mesh.tets)),
            "young_kpa": self.model.system.young_kpa,
            "young_source": self.young_source,
            "model": "full FEM" if self.kind == "virtual" else _REDUCED_PLANT[self.config.reduced_kinematics],
        }
