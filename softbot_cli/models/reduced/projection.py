"""Reduced forces and tangents without the 3N × 3N matrix: projection through rigid node groups.

Every node n follows its barycentric frame b = (k_n, s_n) rigidly (docs/design.md §7): all nodes with the
same (k, s) — one rest plane of a layered mesh — form a *group* γ that moves as one rigid body with
pose (t_γ, R_γ) and twist (v_γ, ω_γ):  x_n = t_γ + R_γ r_n,  δx_n = v_γ + ω_γ × u_n,
u_n = R_γ r_n. The twist is linear in the frame increments of segment k (beam.py):

    v_γ = (1 − s) δt_k + s δt_{k+1},   ω_γ = (I − B_γ) a_k + B_γ b_{k+1}     (T_γ: 6 × 12)

so J = L T with L the rigid maps of the nodes, and

    τ = Jᵀ g = Σ_γ T_γᵀ w_γ,    w_γ = (Σ_{n∈γ} g_n, Σ_{n∈γ} u_n × g_n)
    Jᵀ K J = Σ_(γ,γ') T_γᵀ K_γγ' T_γ',   K_γγ' = Σ_e L_e,γᵀ K_e L_e,γ'
    G (the mapping's geometric term) from M_γ = Σ_{n∈γ} u_n g_nᵀ alone

(projection_kernels.py accumulates w_γ, M_γ and K_γγ' element by element). A layered mesh has ~one group
per layer and ~three ordered pairs per layer, so everything after the element loop is tiny. An
unstructured imported mesh degenerates gracefully to one group per node.

Loads: the pressure load is −Σ_k p_k ∂V_k/∂x, so the triangle kernel stores ∂V_k/∂x projected per
actuator pair k and any pressure is a linear combination (no triangle pass when only p changes);
gravity needs per-group sums of the lumped masses only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numba
import numpy as np
from numba import njit
from numpy.typing import NDArray

from softbot_cli.models.reduced.beam import (
    BeamMapping,
    BeamState,
    _geometric_blocks_grouped,
    _point_frames,
    _segments,
    _velocity_map,
)
from softbot_cli.models.reduced.rotations import exp_so3

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@njit(cache=True)
def rigid_positions(group_of_node, offsets, t_g, R_g, x, u):
    """u_n = R_γ r_n, x_n = t_γ + u_n for every node (in place)."""
    for n in range(offsets.shape[0]):
        g = group_of_node[n]
        r0, r1, r2 = offsets[n, 0], offsets[n, 1], offsets[n, 2]
        for i in range(3):
            ui = R_g[g, i, 0] * r0 + R_g[g, i, 1] * r1 + R_g[g, i, 2] * r2
            u[n, i] = ui
            x[n, i] = t_g[g, i] + ui


@dataclass
class GroupFrames:
    """Per-group poses and twist maps of one beam state (group axis first)."""

    t: FloatArray  # (G, 3)
    R: FloatArray  # (G, 3, 3)
    B: FloatArray  # (G, 3, 3) ω_γ = (I − B) a + B b
    T: FloatArray  # (G, 6, 12) twist of the group from the increments of frames k, k+1
    x: FloatArray  # (N, 3) node positions
    u: FloatArray  # (N, 3) node arms u_n = x_n − t_γ


def _element_tables(
    conn: IntArray, group_of_node: IntArray, pair_index: dict[tuple[int, int], int], pairs: list[tuple[int, int]]
):
    """(loc, nloc, gid, pair) tables of a connectivity (E, m), adding new ordered pairs."""
    E, m = conn.shape
    loc = np.zeros((E, m), dtype=np.int64)
    nloc = np.zeros(E, dtype=np.int64)
    gid = np.zeros((E, m), dtype=np.int64)
    pair = np.zeros((E, m, m), dtype=np.int64)
    if E == 0:
        return loc, nloc, gid, pair
    g = group_of_node[conn]  # (E, m)
    # local index of each node's group among the element's distinct groups (first-seen order)
    rows = np.arange(E)
    for a in range(m):
        if a == 0:
            first = np.ones(E, dtype=bool)
            prev = np.zeros(E, dtype=np.int64)
        else:
            same = g[:, :a] == g[:, a : a + 1]  # (E, a)
            first = ~same.any(axis=1)
            prev = same.argmax(axis=1)
        loc[:, a] = np.where(first, nloc, loc[rows, prev])
        gid[rows[first], nloc[first]] = g[first, a]
        nloc += first
    # canonical order: local groups by ascending global group (so a layer's elements share tables)
    big = np.iinfo(np.int64).max
    key = np.where(np.arange(m)[None, :] < nloc[:, None], gid, big)
    order = np.argsort(key, axis=1, kind="stable")
    rank = np.argsort(order, axis=1)
    gid = np.take_along_axis(key, order, axis=1)
    gid = np.where(gid == big, 0, gid)
    loc = np.take_along_axis(rank, loc, axis=1)
    # ordered pairs (γ_i, γ_j) of every element's local groups
    gi = np.repeat(gid[:, :, None], m, axis=2)
    gj = np.repeat(gid[:, None, :], m, axis=1)
    valid = (np.arange(m)[None, :, None] < nloc[:, None, None]) & (np.arange(m)[None, None, :] < nloc[:, None, None])
    keys = np.unique(np.stack([gi[valid], gj[valid]], axis=1), axis=0)
    for a, b in keys.tolist():
        if (a, b) not in pair_index:
            pair_index[(a, b)] = len(pairs)
            pairs.append((a, b))
    n_g = int(group_of_node.max()) + 1
    lut = {a * n_g + b: i for (a, b), i in pair_index.items()}
    flat = gi * n_g + gj
    uniq, inv = np.unique(flat, return_inverse=True)
    mapped = np.array([lut.get(int(k), -1) for k in uniq], dtype=np.int64)[inv].reshape(flat.shape)
    pair[:] = np.where(valid, mapped, 0)
    return loc, nloc, gid, pair


class RigidGroups:
    """The node groups of a beam mapping and the element tables of the fields projected onto them."""

    def __init__(self, beam: BeamMapping, tets: IntArray, triangles: IntArray, masses: FloatArray):
        self.beam = beam
        keys = np.stack([beam.frame_of_node.astype(np.float64), beam.s_of_node], axis=1)
        uniq, group_of_node = np.unique(keys, axis=0, return_inverse=True)
        self.group_of_node = group_of_node.astype(np.int64).ravel()
        self.n_groups = len(uniq)
        self.k = uniq[:, 0].astype(np.int64)
        self.s = uniq[:, 1].copy()
        self.offsets = np.ascontiguousarray(beam.offsets)
        pair_index: dict[tuple[int, int], int] = {}
        pairs: list[tuple[int, int]] = []
        for g in range(self.n_groups):  # diagonal pairs first (every group has one)
            pair_index[(g, g)] = g
            pairs.append((g, g))
        self.tet_tables = _element_tables(np.asarray(tets, np.int64), self.group_of_node, pair_index, pairs)
        self.tri_tables = _element_tables(np.asarray(triangles, np.int64), self.group_of_node, pair_index, pairs)
        self.pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        self.n_pairs = len(self.pairs)
        # dof columns of each group's 12 twist-map columns (frame k, frame k+1; −1: frame 0)
        cols = np.concatenate([6 * (self.k[:, None] - 1) + np.arange(6), 6 * self.k[:, None] + np.arange(6)], axis=1)
        cols[self.k == 0, :6] = -1
        self.cols = cols
        n_q = beam.n_dofs
        ci = cols[self.pairs[:, 0]][:, :, None]
        cj = cols[self.pairs[:, 1]][:, None, :]
        ok = (ci >= 0) & (cj >= 0)
        self._pair_flat = np.where(ok, ci * n_q + cj, n_q * n_q)  # (P, 12, 12), dummy slot n_q²
        self._vec_flat = np.where(cols >= 0, cols, n_q)  # (G, 12)
        rot = np.concatenate([cols[:, 3:6], cols[:, 9:12]], axis=1)  # rotational dofs (G, 6)
        okr = (rot[:, :, None] >= 0) & (rot[:, None, :] >= 0)
        self._geo_flat = np.where(okr, rot[:, :, None] * n_q + rot[:, None, :], n_q * n_q)
        # gravity: per-group mass and first moment of the rest offsets
        self.mass = np.bincount(self.group_of_node, weights=masses, minlength=self.n_groups)
        self.mass_offset = np.stack(
            [
                np.bincount(self.group_of_node, weights=masses * self.offsets[:, i], minlength=self.n_groups)
                for i in range(3)
            ],
            axis=1,
        )
        self.n_chunks = max(1, 4 * numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]

    # --- per state --------------------------------------------------------------------------------
    def frames(self, state: BeamState) -> GroupFrames:
        seg = _segments(state)
        k, s = self.k, self.s
        pf = _point_frames(seg, k, s, np.zeros((3, self.n_groups)))
        B = _velocity_map(seg, k, s, pf)  # (3, 3, G)
        R = state.R[k] @ exp_so3(pf.psi.T)  # R_k Exp(s φ_k)
        t = np.ascontiguousarray(pf.t_b.T)
        G = self.n_groups
        T = np.zeros((G, 6, 12))
        idx = np.arange(3)
        T[:, idx, idx] = (1.0 - s)[:, None]
        T[:, idx, idx + 6] = s[:, None]
        Bg = np.ascontiguousarray(B.transpose(2, 0, 1))
        T[:, 3:6, 3:6] = np.eye(3) - Bg
        T[:, 3:6, 9:12] = Bg
        N = self.offsets.shape[0]
        x = np.empty((N, 3))
        u = np.empty((N, 3))
        R = np.ascontiguousarray(R)
        rigid_positions(self.group_of_node, self.offsets, t, R, x, u)
        return GroupFrames(t, R, Bg, T, x, u)

    # --- assembly into the reduced coordinates ------------------------------------------------------
    def generalized(self, frames: GroupFrames, F: FloatArray, M: FloatArray) -> FloatArray:
        """τ = Σ_γ T_γᵀ w_γ (n_q,) from group forces F (G, 3) and M_γ = Σ u gᵀ (G, 3, 3)."""
        m = np.stack([M[:, 1, 2] - M[:, 2, 1], M[:, 2, 0] - M[:, 0, 2], M[:, 0, 1] - M[:, 1, 0]], axis=1)
        w = np.concatenate([F, m], axis=1)  # (G, 6)
        tau_g = np.einsum("gij,gi->gj", frames.T, w)  # (G, 12)
        n_q = self.beam.n_dofs
        return cast(FloatArray, np.bincount(self._vec_flat.ravel(), weights=tau_g.ravel(), minlength=n_q + 1)[:n_q])

    def stiffness(self, frames: GroupFrames, K_pairs: FloatArray) -> FloatArray:
        """Σ_(γ,γ') T_γᵀ K_γγ' T_γ' (n_q, n_q) from the pair blocks (P, 6, 6)."""
        T = frames.T
        Ti = T[self.pairs[:, 0]]
        Tj = T[self.pairs[:, 1]]
        blocks = np.matmul(np.swapaxes(Ti, 1, 2), np.matmul(K_pairs, Tj))  # (P, 12, 12)
        n_q = self.beam.n_dofs
        flat = np.bincount(self._pair_flat.ravel(), weights=blocks.ravel(), minlength=n_q * n_q + 1)
        return cast(FloatArray, flat[: n_q * n_q].reshape(n_q, n_q))

    def geometric(self, state: BeamState, M: FloatArray) -> FloatArray:
        """The mapping's geometric term ∂(J(q)ᵀ g)/∂q at fixed g, from M_γ = Σ u gᵀ (G, 3, 3)."""
        seg = _segments(state)
        blocks = _geometric_blocks_grouped(seg, self.k, self.s, np.ascontiguousarray(M.transpose(1, 2, 0)))
        n_q = self.beam.n_dofs
        b = np.ascontiguousarray(blocks.transpose(2, 0, 1))  # (G, 6, 6)
        flat = np.bincount(self._geo_flat.ravel(), weights=b.ravel(), minlength=n_q * n_q + 1)
        return cast(FloatArray, flat[: n_q * n_q].reshape(n_q, n_q))

    def point_rows(self, frames: GroupFrames, nodes: IntArray, weights: FloatArray) -> FloatArray:
        """Σ_n w_n J_n (3, n_q) for an observer y = Σ w_n x_n (e.g. the tip: mean of the top face)."""
        return self.rows_of_points(frames.T, self.group_of_node[nodes], frames.u[nodes], weights)

    def rows_of_points(self, T: FloatArray, g: IntArray, u: FloatArray, weights: FloatArray) -> FloatArray:
        """Σ_n w_n J_n (3, n_q) of points riding on groups g (n,) with arms u (n, 3), from the
        groups' twist maps T (G, 6, 12)."""
        n_q = self.beam.n_dofs
        out = np.zeros((3, n_q + 1))
        L = np.zeros((len(g), 3, 6))
        L[:, :, :3] = np.eye(3)
        # −[u]^
        L[:, 0, 4], L[:, 0, 5] = u[:, 2], -u[:, 1]
        L[:, 1, 3], L[:, 1, 5] = -u[:, 2], u[:, 0]
        L[:, 2, 3], L[:, 2, 4] = u[:, 1], -u[:, 0]
        rows = weights[:, None, None] * np.matmul(L, T[g])  # (n, 3, 12)
        cols = self._vec_flat[g]  # (n, 12)
        for i in range(3):
            out[i] = np.bincount(cols.ravel(), weights=rows[:, i, :].ravel(), minlength=n_q + 1)
        return out[:, :n_q]

    def gravity(self, frames: GroupFrames, gvec: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Group sums of the weights' contribution to g (= −w): F (G, 3), M (G, 3, 3)."""
        F = -self.mass[:, None] * gvec[None, :]
        c = np.einsum("gij,gj->gi", frames.R, self.mass_offset)  # Σ m u
        M = -c[:, :, None] * gvec[None, None, :]
        return F, M
