"""Beam mapping with deformable cross-sections (docs/design.md §7.3): x = A(q), J = ∂A/∂q, G.

A frame sits at every layer of a layered mesh (every rest height that carries nodes, z ≥ 0);
frame 0 is the clamp and never moves. Every node n rides on the frame k = k_n of its layer (nodes
below the clamp on frame 0) and sits at

    x_n = t_k + R_k (r_n + Φ_n c_k),    r_n = (X_n, Y_n, 0),

where c_k (M,) are the section amplitudes of frame k and Φ_n (3 × M) the section modes at node n
in the section's own frame (section_modes.py). With rigid sections (M = 0) this is the rigid
beam mapping with a frame per layer.

Coordinates: D = 6 + M per free frame 1..F−1, ordered [frame 1: δt(3), δθ(3), δc(M), frame 2: …].
An increment acts as t ← t + δt, R ← Exp(δθ) R (spatial, left), c ← c + δc. With
u_n = R_k (r_n + Φ_n c_k) the node's arm:

    J_n = [ I | −[u_n]^ | R_k Φ_n ]                                (3 × D, on frame k's columns)

so each node depends on one frame only and Jᵀ K J is block-tridiagonal over the frames. The
geometric term G = ∂(Jᵀ f)/∂q at fixed nodal forces f is block-diagonal: with the sums over the
frame's nodes,

    G_θθ = Σ (u fᵀ − (f·u) I),   G_θc = −Σ [f]^ R Φ = −R Σ [w]^ Φ (w = Rᵀ f),   G_cθ = G_θcᵀ,

and zero elsewhere (translations and amplitudes enter the positions linearly).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from softbot.errors import UserError
from softbot.models.reduced.rotations import exp_so3, log_so3

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

LAYER_DECIMALS = 6  # rest heights equal to this many decimals (mm) form one layer
MAX_LAYER_FRACTION = 0.2  # more layers than this fraction of the nodes: the mesh is not layered


@dataclass(frozen=True)
class SectionState:
    """Frame poses t (F, 3), R (F, 3, 3) and section amplitudes c (F, M); frame 0 stays at rest."""

    t: FloatArray
    R: FloatArray
    c: FloatArray

    def copy(self) -> SectionState:
        return SectionState(self.t.copy(), self.R.copy(), self.c.copy())


def layer_heights(nodes: FloatArray) -> FloatArray:
    """The rest heights (z ≥ 0) that carry nodes, ascending; a UserError if the mesh has no layers."""
    z = np.unique(np.round(nodes[:, 2], LAYER_DECIMALS))
    z = z[z >= 0]
    if len(z) < 2 or z[0] != 0.0 or len(z) > MAX_LAYER_FRACTION * len(nodes):
        raise UserError(
            "the deformable-section kinematics needs a layered mesh (nodes on a few rest heights, one at z = 0); "
            "use the rigid kinematics on this mesh"
        )
    return z


def _hat(v: FloatArray) -> FloatArray:
    """(n, 3) -> (n, 3, 3) skew matrices."""
    z = np.zeros(len(v))
    return np.stack(
        [np.stack([z, -v[:, 2], v[:, 1]], 1), np.stack([v[:, 2], z, -v[:, 0]], 1), np.stack([-v[:, 1], v[:, 0], z], 1)],
        axis=1,
    )


class SectionMapping:
    """x = A(q) of a layered mesh with section modes Φ (N, 3, M); see the module docstring."""

    def __init__(self, nodes: FloatArray, modes: FloatArray):
        self.nodes = np.asarray(nodes, dtype=np.float64)
        self.frame_z = layer_heights(self.nodes)
        self.modes = np.ascontiguousarray(modes, dtype=np.float64)
        self.n_nodes, self.n_modes = len(self.nodes), self.modes.shape[2]
        self.n_frames = len(self.frame_z)
        self.width = 6 + self.n_modes  # D: coordinates per free frame
        self.n_dofs = (self.n_frames - 1) * self.width
        z = np.round(self.nodes[:, 2], LAYER_DECIMALS)
        self.frame_of_node = np.where(z < 0, 0, np.searchsorted(self.frame_z, z)).astype(np.int64)
        self.offsets = self.nodes * np.array([1.0, 1.0, 0.0])
        self.moving = np.flatnonzero(self.frame_of_node > 0)  # nodes with columns
        # J's sparsity: node n's rows 3n..3n+2 × frame k's D columns
        k = self.frame_of_node[self.moving]
        cols = (k - 1)[:, None] * self.width + np.arange(self.width)[None, :]  # (n, D)
        rows = 3 * self.moving[:, None] + np.arange(3)[None, :]  # (n, 3)
        self._rows = np.broadcast_to(rows[:, :, None], (len(k), 3, self.width)).ravel()
        self._cols = np.broadcast_to(cols[:, None, :], (len(k), 3, self.width)).ravel()
        self._vec = cols.ravel()  # where each node's D values go in a generalised vector

    # --- states -------------------------------------------------------------------------------------
    def rest_state(self) -> SectionState:
        t = np.zeros((self.n_frames, 3))
        t[:, 2] = self.frame_z
        R = np.broadcast_to(np.eye(3), (self.n_frames, 3, 3)).copy()
        return SectionState(t, R, np.zeros((self.n_frames, self.n_modes)))

    def retract(self, state: SectionState, dq: FloatArray) -> SectionState:
        """q ⊕ δq: t ← t + δt, R ← Exp(δθ) R, c ← c + δc on the free frames."""
        d = np.asarray(dq, dtype=np.float64).reshape(self.n_frames - 1, self.width)
        t, R, c = state.t.copy(), state.R.copy(), state.c.copy()
        t[1:] += d[:, :3]
        R[1:] = exp_so3(d[:, 3:6]) @ state.R[1:]
        c[1:] += d[:, 6:]
        return SectionState(t, R, c)

    def increment(self, a: SectionState, b: SectionState) -> FloatArray:
        """δq with retract(a, δq) = b."""
        dth = log_so3(b.R[1:] @ np.swapaxes(a.R[1:], -1, -2))
        return np.concatenate([b.t[1:] - a.t[1:], dth, b.c[1:] - a.c[1:]], axis=1).ravel()

    # --- the mapping ---------------------------------------------------------------------------------
    def arms(self, state: SectionState) -> tuple[FloatArray, FloatArray]:
        """(u (N, 3), R_k Φ_n (N, 3, M)): each node's arm from its frame and its rotated modes."""
        k = self.frame_of_node
        local = self.offsets + np.einsum("nim,nm->ni", self.modes, state.c[k])
        Rn = state.R[k]
        return np.einsum("nij,nj->ni", Rn, local), np.einsum("nij,njm->nim", Rn, self.modes)

    def positions(self, state: SectionState, u: FloatArray | None = None) -> FloatArray:
        """x = A(q), (N, 3)."""
        if u is None:
            u, _ = self.arms(state)
        return state.t[self.frame_of_node] + u

    def node_blocks(self, u: FloatArray, RPhi: FloatArray) -> FloatArray:
        """J_n = [I | −[u]^ | R Φ_n] of the moving nodes, (n, 3, D)."""
        m = self.moving
        blocks = np.empty((len(m), 3, self.width))
        blocks[:, :, :3] = np.eye(3)
        blocks[:, :, 3:6] = -_hat(u[m])
        blocks[:, :, 6:] = RPhi[m]
        return blocks

    def jacobian(self, u: FloatArray, RPhi: FloatArray) -> sp.csr_matrix:
        """J (3N × n_q), CSR."""
        vals = self.node_blocks(u, RPhi).ravel()
        return sp.csr_matrix((vals, (self._rows, self._cols)), shape=(3 * self.n_nodes, self.n_dofs))

    def generalized(self, u: FloatArray, RPhi: FloatArray, f: FloatArray) -> FloatArray:
        """Jᵀ f (n_q,) for nodal vectors f (N, 3) (or (N, 3, m) columns: (n_q, m))."""
        m = self.moving
        cols = f[m]
        if cols.ndim == 2:
            cols = cols[:, :, None]
        per = np.concatenate(
            [cols, np.cross(u[m][:, :, None], cols, axis=1), np.einsum("nim,nij->nmj", RPhi[m], cols)], axis=1
        )  # (n, D, m)
        out = np.zeros((self.n_dofs, per.shape[2]))
        np.add.at(out, self._vec, per.reshape(-1, per.shape[2]))
        return out[:, 0] if f.ndim == 2 else out

    def geometric(self, state: SectionState, u: FloatArray, f: FloatArray) -> FloatArray:
        """G = ∂(J(q)ᵀ f)/∂q at fixed f (N, 3): block-diagonal over the frames, (n_q, n_q)."""
        m = self.moving
        k = self.frame_of_node[m] - 1
        nf = self.n_frames - 1
        uf = u[m][:, :, None] * f[m][:, None, :]  # u fᵀ (n, 3, 3)
        uf -= np.einsum("ni,ni->n", u[m], f[m])[:, None, None] * np.eye(3)
        G_rr = np.zeros((nf, 3, 3))
        np.add.at(G_rr, k, uf)
        w = np.einsum("nji,nj->ni", state.R[self.frame_of_node[m]], f[m])  # Rᵀ f
        wPhi = np.cross(w[:, :, None], self.modes[m], axis=1)  # [w]^ Φ (n, 3, M)
        S = np.zeros((nf, 3, self.n_modes))
        np.add.at(S, k, wPhi)
        G_tc = -np.einsum("kij,kjm->kim", state.R[1:], S)
        D = self.width
        blocks = np.zeros((nf, D, D))
        blocks[:, 3:6, 3:6] = G_rr
        blocks[:, 3:6, 6:] = G_tc
        blocks[:, 6:, 3:6] = np.swapaxes(G_tc, 1, 2)
        G = np.zeros((self.n_dofs, self.n_dofs))
        for i in range(nf):
            G[i * D : (i + 1) * D, i * D : (i + 1) * D] = blocks[i]
        return G
