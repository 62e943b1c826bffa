"""The reduced model with deformable cross-sections (docs/design.md §7): no Poisson locking.

The rigid beam sections forbid the in-plane strain a ν = 0.45 material needs, so the rigid
reduced model bends about three times too stiffly and its calibrated E is a third of the
material's. Here each frame — one per mesh layer — also carries section amplitudes c_k
(sections.py, modes from section_modes.py), and the model is the full FEM's force system
(material, fiber springs, cavity pressure, gravity) seen through x = A(q):

    ρ(q) = Jᵀ r(A(q)) = 0,   r = w − g (the full model's force imbalance),
    T = −∂ρ/∂q = Jᵀ K J − G(r),   Newton: T δq = ρ.

Fibers are kept: a section that can deform can also balloon, which they prevent as in the full
model. The forces and K come from the full model's compiled assembly (its best element kernel);
Jᵀ K J is formed sparse. Same interface as ReducedModel where the controller, the calibration
and the benchmarks use it: solve, reset, state, linearization (W_ea, W_aa), set_young,
tip_sensitivity_to_young, load_sensitivities, set_gravity_direction.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from softbot_cli.fem.assembly import Assembler, CompiledAssembly
from softbot_cli.fem.gravity import STANDARD_GRAVITY, gravity_load
from softbot_cli.mesh.tetmesh import TetMesh
from softbot_cli.models.base import Linearization, StaticResult
from softbot_cli.models.effectors import observers
from softbot_cli.models.reduced.section_modes import DEFAULT_BASIS, section_modes
from softbot_cli.models.reduced.sections import SectionMapping, SectionState, banded_solve, project_csr
from softbot_cli.models.system import ForceSystem, MechanicsConfig
from softbot_cli.numerics.newton import modified_newton, solve_with_load_steps
from softbot_cli.units import KPA

FloatArray = NDArray[np.float64]


@dataclass
class _Point:
    """Everything one evaluation at a state produced."""

    state: SectionState
    u: FloatArray  # (N, 3) arms
    RPhi: FloatArray  # (N, 3, M) rotated modes
    x: FloatArray  # (N, 3) positions
    r: FloatArray  # (N, 3) force imbalance w − g (zero on fixed dofs)
    rho: FloatArray  # Jᵀ r
    T: FloatArray | None = None  # Jᵀ K J − G(r)
    bandwidth: int = 0
    _lu: tuple | None = None

    def solve(self, b: FloatArray) -> FloatArray:
        """T⁻¹ b; T's band LU (n·bw² work) made on first use, LAPACK's if a pivot is tiny."""
        assert self.T is not None
        X, self._lu = banded_solve(self.T, self.bandwidth, self._lu, b)
        return np.asarray(X).reshape(b.shape)


def effector_linearization(
    x: FloatArray, observers: dict, rows: Callable[[str], FloatArray], HaJ: FloatArray, sol: FloatArray
) -> Linearization:
    """The Linearization from T sol = HaJ (the pairs' generalised volume gradients, per N/mm²):
    W_ea = rows(effector) · sol and W_aa = HaJᵀ sol, per kPa, for the tip and (if tracked) the
    middle, observed at the positions x."""
    W_aa = HaJ.T @ sol * KPA
    mid = "middle" in observers
    return Linearization(
        observers["tip"](x),
        observers["middle"](x) if mid else None,
        rows("tip") @ sol * KPA,
        rows("middle") @ sol * KPA if mid else None,
        0.5 * (W_aa + W_aa.T),
    )


class SectionModel:
    """x = A(q) with deformable sections over the full FEM's forces; see the module docstring."""

    kinematics = "sections"

    def __init__(
        self,
        mesh: TetMesh,
        config: MechanicsConfig = MechanicsConfig(),
        basis: tuple[str, ...] | None = None,
        cache: Path | None = None,
    ):
        self._kinematics(mesh, config, basis, cache)
        self._attach(mesh, self.full_mapping, ForceSystem(mesh, config, fibers=True), observers(mesh))

    def _kinematics(self, mesh: TetMesh, config: MechanicsConfig, basis, cache: Path | None) -> None:
        """The mesh, the mechanics, the basis (None: the robot size's default) and x = A(q) over
        every node of the mesh."""
        self.mesh, self.config = mesh, config
        self.basis = tuple(basis) if basis is not None else DEFAULT_BASIS[mesh.geometry.n_modules]
        self.full_mapping = SectionMapping(mesh.nodes, section_modes(mesh, config, self.basis, cache))

    def _attach(self, body: TetMesh, mapping: SectionMapping, system: ForceSystem, obs: dict) -> None:
        """Set the mesh the forces are evaluated on (`body`: the whole mesh, or a sampled one —
        deformable_hyper.py), its mapping, force system and effector observers."""
        self.body, self.mapping, self.system, self.observers = body, mapping, system, obs
        self.assembler = Assembler(body.n_nodes, body.fixed, system.conns)
        self.compiled = CompiledAssembly(self.assembler, system)
        self.free = self.assembler.free
        self._row_of_node = self.assembler.dof_to_free.reshape(-1, 3)
        if np.isin(np.flatnonzero(mapping.frame_of_node > 0), body.fixed).any():
            raise ValueError("a fixed node rides on a moving frame")
        self.frame_z = mapping.frame_z
        self.state = mapping.rest_state()
        self._point: _Point | None = None
        self._load_basis: tuple[FloatArray, FloatArray] | None = None
        self.load_step_retries = 0
        self.timings = {"elements": 0.0, "projection": 0.0, "linear_solve": 0.0}

    @property
    def n_dofs(self) -> int:
        return self.mapping.n_dofs

    def describe(self) -> dict:
        return {
            "kinematics": self.kinematics,
            "basis": list(self.basis),
            "frames": int(self.mapping.n_frames),
            "section_modes": int(self.mapping.n_modes),
            "dofs": int(self.n_dofs),
        }

    # --- residual and tangent ------------------------------------------------------------------
    def _evaluate(self, state: SectionState, with_tangent: bool) -> _Point:
        pt = self._point
        if pt is not None and pt.state is state and (pt.T is not None or not with_tangent):
            return pt
        t0 = time.perf_counter()
        u, RPhi = self.mapping.arms(state)
        x = self.mapping.positions(state, u)
        g, K = self.compiled.assemble(x, with_tangent)
        t1 = time.perf_counter()
        flat = np.zeros(3 * self.body.n_nodes)
        flat[self.free] = -(g - self.system.weights).ravel()[self.free]
        r = flat.reshape(-1, 3)
        pt = _Point(state, u, RPhi, x, r, self.mapping.generalized(u, RPhi, r), bandwidth=2 * self.mapping.width - 1)
        if with_tangent:
            pt.T = self._stiffness(K, self.mapping.node_blocks(u, RPhi)) - self.mapping.geometric(state, u, r)
        self.timings["elements"] += t1 - t0
        self.timings["projection"] += time.perf_counter() - t1
        self._point = pt
        return pt

    def _stiffness(self, K, blocks: FloatArray) -> FloatArray:
        """Jᵀ K J (dense) from the free-dof CSR K and J's node blocks (sections.project_csr)."""
        mp = self.mapping
        T = np.zeros((mp.n_dofs, mp.n_dofs))
        bad = project_csr(
            K.indptr,
            K.indices,
            K.data,
            self._row_of_node,
            self.free // 3,
            self.free % 3,
            mp.frame_of_node,
            mp.frame_ptr,
            mp.frame_nodes,
            blocks,
            T,
        )
        if bad:
            raise ValueError(f"{bad} stiffness couplings between frames that are not neighbours")
        return T

    def tolerance(self) -> float:
        """rtol · ‖Jᵀ load at rest‖₂ (as ReducedModel.tolerance)."""
        if self._load_basis is None:
            rest = self.mapping.rest_state()
            u, RPhi = self.mapping.arms(rest)
            Ha = self.system.pair_volume_gradients(self.body.nodes)
            per_pair = self.mapping.generalized(u, RPhi, np.moveaxis(Ha, 0, -1)).T * KPA
            self._load_basis = (per_pair, self.mapping.generalized(u, RPhi, self.system.weights))
        per_pair, weights = self._load_basis
        load = self.system.pressures_kpa @ per_pair + weights
        floor = float(np.linalg.norm(per_pair.sum(axis=0)))
        return self.config.rtol * max(float(np.linalg.norm(load)), floor)

    # --- solving --------------------------------------------------------------------------------
    def solve(self, pressures_kpa: NDArray[np.float64], warm_start: bool = True) -> StaticResult:
        """Equilibrium at `pressures_kpa` from the last one (or rest); load steps if Newton fails."""
        return solve_with_load_steps(self, "state", self.mapping.rest_state, pressures_kpa, warm_start)

    def _solve_once(self, pressures_kpa: NDArray[np.float64], warm_start: bool) -> StaticResult:
        """Modified Newton (numerics.newton.modified_newton): the last solve's tangent is reused
        at the start (only the cavity terms changed with the pressures) and refreshed when the
        contraction is slow; the tangent at the solution is evaluated with the last trial's
        residual (the linearisation needs it)."""
        t0 = time.perf_counter()
        last = self._point if warm_start and self._point is not None and self._point.T is not None else None
        self.system.set_pressures(np.asarray(pressures_kpa, float))
        self._point = None
        start = self.state if warm_start else self.mapping.rest_state()
        tol = self.tolerance()
        res = modified_newton(
            start,
            lambda s: self._evaluate(s, False).rho,
            lambda s: self._evaluate(s, True),
            self._step,
            self.mapping.retract,
            tol,
            self.config.max_iterations,
            tangent0=last,
            eager_tangent=True,
        )
        self.state = res.state
        self.last_newton = res
        return self._result(res, tol, t0)

    def _result(self, res, tol: float, t0: float) -> StaticResult:
        return StaticResult.of_newton(self._evaluate(res.state, False).x.copy(), self.observers, res, tol, t0)

    def _step(self, pt: _Point, rho: FloatArray) -> FloatArray:
        t = time.perf_counter()
        d = pt.solve(rho)
        self.timings["linear_solve"] += time.perf_counter() - t
        return d

    def reset(self) -> None:
        self.state = self.mapping.rest_state()
        self._point = None

    # --- sensitivities --------------------------------------------------------------------------
    def _rows(self, pt: _Point, key: str) -> FloatArray:
        """(3, n_q): d(effector)/dq (the mean of its nodes)."""
        nodes = self.observers[key].nodes
        F = np.zeros((self.body.n_nodes, 3, 3))
        F[nodes] = np.eye(3) / len(nodes)
        return self.mapping.generalized(pt.u, pt.RPhi, F).T

    def linearization(self) -> Linearization:
        """W_ea = H_e K_r⁻¹ (H_a J)ᵀ and W_aa = H_a J K_r⁻¹ (H_a J)ᵀ at the current equilibrium."""
        pt = self._evaluate(self.state, True)
        Ha = self.system.pair_volume_gradients(pt.x)  # (n_pairs, N, 3)
        HaJ = self.mapping.generalized(pt.u, pt.RPhi, np.moveaxis(Ha, 0, -1))  # (n_q, n_pairs)
        t0 = time.perf_counter()
        sol = pt.solve(HaJ)
        self.timings["linear_solve"] += time.perf_counter() - t0
        return effector_linearization(pt.x, self.observers, lambda key: self._rows(pt, key), HaJ, sol)

    def tip_sensitivity_to_young(self) -> NDArray[np.float64]:
        """d tip / d E (mm per kPa): T dq/dE = ∂ρ/∂E = −Jᵀ g_elastic / E (the material ∝ E)."""
        return self.load_sensitivities()["tip"][0]

    def load_sensitivities(self) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """Per effector: (d y/dE (3,), d y/dĝ (3, 3) at fixed weight magnitude), as ReducedModel's."""
        pt = self._evaluate(self.state, True)
        g_el = self.assembler.vector([self.system.elastic_local(pt.x)]).reshape(-1, 3)
        g_el[self.body.fixed] = 0.0
        rhs = [-self.mapping.generalized(pt.u, pt.RPhi, g_el) / self.system.young_kpa]
        g = STANDARD_GRAVITY if self.config.gravity else 0.0
        for e in np.eye(3):
            w = gravity_load(self.system.masses, e, g)
            w[self.body.fixed] = 0.0
            rhs.append(self.mapping.generalized(pt.u, pt.RPhi, w))
        dq = pt.solve(np.stack(rhs, axis=1))
        out = {}
        for key in self.observers:
            rows = self._rows(pt, key) @ dq
            out[key] = (rows[:, 0], rows[:, 1:])
        return out

    def set_young(self, young_kpa: float) -> None:
        self.system.set_young(young_kpa)
        self._point = None

    def set_gravity_direction(self, direction: NDArray[np.float64] | tuple[float, float, float]) -> None:
        gx, gy, gz = (float(v) for v in direction)
        self.config = replace(self.config, gravity_direction=(gx, gy, gz))
        self.system.config = self.config
        d = np.asarray(self.config.gravity_direction) / np.linalg.norm(self.config.gravity_direction)
        self.system.weights = gravity_load(self.system.masses, d) if self.config.gravity else 0.0 * self.system.weights
        self._load_basis = None
        self._point = None
