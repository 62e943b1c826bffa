"""Replay the applied pressures of a logged closed-loop run through candidate solvers of the virtual
rig's full FEM, and compare every step with the rtol-1e-6 plain-Newton solution.

Usage (one thread for every measurement):

    NUMBA_NUM_THREADS=1 MKL_NUM_THREADS=1 OMP_NUM_THREADS=1 \\
    python scripts/plant-solver-directions.py LOG.mcap --mesh medium --steps 0:40 \\
        --reference REF.npz --direction plant --direction answer:2 --json OUT.json

LOG.mcap: a run's log (`softbot run exp2 --closed-loop --trajectory C40 ...`); its
/pressure/applied messages are the pressures replayed, from `--steps A:B` (the first solve of the
replay is at the first selected pressures from rest, as the plant's start). The model is the
virtual rig's (plants.simulated.SimulatedPlant: material, efficiencies, tilted gravity), warm-started
from step to step as the plant does. The reference (FullModel.solve_reference: a fresh
factorisation at every Newton iteration, rtol 1e-6, from the last reference solution) is computed
once and kept in `--reference` (an .npz, reused when its pressures match).

Directions (`--direction NAME[:ARG]`, repeatable; S: the answer-based stop, FullModel.answer_test:
every node within 0.01 mm and the tracked points within 0.002 mm, bounds divided by the safety S):
- `plant`          the virtual rig's plant solver as shipped (FullModel.configure_plant: the Galerkin
                   start on the last solutions, newton.SubspaceStart, single-precision
                   factorisations, rtol 1e-6 and the settle guard on the last step,
                   PLANT_SETTLE_MM; --no-settle without it); `plant-double` the same with
                   double-precision ones; every other direction factorises in double precision,
                   to rtol 1e-6 without the guard (--tighten F: ‖r‖ to F × rtol, any direction);
- `anderson`       FullModel.solve without that start: the predictor's extrapolation, then
                   Anderson-accelerated modified Newton (rtol 1e-6);
- `trace`          `anderson`, recording each step's increment and the error left after it (the data
                   the answer-based stop is calibrated on);
- `rtol:R`         `anderson` with the residual tolerance rtol R (the residual-norm stop);
- `answer:S`       `anderson` with the answer-based stop;
- `stale:S`        `answer:S`, and every solve starts with the factorisation at hand (none at the
                   start; refactored only when the Anderson/secant iteration stalls);
- `lbfgs:S`        L-BFGS (Matthies–Strang: the initial inverse the factorisation at hand, memory
                   10) with the energy line search, refactored when it stalls;
- `nk:S`           Newton–Krylov: the exact tangent assembled at every Newton iteration (no
                   factorisation), its system solved by PCG preconditioned with the factorisation at
                   hand (Eisenstat–Walker forcing terms); refactored when PCG needs more than 25
                   iterations;
- `nk-coarse:S`    `nk:S` with a Galerkin coarse correction on the layers' rigid motions
                   (6 per node layer) added to the preconditioner (two-level, additive);
- `gcrodr[:S]`     `nk:S` (without S: rtol 1e-6 alone) with flexible GCRO-DR(20, k) instead of PCG (Krylov recycling: k
                   directions, --recycled, carried from system to system and step to step; GMRES's
                   minimal residual, so an indefinite tangent does not stop it), preconditioned by
                   the single-precision factorisation at hand; refactored when it needs more than
                   40 iterations. `nk`, `nk-coarse`, `gcrodr`: --krylov-rtol F, a fixed forcing
                   term F instead of Eisenstat–Walker's;
- `async`          Courtecuisse et al.'s asynchronous preconditioner, emulated: before each solve
                   the tangent at the last solution (the last pressures) is factorised as if on
                   another core — its CPU is reported as `async_s`, left out of the step's — and
                   the solve starts on it (`plant` otherwise; a refactorisation in the solve, on a
                   stall, counts as the step's own); the most favourable lag, one step;
- `warped`         `async` with that factor warped by the nodes' rotations (their "warped"
                   preconditioner): T⁻¹ applied as Q T⁻¹ Qᵀ, Q block-diagonal with each node's
                   rotation from the factor's state to the predictor's start (the polar part of the
                   mean deformation gradient of the node's tets between the two), made once a
                   step and counted in it;
- `subspace:S`     `plant-double` with the answer-based stop; `subspace1` with one Galerkin step;
                   `subspace-stale:S` / `subspace-stale-exact` `subspace:S` / `plant-double` with
                   every solve starting on the factorisation at hand. The Galerkin start's settings:
                   --recycle, --subspace-steps, --subspace-refresh, --subspace-depth (default:
                   SubspaceStart's); --inner adds a Galerkin chord step on its basis after every
                   step of the iteration (FullModel.subspace_inner).

`--fiber-stiffness K` builds the replay's model with the fibers at K N/mm per spring segment
instead of the virtual rig's (VirtualRigConfig.fiber_stiffness_n_per_mm): a measurement device for
the fibers' share in the solve's conditioning (any K other than the rig's is another robot, so its
reference is another one too: give it its own `--reference`).

Per step: CPU seconds (time.process_time), factorisations, Newton iterations, residual
evaluations, the tip / middle / largest node distance to the reference. Prints one summary row per
direction (median and p90 CPU ms, means of the counts, largest distances; `fresh`: the fraction of
steps that factorised at least once, `reuse it`: the mean iterations of the steps that did not, on
the factor of an earlier step alone).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from softbot_cli.errors import ConvergenceError
from softbot_cli.fem.tet import tet_rest
from softbot_cli.logs.mcap import read_log
from softbot_cli.models.full import FullModel
from softbot_cli.numerics.newton import AndersonMixer, NewtonResult, SubspaceStart, energy_search
from softbot_cli.plants.simulated import SimulatedPlant, VirtualRigConfig

NODE_MM, POINT_MM = 0.01, 0.002  # the answer's bounds: every node, the tracked points
NO_SETTLE = False  # the plant without its settle guard (--no-settle)
INNER = False  # a Galerkin chord step after every step of the iteration too (--inner)
TIGHTEN: float | None = None  # the fast path's tolerance factor (--tighten; default: the direction's)
RECYCLED = 20  # GCRO-DR's recycled directions k (--recycled)
KRYLOV_RTOL: float | None = (
    None  # gcrodr: a fixed relative tolerance of each solve (--krylov-rtol; default Eisenstat–Walker)
)
SUBSPACE: dict = {}  # SubspaceStart's settings (--recycle, --subspace-steps, --subspace-refresh)


def applied_pressures(log_path: Path, steps: slice) -> np.ndarray:
    log = read_log(log_path)
    return np.array([m["kpa"] for m in log.messages["/pressure/applied"]], float)[steps]


def build_model(mesh: str, n_modules: int, fiber_stiffness: float | None = None) -> FullModel:
    config = VirtualRigConfig()
    if fiber_stiffness is not None:
        config = replace(config, fiber_stiffness_n_per_mm=fiber_stiffness)
    model = SimulatedPlant("virtual", n_modules, config=config, mesh=mesh).model
    assert isinstance(model, FullModel)
    return model


def reference(model: FullModel, P: np.ndarray, cache: Path | None) -> np.ndarray:
    if cache is not None and cache.exists():
        data = np.load(cache)
        if data["pressures"].shape == P.shape and np.array_equal(data["pressures"], P):
            return data["states"]
    states = []
    t0 = time.perf_counter()
    for k, p in enumerate(P):
        res = model.solve_reference(p, warm_start=k > 0)
        states.append(res.x.copy())
        print(f"reference {k + 1}/{len(P)}: {res.iterations} iterations, {time.perf_counter() - t0:.0f} s", flush=True)
    out = np.array(states)
    if cache is not None:
        np.savez(cache, pressures=P, states=out)
    return out


# --- candidate solves ---------------------------------------------------------------------------
class LBFGS:
    """L-BFGS inverse with the factorised tangent T as initial inverse (Matthies–Strang BFGS)."""

    def __init__(self, memory: int = 10):
        self.memory = memory
        self.pairs: list[tuple[np.ndarray, np.ndarray, float]] = []

    def apply(self, solve, r: np.ndarray) -> np.ndarray:
        q = r.copy()
        alphas = []
        for s, y, rho in reversed(self.pairs):
            a = rho * float(s @ q)
            alphas.append(a)
            q -= a * y
        z = solve(q)
        for (s, y, rho), a in zip(self.pairs, reversed(alphas)):
            b = rho * float(y @ z)
            z += (a - b) * s
        return z

    def add(self, s: np.ndarray, y: np.ndarray) -> None:
        sy = float(s @ y)
        if sy > 1e-12 * float(np.linalg.norm(s) * np.linalg.norm(y)):
            self.pairs = (self.pairs + [(s, y, 1.0 / sy)])[-self.memory :]


def _start(model: FullModel, p: np.ndarray, warm: bool):
    """The plant's start (FullModel._solve_once): pressures set, predictor's guess, tolerance."""
    model.system.set_pressures(np.asarray(p, float))
    x0 = model.x if warm else model.mesh.nodes.copy()
    start, r0 = x0, None
    guess = model._predictor.predict(model.system.pressures_kpa) if warm and model.predictor else None
    if guess is not None:
        try:
            r0 = model.residual(guess)
            start = guess
        except ConvergenceError:
            r0 = None
    if r0 is None:
        r0 = model.residual(start)
    return start, r0, model.tolerance()


def _answer(model: FullModel):
    """The model's answer-based test, restarted for a new solve (these directions need one)."""
    answer = model.answer
    assert answer is not None, "this direction needs the answer-based stop (NAME:S)"
    answer.restart()
    return answer


