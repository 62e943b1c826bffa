"""Hyper-reduced beam model: the reduced model with no per-step work on the full mesh
(docs/design.md §7; selectable as the controller's model, `--controller-model hyper`).

The plain reduced model's cost is the element passes over the whole tetrahedral mesh, the cavity
triangles and the node positions. Here every per-step term is reduced:

- elastic forces and tangents: ECSW (energy-conserving sampling and weighting — Farhat et al.
  2014; the idea of SOFA's ModelOrderReduction) replaces the sum over all elements by a weighted
  sum over a few,  τ_el(q) = Σ_e τ_e(q) ≈ Σ_{e ∈ S} ξ_e τ_e(q), ξ_e > 0, with S and ξ from a sparse
  non-negative least-squares fit (`sparse_nnls`) of the per-element generalised forces at training
  states (`training_states`: the plain model's equilibria at rest, at each pair alone at the top
  of the command range and at seeded random pressure sets over the whole range). The weights scale
  the element volumes, so the tangent is still the exact derivative of the model's own residual;
  the element kernel runs over the sampled elements and the positions of their nodes only;
- cavity pressure forces and their tangents: exact, from per-group moment tensors (cavity.py);
- gravity: exact per-group sums (as in the plain model);
- effectors (tip and the other trackers): exact — their nodes ride on a few groups, so the mean of the face is a
  weighted sum of one point per group; W_ea from the same points;
- group poses, twist maps, the reduced stiffness and geometric term, the retraction: compiled per
  group (compiled.py).

The fit is paid once: `HyperReduction.load`/`save` keep it in an .npz keyed by the mesh arrays,
the material, E, the frame spacing and the training set (`reduction_key`), under `cache_dir()`;
the fits of the shipped calibrations on the named meshes come with the package (`SHIPPED`).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_triangular

from softbot_cli.errors import ConvergenceError
from softbot_cli.fem.tet import lame
from softbot_cli.mesh.tetmesh import TetMesh, mesh_digest
from softbot_cli.models.base import LazyResult, StaticResult, solve_from_rest
from softbot_cli.models.loadcases import calibration_cases
from softbot_cli.models.reduced import compiled, projection_kernels
from softbot_cli.models.reduced.beam import BeamState
from softbot_cli.models.reduced.cavity import GroupCavities
from softbot_cli.models.reduced.model import ReducedModel
from softbot_cli.models.reduced.projection import GroupFrames
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.numerics.newton import NewtonResult
from softbot_cli.resources import HYPER, data_dir

FORMAT_VERSION = 2  # of the cached fit; a change of the training or fitting code bumps it


@dataclass(frozen=True)
class TrainingSet:
    """Which plain-model equilibria the ECSW weights are fitted on, and how tightly.

    Pressures: rest, each pair alone at `p_max_kpa`, and `n_random` seeded sets in which each pair
    is at 0 with probability ⅓ and else uniform in [0, p_max] (the protocols command 0–250 kPa,
    QPSettings.p_max_kpa). `tolerance`: the fit stops at ‖A ξ − b‖ ≤ tolerance ‖b‖. Measured on
    `medium`, one module: 1e-5 keeps 481 elements (tips within 0.0025 mm of the plain model in the
    calibration tests), 1e-4 keeps 350 (0.0075 mm), 3e-4 keeps 302 (0.025 mm); the element kernel's
    cost is proportional to the count, and the accuracy requirement is 0.05 mm."""

    n_random: int = 16
    seed: int = 0
    p_max_kpa: float = 250.0
    tolerance: float = 1e-4
    max_candidates: int = 6000

    def pressures(self, n_pairs: int) -> list[NDArray[np.float64]]:
        rng = np.random.default_rng(self.seed)
        out = [np.zeros(n_pairs)]
        out += [self.p_max_kpa * np.eye(n_pairs)[k] for k in range(n_pairs)]
        for _ in range(self.n_random):
            p = rng.uniform(0.0, self.p_max_kpa, n_pairs)
            p[rng.uniform(size=n_pairs) < 1.0 / 3.0] = 0.0
            out.append(p)
        return out


@dataclass
class HyperReduction:
    """The fit: selected elements, weights, and how well they reproduce the training forces."""

    elements: NDArray[np.int64]
    weights: NDArray[np.float64]
    n_elements_total: int
    n_candidates: int
    n_training_states: int
    relative_residual: float  # ‖A ξ − b‖ / ‖b‖ over the training forces
    seconds: float
    info: dict = field(default_factory=dict)

    def describe(self) -> dict[str, Any]:
        """What a run's /meta keeps of the reduction."""
        return {
            "elements": int(len(self.elements)),
            "elements_total": int(self.n_elements_total),
            "candidates": int(self.n_candidates),
            "training_states": int(self.n_training_states),
            "fit_relative_residual": float(self.relative_residual),
            "fit_seconds": float(self.seconds),
            **{
                k: v
                for k, v in self.info.items()
                if k in ("training", "training_seconds", "key", "cache", "block_residual_max")
            },
        }

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {k: getattr(self, k) for k in ("n_elements_total", "n_candidates", "n_training_states")}
        meta.update(relative_residual=self.relative_residual, seconds=self.seconds, info=self.info)
        tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npz")
        np.savez(tmp, elements=self.elements, weights=self.weights, meta=json.dumps(meta))
        os.replace(tmp, path)  # atomic: a concurrent reader sees the old file or the new one

    @classmethod
    def load(cls, path: Path) -> HyperReduction:
        with np.load(path) as z:
            meta = json.loads(str(z["meta"]))
            return cls(
                z["elements"].astype(np.int64),
                z["weights"].astype(np.float64),
                int(meta["n_elements_total"]),
                int(meta["n_candidates"]),
                int(meta["n_training_states"]),
                float(meta["relative_residual"]),
                float(meta["seconds"]),
                dict(meta["info"]),
            )


