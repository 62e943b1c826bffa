"""Hyper-reduced deformable-section model (docs/design.md §7): the forces of a few elements.

SectionModel (deformable.py) evaluates every tetrahedron of the mesh at every Newton iteration
and projects the whole stiffness matrix. Here the forces are evaluated on a *sampled body*:

- elastic forces and tangents: ECSW, as for the rigid beam (hyper.py): Σ_e τ_e(q) ≈ Σ_{e ∈ S} ξ_e τ_e(q)
  with τ_e = J_eᵀ g_e the generalised elastic force of element e, S and ξ > 0 from sparse
  non-negative least-squares fits of the τ_e at the plain model's equilibria on the training set
  (hyper.TrainingSet), one per pair of adjacent frames (hyper.blockwise_ecsw_fit): a tet's nodes
  are on two adjacent frames, so its τ_e has entries on their coordinates only, and each pair's
  elements are fitted to the pair's own force. The weights scale the element volumes, so the
  tangent is still the exact derivative of the model's own residual;
- fiber springs and cavity pressures: exact (all of them — a few thousand segments and triangles
  on the chamber walls, where the sections balloon);
- gravity: exact with one point per frame. J_n = [I | −[R(r_n + Φ_n c)]^ | R Φ_n] is affine in the
  node's rest offset r_n and modes Φ_n, so Σ_n J_nᵀ m_n ĝ = J_p̄ᵀ M_k ĝ for the point p̄ at the
  frame's mass-weighted mean offset and modes, carrying the frame's mass M_k; the geometric term of
  the weights is linear in the same sums;
- effectors: exact (their nodes are in the body).

The body is a TetMesh of these nodes and points; SectionModel's evaluation runs on it unchanged.
The fit is paid once and kept as .npz under hyper.cache_dir(), keyed by the mesh, the mechanics,
the basis and the training set.
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softbot_cli.fem.elements import rest_data
from softbot_cli.mesh.tetmesh import Cavity, TetMesh, mesh_digest
from softbot_cli.models.effectors import PointObserver, observers
from softbot_cli.models.reduced.deformable import SectionModel
from softbot_cli.models.reduced.deformable_step import ReducedStep
from softbot_cli.models.reduced.hyper import (
    HyperReduction,
    TrainingSet,
    blockwise_ecsw_fit,
    cached_reduction,
    training_states,
)
from softbot_cli.models.reduced.sections import SectionMapping, SectionState
from softbot_cli.models.system import ForceSystem, MechanicsConfig, node_masses

FloatArray = NDArray[np.float64]

FORMAT_VERSION = 2  # of the cached fit; a change of the training or fitting code bumps it
SOLVER = MechanicsConfig()  # the Newton settings, which the key leaves out
# per robot size; every element a candidate (the blocks are small: blockwise_ecsw_fit)
TRAINING = {n: TrainingSet(tolerance=3e-3, max_candidates=1_000_000) for n in (1, 2)}
# the training equilibria's load steps: 125 kPa took 37 % fewer Newton iterations than 50 kPa on
# `coarse`, two modules (161 against 256 over 6 training states; 250 kPa: 134, but 2–3× the time
# on two of them), the equilibria the same to the solver's tolerance (tips within 4e-4 mm)
RAMP_KPA = 125.0


def reduction_key(mesh: TetMesh, config: MechanicsConfig, basis: tuple[str, ...], training: TrainingSet) -> str:
    """Hash of what the fit depends on: the mesh arrays, the mechanics, the basis, the training."""
    mechanics = asdict(replace(config, rtol=SOLVER.rtol, max_iterations=SOLVER.max_iterations))  # not the solver's
    meta = [FORMAT_VERSION, mechanics, list(basis), asdict(training), RAMP_KPA]
    return mesh_digest(mesh, (mesh.fibers,), json.dumps(meta, sort_keys=True, default=str))


def frame_pairs(model: SectionModel) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(M,) each element's block, the lower of its frames (a tet spans one layer of the mesh: its
    nodes are on at most two adjacent frames k, k + 1), and (F, 2D) the block's rows, the
    coordinates of frames k and k + 1 (−1: frame 0, the clamp, or past the last frame)."""
    mp = model.mapping
    fo = mp.frame_of_node[model.mesh.tets]
    lo = fo.min(axis=1)
    assert np.all(fo.max(axis=1) - lo <= 1)
    D, F = mp.width, mp.n_frames
    frames = np.arange(F)[:, None] + np.arange(2)[None, :]  # (F, 2)
    rows = ((frames - 1)[:, :, None] * D + np.arange(D)).reshape(F, 2 * D)
    rows[np.repeat((frames == 0) | (frames >= F), D, axis=1)] = -1
    return lo.astype(np.int64), rows