def _finish(model: FullModel, x, history, tangents) -> None:
    model._predictor.remember(model.system.pressures_kpa, x)
    model.x = x
    model.last_newton = NewtonResult(x, len(history) - 1, history[-1], True, history, model._factor, tangents)


def lbfgs_solve(model: FullModel, p: np.ndarray, warm: bool, stall: float = 0.8, max_iter: int = 80) -> None:
    x, r, tol = _start(model, p, warm)
    if model._factor is None:
        model.tangent(x)
    answer = _answer(model)
    H = LBFGS()
    history = [float(np.linalg.norm(r))]
    f0 = model.factorizations
    dd_prev = None
    while len(history) <= max_iter and history[-1] > tol:
        f = model._factor
        assert f is not None
        d = H.apply(f.solve, r)
        dd = float(d @ r)
        if dd_prev is not None and (dd <= 0.0 or dd >= stall * stall * dd_prev):
            model.tangent(x)
            H = LBFGS()
            dd_prev = None
            continue
        got = energy_search(partial(model._moved, x), d, r, history[-1])
        if got is None:
            model.tangent(x)
            H = LBFGS()
            dd_prev = None
            continue
        x_new, r_new, n_new, alpha = got
        H.add(alpha * d, r - r_new)  # y = Δg = −Δr
        x, r = x_new, r_new
        history.append(n_new)
        dd_prev = dd
        if answer(alpha * d):
            break
    _finish(model, x, history, model.factorizations - f0)


