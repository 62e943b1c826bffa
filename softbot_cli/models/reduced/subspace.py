"""The deformable-section model in a subspace of its coordinates (docs/design.md §7.3): the
controller's fast physical model.

The hyper-reduced deformable-section model (deformable_hyper.py) still has 23 coordinates per
frame (460 for one module) and needs about 1,500 sampled tetrahedra because each pair of frames
keeps its own. The equilibria the controller asks for lie close to a few-dimensional subspace of
those coordinates, so a second reduction restricts them to it:

- coordinates z (r,): the frames' coordinates in exponential form, q̂ = [t_k − t_k⁰, Log R_k, c_k]
  per free frame, are q̂ = V z. V (n_q × r) is the POD basis of the plain model's equilibria and
  their actuation sensitivities ∂q/∂p at the training set (hyper.TrainingSet), orthonormal in the
  rest nodal metric (Σ_n ‖J_n δq‖² / N); r is where the singular values fall below POD_TOLERANCE
  of the first;
- the residual and the tangent: with the increments of sections.py (R ← Exp(δθ) R), ∂q/∂z = B(z)
  = blockdiag(I, J_l(θ_k), I) V, so ρ_z = Bᵀ ρ and

      T_z = −∂ρ_z/∂z = Bᵀ T B − Σ_k V_θkᵀ ∂(J_r(θ_k) m_k)/∂θ_k V_θk,

  m_k the moment part of ρ at frame k (the exponential map's curvature; J_l(θ)ᵀ = J_r(θ));
- the forces: ECSW in z — a few tetrahedra, fiber segments and cavity triangles with weights from
  sparse NNLS fits of their z-forces at the training equilibria (elements and fibers against the
  total, each pair's triangles against that pair's volume gradient). Gravity and the effectors are
  exact (one point per frame; deformable_hyper.sampled_body);
- the solve: Newton in z with the r × r tangent reused across iterations, Broyden-updated, refreshed
  by cost, started from the last equilibrium plus the last solve's remainder; the linearisation
  W_ea = H_e B T_z⁻¹ Bᵀ H_aᵀ, W_aa likewise, with the exact tangent at the equilibrium.

The residual and the tangent are those of deformable_step.ReducedStep on the sampled body; with
V = I, every weight 1 and the exponential coordinates they are the plain model's in other
coordinates (tests/test_subspace.py).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, cast

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from softbot_cli.errors import ConvergenceError
from softbot_cli.fem.cavity import volume_gradient
from softbot_cli.fem.elements import rest_data
from softbot_cli.fem.gravity import STANDARD_GRAVITY, gravity_load
from softbot_cli.mesh.tetmesh import TetMesh
from softbot_cli.models.base import Linearization, StaticResult
from softbot_cli.models.reduced import section_kernels as sk
from softbot_cli.models.reduced.deformable import SectionModel, effector_linearization
from softbot_cli.models.reduced.deformable_hyper import (
    RAMP_KPA,
    frame_pairs,
    pair_contributions,
    reduction_key,
    sampled_body,
)
from softbot_cli.models.reduced.deformable_step import MAX_UPDATES, TANGENT_COST, ReducedStep
from softbot_cli.models.reduced.hyper import HyperReduction, TrainingSet, cached_reduction, sparse_nnls, training_states
from softbot_cli.models.reduced.rotations import exp_so3, left_jacobian, log_so3, right_jacobian_derivative
from softbot_cli.models.reduced.sections import SectionMapping, SectionState
from softbot_cli.models.system import ForceSystem, MechanicsConfig, node_masses
from softbot_cli.numerics.newton import modified_newton
from softbot_cli.units import KPA

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

FORMAT_VERSION = 1  # of the cached fit
POD_TOLERANCE = 2e-5  # basis size: singular values above this fraction of the first
# ECSW: the fits stop at ‖A ξ − b‖ ≤ tolerance ‖b‖
TOLERANCE = {"elements": 1e-5, "fibers": 1e-5, "triangles": 1e-5}
MAX_CANDIDATES = 8000  # tetrahedra offered to the elements' fit (a seeded draw)
SENSITIVITY_KPA = 100.0  # the sensitivities enter the POD as the motion of 100 kPa


# --- the coordinates --------------------------------------------------------------------------
def exponential_coordinates(mapping: SectionMapping, state: SectionState) -> FloatArray:
    """q̂ (n_q,): [t_k − t_k⁰, Log R_k, c_k] per free frame."""
    rest = mapping.rest_state()
    return np.concatenate([state.t[1:] - rest.t[1:], log_so3(state.R[1:]), state.c[1:]], axis=1).ravel()


def increments_to_exponential(mapping: SectionMapping, state: SectionState, dq: FloatArray) -> FloatArray:
    """Increments δq (n_q, m) at `state` (sections.py's, R ← Exp(δθ) R) as changes of q̂."""
    F1, D = mapping.n_frames - 1, mapping.width
    d = np.array(dq, dtype=np.float64).reshape(F1, D, -1)
    Jl = left_jacobian(log_so3(state.R[1:]))
    d[:, 3:6] = np.linalg.solve(Jl, d[:, 3:6])
    return d.reshape(F1 * D, -1)


@dataclass(frozen=True)
class Subspace:
    """q̂ = V z over a mapping's free frames (module docstring)."""

    V: FloatArray  # (n_q, r)
    width: int  # D, coordinates per frame

    @property
    def rank(self) -> int:
        return int(self.V.shape[1])

    def _frames(self) -> FloatArray:
        return self.V.reshape(-1, self.width, self.rank)

    def state(self, rest: SectionState, z: FloatArray) -> SectionState:
        d = (self.V @ z).reshape(-1, self.width)
        t, R, c = rest.t.copy(), rest.R.copy(), rest.c.copy()
        t[1:] += d[:, :3]
        R[1:] = exp_so3(d[:, 3:6])
        c[1:] = d[:, 6:]
        return SectionState(t, R, c)

    def jacobian(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(B = ∂q/∂z (n_q, r), θ (F−1, 3)) at z."""
        theta = (self.V @ z).reshape(-1, self.width)[:, 3:6]
        return self.jacobian_at(theta), theta

    def jacobian_at(self, theta: FloatArray) -> FloatArray:
        """B (n_q, r) where the frames' rotation vectors are θ (F−1, 3)."""
        Vf = self._frames()
        B = Vf.copy()
        B[:, 3:6] = left_jacobian(theta) @ Vf[:, 3:6]
        return B.reshape(-1, self.rank)

    def curvature(self, theta: FloatArray, rho: FloatArray) -> FloatArray:
        """Σ_k V_θkᵀ ∂(J_r(θ_k) m_k)/∂θ_k V_θk, (r, r); m_k = ρ's moment rows of frame k."""
        Vth = self._frames()[:, 3:6]
        m = rho.reshape(-1, self.width)[:, 3:6]
        dg = right_jacobian_derivative(theta, m)  # (F−1, 3, 3)
        r = self.rank
        return Vth.reshape(-1, r).T @ (dg @ Vth).reshape(-1, r)


def pod_basis(snapshots: FloatArray, metric: FloatArray, tolerance: float = POD_TOLERANCE) -> FloatArray:
    """V (n_q, r): the left singular vectors of the snapshots in the metric M (Vᵀ M V = I) whose
    singular values exceed `tolerance` of the first."""
    L = np.linalg.cholesky(metric + 1e-12 * np.trace(metric) / len(metric) * np.eye(len(metric)))
    U, sv, _ = np.linalg.svd(L.T @ snapshots, full_matrices=False)
    r = int(np.sum(sv > tolerance * sv[0]))
    return np.asarray(sla.solve_triangular(L.T, U[:, :r], lower=False), dtype=np.float64)


def nodal_metric(mapping: SectionMapping) -> FloatArray:
    """(n_q, n_q): Σ_n J_nᵀ J_n / N at rest, the mean squared nodal motion of a coordinate change."""
    u, RPhi = mapping.arms(mapping.rest_state())
    J = mapping.jacobian(u, RPhi)
    return np.asarray((J.T @ J).toarray(), dtype=np.float64) / mapping.n_nodes


# --- the fit ----------------------------------------------------------------------------------
@dataclass
class SubspaceReduction:
    """The fit: the basis, and the kept tetrahedra, fiber segments and cavity triangles with their
    weights (indices into the mesh's tets, fibers and its cavities' triangles in order)."""

    V: FloatArray
    elements: IntArray
    weights: FloatArray
    fibers: IntArray
    fiber_weights: FloatArray
    triangles: IntArray
    triangle_weights: FloatArray
    info: dict = field(default_factory=dict)

    def describe(self) -> dict[str, Any]:
        return {
            "subspace_rank": int(self.V.shape[1]),
            "elements": int(len(self.elements)),
            "fibers": int(len(self.fibers)),
            "triangles": int(len(self.triangles)),
            **{k: v for k, v in self.info.items() if k in ("key", "cache", "training_seconds", "residuals")},
        }

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {
            k: getattr(self, k)
            for k in ("V", "elements", "weights", "fibers", "fiber_weights", "triangles", "triangle_weights")
        }
        tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npz")
        np.savez(tmp, meta=json.dumps(self.info, default=str), **arrays)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path) -> SubspaceReduction:
        with np.load(path) as z:
            ints = {k: z[k].astype(np.int64) for k in ("elements", "fibers", "triangles")}
            floats = {k: z[k].astype(np.float64) for k in ("V", "weights", "fiber_weights", "triangle_weights")}
            return cls(**floats, **ints, info=dict(json.loads(str(z["meta"]))))


def _nnls(blocks: list[FloatArray], rhs: list[FloatArray], tolerance: float) -> tuple[IntArray, FloatArray, float]:
    """Kept columns, their weights and the relative residual of the stacked ECSW problem (each block
    of rows scaled to a unit right-hand side)."""
    rows = [(A / np.linalg.norm(b), b / np.linalg.norm(b)) for A, b in zip(blocks, rhs) if np.linalg.norm(b) > 0]
    A, b = np.vstack([a for a, _ in rows]), np.concatenate([y for _, y in rows])
    xi = sparse_nnls(A, b, tolerance, lazy=True)
    sel = np.flatnonzero(xi > 0)
    return sel, xi[sel], float(np.linalg.norm(A[:, sel] @ xi[sel] - b) / np.linalg.norm(b))


def _node_forces_z(mp: SectionMapping, B: FloatArray, blocks: FloatArray, nodes: IntArray, f: FloatArray) -> FloatArray:
    """(n_items, r): Σ_a (J_aᵀ f_a) · B on node a's frame, for items of nodes (n_items, a) with
    forces f (n_items, a, 3); `blocks`: every node's J_n (mp.node_blocks)."""
    Bf = np.concatenate([np.zeros((1, mp.width, B.shape[1])), B.reshape(-1, mp.width, B.shape[1])])
    q = np.einsum("nakd,nak->nad", blocks[nodes], f)
    return np.einsum("nad,nadr->nr", q, Bf[mp.frame_of_node[nodes]])


def fit_subspace(plain: SectionModel, training: TrainingSet, progress=None) -> SubspaceReduction:
    """Train the reduction on the plain model (module docstring)."""
    t0 = time.perf_counter()
    mp, sysm = plain.mapping, plain.system
    trained = training_states(plain, training, RAMP_KPA)  # type: ignore[arg-type]
    states = [(p, cast(SectionState, s)) for p, s in trained]
    snaps = []
    for p, state in states:
        sysm.set_pressures(np.asarray(p, float))
        plain._point = None
        pt = plain._evaluate(state, True)
        Ha = sysm.pair_volume_gradients(pt.x)
        dq = pt.solve(mp.generalized(pt.u, pt.RPhi, np.moveaxis(Ha, 0, -1)))
        snaps += [
            exponential_coordinates(mp, state)[:, None],
            SENSITIVITY_KPA * KPA * increments_to_exponential(mp, state, dq),
        ]
    plain.reset()
    sub = Subspace(pod_basis(np.hstack(snaps), nodal_metric(mp)), mp.width)
    if progress:
        progress(f"{len(states)} training states, basis of {sub.rank}: {time.perf_counter() - t0:.1f} s")
    block, rows = frame_pairs(plain)
    n_el = len(block)
    rng = np.random.default_rng(training.seed)
    cand = np.sort(rng.choice(n_el, size=min(n_el, MAX_CANDIDATES), replace=False))
    fibers, tris = plain.mesh.fibers, sysm.triangles
    el_A, el_b, fb_A, fb_b, tr_A, tr_b = [], [], [], [], [], []
    n_pairs = plain.mesh.n_pairs
    groups = [(k, np.flatnonzero(block == k)) for k in np.unique(block)]  # each pair of frames' elements
    onehot = np.eye(n_pairs)[sysm.tri_pair]  # (T, n_pairs)
    for _, state in states:
        B = sub.jacobian_at(log_so3(state.R[1:]))
        tau = pair_contributions(plain, state, block)
        Bp = np.vstack([B, np.zeros((1, sub.rank))])
        tz = np.empty((n_el, sub.rank))
        for k, sel in groups:
            tz[sel] = tau[sel] @ Bp[rows[k]]
        el_A.append(tz[cand].T)
        el_b.append(tz.sum(axis=0))
        u, RPhi = mp.arms(state)
        x, blocks = mp.positions(state, u), mp.node_blocks(u, RPhi)
        if sysm.springs is not None:
            f = sysm.springs.force(x[fibers], False)[0]
            fz = _node_forces_z(mp, B, blocks, fibers, f)
            fb_A.append(fz.T)
            fb_b.append(fz.sum(axis=0))
        hz = _node_forces_z(mp, B, blocks, tris, volume_gradient(x[tris]))
        A = np.einsum("tr,tk->krt", hz, onehot).reshape(n_pairs * sub.rank, len(tris))
        tr_A.append(A)
        tr_b.append(A.sum(axis=1))
    if progress:
        progress(f"forces in z: {time.perf_counter() - t0:.1f} s")
    e_sel, e_w, e_res = _nnls(el_A, el_b, TOLERANCE["elements"])
    f_sel, f_w, f_res = (np.zeros(0, np.int64), np.zeros(0), 0.0)
    if fb_A:
        f_sel, f_w, f_res = _nnls(fb_A, fb_b, TOLERANCE["fibers"])
    t_blocks = [A[k * sub.rank : (k + 1) * sub.rank] for A in tr_A for k in range(n_pairs)]
    t_rhs = [b[k * sub.rank : (k + 1) * sub.rank] for b in tr_b for k in range(n_pairs)]
    t_sel, t_w, t_res = _nnls(t_blocks, t_rhs, TOLERANCE["triangles"])
    if progress:
        progress(
            f"NNLS: {len(e_sel)} tets, {len(f_sel)} fibers, {len(t_sel)} triangles: {time.perf_counter() - t0:.1f} s"
        )
    info = {"residuals": {"elements": e_res, "fibers": f_res, "triangles": t_res}, "training_states": len(states)}
    return SubspaceReduction(sub.V, cand[e_sel], e_w, f_sel, f_w, t_sel, t_w, info)


def fit_key(mesh: TetMesh, config: MechanicsConfig, basis: tuple[str, ...], training: TrainingSet) -> str:
    """What the fit depends on (deformable_hyper.reduction_key's, with this fit's settings)."""
    settings = [FORMAT_VERSION, POD_TOLERANCE, TOLERANCE, MAX_CANDIDATES, SENSITIVITY_KPA]
    return reduction_key(mesh, config, (*basis, json.dumps(settings, sort_keys=True)), training)


def fitted_subspace(
    mesh: TetMesh, config: MechanicsConfig, basis: tuple[str, ...], training: TrainingSet, cache: Path | None
) -> SubspaceReduction:
    """The fit from `cache` or the shipped fits if either holds it, else trained on a plain
    SectionModel and stored in `cache`."""
    key = fit_key(mesh, config, basis, training)
    return cached_reduction(
        f"sections-subspace-{key}.npz",
        cache,
        lambda: fit_subspace(SectionModel(mesh, config, basis, cache), training),
        training,
        key,
        SubspaceReduction.load,
    )


class DenseTangent:
    """T_z (r × r) with its LU; `state`: the z it is exact at (None: Broyden-updated)."""

    def __init__(self, T: FloatArray, state: FloatArray | None, residual: float = np.inf, made_in: int = -1):
        self.T, self.state, self.residual, self.made_in = T, state, residual, made_in
        self.updates = 0
        self._lu = sla.lu_factor(T, check_finite=False)

    def solve(self, b: FloatArray) -> FloatArray:
        return np.asarray(sla.lu_solve(self._lu, b, check_finite=False), dtype=np.float64)

    def secant(self, d: FloatArray, y: FloatArray) -> DenseTangent:
        """T' = T + (y − T d) dᵀ / dᵀd (T' d = y)."""
        dd = float(d @ d)
        if not dd > 0.0:
            return self
        out = DenseTangent(self.T + np.outer(y - self.T @ d, d) / dd, None, made_in=self.made_in)
        out.updates = self.updates + 1
        return out


class SubspaceSectionModel(ReducedStep, SectionModel):
    """The deformable-section model in the subspace q̂ = V z, its forces hyper-reduced in z (module
    docstring): solve, linearization, reset and the rest of SectionModel's interface."""

    def __init__(
        self,
        mesh: TetMesh,
        config: MechanicsConfig = MechanicsConfig(),
        basis: tuple[str, ...] | None = None,
        reduction: SubspaceReduction | None = None,
        training: TrainingSet | None = None,
        cache: Path | None = None,
    ):
        self._kinematics(mesh, config, basis, cache)
        red = reduction or fitted_subspace(mesh, config, self.basis, training or TrainingSet(), cache)
        self.reduction = red
        masses = node_masses(rest_data(mesh.nodes, mesh.tets), mesh.tets, mesh.n_nodes, config.density_kg_m3)
        tets = HyperReduction(red.elements, red.weights, len(mesh.tets), 0, 0, 0.0, 0.0)
        body, modes, body_masses, obs = sampled_body(
            mesh, self.full_mapping, masses, tets, red.fibers, red.triangles, effector_points=True
        )
        system = ForceSystem(
            body,
            config,
            fibers=True,
            element_weights=red.weights,
            fiber_weights=red.fiber_weights,
            triangle_weights=red.triangle_weights,
            nodal_masses=body_masses,
        )
        self._attach(body, SectionMapping(body.nodes, modes), system, obs)
        self._setup_step()
        self.subspace = Subspace(red.V, self.mapping.width)
        self._rest = self.mapping.rest_state()
        self.z = np.zeros(self.subspace.rank)
        self._at: tuple[FloatArray, SectionState, FloatArray, FloatArray] | None = None

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), **self.reduction.describe(), "body_nodes": int(self.body.n_nodes)}

    # --- z ↔ the sections' state ----------------------------------------------------------------
    def _point_at(self, z: FloatArray) -> tuple[SectionState, FloatArray, FloatArray]:
        """(the state, B, θ) at z, kept for the last z (the solve asks for each several times)."""
        at = self._at
        if at is None or at[0] is not z:
            B, theta = self.subspace.jacobian(z)
            at = self._at = (z, self.subspace.state(self._rest, z), B, theta)
        return at[1], at[2], at[3]

    def _state(self, z: FloatArray) -> SectionState:
        return self._point_at(z)[0]

    def _z_residual(self, z: FloatArray) -> FloatArray:
        state, B, _ = self._point_at(z)
        return B.T @ self.fast_residual(state)

    def _z_tangent(self, z: FloatArray) -> DenseTangent:
        """T_z = Bᵀ (T_elements − G_surface) B + Lᵀ K_surface L − curvature, L the surface nodes'
        ∂x/∂z (the surface projected straight into z)."""
        state, B, theta = self._point_at(z)
        rho = self.fast_residual(state)
        pt = self._evaluate_point(state)
        T, G_surface = self._tangent_parts(state, pt)
        T += G_surface
        data = self._surface_stiffness(pt)
        t0 = time.perf_counter()
        D, r = self.mapping.width, self.subspace.rank
        Bt = np.zeros((self.mapping.n_frames, r, D))
        Bt[1:] = B.reshape(-1, D, r).transpose(0, 2, 1)
        Lz = np.empty((len(pt.x), 3, r))
        sk.node_jacobians_z(self._surface.frame_of_node, pt.u, pt.RPhi, Bt, Lz)
        L = Lz.reshape(-1, r)
        indptr, indices, _, _ = self._pattern
        KL = np.empty_like(L)
        sk.csr_times_dense(indptr, indices, data, L, KL)
        Tz = B.T @ _band_times(T, B, D) - self.subspace.curvature(theta, rho) + L.T @ KL
        self.timings["projection"] += time.perf_counter() - t0
        return DenseTangent(Tz, z, float(np.linalg.norm(B.T @ rho)), self._solves)

    # --- solving --------------------------------------------------------------------------------
    def _solve_once(self, pressures_kpa: FloatArray, warm_start: bool) -> StaticResult:
        t0 = time.perf_counter()
        self._solves += 1
        self.system.set_pressures(np.asarray(pressures_kpa, float))
        self._point = None
        z0 = self.z if warm_start else np.zeros(self.subspace.rank)
        tg = self._tangent if warm_start else None
        if tg is not None and tg.updates >= MAX_UPDATES:
            tg = None
        tol = self.tolerance()
        start, r0, d1 = z0, self._z_residual(z0), None
        if tg is not None:
            d1 = tg.solve(r0)
            inc = self._predictor.increment(d1)
            if inc is not d1:
                try:
                    r_trial = self._z_residual(z0 + inc)
                    if np.linalg.norm(r_trial) < np.linalg.norm(r0):
                        tg = tg.secant(inc, r0 - r_trial)
                        start, r0 = z0 + inc, r_trial
                except ConvergenceError:
                    pass
        res = modified_newton(
            start,
            self._z_residual,
            self._z_tangent,
            lambda T, rho: T.solve(rho),
            lambda z, d: z + d,
            tol,
            self.config.max_iterations,
            tangent0=tg,
            secant=lambda T, d, r_old, r_new: T.secant(d, r_old - r_new),
            tangent_cost=TANGENT_COST,
            r0=r0,
        )
        if d1 is not None:
            self._predictor.remember(d1, res.state - z0)
        self._tangent = res.tangent
        if isinstance(res.tangent, DenseTangent) and res.tangent.state is not None:
            self._exact = res.tangent
        self._tolerance = tol
        self.z = res.state
        self.state = self._state(res.state)
        self.last_newton = res
        return self._step_result(replace(res, state=self.state), tol, t0)

    def linearization(self) -> Linearization:
        """W_ea = H_e B T_z⁻¹ (H_a J B)ᵀ, W_aa = (H_a J B) T_z⁻¹ (H_a J B)ᵀ at the equilibrium, with
        the exact tangent there (the solve's last one if it was made within LINEARIZE_NEAR
        tolerances), which the next solve starts with."""
        z = self.z
        state, B, _ = self._point_at(z)
        pt = self._evaluate_point(state)
        tg = self._linearization_tangent(lambda: self._z_tangent(z))
        HaB = B.T @ pt.HaJ
        t0 = time.perf_counter()
        sol = tg.solve(HaB)
        self.timings["linear_solve"] += time.perf_counter() - t0
        rows = lambda key: self._effector_rows(pt, key) @ B  # noqa: E731
        return effector_linearization(pt.x, self._surface_obs, rows, HaB, sol)

    def load_sensitivities(self) -> dict[str, tuple[FloatArray, FloatArray]]:
        """Per effector: (d y/dE (3,), d y/dĝ (3, 3) at fixed weight magnitude), as SectionModel's,
        in z: T_z dz = Bᵀ ∂ρ/∂(E, ĝ)."""
        z = self.z
        state, B, _ = self._point_at(z)
        pt = self._evaluate_point(state)
        tau, *_ = self._elements(state, False)  # the elastic generalised force, ∝ E
        rhs = [-tau / self.system.young_kpa]
        u, RPhi = self.mapping.arms(state)
        g = STANDARD_GRAVITY if self.config.gravity else 0.0
        for e in np.eye(3):
            w = gravity_load(self.system.masses, e, g)
            w[self.body.fixed] = 0.0
            rhs.append(self.mapping.generalized(u, RPhi, w))
        dq = B @ self._z_tangent(z).solve(B.T @ np.stack(rhs, axis=1))
        out = {}
        for key in self._surface_obs:
            rows = self._effector_rows(pt, key) @ dq
            out[key] = (rows[:, 0], rows[:, 1:])
        return out

    @property
    def n_dofs(self) -> int:
        return self.subspace.rank

    def reset(self) -> None:
        super().reset()
        self.z = np.zeros(self.subspace.rank)
        self._at = None


def _band_times(T: FloatArray, B: FloatArray, D: int) -> FloatArray:
    """T B for T block-tridiagonal over frames of D coordinates (the reduced tangent)."""
    n = len(T)
    out = np.empty((n, B.shape[1]))
    for r0 in range(0, n, D):
        lo, hi = max(0, r0 - D), min(n, r0 + 2 * D)
        out[r0 : r0 + D] = T[r0 : r0 + D, lo:hi] @ B[lo:hi]
    return out
