"""The hyper-reduced deformable-section model's step in the reduced coordinates (docs/design.md §7,
docs/performance.md): what deformable_hyper.HyperSectionModel solves and linearises with.

SectionModel's evaluation (deformable.py) maps every node of the sampled body, assembles the body's
3N × 3N tangent and projects it (Jᵀ K J over the CSR matrix). Here:

- the elastic forces and tangent come from the sampled elements alone, in the reduced coordinates
  (section_kernels.element_pass: F from per-element rest tables and the frames' poses and
  amplitudes; the stiffness as one dense product per pair of neighbouring frames);
- fibers, cavity triangles, effectors and the frames' gravity points are mapped on their own nodes
  only (a SectionMapping of those nodes) and evaluated exactly: the spring forces, each pair's
  volume gradient (so the residual at a state is kept per pair and a new pressure costs no
  evaluation) and their tangent blocks;
- a solve starts at the first step from the last equilibrium plus the last solve's remainder
  (numerics.newton.RemainderPredictor, as the rigid model);
- Newton reuses the reduced tangent across iterations and solves, Broyden-updated after every
  step (Sherman–Morrison on the band LU: no refactorisation), and refreshes it by cost
  (TANGENT_COST, as the rigid model, models/reduced/model.py) or after MAX_UPDATES updates. The
  linearisation (W_ea, W_aa) needs an exact tangent (a secant one measured a closed-loop tracking
  error ten times the exact one's): the solve's last refresh if it was made within LINEARIZE_NEAR
  tolerances of the equilibrium, else one made there; the next solve starts from it. A
  controller's model so pays about one tangent per step.

The residual and the exact tangent equal SectionModel's on the same body to round-off (with
every element at weight 1: the plain model; tests/test_sections_fast.py); the equilibria are the
same to the Newton tolerance.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numba
import numpy as np
from numpy.typing import NDArray

from softbot_cli.errors import ConvergenceError
from softbot_cli.fem.material_kernels import MATERIAL_COROTATIONAL, MATERIAL_NEOHOOKEAN
from softbot_cli.fem.tet import lame
from softbot_cli.models.base import LazyResult, Linearization, StaticResult
from softbot_cli.models.effectors import PointObserver
from softbot_cli.models.reduced import section_kernels as sk
from softbot_cli.models.reduced.deformable import effector_linearization
from softbot_cli.models.reduced.sections import SectionMapping, SectionState, banded_solve, project_csr
from softbot_cli.numerics.newton import NewtonResult, RemainderPredictor, modified_newton
from softbot_cli.units import KPA

FloatArray = NDArray[np.float64]

# The refresh rule's price of a tangent in residual evaluations (modified_newton's tangent_cost): a
# constant, not a timer, so that every run is reproducible to the bit (model.TANGENT_COST). Measured
# (medium, one module, closed loop, without the predicted start): 4 took 2.8 residuals and 1.85
# tangents a step, 10 took 5.4 and 1.8.
TANGENT_COST = 4.0
# secant updates a reused tangent may carry before the next solve starts with an exact one
MAX_UPDATES = 24
# the linearisation takes the last exact tangent of the solve that found the equilibrium if it was
# made at an iterate whose residual was within this many tolerances (else it makes one there)
LINEARIZE_NEAR = 100.0


@dataclass
class _Point:
    """The pressure-independent parts of the residual at a state: ρ = w − τ_el − τ_spr + Σ_k p_k H_k."""

    state: SectionState
    u: FloatArray  # (n, 3) arms of the surface nodes
    RPhi: FloatArray  # (n, 3, M)
    x: FloatArray  # (n, 3) their positions
    f_spr: FloatArray  # (n, 3) spring forces
    h: FloatArray  # (n, 3, n_pairs) efficiency-weighted volume gradients
    base: FloatArray  # (n_q,) Jᵀ w − τ_el − Jᵀ f_spr
    HaJ: FloatArray  # (n_q, n_pairs) Jᵀ h_k


class Tangent(Protocol):
    """A reduced tangent a solve can reuse: BandTangent here, subspace.DenseTangent in z."""

    state: Any  # the state it is exact at (None: updated)
    T: FloatArray
    residual: float
    made_in: int

    @property
    def updates(self) -> int: ...

    def solve(self, b: FloatArray) -> FloatArray: ...

    def secant(self, d: FloatArray, y: FloatArray) -> Any: ...


@dataclass
class BandTangent:
    """A reduced tangent T with its band LU (made on first use; LAPACK's pivoting LU if a pivot is
    tiny) and the Broyden updates applied since: T' = T + (y − T d) dᵀ/dᵀd, whose solves apply
    H' = H + (d − H y) dᵀ H / dᵀ H y (z ← z + p (dᵀ z) per update after the LU solve)."""

    state: SectionState | None  # the state it is exact at (None: updated)
    T: FloatArray
    bandwidth: int
    residual: float = np.inf  # ‖ρ‖ at that state (for the pressures then)
    made_in: int = -1  # the solve (ReducedStep._solves) it was made in
    _lu: tuple | None = None
    d: tuple = field(default_factory=tuple)
    p: tuple = field(default_factory=tuple)

    def solve(self, b: FloatArray) -> FloatArray:
        X, self._lu = banded_solve(self.T, self.bandwidth, self._lu, b)
        if self.d:
            X = sk.band_update_solve(np.ascontiguousarray(X), np.array(self.p), np.array(self.d))
        return np.asarray(X).reshape(b.shape)

    @property
    def updates(self) -> int:
        return len(self.d)

    def secant(self, d: FloatArray, y: FloatArray) -> BandTangent:
        """The tangent updated so that T' d = y (belonging to no state); unchanged where the update
        would be singular."""
        Hy = self.solve(y)
        den = float(d @ Hy)
        if not abs(den) > 1e-12 * float(np.linalg.norm(d) * np.linalg.norm(Hy)):
            return BandTangent(None, self.T, self.bandwidth, _lu=self._lu, d=self.d, p=self.p)
        return BandTangent(None, self.T, self.bandwidth, _lu=self._lu, d=(*self.d, d), p=(*self.p, (d - Hy) / den))