def layer_basis(model: FullModel) -> sp.csr_matrix:
    """Rigid motions (3 translations, 3 small rotations about the layer's centroid) of every node
    layer (nodes of one rest height), on the free dofs, at the current positions."""
    X = model.mesh.nodes
    z = np.round(X[:, 2], 6)
    cols, rows, vals = [], [], []
    col = 0
    x = model.x
    for zl in np.unique(z):
        idx = np.flatnonzero(z == zl)
        c = x[idx].mean(axis=0)
        u = x[idx] - c
        for a in range(3):  # translations
            rows += list(3 * idx + a)
            vals += [1.0] * len(idx)
            cols += [col] * len(idx)
            col += 1
        for a in range(3):  # rotations: e_a × u
            e = np.zeros(3)
            e[a] = 1.0
            w = np.cross(e, u)
            for b in range(3):
                rows += list(3 * idx + b)
                vals += list(w[:, b])
                cols += [col] * len(idx)
            col += 1
    Z = sp.csr_matrix((vals, (rows, cols)), shape=(3 * model.mesh.n_nodes, col))
    Z = Z[model.assembler.free]
    keep = np.flatnonzero(np.asarray(abs(Z).sum(axis=0)).ravel() > 1e-9)
    return Z[:, keep].tocsc()


def pcg(K, b, precond, rtol: float, max_iter: int):
    x = np.zeros_like(b)
    r = b.copy()
    z = precond(r)
    pvec = z.copy()
    rz = float(r @ z)
    nb = float(np.linalg.norm(b))
    for k in range(1, max_iter + 1):
        Kp = K @ pvec
        pKp = float(pvec @ Kp)
        if pKp <= 0.0:
            return x, k, False
        a = rz / pKp
        x += a * pvec
        r -= a * Kp
        if float(np.linalg.norm(r)) <= rtol * nb:
            return x, k, True
        z = precond(r)
        rz_new = float(r @ z)
        pvec = z + (rz_new / rz) * pvec
        rz = rz_new
    return x, max_iter, False