# fits shipped with the package: the shipped calibrations on the `coarse` and `medium` meshes, so
# that a run with the default controller model trains nothing (tests/test_setup.py checks that
# they are the fits those setups ask for)
SHIPPED = data_dir(HYPER)


def cache_dir() -> Path:
    """$SOFTBOT_CACHE_DIR, else $XDG_CACHE_HOME/softbot, else ~/.cache/softbot."""
    env = os.environ.get("SOFTBOT_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "softbot"


def reduction_key(mesh: TetMesh, config: MechanicsConfig, frame_z: NDArray[np.float64], training: TrainingSet) -> str:
    """Hash of everything the fit depends on: the mesh arrays, the mechanics, the frames, the
    training set and the fitting code's version."""
    meta = json.dumps([FORMAT_VERSION, asdict(config), asdict(training)], sort_keys=True, default=str)
    return mesh_digest(mesh, (frame_z,), meta)


def training_states(
    model: ReducedModel, training: TrainingSet = TrainingSet(), max_step_kpa: float = 50.0
) -> list[tuple[NDArray[np.float64], BeamState]]:
    """(pressures, equilibrium state) of the plain model at the training set's pressures
    (load-ramped solves from rest, load steps of at most `max_step_kpa`)."""
    out = []
    for p in training.pressures(model.mesh.n_pairs):
        solve_from_rest(model, p, max_step_kpa)
        out.append((p, model.state))
    model.reset()
    return out


def element_contributions(model: ReducedModel, state) -> NDArray[np.float64]:
    """(n_q, M): each element's generalised elastic force τ_e = Σ_γ T_γᵀ w_e,γ at `state`."""
    grp = model.groups
    fr = grp.frames(state)
    el = model._elements
    loc, nloc, gid, _ = el.tables
    M = len(el.tets)
    F = np.zeros((M, 4, 3))
    Mm = np.zeros((M, 4, 3, 3))
    mu, lam = lame(model.system.material.young, model.config.poisson)
    bad = projection_kernels.element_group_wrenches(
        model._material_code, fr.x, fr.u, el.tets, el.grad, el.volume, mu, lam, loc, nloc, F, Mm
    )
    if bad:
        raise ConvergenceError(f"{bad} element(s) inverted at a training state")
    m = np.stack([Mm[..., 1, 2] - Mm[..., 2, 1], Mm[..., 2, 0] - Mm[..., 0, 2], Mm[..., 0, 1] - Mm[..., 1, 0]], axis=-1)
    w = np.concatenate([F, m], axis=-1)  # (M, 4, 6)
    valid = np.arange(4)[None, :] < nloc[:, None]
    T = fr.T[gid]  # (M, 4, 6, 12)
    tau = np.einsum("egij,egi->egj", T, w) * valid[:, :, None]  # (M, 4, 12)
    cols = grp._vec_flat[gid]  # (M, 4, 12), dummy column n_q for frame 0
    n_q = model.n_dofs
    out = np.zeros((M, n_q + 1))
    rows = np.broadcast_to(np.arange(M)[:, None, None], cols.shape)
    np.add.at(out, (rows.ravel(), cols.ravel()), tau.ravel())
    return out[:, :n_q].T


@numba.njit(cache=True)
def _rows_times(P, k, x, out):
    """out = P[:k]ᵀ x[:k] (compiled, one thread: numpy's gemv through a threaded OpenBLAS measured
    ~40 ms per call at any size on a loaded machine)."""
    out[:] = 0.0
    for s in range(k):
        xs = x[s]
        if xs != 0.0:
            for j in range(P.shape[1]):
                out[j] += xs * P[s, j]


def _cholesky_delete(L: NDArray[np.float64], i: int) -> NDArray[np.float64]:
    """The Cholesky factor of G without row and column i, from the factor L of G (Givens
    rotations on R = Lᵀ without its column i: O(k²), no refactorisation)."""
    R = np.delete(L.T, i, axis=1)
    for j in range(i, R.shape[0] - 1):
        a, b = R[j, j], R[j + 1, j]
        h = float(np.hypot(a, b))
        c, s = a / h, b / h
        rj, rj1 = R[j, j:].copy(), R[j + 1, j:]
        R[j, j:] = c * rj + s * rj1
        R[j + 1, j:] = c * rj1 - s * rj
    return np.ascontiguousarray(R[:-1].T)


def sparse_nnls(
    A: NDArray[np.float64], b: NDArray[np.float64], tolerance: float, lazy: bool = False
) -> NDArray[np.float64]:
    """Lawson–Hanson active-set NNLS, stopped as soon as ‖A ξ − b‖ ≤ tolerance ‖b‖ (ECSW's sparse
    solution: each outer step adds the column most correlated with the residual). It works on the
    Gram matrix AᵀA (one matrix product; then every step costs O(n k), not O(m n), for k active
    columns): the correlations are Aᵀb − (AᵀA)_P ξ_P, with the active columns of AᵀA kept in a
    buffer; the Cholesky factor of their Gram block gains one row per added column and loses a
    leaving one by Givens rotations; a column numerically dependent on the active ones is skipped.
    ‖A ξ − b‖² = bᵀb − ξ_Pᵀ(Aᵀb)_P (ξ_P solves the active least-squares problem) decides while it
    is above round-off; the residual itself confirms. `lazy`: a row of AᵀA is computed when its
    column enters (Aᵀ a_j, O(m n)) instead of all of AᵀA at once (O(m n²) time, n² memory): for
    wide problems with few active columns."""
    m, n = A.shape
    A = np.ascontiguousarray(A, dtype=np.float64)
    G = None if lazy else A.T @ A
    c = A.T @ b
    bb = float(b @ b)
    x = np.zeros(n)
    active: list[int] = []
    slot: list[int] = []  # the row of PG that holds G[active[i]]; rows of columns that left are reused
    free: list[int] = []
    skip = np.zeros(n, dtype=bool)
    cap = min(m, n)
    PG = np.zeros((cap if G is not None else min(cap, 64), n))
    xs = np.zeros(cap)  # ξ by PG row
    Lbuf = np.zeros((cap, cap))
    w = np.empty(n)
    k = rows = 0

    def converged() -> bool:
        xa = x[active]
        if bb - float(xa @ c[active]) > max(tolerance**2, 1e-12) * bb:  # ξ_P solves G_PP ξ_P = c_P
            return False
        return float(np.linalg.norm(A[:, active] @ xa - b)) <= tolerance * np.sqrt(bb)

    while k < cap and not converged():
        _rows_times(PG, rows, xs, w)
        w = c - w
        w[active] = -np.inf
        w[skip] = -np.inf
        j = int(np.argmax(w))
        if not w[j] > 0.0:
            break
        Gj = G[j] if G is not None else A.T @ A[:, j]
        g = Gj[active]
        ell = solve_triangular(Lbuf[:k, :k], g, lower=True, check_finite=False) if k else g[:0]
        d2 = Gj[j] - float(ell @ ell)
        if d2 <= 1e-12 * Gj[j]:
            skip[j] = True
            continue
        if free:
            r = free.pop()
        else:
            r, rows = rows, rows + 1
            if r == len(PG):
                PG = np.concatenate([PG, np.zeros((min(len(PG), cap - len(PG)), n))])
        PG[r] = Gj
        Lbuf[k, :k] = ell
        Lbuf[k, k] = np.sqrt(d2)
        Lbuf[:k, k] = 0.0
        k += 1
        active.append(j)
        slot.append(r)
        while True:
            L = Lbuf[:k, :k]
            z = solve_triangular(
                L.T, solve_triangular(L, c[active], lower=True, check_finite=False), check_finite=False
            )
            if np.all(z > 0.0):
                x[active] = z
                break
            xa = x[active]
            neg = z <= 0.0
            step = float(np.min(xa[neg] / (xa[neg] - z[neg])))
            xa = xa + step * (z - xa)
            keep = xa > 1e-14 * max(float(xa.max()), 1e-300)
            L = L.copy()
            for i in np.flatnonzero(~keep)[::-1]:
                L = _cholesky_delete(L, int(i))
            kept = np.flatnonzero(keep)
            k = len(kept)
            Lbuf[:k, :k] = L
            x[active] = 0.0
            free += [slot[i] for i in np.flatnonzero(~keep)]
            active = [active[i] for i in kept]
            slot = [slot[i] for i in kept]
            x[active] = xa[keep]
        xs[:] = 0.0
        xs[slot] = x[active]
    return x


def fit(model: ReducedModel, states, training: TrainingSet = TrainingSet()) -> HyperReduction:
    """ECSW weights of the beam model's elements (ecsw_fit over element_contributions)."""

    def contributions(state, cand):
        C = element_contributions(model, state)
        return C[:, cand], C.sum(axis=1)

    return ecsw_fit(contributions, states, len(model._elements.tets), training)


def ecsw_fit(
    contributions: Callable[[Any, NDArray[np.int64]], tuple[NDArray[np.float64], NDArray[np.float64]]],
    states,
    n_elements: int,
    training: TrainingSet,
) -> HyperReduction:
    """ECSW weights by sparse NNLS on the per-element generalised forces of the training states:
    `contributions(state, candidates)` gives the candidates' forces (n_q, C) and the sum over every
    element (n_q,). Rows are scaled per state (each state's total force has unit norm); columns
    are a seeded random subset of at most `training.max_candidates` elements."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(training.seed)
    cand = np.sort(rng.choice(n_elements, size=min(n_elements, training.max_candidates), replace=False))
    blocks, rhs = [], []
    for _, state in states:
        C, b = contributions(state, cand)
        nb = np.linalg.norm(b)
        if nb == 0.0:
            continue
        blocks.append(C / nb)
        rhs.append(b / nb)
    A, b = np.vstack(blocks), np.concatenate(rhs)
    xi = sparse_nnls(A, b, training.tolerance)
    sel = np.flatnonzero(xi > 0)
    res = float(np.linalg.norm(A[:, sel] @ xi[sel] - b) / np.linalg.norm(b))
    return HyperReduction(cand[sel], xi[sel], n_elements, len(cand), len(blocks), res, time.perf_counter() - t0)


def blockwise_ecsw_fit(
    contributions: Callable[[Any], NDArray[np.float64]],
    states,
    block_of_element: NDArray[np.int64],
    training: TrainingSet,
    progress: Callable[[str], None] | None = None,
) -> HyperReduction:
    """ECSW weights fitted block by block, for forces whose elements each act on a few rows only
    (a deformable-section element on the coordinates of its two frames). `contributions(state)`
    gives every element's force on its block's rows, (M, W); block b's elements sum to the block's
    force b_b, and Σ_b b_b is the total. Each block is its own sparse NNLS (rows: its W rows at
    every training state, scaled per state to a unit block force; columns: its elements, or a
    seeded draw of a share of `training.max_candidates` proportional to the block's size), stopped
    at ‖A_b ξ_b − b_b‖ ≤ tolerance ‖b_b‖. So every block keeps elements, each block's force is
    reproduced to the tolerance, and the problems are small (W × states rows, the block's
    elements as columns) where the one NNLS over all blocks is as wide as its candidate set.
    `relative_residual`: over the stacked block problems; info["block_residual_max"]: the worst block's."""
    t0 = time.perf_counter()
    block_of_element = np.asarray(block_of_element, dtype=np.int64)
    M = len(block_of_element)
    rng = np.random.default_rng(training.seed)
    members = []
    for b in range(int(block_of_element.max()) + 1):
        el = np.flatnonzero(block_of_element == b)
        n = min(len(el), max(1, int(np.ceil(training.max_candidates * len(el) / M))))
        members.append(el if n == len(el) else np.sort(rng.choice(el, size=n, replace=False)))
    cols: list[list[NDArray[np.float64]]] = [[] for _ in members]
    rhs: list[list[NDArray[np.float64]]] = [[] for _ in members]
    n_states = 0
    for _, state in states:
        T = contributions(state)
        totals = np.zeros((len(members), T.shape[1]))
        np.add.at(totals, block_of_element, T)
        for b, el in enumerate(members):
            nb = float(np.linalg.norm(totals[b]))
            if nb > 0.0:
                cols[b].append(T[el].T / nb)
                rhs[b].append(totals[b] / nb)
        n_states += 1
    if progress:
        progress(f"contributions of {n_states} states: {time.perf_counter() - t0:.1f} s")
    elements, weights, worst, r2, b2 = [], [], 0.0, 0.0, 0.0
    for b, el in enumerate(members):
        if not rhs[b]:
            continue
        A, y = np.vstack(cols[b]), np.concatenate(rhs[b])
        xi = sparse_nnls(A, y, training.tolerance)
        sel = np.flatnonzero(xi > 0)
        r = float(np.linalg.norm(A[:, sel] @ xi[sel] - y))
        worst = max(worst, r / float(np.linalg.norm(y)))
        r2, b2 = r2 + r * r, b2 + float(y @ y)
        elements.append(el[sel])
        weights.append(xi[sel])
    if progress:
        progress(f"NNLS of {len(members)} blocks: {time.perf_counter() - t0:.1f} s")
    order = np.argsort(np.concatenate(elements))
    return HyperReduction(
        np.concatenate(elements)[order],
        np.concatenate(weights)[order],
        M,
        int(sum(len(el) for el in members)),
        n_states,
        float(np.sqrt(r2 / b2)),
        time.perf_counter() - t0,
        {"blocks": len(members), "block_residual_max": worst},
    )


def fitted_reduction(
    mesh: TetMesh,
    config: MechanicsConfig,
    frame_spacing: float | None = None,
    training: TrainingSet = TrainingSet(),
    cache: Path | None = None,
) -> HyperReduction:
    """The reduction for a mesh and mechanics: read from `cache` (a directory) or from the shipped
    fits (`SHIPPED`) if either holds one for the same key, else trained on a plain ReducedModel,
    fitted and stored in `cache`."""
    model = ReducedModel(mesh, config, frame_spacing)
    key = reduction_key(mesh, config, model.frame_z, training)
    return cached_reduction(
        f"hyper-{key}.npz",
        cache,
        lambda: fit(model, training_states(model, training), training),
        training,
        key,
        HyperReduction.load,
    )


class _Fit(Protocol):
    info: dict

    def save(self, path: Path) -> None: ...


Fit = TypeVar("Fit", bound=_Fit)


def cached_reduction(
    name: str,
    cache: Path | None,
    train: Callable[[], Fit],
    training: TrainingSet,
    key: str,
    load: Callable[[Path], Fit],
) -> Fit:
    """The fit `name` from `cache` (a directory) or the shipped fits if either holds it (read by
    `load`), else `train()`'s, stored in `cache` (an unreadable file is refitted and replaced)."""
    path = None if cache is None else Path(cache) / name
    for found in (path, SHIPPED / name):
        if found is not None and found.exists():
            try:
                red = load(found)
                red.info["cache"] = str(found)
                return red
            except (OSError, ValueError, KeyError):
                pass
    t0 = time.perf_counter()
    red = train()
    red.info.update(training=asdict(training), training_seconds=time.perf_counter() - t0, key=key)
    if path is not None:
        red.save(path)
        red.info["cache"] = str(path)
    return red


@dataclass
class _Frames(GroupFrames):
    """GroupFrames with the segment data the compiled geometric term needs (x, u: the sampled
    elements' nodes only)."""

    phi: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    theta: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    Mseg: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3, 3)))


