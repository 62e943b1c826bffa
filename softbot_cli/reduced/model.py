"""The beam-reduced FEM (paper §III-A, eqs. 1–10; SPEC §5).

The mesh nodes follow rigid beam cross-sections, x = A(q). Forces and tangents are computed on the
full tetrahedral mesh by the same force fields as the full model (no fiber springs: the rigid
sections already prevent ballooning) and projected: τ = Jᵀ g, K_r = Jᵀ K J + G(g), where
G = ∂(J(q)ᵀ g)/∂q at fixed g is the geometric term of the nonlinear mapping (kept so the Newton
tangent is exact, which the calibration's implicit derivative needs). Equilibrium τ(q) = 0 is
solved by Newton in the small space q.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from .. import KPA
from ..effectors import observers
from ..errors import ConvergenceError
from ..fem.assembly import Assembler
from ..fem.system import ForceSystem, MechanicsConfig
from ..full import StaticResult
from ..mesh import TetMesh
from ..solve import newton
from .beam import BeamMapping, BeamState


@dataclass
class Linearization:
    """Sensitivities at the current equilibrium, in user units (mm, kPa)."""

    tip: NDArray[np.float64]  # (3,)
    middle: NDArray[np.float64] | None
    W_ea: NDArray[np.float64]  # (3, n_pairs) mm/kPa: H_e K_r⁻¹ H_aᵀ
    W_ea_middle: NDArray[np.float64] | None
    W_aa: NDArray[np.float64]  # (n_pairs, n_pairs) mm³/kPa: H_a K_r⁻¹ H_aᵀ


class ReducedModel:
    def __init__(self, mesh: TetMesh, config: MechanicsConfig = MechanicsConfig(),
                 frame_spacing: float | None = None):
        geom = mesh.geometry if frame_spacing is None else replace(mesh.geometry, frame_spacing=frame_spacing)
        self.mesh = mesh
        self.config = config
        self.frame_z = geom.frame_z()
        self.system = ForceSystem(mesh, config, fibers=False)
        self.beam = BeamMapping(mesh.nodes, self.frame_z)
        self.assembler = Assembler(mesh.n_nodes, np.zeros(0, dtype=np.int64), self.system.conns)
        self.observers = observers(mesh)
        self._He = {k: o.matrix(mesh.n_nodes) for k, o in self.observers.items()}
        self.state: BeamState = self.beam.rest_state()
        self._last = None  # (state, g, K, J, T) of the last evaluation at the solution

    @property
    def n_dofs(self) -> int:
        return self.beam.n_dofs

    # --- residual and tangent in q ---------------------------------------------------------
    def _nodal(self, state: BeamState):
        x = self.beam.positions(state)
        loc = self.system.local(x)
        g = self.assembler.vector([f for f, _ in loc]) - self.system.weights
        K = self.assembler.matrix([k for _, k in loc])
        return x, g, K

    def evaluate(self, state: BeamState):
        x, g, K = self._nodal(state)
        J = self.beam.jacobian(state)
        r = -(J.T @ g.ravel())
        T = (J.T @ (K @ J)).toarray() if hasattr(J, "toarray") else J.T @ (K @ J)
        T += self.beam.geometric_stiffness(state, g)
        self._last = (state, x, g, J, T)
        return r, T

    @staticmethod
    def _step(T, r):
        try:
            return sla.solve(T, r, assume_a="sym")
        except (sla.LinAlgError, ValueError):
            return np.linalg.lstsq(T, r, rcond=None)[0]

    def tolerance(self) -> float:
        """rtol · ‖Jᵀ load at rest‖₂: the full model's tolerance semantics, in the reduced space."""
        rest = self.beam.rest_state()
        load = self.system.external_load(self.mesh.nodes).ravel()
        return self.config.rtol * max(float(np.linalg.norm(self.beam.jacobian(rest).T @ load)), 1e-12)

    def solve(self, pressures_kpa: NDArray[np.float64], warm_start: bool = True) -> StaticResult:
        t0 = time.perf_counter()
        self.system.set_pressures(np.asarray(pressures_kpa, float))
        start = self.state if warm_start else self.beam.rest_state()
        tol = self.tolerance()
        res = newton(start, self.evaluate, self._step, self.beam.retract, tol, self.config.max_iterations)
        self.state = res.state
        x = self.beam.positions(res.state)
        mid = self.observers.get("middle")
        return StaticResult(x, self.observers["tip"](x), mid(x) if mid else None, res.iterations,
                            res.residual, tol, res.converged, time.perf_counter() - t0)

    def reset(self) -> None:
        self.state = self.beam.rest_state()

    # --- sensitivities -------------------------------------------------------------------
    def _at_solution(self):
        if self._last is None or self._last[0] is not self.state:
            self.evaluate(self.state)
        return self._last

    def linearization(self) -> Linearization:
        """W_ea = H_e K_r⁻¹ H_aᵀ and W_aa = H_a K_r⁻¹ H_aᵀ at the current equilibrium (SPEC §6)."""
        state, x, g, J, T = self._at_solution()
        Ha = self.system.pair_volume_gradients(x).reshape(self.mesh.n_pairs, -1)  # mm²
        HaJ = np.asarray((J.T @ Ha.T)).T  # (n_pairs, n_q)
        sol = self._step(T, HaJ.T)  # K_r⁻¹ (H_a J)ᵀ, per N/mm²
        def eff(key):
            return np.asarray(self._He[key] @ (J @ sol)) * KPA  # mm / kPa
        W_aa = HaJ @ sol * KPA
        mid = self.observers.get("middle")
        return Linearization(self.observers["tip"](x), mid(x) if mid else None, eff("tip"),
                             eff("middle") if mid else None, 0.5 * (W_aa + W_aa.T))

    def tip_sensitivity_to_young(self) -> NDArray[np.float64]:
        """d tip / d E (mm per kPa) at the current equilibrium, by implicit differentiation:
        τ(q, E) = Jᵀ g = 0 ⇒ dq/dE = −K_r⁻¹ Jᵀ ∂g/∂E, with ∂g/∂E = g_elastic / E."""
        state, x, g, J, T = self._at_solution()
        f_el = self.assembler.vector([self.system.elastic_local(x)] + [None] * (len(self.system.conns) - 1))
        dg_dE = f_el.ravel() / self.system.young_kpa
        dq = -self._step(T, J.T @ dg_dE)
        return np.asarray(self._He["tip"] @ (J @ dq)).ravel()

    def set_young(self, young_kpa: float) -> None:
        self.system.set_young(young_kpa)
        self._last = None


def check_converged(result: StaticResult) -> StaticResult:
    if not result.converged:
        raise ConvergenceError(f"reduced model did not converge (residual {result.residual:.3e})")
    return result