def nk_solve(
    model: FullModel,
    p: np.ndarray,
    warm: bool,
    coarse: bool = False,
    linear=None,
    max_inner: int = 25,
    max_iter: int = 30,
):
    """Inexact Newton on the exact tangent: each system solved by `linear(K, r, factor, eta)` ->
    (d, iterations, converged), default PCG preconditioned by the factor at hand (with the layers'
    coarse correction if `coarse`), to the Eisenstat–Walker forcing term (--krylov-rtol: a fixed
    one); refactorised when the solve fails. The answer-based stop if the direction has one, else
    ‖r‖ ≤ rtol alone. Returns the inner iterations."""
    x, r, tol = _start(model, p, warm)
    if model._factor is None:
        model.tangent(x)
    answer = model.answer
    if answer is not None:
        answer.restart()
    history = [float(np.linalg.norm(r))]
    f0 = model.factorizations
    eta, n_prev = 0.1, None
    inner_total = 0
    loops = 0
    while len(history) <= max_iter and history[-1] > tol:
        loops += 1
        if loops > 2 * max_iter:
            raise ConvergenceError("Newton-Krylov: no progress")
        r_, K = model.evaluate(x)
        f = model._factor
        assert f is not None
        if KRYLOV_RTOL is not None:
            eta = KRYLOV_RTOL
        elif n_prev is not None:  # Eisenstat–Walker choice 2 (γ 0.9, exponent 2), safeguarded
            eta_new = 0.9 * (history[-1] / n_prev) ** 2
            eta = float(np.clip(max(eta_new, 0.9 * eta * eta) if 0.9 * eta * eta > 0.1 else eta_new, 1e-4, 0.5))
        if linear is not None:
            d, k, ok = linear(K, r, f, eta)
        else:
            d, k, ok = pcg(K, r, _preconditioner(model, K, f, coarse), eta, max_inner)
        inner_total += k
        if not ok:
            model.tangent(x)
            continue
        got = energy_search(partial(model._moved, x), d, r, history[-1])
        if got is None:
            model.tangent(x)
            continue
        x, r, n_new, alpha = got
        n_prev = history[-1]
        history.append(n_new)
        if answer is not None and answer(alpha * d):
            break
    _finish(model, x, history, model.factorizations - f0)
    return inner_total


def _preconditioner(model: FullModel, K, f, coarse: bool):
    """The factor's solve, plus the additive Galerkin correction on the layers' rigid motions."""
    if not coarse:
        return f.solve
    Z = layer_basis(model)
    Ac_inv = np.linalg.inv(np.asarray((Z.T @ (K @ Z)).todense()))
    return lambda v: f.solve(v) + Z @ (Ac_inv @ (Z.T @ v))


class Recycled:
    """GCRO-DR's recycled space, kept across Newton iterations and steps (flexible form: the
    preconditioner M⁻¹, the factor at hand, changes on a refactorisation): `k` directions Z in the
    solution space with U = M Z (exact while M is the factor `owner`; after a refactorisation Z is
    rebuilt as M⁻¹U, k solves). C = K Z is rebuilt for each new tangent by k sparse products."""

    def __init__(self, k: int):
        self.k = k
        self.Z: np.ndarray | None = None
        self.U: np.ndarray | None = None
        self.owner: object = None

    def update(self, Z: np.ndarray, U: np.ndarray, G: np.ndarray, VW: np.ndarray) -> None:
        """The k harmonic Ritz vectors of K M⁻¹ on span U with the smallest values (Parks et al.
        2006): Gᵀ G y = θ Gᵀ (V̂ᵀ Ŵ) y, K Z = V̂ G, Ŵ = U."""
        if Z.shape[1] <= self.k:
            self.Z, self.U = Z, U
            return
        vals, vecs = scipy.linalg.eig(G.T @ G, G.T @ VW)
        order = np.argsort(np.abs(vals))
        P = []
        for i in order:  # a complex pair gives its real and imaginary parts
            for part in (vecs[:, i].real, vecs[:, i].imag):
                if len(P) < self.k and np.linalg.norm(part) > 1e-12:
                    P.append(part)
        Q = np.linalg.qr(np.array(P).T)[0]
        self.Z, self.U = Z @ Q, U @ Q