@dataclass(frozen=True)
class _GroupPoints:
    """An effector as one weighted point per group: y = c + Σ_γ w_γ (t_γ + R_γ r_γ)."""

    groups: NDArray[np.int64]
    weights: NDArray[np.float64]
    offsets: NDArray[np.float64]
    constant: NDArray[np.float64]


class HyperReducedModel(ReducedModel):
    """ReducedModel with every per-step term reduced (see the module docstring)."""

    def __init__(
        self,
        mesh: TetMesh,
        config: MechanicsConfig = MechanicsConfig(),
        frame_spacing: float | None = None,
        reduction: HyperReduction | None = None,
        training: TrainingSet = TrainingSet(),
        cache: Path | None = None,
    ):
        super().__init__(mesh, config, frame_spacing)
        self.training = training
        if reduction is None:
            reduction = fitted_reduction(mesh, config, frame_spacing, training, cache)
        self.reduction = reduction
        grp = self.groups
        self.plain_elements = self._elements
        sub = self._elements.subset(self.reduction.elements, self.reduction.weights)
        nodes, local = np.unique(sub.tets, return_inverse=True)
        self._elements = replace(sub, tets=local.reshape(sub.tets.shape).astype(np.int64))
        self._nodes = nodes
        self._node_group = np.ascontiguousarray(grp.group_of_node[nodes])
        self._node_offsets = np.ascontiguousarray(grp.offsets[nodes])
        self.cavities = GroupCavities(grp, self._tris, self._tri_pair, self.system.efficiency, mesh.n_pairs)
        self._points = {key: self._group_points(obs) for key, obs in self.observers.items()}
        self._kg = np.ascontiguousarray(grp.k)
        self._sg = np.ascontiguousarray(grp.s)
        self._cols = np.ascontiguousarray(grp.cols)
        self._rot_dofs = np.ascontiguousarray(np.concatenate([grp.cols[:, 3:6], grp.cols[:, 9:12]], axis=1))
        self._pairs = np.ascontiguousarray(grp.pairs)
        self._chunks = 1
        self._mass = np.ascontiguousarray(grp.mass, dtype=np.float64)
        self._mass_offset = np.ascontiguousarray(grp.mass_offset, dtype=np.float64)
        self._eval = None
        self._tangent = None

    def _group_points(self, obs) -> _GroupPoints:
        grp = self.groups
        g = grp.group_of_node[obs.nodes]
        n = len(obs.nodes)
        groups, inv = np.unique(g, return_inverse=True)
        w = np.bincount(inv, minlength=len(groups)) / n
        off = np.stack([np.bincount(inv, weights=grp.offsets[obs.nodes, i]) for i in range(3)], axis=1) / n
        return _GroupPoints(groups, w, off / w[:, None], obs.rest_point - obs.rest_nodes.mean(axis=0))

    def describe(self) -> dict[str, Any]:
        """The reduction's size and training set, and the reduced terms' sizes."""
        return {
            **self.reduction.describe(),
            "sampled_nodes": int(len(self._nodes)),
            "cavity_triples": int(self.cavities.n_triples),
            "cavity_triangles": int(len(self._tris)),
        }

    # --- the reduced terms -------------------------------------------------------------------------
    def _frames(self, state: BeamState) -> _Frames:
        grp = self.groups
        nf, G = state.t.shape[0], grp.n_groups
        phi, theta = np.empty((nf - 1, 3)), np.empty(nf - 1)
        Mseg, P = np.empty((nf - 1, 3, 3)), np.empty((nf - 1, 3, 3, 3))
        t, R = np.ascontiguousarray(state.t), np.ascontiguousarray(state.R)
        compiled.segments(t, R, phi, theta, Mseg, P)
        t_g, R_g, B_g, T_g = np.empty((G, 3)), np.empty((G, 3, 3)), np.empty((G, 3, 3)), np.empty((G, 6, 12))
        compiled.group_frames(t, R, self._kg, self._sg, phi, theta, P, t_g, R_g, B_g, T_g)
        x, u = np.empty((len(self._nodes), 3)), np.empty((len(self._nodes), 3))
        compiled.rigid_points(self._node_group, self._node_offsets, t_g, R_g, x, u)
        return _Frames(t_g, R_g, B_g, T_g, x, u, phi, theta, Mseg)

    def _cavity_pass(self, fr: GroupFrames, with_tangent: bool):
        return self.cavities.evaluate(fr.t, fr.R, with_tangent)

    def _generalized(self, fr: GroupFrames, F: NDArray[np.float64], M: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.empty(self.n_dofs)
        compiled.generalized(fr.T, self._cols, np.ascontiguousarray(F), np.ascontiguousarray(M), out)
        return out

    def _assemble_tangent(
        self, state: BeamState, fr: GroupFrames, K: NDArray[np.float64], M: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        assert isinstance(fr, _Frames)
        out = np.zeros((self.n_dofs, self.n_dofs))
        compiled.stiffness(fr.T, self._cols, self._pairs, np.ascontiguousarray(K), out)
        R = np.ascontiguousarray(state.R)
        compiled.geometric(
            R, self._kg, self._sg, fr.phi, fr.theta, fr.Mseg, fr.B, self._rot_dofs, np.ascontiguousarray(M), out
        )
        return out

    def _retract(self, state: BeamState, dq: NDArray[np.float64]) -> BeamState:
        t, R = np.empty_like(state.t), np.empty_like(state.R)
        compiled.retract(
            np.ascontiguousarray(state.t), np.ascontiguousarray(state.R), np.ascontiguousarray(dq, float), t, R
        )
        return BeamState(t, R)

    def _increment(self, a: BeamState, b: BeamState) -> NDArray[np.float64]:
        out = np.empty(self.n_dofs)
        compiled.increment(
            np.ascontiguousarray(a.t),
            np.ascontiguousarray(a.R),
            np.ascontiguousarray(b.t),
            np.ascontiguousarray(b.R),
            out,
        )
        return out

    def _point(self, key: str, fr: GroupFrames) -> NDArray[np.float64]:
        p = self._points[key]
        out = np.empty(3)
        compiled.group_point(fr.t, fr.R, p.groups, p.weights, p.offsets, p.constant, out)
        return out

    def _effector_rows(self, key: str, frames: GroupFrames) -> NDArray[np.float64]:
        p = self._points[key]
        out = np.empty((3, self.n_dofs))
        compiled.group_point_rows(frames.T, frames.R, self._cols, p.groups, p.weights, p.offsets, out)
        return out

    def _elastic_pass(self, fr: GroupFrames, with_tangent: bool):
        """One thread, one chunk: the sampled elements are too few to share (two threads measured
        slower per step, and a thread's wait for the other is a latency spike under load)."""
        n = numba.get_num_threads()
        numba.set_num_threads(1)
        try:
            return super()._elastic_pass(fr, with_tangent)
        finally:
            numba.set_num_threads(n)

    def _gravity(
        self, fr: GroupFrames, g: NDArray[np.float64] | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        G = len(fr.R)
        F, M = np.empty((G, 3)), np.empty((G, 3, 3))
        g = np.ascontiguousarray(self._gvec if g is None else g, dtype=np.float64)
        compiled.gravity(fr.R, self._mass, self._mass_offset, g, F, M)
        return F, M

    def _result(self, res: NewtonResult, tol: float, t0: float) -> StaticResult:
        ev = self._eval
        fr = ev.frames if ev is not None and ev.state is res.state else self._frames(res.state)
        state = res.state
        trackers = {key: self._point(key, fr) for key in self._points if key != "tip"}
        return LazyResult(
            lambda: self.beam.positions(state),
            self._point("tip", fr),
            trackers.get("middle"),
            res.iterations,
            res.residual,
            tol,
            res.converged,
            time.perf_counter() - t0,
            trackers,
        )


def compare_to_plain(plain: ReducedModel, hyper: ReducedModel) -> dict[str, float]:
    """|tip_hyper − tip_plain| (mm) in the calibration tests (load-ramped solves from rest; not
    training states)."""
    cases = calibration_cases(plain.mesh.geometry.n_modules, plain.mesh.n_pairs)
    return {
        name: float(np.linalg.norm(solve_from_rest(hyper, p).tip - solve_from_rest(plain, p).tip))
        for name, p in cases.items()
    }
