"""The sum of force fields over one mesh: elastic material, fiber springs, cavity pressure, gravity.

Shared by the full model (assembled and solved in x) and the reduced model (projected with the beam
Jacobian and solved in q): both call `local()` and get per-element forces and tangents.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from softbot_cli.config import check
from softbot_cli.fem.cavity import CavityPressure, volume, volume_gradient
from softbot_cli.fem.corotational import Corotational
from softbot_cli.fem.elements import rest_data
from softbot_cli.fem.gravity import gravity_load
from softbot_cli.fem.neohookean import NeoHookean
from softbot_cli.fem.springs import Springs
from softbot_cli.fem.tet import TetRest, deformation_gradient
from softbot_cli.mesh.tetmesh import TetMesh
from softbot_cli.units import KPA


@dataclass(frozen=True)
class MechanicsConfig:
    """Mechanics of one model. User-facing units: kPa, kg/m³, N/mm."""

    material: Literal["linear", "neohookean"] = "linear"
    young_kpa: float = 100.0
    poisson: float = 0.45
    density_kg_m3: float = 1070.0
    fiber_stiffness_n_per_mm: float = 100.0  # per spring segment; 0 turns the fibers off
    gravity: bool = True
    gravity_direction: tuple[float, float, float] = (0.0, 0.0, 1.0)  # robot hangs: +z
    pair_efficiency: tuple[float, ...] = ()  # per pair force-per-kPa factor; () = all 1
    rtol: float = 1e-6  # Newton stops when ‖residual‖₂ ≤ rtol · ‖load‖₂ on the free dofs
    max_iterations: int = 60

    def __post_init__(self) -> None:
        check(self.young_kpa > 0 and np.isfinite(self.young_kpa), "young_kpa", f"must be > 0, got {self.young_kpa}")
        check(-1.0 < self.poisson < 0.5, "poisson", f"must be in (−1, 0.5), got {self.poisson}")
        check(self.density_kg_m3 >= 0, "density_kg_m3", "must be ≥ 0")
        check(self.fiber_stiffness_n_per_mm >= 0, "fiber_stiffness_n_per_mm", "must be ≥ 0")
        check(all(e > 0 for e in self.pair_efficiency), "pair_efficiency", "factors must be > 0")
        check(0 < self.rtol < 1e-2, "rtol", f"must be in (0, 1e-2), got {self.rtol}")
        n = float(np.linalg.norm(self.gravity_direction))
        check(n > 0, "gravity_direction", "must be a non-zero vector")


def node_masses(rest: TetRest, tets: NDArray[np.int64], n_nodes: int, density_kg_m3: float) -> NDArray[np.float64]:
    """Nodal masses (t), ρ ∫ N_a dV: lumped on linear tets; consistent, negative at the corners, on
    10-node ones."""
    return density_kg_m3 * 1e-12 * rest.nodal_volumes(tets, n_nodes)


@dataclass
class ForceSystem:
    mesh: TetMesh
    config: MechanicsConfig
    fibers: bool = True  # the full model has fiber springs; the reduced model does not need them
    # a sampled mesh (ECSW): each tet's weight on its volume, each fiber segment's on its stiffness,
    # each cavity triangle's on its pressure, and the nodal masses (None: the mesh's own)
    element_weights: NDArray[np.float64] | None = None
    fiber_weights: NDArray[np.float64] | None = None
    triangle_weights: NDArray[np.float64] | None = None
    nodal_masses: NDArray[np.float64] | None = None
    conns: list[NDArray[np.int64]] = field(init=False)

    def __post_init__(self) -> None:
        mesh, cfg = self.mesh, self.config
        self.rest = rest_data(mesh.nodes, mesh.tets)
        if self.element_weights is not None:
            w = np.repeat(np.asarray(self.element_weights, dtype=float), self.rest.points)
            self.rest = replace(self.rest, volume=self.rest.volume * w)
        self.material = self._material(cfg.young_kpa)
        self.conns = [mesh.tets]
        self.springs = None
        if self.fibers and cfg.fiber_stiffness_n_per_mm > 0 and len(mesh.fibers):
            l0 = np.linalg.norm(mesh.nodes[mesh.fibers[:, 1]] - mesh.nodes[mesh.fibers[:, 0]], axis=1)
            k = cfg.fiber_stiffness_n_per_mm
            self.springs = Springs(l0, k if self.fiber_weights is None else k * np.asarray(self.fiber_weights, float))
            self.conns.append(mesh.fibers)
        self.triangles = np.concatenate([c.triangles for c in mesh.cavities])
        self.tri_pair = np.concatenate([np.full(len(c.triangles), c.pair) for c in mesh.cavities])
        self.tri_cavity = np.concatenate([np.full(len(c.triangles), i) for i, c in enumerate(mesh.cavities)])
        self.conns.append(self.triangles)
        self.tri_weight = np.ones(len(self.triangles))
        if self.triangle_weights is not None:
            self.tri_weight = np.asarray(self.triangle_weights, dtype=float)
        self.pressure = CavityPressure(np.zeros(len(self.triangles)))
        eff = np.ones(mesh.n_pairs)
        if cfg.pair_efficiency:
            if len(cfg.pair_efficiency) != mesh.n_pairs:
                raise ValueError(f"pair_efficiency has {len(cfg.pair_efficiency)} values for {mesh.n_pairs} pairs")
            eff = np.asarray(cfg.pair_efficiency, dtype=float)
        self.efficiency = eff
        self.masses = (
            node_masses(self.rest, mesh.tets, mesh.n_nodes, cfg.density_kg_m3)
            if self.nodal_masses is None
            else np.asarray(self.nodal_masses, dtype=float)
        )
        direction = np.asarray(cfg.gravity_direction, float)
        self.weights = (
            gravity_load(self.masses, direction / np.linalg.norm(direction))
            if cfg.gravity
            else np.zeros((mesh.n_nodes, 3))
        )
        self.pressures_kpa = np.zeros(mesh.n_pairs)

    def _material(self, young_kpa: float):
        cls = Corotational if self.config.material == "linear" else NeoHookean
        return cls(self.rest, young_kpa * KPA, self.config.poisson)

    @property
    def young_kpa(self) -> float:
        return self.material.young / KPA

    def set_young(self, young_kpa: float) -> None:
        self.material = self._material(young_kpa)

    def set_pressures(self, pressures_kpa: NDArray[np.float64]) -> None:
        p = np.asarray(pressures_kpa, dtype=float)
        if p.shape != (self.mesh.n_pairs,):
            raise ValueError(f"expected {self.mesh.n_pairs} pressures, got {p.shape}")
        self.pressures_kpa = p.copy()
        self.pressure.pressure_per_tri = (self.efficiency * p * KPA)[self.tri_pair] * self.tri_weight

    def local(self, x: NDArray[np.float64], with_stiffness: bool = True):
        """Per-field element forces and tangents at nodal positions x (N, 3), in `conns` order."""
        out = [self.material.force(x[self.mesh.tets], with_stiffness)]
        if self.springs is not None:
            out.append(self.springs.force(x[self.mesh.fibers], with_stiffness))
        out.append(self.pressure.force(x[self.triangles], with_stiffness))
        return out

    def jacobians(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """det F at every integration point (one per linear tet, four per 10-node tet) at positions
        x: ≤ 0 where an element is inverted. The corotational material accepts inverted elements
        (its rotation has the reflection fix), so a solution can contain them; the Neo-Hookean one
        refuses them (ln J)."""
        return np.linalg.det(deformation_gradient(self.rest.expand(x[self.mesh.tets]), self.rest.grad))

    def elastic_local(self, x: NDArray[np.float64]):
        """Element forces of the material alone (∝ E): used by the calibration's ∂g/∂E."""
        return self.material.force(x[self.mesh.tets], False)[0]

    def external_load(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Nodal external load (N, 3) at positions x: pressure p ∂V/∂x plus weights (the scale of the
        residual tolerance)."""
        f = -self.pressure.force(x[self.triangles], False)[0]
        dofs = (3 * self.triangles[:, :, None] + np.arange(3)).ravel()
        fp = np.bincount(dofs, weights=f.ravel(), minlength=self.mesh.n_dofs).reshape(-1, 3)
        return fp + self.weights

    # --- cavity geometry (one place for V and dV/dx, shared with the inverse problem) ------
    def pair_volumes(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Volume (mm³) of each pair's cavities at positions x."""
        out = np.zeros(self.mesh.n_pairs)
        for c in self.mesh.cavities:
            out[c.pair] += volume(x[c.triangles])
        return out

    def pair_volume_gradients(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """H_a: ∂V_pair/∂x for each pair, (n_pairs, N, 3), scaled by the pair efficiency
        (so that g_pressure = −Σ_k p_k H_a[k] with p in N/mm²)."""
        gl = volume_gradient(x[self.triangles]) * (self.efficiency[self.tri_pair] * self.tri_weight)[:, None, None]
        H = np.zeros((self.mesh.n_pairs, self.mesh.n_dofs))
        dofs = (3 * self.triangles[:, :, None] + np.arange(3)).reshape(len(self.triangles), -1)
        for k in range(self.mesh.n_pairs):
            sel = self.tri_pair == k
            H[k] = np.bincount(dofs[sel].ravel(), weights=gl[sel].ravel(), minlength=self.mesh.n_dofs)
        return H.reshape(self.mesh.n_pairs, -1, 3)