def _recycled_start(K, Z: np.ndarray, U: np.ndarray, x: np.ndarray, r: np.ndarray):
    """C = K Z orthonormalised, Z and U scaled alike (dependent directions dropped), and x, r
    corrected by the residual's projection on span C: (C, Z, U, x, r)."""
    Q, R = np.linalg.qr(K @ Z)
    keep = np.abs(np.diag(R)) > 1e-12 * np.abs(np.diag(R)).max()
    Rk, C = R[np.ix_(keep, keep)], Q[:, keep]
    Z = scipy.linalg.solve_triangular(Rk, Z[:, keep].T, trans="T").T
    U = scipy.linalg.solve_triangular(Rk, U[:, keep].T, trans="T").T
    y = C.T @ r
    return C, Z, U, x + Z @ y, r - C @ y


def gcrodr(K, b: np.ndarray, precond, rtol: float, m: int, max_iter: int, rec: Recycled, owner: object):
    """Flexible GCRO-DR(m, k) for K x = b from x = 0: the recycled directions first (C = K Z
    orthonormalised, x = Z Cᵀb), then cycles of m flexible Arnoldi steps on (I − C Cᵀ) K with the
    preconditioner; each cycle updates the recycled space. (x, iterations, converged)."""
    nb = float(np.linalg.norm(b))
    x, r = np.zeros_like(b), b.copy()
    C = Z = U = None
    if rec.Z is not None and rec.U is not None:
        Z = rec.Z if rec.owner is owner else np.column_stack([precond(u) for u in rec.U.T])
        C, Z, U, x, r = _recycled_start(K, Z, rec.U, x, r)
    its = 0
    while float(np.linalg.norm(r)) > rtol * nb and its < max_iter:
        beta = float(np.linalg.norm(r))
        V, W = [r / beta], []
        H = np.zeros((m + 1, m))
        B = np.zeros((0 if C is None else C.shape[1], m))
        j = 0
        for j in range(m):
            z = precond(V[j])
            W.append(z)
            w = K @ z
            its += 1
            if C is not None:
                B[:, j] = C.T @ w
                w -= C @ B[:, j]
            for _ in range(2):  # Gram–Schmidt twice
                h = np.array(V) @ w
                H[: j + 1, j] += h
                w -= np.array(V).T @ h
            H[j + 1, j] = float(np.linalg.norm(w))
            V.append(w / H[j + 1, j] if H[j + 1, j] > 0 else w)
            e = np.zeros(j + 2)
            e[0] = beta
            y = np.linalg.lstsq(H[: j + 2, : j + 1], e, rcond=None)[0]
            if H[j + 1, j] <= 1e-14 * beta or np.linalg.norm(e - H[: j + 2, : j + 1] @ y) <= rtol * nb:
                break
        n = j + 1
        Wm, Vn1 = np.array(W).T, np.array(V[: n + 1]).T
        dx = Wm @ y
        if C is not None:
            dx -= Z @ (B[:, :n] @ y)
        x += dx
        r = b - K @ x
        if rec.k:  # K [Z, Wm] = [C, V_{n+1}] G, with U = M [Z, Wm] = [U, V_n]
            k0 = 0 if C is None else C.shape[1]
            G = np.zeros((k0 + n + 1, k0 + n))
            G[k0:, k0:] = H[: n + 1, :n]
            Zs, Us = Wm, Vn1[:, :n]
            VW = np.zeros((k0 + n + 1, k0 + n))
            VW[k0 : k0 + n, k0:] = np.eye(n)
            if C is not None:
                G[:k0, :k0] = np.eye(k0)
                G[:k0, k0:] = B[:, :n]
                Zs, Us = np.hstack([Z, Wm]), np.hstack([U, Vn1[:, :n]])
                VW[:k0, :k0] = C.T @ U
                VW[k0:, :k0] = Vn1.T @ U
            rec.update(Zs, Us, G, VW)
            rec.owner = owner
            C = Z = U = None  # the next cycle restarts on the updated space
            if float(np.linalg.norm(r)) > rtol * nb and rec.Z is not None and rec.U is not None:
                C, Z, U, x, r = _recycled_start(K, rec.Z, rec.U, x, r)
    return x, its, float(np.linalg.norm(r)) <= rtol * nb


