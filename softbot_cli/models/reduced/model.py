"""The beam-reduced FEM (paper §III-A, eqs. 1–10; docs/design.md §7).

The mesh nodes follow rigid beam cross-sections, x = A(q). Forces and tangents are computed on the
full tetrahedral mesh by the same force fields as the full model (no fiber springs: the rigid
sections already prevent ballooning) and projected: τ = Jᵀ g, K_r = Jᵀ K J + G(g), where
G = ∂(J(q)ᵀ g)/∂q at fixed g is the geometric term of the nonlinear mapping (kept so the tangent
is exact, which the linearisation W_ea and the calibration's implicit derivative need).
Equilibrium τ(q) = 0 is solved by Newton in the small space q.

Fast path (projection.py, projection_kernels.py): the element kernels project forces and tangents
straight onto the rigid node groups (one per mesh layer), so neither J nor the 3N × 3N K is ever
formed; `evaluate_reference` keeps the direct formulation (J, sparse K, Jᵀ K J) for the tests.
Between control steps only the pressures change: the cavity terms are stored per actuator pair
(the pressure load is linear in p), so the residual and tangent at the previous equilibrium under
new pressures cost no element pass. Newton reuses that exact tangent (modified Newton with the
refresh rule of solve.modified_newton) and the exact tangent at the solution is computed once,
lazily, when `linearization()` or `tip_sensitivity_to_young()` asks for it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import cast

import numpy as np
from numpy.typing import NDArray

from softbot_cli.errors import ConvergenceError, UserError
from softbot_cli.fem.assembly import Assembler
from softbot_cli.fem.gravity import STANDARD_GRAVITY, gravity_load
from softbot_cli.fem.material_kernels import MATERIAL_COROTATIONAL, MATERIAL_NEOHOOKEAN, readonly
from softbot_cli.fem.tet import lame
from softbot_cli.mesh.tetmesh import TetMesh
from softbot_cli.models.base import Linearization, StaticResult
from softbot_cli.models.effectors import observers
from softbot_cli.models.reduced import compiled, projection_kernels
from softbot_cli.models.reduced.beam import BeamMapping, BeamState
from softbot_cli.models.reduced.projection import GroupFrames, RigidGroups
from softbot_cli.models.reduced.rotations import log_so3
from softbot_cli.models.system import ForceSystem, MechanicsConfig
from softbot_cli.numerics import dense
from softbot_cli.numerics.newton import (
    NewtonResult,
    RemainderPredictor,
    TrajectoryPredictor,
    modified_newton,
    newton,
    solve_with_load_steps,
)
from softbot_cli.units import KPA

# a solve that needed this many Newton iterations marks the path as hard (see _solve_once)
HARD_ITERATIONS = 5
# A tangent evaluation (element tangents, projection, factorisation) costs about four residual
# evaluations (idle machine, medium mesh): modified_newton's refresh rule weighs the two with this
# constant, not with timers, so a solve's iterations, and so every run, are reproducible to the
# bit whatever the load of the machine (a timed ratio made runs differ by up to 1e-6 mm per solve,
# which a closed loop amplifies).
TANGENT_COST = 4.0


@dataclass
class _Evaluation:
    """Everything the element passes produced at one state (pressure-independent parts)."""

    state: BeamState
    frames: GroupFrames
    F_el: NDArray[np.float64]  # (G, 3) elastic group forces
    M_el: NDArray[np.float64]  # (G, 3, 3)
    F_v: NDArray[np.float64]  # (n_pairs, G, 3) ∂V_k/∂x per group
    M_v: NDArray[np.float64]  # (n_pairs, G, 3, 3)
    F_w: NDArray[np.float64]  # (G, 3) gravity
    M_w: NDArray[np.float64]
    K_el: NDArray[np.float64] | None = None  # (P, 6, 6) elastic pair blocks
    K_v: NDArray[np.float64] | None = None  # (n_pairs, P, 6, 6) volume Hessians per pair


@dataclass(frozen=True)
class _ElementSet:
    tets: NDArray[np.int64]  # (E, 4)
    grad: NDArray[np.float64]  # (E, 4, 3)
    volume: NDArray[np.float64]  # (E,) rest volume × weight
    tables: tuple  # (loc, nloc, gid, pair) of projection.RigidGroups

    def __post_init__(self) -> None:
        # read-only views: the full set and a hyper-reduced subset share one compiled kernel
        for name in ("tets", "grad", "volume"):
            object.__setattr__(self, name, readonly(getattr(self, name)))
        object.__setattr__(self, "tables", tuple(readonly(t) for t in self.tables))

    def __deepcopy__(self, memo: dict) -> _ElementSet:
        # immutable: a copied model shares it (a deep copy's arrays would be writable, a second
        # specialisation of the element kernel to compile)
        return self

    def subset(self, index: NDArray[np.int64], weights: NDArray[np.float64]) -> _ElementSet:
        return _ElementSet(
            self.tets[index], self.grad[index], self.volume[index] * weights, tuple(t[index] for t in self.tables)
        )


@dataclass
class _Tangent:
    """Exact reduced tangent at a state for given pressures (dense, n_q ≤ a few hundred), with its
    LU factorisation made on first use (compiled: numerics.dense.lu_factor_dense — numpy/scipy
    LAPACK through a threaded OpenBLAS measured 3–100 ms per small solve inside the loop).

    `secant` returns the Broyden-updated tangent T' = T + (y − T d) dᵀ/dᵀd without a new
    factorisation: its solves apply the update's inverse (Sherman–Morrison),
    H' = H + (d − H y) dᵀ H / dᵀ H y, i.e. z ← z + p (dᵀ z) per update after the LU solve."""

    state: BeamState | None
    pressures_kpa: NDArray[np.float64]
    T: NDArray[np.float64]  # the exact tangent the updates start from
    _lu: tuple | None = None
    updates: tuple = ()  # (d, y, p) per secant update

    def solve(self, b: NDArray[np.float64]) -> NDArray[np.float64]:
        if self._lu is None:
            self._lu = dense.lu_factor_dense(self.T)
        z = dense.lu_solve_dense(self._lu[0], self._lu[1], np.ascontiguousarray(b, dtype=np.float64))
        for d, _, p in self.updates:
            z = z + np.multiply.outer(p, d @ z)
        return z

    def secant(self, d: NDArray[np.float64], y: NDArray[np.float64]) -> _Tangent:
        """The tangent updated so that T' d = y (belonging to no state); unchanged where the
        update would be singular (dᵀ H y ≈ 0)."""
        Hy = self.solve(y)
        den = float(d @ Hy)
        if not abs(den) > 1e-12 * float(np.linalg.norm(d) * np.linalg.norm(Hy)):
            return _Tangent(None, self.pressures_kpa, self.T, self._lu, self.updates)
        return _Tangent(None, self.pressures_kpa, self.T, self._lu, (*self.updates, (d, y, (d - Hy) / den)))

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The (updated) tangent as a dense matrix."""
        T = self.T
        for d, y, _ in self.updates:
            T = dense.broyden_update(T, d, y)
        return T


class ReducedModel:
    def __init__(self, mesh: TetMesh, config: MechanicsConfig = MechanicsConfig(), frame_spacing: float | None = None):
        if mesh.order != 1:
            raise UserError(
                "the reduced model needs a linear-tetrahedra mesh (order=1); quadratic meshes are for the full model"
            )
        geom = mesh.geometry if frame_spacing is None else replace(mesh.geometry, frame_spacing=frame_spacing)
        self.mesh = mesh
        self.config = config
        self.frame_z = geom.frame_z()
        self.system = ForceSystem(mesh, config, fibers=False)
        self.beam = BeamMapping(mesh.nodes, self.frame_z)
        self.observers = observers(mesh)
        self._He = {k: o.matrix(mesh.n_nodes) for k, o in self.observers.items()}
        self.state: BeamState = self.beam.rest_state()
        self.groups = RigidGroups(self.beam, mesh.tets, self.system.triangles, self.system.masses)
        rest = self.system.rest
        # the elements the element passes run over (all of them; a hyper-reduced model keeps a
        # weighted subset): connectivity, rest gradients, (weighted) volumes, group tables
        self._elements = _ElementSet(
            mesh.tets.astype(np.int64, copy=False), rest.grad, rest.volume, self.groups.tet_tables
        )
        self._tris = np.ascontiguousarray(self.system.triangles, dtype=np.int64)
        self._tri_pair = np.ascontiguousarray(self.system.tri_pair, dtype=np.int64)
        self._tri_eff = np.ascontiguousarray(self.system.efficiency[self.system.tri_pair], dtype=np.float64)
        d = np.asarray(config.gravity_direction, float)
        self._gvec = (STANDARD_GRAVITY * d / np.linalg.norm(d)) if config.gravity else np.zeros(3)
        self._chunks = self.groups.n_chunks  # of the element kernel (its parallel work units)
        self._material_code = MATERIAL_COROTATIONAL if config.material == "linear" else MATERIAL_NEOHOOKEAN
        self._eval: _Evaluation | None = None  # element passes at the last evaluated state
        self._tangent: _Tangent | None = None  # exact tangent (and LU) at the last state it was asked
        self._load_basis: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._assembler: Assembler | None = None  # reference path only
        self.last_newton: NewtonResult | None = None
        self._linearized = False  # linearization() was used: evaluate the tangent eagerly at the solution
        self.predictor = True  # second-order predictor from the previous solve (solve.RemainderPredictor)
        self._predictor = RemainderPredictor()
        self._trajectory = TrajectoryPredictor()  # extrapolated start (solve.TrajectoryPredictor)
        self._extrapolating = False  # the path is hard: try the extrapolation with the exact tangent too
        self.extrapolate = True
        self.timings: dict[str, float] = {"elements": 0.0, "projection": 0.0, "linear_solve": 0.0}
        self.passes = {"force": 0, "tangent": 0}  # element passes (residual only / with tangent)
        self.load_step_retries = 0  # solves that needed the load-step fallback

    @property
    def n_dofs(self) -> int:
        return self.beam.n_dofs

    # --- element passes (fast path) ------------------------------------------------------------
    def _element_pass(self, state: BeamState, with_tangent: bool) -> _Evaluation:
        ev = self._eval
        if ev is not None and ev.state is state and (ev.K_el is not None or not with_tangent):
            return ev
        t0 = time.perf_counter()
        fr = self._frames(state) if ev is None or ev.state is not state else ev.frames
        F, M, K = self._elastic_pass(fr, with_tangent)
        Fv, Mv, Kv = self._cavity_pass(fr, with_tangent)
        Fw, Mw = self._gravity(fr)
        ev = _Evaluation(state, fr, F, M, Fv, Mv, Fw, Mw, K, Kv)
        self._eval = ev
        self.timings["elements"] += time.perf_counter() - t0
        self.passes["tangent" if with_tangent else "force"] += 1
        return ev

    def _elastic_pass(self, fr: GroupFrames, with_tangent: bool):
        """(F_el (G, 3), M_el (G, 3, 3), K_el (P, 6, 6) or None): the element kernel over the
        model's element set, in `self._chunks` chunks."""
        grp = self.groups
        G, P, C = grp.n_groups, grp.n_pairs, self._chunks
        F = np.zeros((C, G, 3))
        M = np.zeros((C, G, 3, 3))
        K = np.zeros((C, P, 6, 6)) if with_tangent else np.zeros((1, 1, 6, 6))
        mu, lam = lame(self.system.material.young, self.config.poisson)
        el = self._elements
        loc, nloc, gid, pair = el.tables
        bad = projection_kernels.project_tets(
            self._material_code,
            fr.x,
            fr.u,
            el.tets,
            el.grad,
            el.volume,
            mu,
            lam,
            loc,
            nloc,
            gid,
            pair,
            C,
            with_tangent,
            F,
            M,
            K,
        )
        if bad:
            raise ConvergenceError(f"{bad} Neo-Hookean element(s) inverted (det F ≤ 0)")
        return F.sum(axis=0), M.sum(axis=0), (K.sum(axis=0) if with_tangent else None)

    # --- the parts a hyper-reduced model replaces (hyper.py) ----------------------------------------
    def _frames(self, state: BeamState) -> GroupFrames:
        """Group poses and twist maps at `state`, with the positions of every mesh node."""
        return self.groups.frames(state)

    def _cavity_pass(self, fr: GroupFrames, with_tangent: bool):
        """(F_v, M_v, K_v or None): the cavity volume gradients (and Hessians) per actuator pair,
        projected onto the groups, from the cavity triangles."""
        grp = self.groups
        n_pairs, G, P = self.mesh.n_pairs, grp.n_groups, grp.n_pairs
        Fv = np.zeros((n_pairs, G, 3))
        Mv = np.zeros((n_pairs, G, 3, 3))
        Kv = np.zeros((n_pairs, P, 6, 6)) if with_tangent else np.zeros((1, 1, 6, 6))
        loc, nloc, gid, pair = grp.tri_tables
        projection_kernels.project_triangles(
            fr.x, fr.u, self._tris, self._tri_pair, self._tri_eff, loc, nloc, gid, pair, with_tangent, Fv, Mv, Kv
        )
        return Fv, Mv, (Kv if with_tangent else None)

    def _gravity(
        self, fr: GroupFrames, g: NDArray[np.float64] | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Group forces and moments of gravity `g` (mm/s², default the model's)."""
        return self.groups.gravity(fr, self._gvec if g is None else g)

    def _generalized(self, fr: GroupFrames, F: NDArray[np.float64], M: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.groups.generalized(fr, F, M)

    def _assemble_tangent(
        self, state: BeamState, fr: GroupFrames, K: NDArray[np.float64], M: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Jᵀ K J + G from the group-pair blocks K and the group moments M."""
        return self.groups.stiffness(fr, K) + self.groups.geometric(state, M)

    def _retract(self, state: BeamState, dq: NDArray[np.float64]) -> BeamState:
        return self.beam.retract(state, dq)

    def _point(self, key: str, fr: GroupFrames) -> NDArray[np.float64]:
        """Effector `key` (tip, or another tracker) at the frames' state."""
        return self.observers[key](fr.x)

    def _result(self, res: NewtonResult, tol: float, t0: float) -> StaticResult:
        ev = self._eval
        x = ev.frames.x if ev is not None and ev.state is res.state else self.beam.positions(res.state)
        return StaticResult.of_newton(x.copy(), self.observers, res, tol, t0)

    def _pressures(self) -> NDArray[np.float64]:
        return self.system.pressures_kpa * KPA  # N/mm²

    def _minus_pressure(self, a: NDArray[np.float64], V: NDArray[np.float64], p: NDArray[np.float64]):
        """a − Σ_k p_k V_k (V: one term per actuator pair, each shaped like a; compiled: a numpy
        tensordot was ~25 µs of call overhead, several times per Newton iteration)."""
        out = np.empty_like(a)
        compiled.minus_pressure_terms(
            np.ascontiguousarray(a).reshape(-1), np.ascontiguousarray(V).reshape(len(p), -1), p, out.reshape(-1)
        )
        return out

    def _group_loads(self, ev: _Evaluation) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        p = self._pressures()
        return self._minus_pressure(ev.F_el + ev.F_w, ev.F_v, p), self._minus_pressure(ev.M_el + ev.M_w, ev.M_v, p)

    def residual(self, state: BeamState) -> NDArray[np.float64]:
        """r = −Jᵀ g at `state` for the current pressures."""
        ev = self._element_pass(state, False)
        t0 = time.perf_counter()
        F, M = self._group_loads(ev)
        r = -self._generalized(ev.frames, F, M)
        self.timings["projection"] += time.perf_counter() - t0
        return r

    def tangent(self, state: BeamState) -> _Tangent:
        """Exact K_r = Jᵀ K J + G at `state` for the current pressures, factorised."""
        tg = self._tangent
        p = self.system.pressures_kpa
        if tg is not None and tg.state is state and np.array_equal(tg.pressures_kpa, p):
            return tg
        ev = self._element_pass(state, True)
        t0 = time.perf_counter()
        pk = self._pressures()
        assert ev.K_el is not None and ev.K_v is not None  # with_tangent=True computed them
        Kp = self._minus_pressure(ev.K_el, ev.K_v, pk)
        _, M = self._group_loads(ev)
        T = self._assemble_tangent(state, ev.frames, Kp, M)
        self.timings["projection"] += time.perf_counter() - t0
        self._tangent = _Tangent(state, p.copy(), T)
        return self._tangent

    def evaluate(self, state: BeamState):
        """(r, T): residual r = −Jᵀ g and exact tangent T = ∂(Jᵀ g)/∂q at `state` (dense)."""
        return self.residual(state), self.tangent(state).T

    def _secant(self, tg: _Tangent, d, r_old, r_new) -> _Tangent:
        """Broyden update of a reused tangent (τ = −r): T' = T + ((r_old − r_new) − T d) dᵀ/dᵀd.
        The result belongs to no state, so it is never mistaken for the exact tangent."""
        t0 = time.perf_counter()
        out = tg.secant(np.ascontiguousarray(d), np.ascontiguousarray(r_old - r_new))
        self.timings["linear_solve"] += time.perf_counter() - t0
        return out

    def _step(self, tg: _Tangent, r: NDArray[np.float64]) -> NDArray[np.float64]:
        t0 = time.perf_counter()
        d = tg.solve(r)
        if not np.all(np.isfinite(d)):
            d = np.asarray(np.linalg.lstsq(tg.matrix, r, rcond=None)[0], dtype=np.float64)
        self.timings["linear_solve"] += time.perf_counter() - t0
        return d

    # --- reference formulation (J and the sparse 3N × 3N tangent), for tests -----------------------
    def evaluate_reference(self, state: BeamState):
        """(r, T) by the direct formulation: x = A(q), nodal g and sparse K assembled from the
        reference numpy kernels, r = −Jᵀ g, T = Jᵀ K J + G(g)."""
        if self._assembler is None:
            self._assembler = Assembler(self.mesh.n_nodes, np.zeros(0, dtype=np.int64), self.system.conns)
        x = self.beam.positions(state)
        loc = self.system.local(x)
        g = self._assembler.vector([f for f, _ in loc]) - self.system.weights
        K = self._assembler.matrix([k for _, k in loc])
        J = self.beam.jacobian(state)
        r = -(J.T @ g.ravel())
        T = (J.T @ (K @ J)).toarray()
        T += self.beam.geometric_stiffness(state, g)
        return r, T

    def solve_reference(self, pressures_kpa: NDArray[np.float64], warm_start: bool = True) -> StaticResult:
        """solve() with the reference formulation and plain Newton (for the equivalence tests)."""
        t0 = time.perf_counter()
        self.system.set_pressures(np.asarray(pressures_kpa, float))
        start = self.state if warm_start else self.beam.rest_state()
        tol = self.tolerance()

        def step(T, r):
            return np.linalg.solve(T, r)

        res = newton(start, self.evaluate_reference, step, self.beam.retract, tol, self.config.max_iterations)
        self.state = res.state
        return StaticResult.of_newton(self.beam.positions(res.state), self.observers, res, tol, t0)

    # --- statics -------------------------------------------------------------------------------
    def tolerance(self) -> float:
        """rtol · ‖Jᵀ load at rest‖₂: the full model's tolerance semantics, in the reduced space.
        The load is linear in the pressures, so its projections per pair are computed once."""
        if self._load_basis is None:
            J = self.beam.jacobian(self.beam.rest_state())
            Ha = self.system.pair_volume_gradients(self.mesh.nodes).reshape(self.mesh.n_pairs, -1)
            self._load_basis = (np.asarray(J.T @ Ha.T).T * KPA, np.asarray(J.T @ self.system.weights.ravel()))
        per_pair, weights = self._load_basis
        load = self.system.pressures_kpa @ per_pair + weights
        # floor: the load of 1 kPa in every pair, so an unloaded solve has a reachable tolerance
        floor = float(np.linalg.norm(per_pair.sum(axis=0)))
        return self.config.rtol * max(float(np.linalg.norm(load)), floor)

    def solve(self, pressures_kpa: NDArray[np.float64], warm_start: bool = True) -> StaticResult:
        """Equilibrium at `pressures_kpa`, warm-started from the last one (or from rest); if Newton
        fails, the pressure change is retried in load steps (solve.solve_in_load_steps)."""
        return solve_with_load_steps(self, "state", self.beam.rest_state, pressures_kpa, warm_start)

    def _solve_once(self, pressures_kpa: NDArray[np.float64], warm_start: bool) -> StaticResult:
        t0 = time.perf_counter()
        self.system.set_pressures(np.asarray(pressures_kpa, float))
        q0 = self.state if warm_start else self.beam.rest_state()
        tol = self.tolerance()
        tangent0 = None
        if self._eval is not None and self._eval.state is q0 and self._eval.K_el is not None:
            tangent0 = self.tangent(q0)  # exact at the start under the new pressures: no element pass
        r0 = self.residual(q0)
        start, r_start, d1 = q0, r0, None
        if tangent0 is not None and self.predictor:  # the exact first step costs no element pass
            start, r_start, tangent0, d1 = self._first_step_start(q0, r0, tangent0)
        # Start at the extrapolation of the last solutions if it beats the start so far: always
        # without the exact tangent (a plant; measured, C40 pressures: 3.5 -> 1.4 iterations per
        # step); with it (a controller that linearises at every solution, whose exact first step
        # is better on a smooth path) while the path is hard, i.e. the last solve needed
        # HARD_ITERATIONS or more or started at the extrapolation (the lead-in's ramp from rest:
        # measured 6-8 -> at most 6 iterations per step, one residual more per step only there).
        exact, hard = tangent0 is not None, self._extrapolating
        self._extrapolating = False
        wanted = warm_start and self.extrapolate and (hard or not exact)
        guess = self._extrapolated(self.system.pressures_kpa) if wanted else None
        if guess is not None:
            bound = (0.5 if exact else 1.0) * float(np.linalg.norm(r_start))
            r_guess = self._residual_below(guess, bound)
            if r_guess is not None:
                start, r_start, d1 = guess, r_guess, None
                self._extrapolating = exact
        res = modified_newton(
            start,
            self.residual,
            self.tangent,
            self._step,
            self._retract,
            tol,
            self.config.max_iterations,
            tangent0=tangent0,
            secant=self._secant,
            tangent_cost=TANGENT_COST,
            eager_tangent=self._linearized,
            r0=r_start,
        )
        if d1 is not None:
            self._predictor.remember(d1, self._increment(q0, res.state))
        self._trajectory.remember(self.system.pressures_kpa, res.state)
        self._extrapolating |= exact and res.iterations >= HARD_ITERATIONS
        self.last_newton = res
        self.state = res.state
        return self._result(res, tol, t0)

    def reset(self) -> None:
        self.state = self.beam.rest_state()
        self._predictor.reset()
        self._trajectory.reset()
        self._extrapolating = False

    def _first_step_start(self, q0: BeamState, r0: NDArray[np.float64], tangent0: _Tangent):
        """The exact first step d1 = T⁻¹r from q0 plus the predictor's remainder (solve.
        RemainderPredictor), kept if it beats q0: then it is a secant of the tangent and Newton
        starts with it. Returns (start, r(start), tangent, d1)."""
        d1 = tangent0.solve(r0)
        inc = self._predictor.increment(d1)
        if inc is not d1:  # a remainder was added: keep it only if it beats the plain step
            trial = self._retract(q0, inc)
            r_trial = self._residual_below(trial, float(np.linalg.norm(r0)))
            if r_trial is not None:
                return trial, r_trial, self._secant(tangent0, inc, r0, r_trial), d1
        return q0, r0, tangent0, d1  # start at q0: modified_newton's own first step has its safeguards

    def _residual_below(self, state: BeamState, bound: float) -> NDArray[np.float64] | None:
        """r(state) if ‖r‖ < bound at an admissible state (its evaluation then kept), else None."""
        ev0 = self._eval
        try:
            r = self.residual(state)
            if np.linalg.norm(r) < bound:
                return r
        except ConvergenceError:
            pass
        self._eval = ev0
        return None

    def _extrapolated(self, pressures: NDArray[np.float64]) -> BeamState | None:
        """TrajectoryPredictor's affine combination on the frames: q_0 ⊕ Σ_j w_j δ_j, δ_j the
        increment from the newest solution q_0 to q_j."""
        w = self._trajectory.weights(pressures)
        if w is None:
            return None
        h = cast(list[BeamState], [q for _, q in self._trajectory.history])  # the reduced model's states
        return self._retract(h[0], np.sum([wj * self._increment(h[0], q) for wj, q in zip(w[1:], h[1:])], axis=0))

    # --- second-order predictor --------------------------------------------------------------------
    def _increment(self, a: BeamState, b: BeamState) -> NDArray[np.float64]:
        """δq with retract(a, δq) = b (translations and spatial rotation vectors of frames 1…)."""
        dt = b.t[1:] - a.t[1:]
        dth = log_so3(b.R[1:] @ np.swapaxes(a.R[1:], -1, -2))
        return np.concatenate([dt, dth], axis=1).ravel()

    # --- sensitivities -------------------------------------------------------------------------
    def _effector_rows(self, key: str, frames: GroupFrames) -> NDArray[np.float64]:
        obs = self.observers[key]
        n = len(obs.nodes)
        return self.groups.point_rows(frames, obs.nodes, np.full(n, 1.0 / n))

    def linearization(self) -> Linearization:
        """W_ea = H_e K_r⁻¹ H_aᵀ and W_aa = H_a K_r⁻¹ H_aᵀ at the current equilibrium (docs/design.md §10)."""
        self._linearized = True
        state = self.state
        tg = self.tangent(state)
        ev = self._eval
        assert ev is not None  # tangent() evaluated this state
        fr = ev.frames
        t0 = time.perf_counter()
        HaJ = np.stack([self._generalized(fr, ev.F_v[k], ev.M_v[k]) for k in range(self.mesh.n_pairs)])
        t1 = time.perf_counter()
        sol = tg.solve(HaJ.T)  # K_r⁻¹ (H_a J)ᵀ, per N/mm²
        t2 = time.perf_counter()
        W_aa = HaJ @ sol * KPA
        tip = self._point("tip", fr)
        W_tip = self._effector_rows("tip", fr) @ sol * KPA
        others = [key for key in self.observers if key != "tip"]
        points = {key: self._point(key, fr) for key in others}
        W = {key: self._effector_rows(key, fr) @ sol * KPA for key in others}
        self.timings["projection"] += (t1 - t0) + (time.perf_counter() - t2)
        self.timings["linear_solve"] += t2 - t1
        return Linearization(tip, points.get("middle"), W_tip, W.get("middle"), 0.5 * (W_aa + W_aa.T), points, W)

    def tip_sensitivity_to_young(self) -> NDArray[np.float64]:
        """d tip / d E (mm per kPa) at the current equilibrium, by implicit differentiation:
        τ(q, E) = Jᵀ g = 0 ⇒ dq/dE = −K_r⁻¹ Jᵀ ∂g/∂E, with ∂g/∂E = g_elastic / E."""
        return self.load_sensitivities()["tip"][0]

    def load_sensitivities(self) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """Per effector ("tip", then the robot's other trackers): (d y/dE (3,) mm per kPa, d y/dĝ (3, 3)
        mm per unit of the gravity direction ĝ at fixed weight magnitude) at the current equilibrium,
        by implicit differentiation with one factorised tangent: dq/dθ = −K_r⁻¹ ∂τ/∂θ, where
        ∂τ/∂E = Jᵀ g_elastic / E and ∂τ/∂ĝ_i = Jᵀ (weights along e_i) (the weights are linear in ĝ)."""
        state = self.state
        tg = self.tangent(state)
        ev = self._eval
        assert ev is not None  # tangent() evaluated this state
        fr = ev.frames
        rhs = [self._generalized(fr, ev.F_el, ev.M_el) / self.system.young_kpa]
        g = STANDARD_GRAVITY if self.config.gravity else 0.0
        for e in np.eye(3):
            rhs.append(self._generalized(fr, *self._gravity(fr, g * e)))
        dq = -tg.solve(np.stack(rhs, axis=1))
        out = {}
        for key in self.observers:
            rows = self._effector_rows(key, fr) @ dq
            out[key] = (rows[:, 0], rows[:, 1:])
        return out

    def snapshot(self) -> tuple[BeamState, _Evaluation | None, float]:
        """The equilibrium to come back to (`restore`): the state, its element pass if it has one,
        and the E it was made at."""
        ev = self._eval if self._eval is not None and self._eval.state is self.state else None
        return self.state, ev, self.system.young_kpa

    def restore(self, snap: tuple[BeamState, _Evaluation | None, float]) -> None:
        """Back to a `snapshot`'s state with its element pass, valid at today's E and gravity: the
        elastic forces and stiffness are linear in E at a fixed state (both Lamé parameters are), the
        weights are recomputed; so the next solve starts with the exact tangent there at no element
        pass (an identification revisits each hold at a new E and mounting)."""
        state, ev, young = snap
        self.state, self._tangent, self._eval = state, None, None
        if ev is not None:
            s = self.system.young_kpa / young
            F_w, M_w = self._gravity(ev.frames)
            K_el = None if ev.K_el is None else ev.K_el * s
            self._eval = replace(ev, F_el=ev.F_el * s, M_el=ev.M_el * s, K_el=K_el, F_w=F_w, M_w=M_w)

    def set_gravity_direction(self, direction: NDArray[np.float64] | tuple[float, float, float]) -> None:
        """Gravity along `direction` in the robot frame (what a mounting rotation does to the robot);
        the weights keep their magnitude."""
        gx, gy, gz = (float(v) for v in direction)
        self.config = replace(self.config, gravity_direction=(gx, gy, gz))
        self.system.config = self.config
        d = np.asarray(self.config.gravity_direction) / np.linalg.norm(self.config.gravity_direction)
        self.system.weights = gravity_load(self.system.masses, d) if self.config.gravity else 0.0 * self.system.weights
        self._gvec = STANDARD_GRAVITY * d if self.config.gravity else np.zeros(3)
        self._load_basis = None
        self._eval = None
        self._tangent = None

    def set_young(self, young_kpa: float) -> None:
        self.system.set_young(young_kpa)
        self._eval = None
        self._tangent = None


def check_converged(result: StaticResult) -> StaticResult:
    if not result.converged:
        raise ConvergenceError(f"reduced model did not converge (residual {result.residual:.3e})")
    return result