def pair_contributions(model: SectionModel, state: SectionState, block: NDArray[np.int64]) -> FloatArray:
    """(M, 2D): τ_e = Σ_a J_aᵀ g_e,a, each element's generalised elastic force on the coordinates
    of its frames `block` and `block` + 1 (zero on frame 0's)."""
    mp = model.mapping
    u, RPhi = mp.arms(state)
    g = model.system.elastic_local(mp.positions(state, u))  # (M, n, 3)
    tets = model.mesh.tets
    tau = np.einsum("cakd,cak->cad", mp.node_blocks(u, RPhi)[tets], g)  # (M, n, D); zero on frame 0
    D = mp.width
    slot = mp.frame_of_node[tets] - block[:, None]  # 0 or 1
    out = np.zeros((len(tets), 2, D))
    for a in range(tets.shape[1]):
        out[np.arange(len(tets)), slot[:, a]] += tau[:, a]
    return out.reshape(len(tets), 2 * D)


def fitted_reduction(
    mesh: TetMesh,
    config: MechanicsConfig,
    basis: tuple[str, ...],
    training: TrainingSet | None = None,
    cache: Path | None = None,
) -> HyperReduction:
    """The reduction from `cache` or the shipped fits (hyper.SHIPPED) if either holds one for the
    same key, else trained on a plain SectionModel, fitted and stored in `cache`. `training`:
    default TRAINING of the robot size."""
    training = training or TRAINING[mesh.geometry.n_modules]
    key = reduction_key(mesh, config, basis, training)

    def train() -> HyperReduction:
        plain = SectionModel(mesh, config, basis, cache)
        states = training_states(plain, training, RAMP_KPA)  # type: ignore[arg-type]
        block, _ = frame_pairs(plain)
        return blockwise_ecsw_fit(lambda state: pair_contributions(plain, state, block), states, block, training)

    return cached_reduction(f"sections-hyper-{key}.npz", cache, train, training, key, HyperReduction.load)