def gcrodr_solve(model: FullModel, p: np.ndarray, warm: bool, rec: Recycled, m: int = 20, max_inner: int = 40):
    """`nk_solve` with flexible GCRO-DR(m, k) on the exact tangent, preconditioned by the factor at
    hand, the recycled space carried from system to system; refactorised when GCRO-DR does not
    reach its forcing term in `max_inner` iterations."""

    def linear(K, r, f, eta):
        return gcrodr(K, r, f.solve, eta, m, max_inner, rec, f)

    return nk_solve(model, p, warm, linear=linear)


class _Tracer:
    """An answer hook that never stops: records, per accepted step of solve k, the increment's
    largest node and tracked-point displacement and the errors left after it (to the reference)."""

    def __init__(self, model: FullModel, ref: np.ndarray, out: list):
        self.model, self.ref, self.out, self.k = model, ref, out, 0
        self.measure = model.answer_test(NODE_MM, POINT_MM).measure
        self.last_x: np.ndarray | None = None
        residual = model.residual

        def recording(x):
            self.last_x = x
            return residual(x)

        model.residual = recording  # type: ignore[method-assign]

    def restart(self) -> None:
        pass

    def __call__(self, s: np.ndarray) -> bool:
        x, xr, obs = self.last_x, self.ref[self.k], self.model.observers
        assert x is not None
        m = self.measure(s)
        node = float(np.sqrt(np.max(np.sum((x - xr) ** 2, axis=1))))
        point = max(float(np.linalg.norm(o(x) - o(xr))) for o in obs.values())
        self.out.append([self.k, float(m[0]), float(m[1]), node, point, self.model.factorizations])
        return False


def node_rotations(mesh, x_from: np.ndarray, x_to: np.ndarray) -> np.ndarray:
    """(N, 3, 3): each node's rotation from x_from to x_to, the polar part of the volume-weighted
    mean deformation gradient between the two over the node's tetrahedra."""
    tets = mesh.tets
    ref = tet_rest(x_from, tets)  # ∂N_a/∂X and volumes at x_from
    F = np.einsum("eai,eaj->eij", x_to[tets], ref.grad) * ref.volume[:, None, None]
    node_F = np.zeros((mesh.n_nodes, 3, 3))
    for k in range(tets.shape[1]):
        np.add.at(node_F, tets[:, k], F)
    U, _, Vt = np.linalg.svd(node_F)
    U[np.linalg.det(U @ Vt) < 0, :, 2] *= -1  # a rotation, not a reflection
    return U @ Vt


def warp(model: FullModel, f, Q: np.ndarray):
    """The factor f with its solve warped: Q f⁻¹ Qᵀ on the free dofs (Q (N, 3, 3) per node)."""
    free, n = model.assembler.free, model.mesh.n_nodes

    def solve(b):
        full = np.zeros(3 * n)
        full[free] = b
        y = np.einsum("nji,nj->ni", Q, full.reshape(n, 3)).ravel()  # Qᵀ b
        full[:] = 0.0
        full[free] = f.solve(y[free])
        return np.einsum("nij,nj->ni", Q, full.reshape(n, 3)).ravel()[free]

    return replace(f, solve=solve)