class ReducedStep:
    """The evaluation and the solve of the module docstring, for a SectionModel on a sampled body
    (mixin: HyperSectionModel calls `_setup_step()` once its body, mapping and force system exist)."""

    state: SectionState  # SectionModel's
    _point: Any  # SectionModel's nodal evaluation

    def _setup_step(self) -> None:
        mp, body, sysm = self.mapping, self.body, self.system  # type: ignore[attr-defined]
        self._code = MATERIAL_COROTATIONAL if sysm.config.material == "linear" else MATERIAL_NEOHOOKEAN
        F, D = mp.n_frames, mp.width
        tets = np.ascontiguousarray(body.tets, dtype=np.int64)
        frames, s, B = sk.element_tables(tets, sysm.rest.grad, mp.frame_of_node, mp.offsets, mp.modes, F)
        order = np.argsort(frames[:, 0], kind="stable")
        self._el = (
            np.ascontiguousarray(frames[order]),
            np.ascontiguousarray(s[order]),
            np.ascontiguousarray(B[order]),
            np.ascontiguousarray(sysm.rest.volume[order]),
        )
        lower = self._el[0][:, 0]
        self._pairs = np.unique(lower)
        self._pair_ptr = np.searchsorted(lower, np.append(self._pairs, F)).astype(np.int64)
        E = len(order)
        self._tau = np.empty((E, 2, D))
        # the surface: fiber and triangle nodes, effector nodes, the frames' gravity points
        obs = self.observers  # type: ignore[attr-defined]
        points = np.arange(body.n_nodes - F, body.n_nodes)  # sampled_body puts them last
        used = [body.fibers.ravel(), sysm.triangles.ravel(), points] + [o.nodes for o in obs.values()]
        S = np.unique(np.concatenate(used)).astype(np.int64)
        local = -np.ones(body.n_nodes, dtype=np.int64)
        local[S] = np.arange(len(S))
        self._surface_nodes = S
        self._surface = SectionMapping(body.nodes[S], mp.modes[S])
        if not np.array_equal(self._surface.frame_of_node, mp.frame_of_node[S]):
            raise ValueError("the surface nodes' frames differ from the body's")
        self._fibers = np.ascontiguousarray(local[body.fibers], dtype=np.int64).reshape(-1, 2)
        springs = sysm.springs
        self._rest_length = np.asarray(springs.rest_length if springs else np.zeros(0), dtype=np.float64)
        self._spring_k = np.zeros(0)
        if springs is not None:
            self._spring_k = np.ascontiguousarray(
                np.broadcast_to(springs.stiffness, (len(self._fibers),)), dtype=np.float64
            )
        else:
            self._fibers = np.zeros((0, 2), dtype=np.int64)
        self._tris = np.ascontiguousarray(local[sysm.triangles], dtype=np.int64)
        self._tri_pair = np.ascontiguousarray(sysm.tri_pair, dtype=np.int64)
        self._tri_eff = np.ascontiguousarray(sysm.efficiency[sysm.tri_pair] * sysm.tri_weight, dtype=np.float64)
        self._pattern = sk.surface_pattern(self._fibers, self._tris, len(S))
        n = len(S)
        self._dof_of_node = np.arange(3 * n, dtype=np.int64).reshape(n, 3)
        self._node_of_dof = np.arange(3 * n, dtype=np.int64) // 3
        self._comp_of_dof = np.arange(3 * n, dtype=np.int64) % 3
        self._surface_obs = {k: PointObserver(local[o.nodes], o.rest_point, o.rest_nodes) for k, o in obs.items()}
        self._fast: _Point | None = None
        self._tangent: Tangent | None = None  # what the next solve starts with
        self._exact: Tangent | None = None  # the last exact tangent made
        self._solves = 0  # solves so far (a tangent's pressures are its solve's)
        self._predictor = RemainderPredictor()
        self._tolerance = 0.0  # of the last solve
        self.step_counts = {"residuals": 0, "tangents": 0}

    # --- evaluation ---------------------------------------------------------------------------------
    def _material(self) -> tuple[float, float]:
        sysm = self.system  # type: ignore[attr-defined]
        return lame(sysm.material.young, sysm.config.poisson)

    def _elements(self, state: SectionState, with_tangent: bool):
        frames, s, B, vol = self._el
        E, D = len(vol), self.mapping.width  # type: ignore[attr-defined]
        M = D - 6
        mu, lam = self._material()
        G = len(self._pairs)
        if with_tangent:
            Gth, Sc, blocks = np.empty((E, 2, 3, 3)), np.empty((E, 2, 3, M)), np.empty((G, 2 * D, 2 * D))
        else:
            Gth, Sc, blocks = np.empty((1, 2, 3, 3)), np.empty((1, 2, 3, M)), np.empty((1, 2 * D, 2 * D))
        t, R, c = (np.ascontiguousarray(a) for a in (state.t, state.R, state.c))
        chunks = numba.get_num_threads()
        bad = sk.element_pass(
            self._code, t, R, c, frames, s, B, vol, mu, lam, with_tangent, chunks, self._pair_ptr, self._tau, Gth, Sc,
            blocks,
        )  # fmt: skip
        if bad:
            raise ConvergenceError(f"{bad} Neo-Hookean element(s) inverted (det F ≤ 0)")
        tau = np.zeros(self.mapping.n_dofs)  # type: ignore[attr-defined]
        sk.gather_elements(frames, self._tau, D, tau)
        return tau, Gth, Sc, blocks

    def _evaluate_point(self, state: SectionState) -> _Point:
        pt = self._fast
        if pt is not None and pt.state is state:
            return pt
        t0 = time.perf_counter()
        tau, *_ = self._elements(state, False)
        t1 = time.perf_counter()
        sm = self._surface
        u, RPhi = sm.arms(state)
        x = sm.positions(state, u)
        n, n_pairs = len(x), len(self.system.pressures_kpa)  # type: ignore[attr-defined]
        f_spr, h = np.empty((n, 3)), np.empty((n, 3, n_pairs))
        sk.surface_forces(
            x, self._fibers, self._rest_length, self._spring_k, self._tris, self._tri_pair, self._tri_eff, f_spr, h
        )
        w = self.system.weights[self._surface_nodes]  # type: ignore[attr-defined]
        gen = sm.generalized(u, RPhi, np.concatenate([f_spr[:, :, None], h, w[:, :, None]], axis=2))
        pt = _Point(state, u, RPhi, x, f_spr, h, gen[:, -1] - tau - gen[:, 0], np.ascontiguousarray(gen[:, 1:-1]))
        self.timings["elements"] += t1 - t0  # type: ignore[attr-defined]
        self.timings["projection"] += time.perf_counter() - t1  # type: ignore[attr-defined]
        self.step_counts["residuals"] += 1
        self._fast = pt
        return pt

    def fast_residual(self, state: SectionState) -> FloatArray:
        """ρ = Jᵀ r at `state` for the current pressures (SectionModel._evaluate(state).rho)."""
        pt = self._evaluate_point(state)
        return pt.base + pt.HaJ @ (self.system.pressures_kpa * KPA)  # type: ignore[attr-defined]

    def fast_tangent_matrix(self, state: SectionState) -> FloatArray:
        """T = Jᵀ K J − G(r) at `state` for the current pressures (SectionModel's pt.T)."""
        pt = self._evaluate_point(state)
        T, G_surface = self._tangent_parts(state, pt)
        data = self._surface_stiffness(pt)
        t0 = time.perf_counter()
        sm = self._surface
        indptr, indices, _, _ = self._pattern
        project_csr(
            indptr,
            indices,
            data,
            self._dof_of_node,
            self._node_of_dof,
            self._comp_of_dof,
            sm.frame_of_node,
            sm.frame_ptr,
            sm.frame_nodes,
            sm.node_blocks(pt.u, pt.RPhi),
            T,
        )
        T += G_surface
        self.timings["projection"] += time.perf_counter() - t0  # type: ignore[attr-defined]
        return T

    def _tangent_parts(self, state: SectionState, pt: _Point) -> tuple[FloatArray, FloatArray]:
        """(the elements' Jᵀ K J − G(g_el), the surface's −G(r_surface)), both (n_q, n_q)."""
        t0 = time.perf_counter()
        mp = self.mapping  # type: ignore[attr-defined]
        D = mp.width
        _, Gth, Sc, blocks = self._elements(state, True)
        t1 = time.perf_counter()
        T = np.zeros((mp.n_dofs, mp.n_dofs))
        sk.element_stiffness(self._pairs, blocks, D, T)
        sk.element_geometric(self._el[0], np.ascontiguousarray(state.R), Gth, Sc, D, T)
        sysm = self.system  # type: ignore[attr-defined]
        g = pt.f_spr - pt.h @ (sysm.pressures_kpa * KPA) - sysm.weights[self._surface_nodes]
        G_surface = self._surface.geometric(state, pt.u, np.ascontiguousarray(g))
        self.timings["elements"] += t1 - t0  # type: ignore[attr-defined]
        self.timings["projection"] += time.perf_counter() - t1  # type: ignore[attr-defined]
        self.step_counts["tangents"] += 1
        return T, G_surface

    def _surface_stiffness(self, pt: _Point) -> FloatArray:
        """The fibers' and cavity triangles' stiffness at the surface nodes, CSR data over
        self._pattern (3n × 3n)."""
        t0 = time.perf_counter()
        indptr, indices, slot, n_entries = self._pattern
        vals = np.empty(int(n_entries))
        sk.surface_blocks(
            pt.x, self._fibers, self._rest_length, self._spring_k, self._tris,
            self.system.pressure.pressure_per_tri, vals,  # type: ignore[attr-defined]
        )  # fmt: skip
        data: FloatArray = np.bincount(slot, weights=vals, minlength=len(indices)).astype(np.float64)
        self.timings["projection"] += time.perf_counter() - t0  # type: ignore[attr-defined]
        return data

    def fast_tangent(self, state: SectionState) -> Tangent:
        """The exact tangent at `state` (the last one made if it is at `state`, for these pressures)."""
        tg = self._exact
        if tg is not None and tg.state is state and tg.made_in == self._solves:
            return tg
        norm = float(np.linalg.norm(self.fast_residual(state)))
        T = self.fast_tangent_matrix(state)
        self._exact = BandTangent(state, T, 2 * self.mapping.width - 1, norm, self._solves)  # type: ignore[attr-defined]
        return self._exact

    # --- solving --------------------------------------------------------------------------------
    def _secant(self, tg: Tangent, d: FloatArray, r_old: FloatArray, r_new: FloatArray) -> Tangent:
        t0 = time.perf_counter()
        out = tg.secant(np.ascontiguousarray(d), np.ascontiguousarray(r_old - r_new))
        self.timings["linear_solve"] += time.perf_counter() - t0  # type: ignore[attr-defined]
        return out

    def _fast_step(self, tg: Tangent, rho: FloatArray) -> FloatArray:
        t0 = time.perf_counter()
        d = tg.solve(rho)
        if not np.all(np.isfinite(d)):
            d = np.asarray(np.linalg.lstsq(tg.T, rho, rcond=None)[0], dtype=np.float64)
        self.timings["linear_solve"] += time.perf_counter() - t0  # type: ignore[attr-defined]
        return d

    def _solve_once(self, pressures_kpa: FloatArray, warm_start: bool) -> StaticResult:
        """Modified Newton with the reused, Broyden-updated tangent (module docstring)."""
        t0 = time.perf_counter()
        self._solves += 1
        self.system.set_pressures(np.asarray(pressures_kpa, float))  # type: ignore[attr-defined]
        self._point = None  # SectionModel's nodal evaluation (sensitivities) is stale
        start = self.state if warm_start else self.mapping.rest_state()  # type: ignore[attr-defined]
        tg = self._tangent if warm_start else None
        if tg is not None and tg.updates >= MAX_UPDATES:
            tg = None
        tol = self.tolerance()  # type: ignore[attr-defined]
        q0, r0, d1 = start, self.fast_residual(start), None
        if tg is not None:  # the first step from the last equilibrium plus the last solve's remainder
            start, r0, tg, d1 = self._predicted_start(q0, r0, tg)
        res = modified_newton(
            start,
            self.fast_residual,
            self.fast_tangent,
            self._fast_step,
            self.mapping.retract,  # type: ignore[attr-defined]
            tol,
            self.config.max_iterations,  # type: ignore[attr-defined]
            tangent0=tg,
            secant=self._secant,
            tangent_cost=TANGENT_COST,
            r0=r0,
        )
        if d1 is not None:
            self._predictor.remember(d1, self.mapping.increment(q0, res.state))  # type: ignore[attr-defined]
        self._tangent = res.tangent
        self._tolerance = tol
        self.state = res.state
        self.last_newton = res
        return self._step_result(res, tol, t0)

    def _predicted_start(self, q0: SectionState, r0: FloatArray, tg: Tangent):
        """(start, ρ(start), tangent, d1): the first step d1 = T⁻¹ρ from q0 plus the remainder
        predicted from the last solve (numerics.newton.RemainderPredictor, as the rigid model's
        ReducedModel._first_step_start), kept if its residual beats q0's — then as a secant of the
        tangent. Measured (medium, one module, C40 closed loop): the first step from the last
        equilibrium alone halves the residual; the refresh it then needs was a second exact tangent
        per step."""
        d1 = self._fast_step(tg, r0)
        inc = self._predictor.increment(d1)
        if inc is not d1:
            trial = self.mapping.retract(q0, inc)  # type: ignore[attr-defined]
            try:
                r_trial = self.fast_residual(trial)
            except ConvergenceError:
                return q0, r0, tg, d1
            if np.linalg.norm(r_trial) < np.linalg.norm(r0):
                return trial, r_trial, self._secant(tg, inc, r0, r_trial), d1
        return q0, r0, tg, d1

    def _step_result(self, res: NewtonResult, tol: float, t0: float) -> StaticResult:
        """Tip and middle from the surface nodes; the mesh's node positions on first access."""
        pt = self._evaluate_point(res.state)
        mid = self._surface_obs.get("middle")
        state = res.state
        return LazyResult(
            lambda: self.full_mapping.positions(state),  # type: ignore[attr-defined]
            self._surface_obs["tip"](pt.x),
            mid(pt.x) if mid else None,
            res.iterations,
            res.residual,
            tol,
            res.converged,
            time.perf_counter() - t0,
        )

    def _effector_rows(self, pt: _Point, key: str) -> FloatArray:
        """(3, n_q): d(effector)/dq."""
        nodes = self._surface_obs[key].nodes
        F = np.zeros((len(pt.x), 3, 3))
        F[nodes] = np.eye(3) / len(nodes)
        return self._surface.generalized(pt.u, pt.RPhi, F).T

    def _linearization_tangent(self, exact: Callable[[], Tangent]) -> Tangent:
        """The solve's last exact tangent if it was made within LINEARIZE_NEAR tolerances of the
        equilibrium, else `exact()` (made there); kept as the next solve's start."""
        tg = self._exact
        if tg is None or tg.made_in != self._solves or tg.residual > LINEARIZE_NEAR * self._tolerance:
            tg = self._exact = exact()
        self._tangent = tg
        return tg

    def linearization(self) -> Linearization:
        """W_ea = H_e T⁻¹ (H_a J)ᵀ and W_aa = H_a J T⁻¹ (H_a J)ᵀ at the current equilibrium with an
        exact tangent (module docstring: the solve's last one if it was made within LINEARIZE_NEAR
        tolerances of the equilibrium), which the next solve starts with."""
        state = self.state  # type: ignore[attr-defined]
        pt = self._evaluate_point(state)
        tg = self._linearization_tangent(lambda: self.fast_tangent(state))
        t0 = time.perf_counter()
        sol = tg.solve(pt.HaJ)
        self.timings["linear_solve"] += time.perf_counter() - t0  # type: ignore[attr-defined]
        rows = lambda key: self._effector_rows(pt, key)  # noqa: E731
        return effector_linearization(pt.x, self._surface_obs, rows, pt.HaJ, sol)

    def _forget(self) -> None:
        self._predictor.reset()
        self._fast = None
        self._tangent = None
        self._exact = None

    def reset(self) -> None:
        super().reset()  # type: ignore[misc]
        self._forget()

    def set_young(self, young_kpa: float) -> None:
        super().set_young(young_kpa)  # type: ignore[misc]
        self._forget()

    def set_gravity_direction(self, direction) -> None:
        super().set_gravity_direction(direction)  # type: ignore[misc]
        self._forget()
