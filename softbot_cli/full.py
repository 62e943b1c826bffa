"""The full FEM model: every mesh node free (but the clamp), fiber springs, solved in x."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import KPA, linsolve
from .effectors import observers
from .fem.assembly import Assembler
from .fem.system import ForceSystem, MechanicsConfig
from .mesh import TetMesh
from .solve import newton


@dataclass
class StaticResult:
    x: NDArray[np.float64]  # (N, 3) nodal positions
    tip: NDArray[np.float64]
    middle: NDArray[np.float64] | None
    iterations: int
    residual: float
    tolerance: float
    converged: bool
    seconds: float


class FullModel:
    """Static equilibrium Σ g(x) = 0 on the free dofs, warm-started from the last solution."""

    def __init__(self, mesh: TetMesh, config: MechanicsConfig = MechanicsConfig(), solver: str = "auto"):
        self.mesh = mesh
        self.config = config
        self.system = ForceSystem(mesh, config, fibers=True)
        self.assembler = Assembler(mesh.n_nodes, mesh.fixed, self.system.conns)
        self.observers = observers(mesh)
        self.solver = linsolve.resolve(solver)
        self.x = mesh.nodes.copy()
        self.factorizations = 0

    def evaluate(self, x: NDArray[np.float64]):
        loc = self.system.local(x)
        g = self.assembler.vector([f for f, _ in loc]) - self.system.weights
        K = self.assembler.matrix([k for _, k in loc])
        return -g.ravel()[self.assembler.free], K

    def _step(self, K, r):
        self.factorizations += 1
        return linsolve.factorize(K, self.solver)(r)

    def _retract(self, x, d):
        out = x.copy().ravel()
        out[self.assembler.free] += d
        return out.reshape(-1, 3)

    def tolerance(self) -> float:
        """rtol · ‖external load at rest‖₂ on the free dofs."""
        load = self.system.external_load(self.mesh.nodes).ravel()[self.assembler.free]
        return self.config.rtol * max(float(np.linalg.norm(load)), 1e-12)

    def solve(self, pressures_kpa: NDArray[np.float64], warm_start: bool = True) -> StaticResult:
        t0 = time.perf_counter()
        self.system.set_pressures(np.asarray(pressures_kpa, float))
        x0 = self.x if warm_start else self.mesh.nodes.copy()
        tol = self.tolerance()
        res = newton(x0, self.evaluate, self._step, self._retract, tol, self.config.max_iterations)
        self.x = res.state
        mid = self.observers.get("middle")
        return StaticResult(res.state, self.observers["tip"](res.state), mid(res.state) if mid else None,
                            res.iterations, res.residual, tol, res.converged, time.perf_counter() - t0)

    def reset(self) -> None:
        self.x = self.mesh.nodes.copy()

    def linearization(self):
        """W_ea = H_e K⁻¹ H_aᵀ, W_aa = H_a K⁻¹ H_aᵀ at the current equilibrium (mm/kPa, mm³/kPa),
        with K the full tangent on the free dofs: the same quantities the reduced model gives."""
        from .reduced.model import Linearization

        _, K = self.evaluate(self.x)
        solve = linsolve.factorize(K, self.solver)
        free = self.assembler.free
        Ha = self.system.pair_volume_gradients(self.x).reshape(self.mesh.n_pairs, -1)[:, free]
        sol = np.column_stack([solve(h) for h in Ha])  # K⁻¹ H_aᵀ
        def eff(key):
            H = self.observers[key].matrix(self.mesh.n_nodes)[:, free]
            return np.asarray(H @ sol) * KPA
        mid = self.observers.get("middle")
        W_aa = Ha @ sol * KPA
        return Linearization(self.observers["tip"](self.x), mid(self.x) if mid else None, eff("tip"),
                             eff("middle") if mid else None, 0.5 * (W_aa + W_aa.T))