# --- the replay ---------------------------------------------------------------------------------
def replay(model: FullModel, P: np.ndarray, ref: np.ndarray, direction: str) -> list[dict]:
    name, _, arg = direction.partition(":")
    model.reset()
    model._factor = None
    model._start = type(model._start)()
    model._mixer.reset()
    rtol = model.config.rtol
    # the Galerkin start on the last solutions (newton.SubspaceStart): the plant's, and the rows built on it
    lagged = name in ("async", "warped")  # the plant with the factor of the last solution
    # the plant's settings; double factors but for the plant's own directions
    model.configure_plant(single_precision=name in ("plant", "gcrodr") or lagged)
    if name not in ("plant", "plant-double") and not lagged:
        model.tighten, model.settle = 1.0, None
    if NO_SETTLE:
        model.settle = None
    if TIGHTEN is not None:
        model.tighten = TIGHTEN
    model.subspace = None
    if name in ("plant", "plant-double") or name.startswith("subspace") or lagged:
        model.subspace = SubspaceStart(**SUBSPACE)
        if name == "subspace1":
            model.subspace.steps = 1
        model.subspace.reset()
    model.answer = None
    if name == "rtol":
        model.config = replace(model.config, rtol=float(arg))
    elif arg:
        model.answer = model.answer_test(NODE_MM, POINT_MM, float(arg))
    model.subspace_inner = INNER
    if "stale" in name or lagged:  # every solve starts with the factorisation at hand
        model._start.fresh = lambda: False  # type: ignore[method-assign]
    recycled = Recycled(RECYCLED)
    obs = model.observers
    rows = []
    trace: list[list] = []
    if name == "trace":  # the Anderson path, each step's increment and the error after it recorded
        model.answer = _Tracer(model, ref, trace)
    for k, p in enumerate(P):
        if isinstance(model.answer, _Tracer):
            model.answer.k = k
        async_s = 0.0
        if lagged and k > 0:  # the last solution's factor, made on "another core"
            a0 = time.process_time()
            model.tangent(model.x)
            async_s = time.process_time() - a0
        f0, r0 = model.factorizations, model.residuals
        c0 = time.process_time()
        inner = 0
        if name == "warped" and k > 0 and model._factor is not None:
            guess = model._predictor.predict(np.asarray(p, float)) if model.predictor else None
            to = model.x if guess is None else guess
            model._factor = warp(model, model._factor, node_rotations(model.mesh, model._factor.x, to))
        if (
            lagged
            or name in ("plant", "plant-double", "anderson", "rtol", "answer", "stale", "trace")
            or name.startswith("subspace")
        ):
            model.solve(p, warm_start=k > 0)
        elif name == "lbfgs":
            lbfgs_solve(model, p, k > 0)
        elif name in ("nk", "nk-coarse"):
            inner = nk_solve(model, p, k > 0, coarse=name == "nk-coarse")
        elif name == "gcrodr":
            inner = gcrodr_solve(model, p, k > 0, recycled)
        else:
            raise SystemExit(f"unknown direction {name!r}")
        cpu = time.process_time() - c0
        x, xr = model.x, ref[k]
        res = model.last_newton
        rows.append(
            {
                "step": k,
                "cpu_s": cpu,
                "factorizations": model.factorizations - f0,
                "iterations": res.iterations if res is not None else 0,
                "residuals": model.residuals - r0,
                "inner": inner,
                "async_s": async_s,
                "tip_mm": float(np.linalg.norm(obs["tip"](x) - obs["tip"](xr))),
                "points_mm": max(float(np.linalg.norm(o(x) - o(xr))) for o in obs.values()),
                "node_mm": float(np.sqrt(np.max(np.sum((x - xr) ** 2, axis=1)))),
            }
        )
        if name == "trace":
            rows[-1]["trace"] = [t for t in trace if t[0] == k]
        print(direction, json.dumps(rows[-1]), flush=True)
    model.config = replace(model.config, rtol=rtol)
    if isinstance(model.answer, _Tracer):
        del model.residual  # the instance's recording wrapper
    return rows