def sampled_body(
    mesh: TetMesh,
    mapping: SectionMapping,
    masses: FloatArray,
    reduction: HyperReduction,
    fibers: NDArray[np.int64] | None = None,
    triangles: NDArray[np.int64] | None = None,
    effector_points: bool = False,
) -> tuple[TetMesh, FloatArray, FloatArray, dict[str, PointObserver]]:
    """(body, its modes, its nodal masses, its effector observers): the nodes of
    the sampled tets, the fibers, the cavity triangles and the effectors, then one gravity point
    per frame (module docstring; frame 0 never moves, its point has no mass). `fibers`,
    `triangles`: the fiber segments and cavity triangles kept (indices into mesh.fibers and the
    cavities' triangles one after the other; None: all). `effector_points`: each effector as one
    massless point at its nodes' mean offset and modes instead of its nodes (an effector's nodes
    are one layer's, on one frame, and x_n is affine in r_n and Φ_n: the point is their mean)."""
    obs = observers(mesh)
    fib = mesh.fibers if fibers is None else mesh.fibers[fibers]
    start = np.cumsum([0] + [len(c.triangles) for c in mesh.cavities])
    keep = [np.arange(len(c.triangles)) for c in mesh.cavities]
    if triangles is not None:
        keep = [triangles[(triangles >= a) & (triangles < b)] - a for a, b in zip(start[:-1], start[1:])]
    tris = [c.triangles[k] for c, k in zip(mesh.cavities, keep)]
    used = [mesh.tets[reduction.elements].ravel(), fib.ravel()]
    used += [t.ravel() for t in tris] + ([] if effector_points else [o.nodes for o in obs.values()])
    nodes = np.unique(np.concatenate(used))
    local = -np.ones(mesh.n_nodes, dtype=np.int64)
    local[nodes] = np.arange(len(nodes))
    F = mapping.n_frames
    frame_mass = np.bincount(mapping.frame_of_node, weights=masses, minlength=F)
    w = masses / frame_mass[mapping.frame_of_node]
    mean = np.stack(
        [np.bincount(mapping.frame_of_node, weights=w * mapping.offsets[:, i], minlength=F) for i in range(3)], 1
    )
    modes = np.einsum("n,nij->nij", w, mapping.modes)
    frame_modes = np.zeros((F,) + mapping.modes.shape[1:])
    np.add.at(frame_modes, mapping.frame_of_node, modes)
    points = mean + np.stack([np.zeros(F), np.zeros(F), mapping.frame_z], 1)
    points[0, 2] = 0.0
    frame_mass[0] = 0.0
    eff_nodes, eff_modes, body_obs = np.zeros((0, 3)), np.zeros((0,) + mapping.modes.shape[1:]), {}
    if effector_points:
        if any(len(np.unique(mapping.frame_of_node[o.nodes])) != 1 for o in obs.values()):
            raise ValueError("an effector's nodes are on more than one frame")
        eff_nodes = np.stack([mesh.nodes[o.nodes].mean(axis=0) for o in obs.values()])
        eff_modes = np.stack([mapping.modes[o.nodes].mean(axis=0) for o in obs.values()])
        body_obs = {
            k: PointObserver(np.array([len(nodes) + i]), o.rest_point, o.rest_nodes.mean(axis=0)[None])
            for i, (k, o) in enumerate(obs.items())
        }
    else:
        body_obs = {k: PointObserver(local[o.nodes], o.rest_point, o.rest_nodes) for k, o in obs.items()}
    body = TetMesh(
        np.concatenate([mesh.nodes[nodes], eff_nodes, points]),
        local[mesh.tets[reduction.elements]],
        tuple(Cavity(c.chamber, c.pair, local[t]) for c, t in zip(mesh.cavities, tris)),
        local[fib],
        local[np.intersect1d(mesh.fixed, nodes)],
        mesh.geometry,
    )
    body_modes: FloatArray = np.concatenate([mapping.modes[nodes], eff_modes, frame_modes])
    body_masses: FloatArray = np.concatenate([np.zeros(len(nodes) + len(eff_nodes)), frame_mass])
    return body, body_modes, body_masses, body_obs


class HyperSectionModel(ReducedStep, SectionModel):
    """SectionModel on a sampled body (see the module docstring), solved and linearised in the
    reduced coordinates (deformable_step.py)."""

    def __init__(
        self,
        mesh: TetMesh,
        config: MechanicsConfig = MechanicsConfig(),
        basis: tuple[str, ...] | None = None,
        reduction: HyperReduction | None = None,
        training: TrainingSet | None = None,
        cache: Path | None = None,
    ):
        self._kinematics(mesh, config, basis, cache)
        self.reduction = reduction or fitted_reduction(mesh, config, self.basis, training, cache)
        masses = node_masses(rest_data(mesh.nodes, mesh.tets), mesh.tets, mesh.n_nodes, config.density_kg_m3)
        body, modes, body_masses, obs = sampled_body(mesh, self.full_mapping, masses, self.reduction)
        system = ForceSystem(
            body, config, fibers=True, element_weights=self.reduction.weights, nodal_masses=body_masses
        )
        self._attach(body, SectionMapping(body.nodes, modes), system, obs)
        assert np.array_equal(self.mapping.frame_z, self.full_mapping.frame_z)  # the same frames
        self._setup_step()

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), **self.reduction.describe(), "body_nodes": int(self.body.n_nodes)}