def summary(direction: str, rows: list[dict], skip: int) -> dict:
    r = rows[skip:]
    cpu = np.array([x["cpu_s"] for x in r]) * 1e3
    reuse = [x["iterations"] for x in r if x["factorizations"] == 0]
    return {
        "direction": direction,
        "steps": len(r),
        "cpu_ms_median": float(np.median(cpu)),
        "cpu_ms_p90": float(np.percentile(cpu, 90)),
        "factorizations": float(np.mean([x["factorizations"] for x in r])),
        "iterations": float(np.mean([x["iterations"] for x in r])),
        "inner": float(np.mean([x["inner"] for x in r])),
        "async_ms_median": float(np.median([x.get("async_s", 0.0) for x in r]) * 1e3),
        "fresh_fraction": float(np.mean([x["factorizations"] > 0 for x in r])),
        "reuse_steps": len(reuse),
        "reuse_iterations": float(np.mean(reuse)) if reuse else float("nan"),
        "max_points_mm": max(x["points_mm"] for x in rows),
        "max_node_mm": max(x["node_mm"] for x in rows),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("log", type=Path)
    ap.add_argument("--mesh", default="medium")
    ap.add_argument("--modules", type=int, default=1)
    ap.add_argument("--steps", default="0:40", help="A:B, the applied pressures replayed")
    ap.add_argument("--skip", type=int, default=3, help="steps left out of the timing summary (the lead-in)")
    ap.add_argument("--reference", type=Path, default=None)
    ap.add_argument("--direction", action="append", default=[])
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--anderson", type=int, default=None, help="Anderson memory (default: the model's)")
    ap.add_argument("--no-settle", action="store_true", help="the plant without its settle guard")
    ap.add_argument("--inner", action="store_true", help="Galerkin chord step after every step")
    ap.add_argument("--tighten", type=float, default=None, help="fast path's tolerance: this × rtol")
    ap.add_argument("--recycle", type=int, default=None, help="remainders in the Galerkin start's basis")
    ap.add_argument("--subspace-depth", type=int, default=None, help="solutions in the Galerkin start's basis")
    ap.add_argument("--subspace-steps", type=int, default=None, help="Galerkin steps of the start")
    ap.add_argument("--subspace-refresh", type=int, default=None, help="VᵀKV by differences every N steps")
    ap.add_argument("--recycled", type=int, default=20, help="gcrodr: recycled directions k (default 20)")
    ap.add_argument("--krylov-rtol", type=float, default=None, help="nk, gcrodr: fixed forcing term")
    ap.add_argument("--stall", type=float, default=None, help="refactorise below this decrement ratio")
    ap.add_argument(
        "--fiber-stiffness", type=float, default=None, help="fibers at K N/mm per segment (default: the rig's)"
    )
    a = ap.parse_args()
    lo, hi = (int(v) for v in a.steps.split(":"))
    P = applied_pressures(a.log, slice(lo, hi))
    model = build_model(a.mesh, a.modules, a.fiber_stiffness)
    model.residual(model.mesh.nodes)  # compile the kernels before any timing
    ref = reference(model, P, a.reference)
    if a.anderson is not None:
        model.anderson = a.anderson
        model._mixer = AndersonMixer(a.anderson, carry=True)
    if a.stall is not None:
        model.stall = a.stall
    global TIGHTEN, INNER, NO_SETTLE, RECYCLED, KRYLOV_RTOL
    TIGHTEN, INNER, NO_SETTLE, RECYCLED, KRYLOV_RTOL = a.tighten, a.inner, a.no_settle, a.recycled, a.krylov_rtol
    for key, v in (
        ("recycle", a.recycle),
        ("steps", a.subspace_steps),
        ("refresh", a.subspace_refresh),
        ("depth", a.subspace_depth),
    ):
        if v is not None:
            SUBSPACE[key] = v
    fibers = model.config.fiber_stiffness_n_per_mm
    out = {"mesh": a.mesh, "modules": a.modules, "steps": [lo, hi], "fiber_n_per_mm": fibers, "directions": {}}
    for d in a.direction or ["plant"]:
        rows = replay(model, P, ref, d)
        out["directions"][d] = {"summary": summary(d, rows, a.skip), "rows": rows}
        print(json.dumps(out["directions"][d]["summary"]), flush=True)
    if a.json:
        a.json.write_text(json.dumps(out, indent=1))
    print(f"fibers {fibers:g} N/mm per segment, mesh {a.mesh}")
    print(
        f"{'direction':14s} {'median':>8s} {'p90':>8s} {'fact':>5s} {'iter':>5s} {'inner':>6s} {'points':>9s} "
        f"{'node':>9s} {'fresh':>6s} {'reuse it':>9s}"
    )
    for d, v in out["directions"].items():
        s = v["summary"]
        print(
            f"{d:14s} {s['cpu_ms_median']:8.0f} {s['cpu_ms_p90']:8.0f} {s['factorizations']:5.2f} "
            f"{s['iterations']:5.1f} {s['inner']:6.1f} {s['max_points_mm']:9.2e} {s['max_node_mm']:9.2e} "
            f"{s['fresh_fraction']:6.2f} {s['reuse_iterations']:5.1f} ({s['reuse_steps']})"
        )


if __name__ == "__main__":
    main()
