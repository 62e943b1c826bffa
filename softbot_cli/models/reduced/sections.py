"""Beam mapping with deformable cross-sections (docs/design.md §7): x = A(q), J = ∂A/∂q, G.

A frame sits at every layer of a layered mesh (every rest height that carries nodes, z ≥ 0);
frame 0 is the clamp and never moves. Every node n rides on the frame k = k_n of its layer (nodes
below the clamp on frame 0) and sits at

    x_n = t_k + R_k (r_n + Φ_n c_k),    r_n = X_n − (0, 0, z_k),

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
import scipy.linalg as sla
import scipy.sparse as sp
from numba import njit, prange
from numpy.typing import NDArray

from softbot_cli.errors import UserError
from softbot_cli.models.reduced.rotations import exp_so3, log_so3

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
        self.offsets = self.nodes.copy()  # r_n: from the frame's rest origin (0, 0, z_k)
        self.offsets[:, 2] -= self.frame_z[self.frame_of_node]
        # the moving nodes (frames 1…) sorted by frame: frame k's are frame_nodes[frame_ptr[k]:frame_ptr[k + 1]]
        self.frame_nodes = np.argsort(self.frame_of_node, kind="stable").astype(np.int64)
        self.frame_ptr = np.searchsorted(self.frame_of_node[self.frame_nodes], np.arange(self.n_frames + 1)).astype(
            np.int64
        )
        self.moving = self.frame_nodes[self.frame_ptr[1] :]
        # J's sparsity: node n's rows 3n..3n+2 × frame k's D columns
        k = self.frame_of_node[self.moving]
        cols = (k - 1)[:, None] * self.width + np.arange(self.width)[None, :]  # (n, D)
        rows = 3 * self.moving[:, None] + np.arange(3)[None, :]  # (n, 3)
        self._rows = np.broadcast_to(rows[:, :, None], (len(k), 3, self.width)).ravel()
        self._cols = np.broadcast_to(cols[:, None, :], (len(k), 3, self.width)).ravel()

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
        u = np.empty((self.n_nodes, 3))
        RPhi = np.empty((self.n_nodes, 3, self.n_modes))
        arms_kernel(
            self.frame_of_node,
            self.offsets,
            self.modes,
            np.ascontiguousarray(state.R),
            np.ascontiguousarray(state.c),
            u,
            RPhi,
        )
        return u, RPhi

    def positions(self, state: SectionState, u: FloatArray | None = None) -> FloatArray:
        """x = A(q), (N, 3)."""
        if u is None:
            u, _ = self.arms(state)
        return state.t[self.frame_of_node] + u

    def node_blocks(self, u: FloatArray, RPhi: FloatArray) -> FloatArray:
        """J_n = [I | −[u]^ | R Φ_n], (N, 3, D); zero on the clamp's frame 0."""
        blocks = np.zeros((self.n_nodes, 3, self.width))
        m = self.moving
        blocks[m, :, :3] = np.eye(3)
        blocks[m, :, 3:6] = -_hat(u[m])
        blocks[m, :, 6:] = RPhi[m]
        return blocks

    def jacobian(self, u: FloatArray, RPhi: FloatArray) -> sp.csr_matrix:
        """J (3N × n_q), CSR: the reference of the compiled products (tests)."""
        vals = self.node_blocks(u, RPhi)[self.moving].ravel()
        return sp.csr_matrix((vals, (self._rows, self._cols)), shape=(3 * self.n_nodes, self.n_dofs))

    def generalized(self, u: FloatArray, RPhi: FloatArray, f: FloatArray) -> FloatArray:
        """Jᵀ f (n_q,) for nodal vectors f (N, 3) (or (N, 3, m) columns: (n_q, m))."""
        cols = f if f.ndim == 3 else f[:, :, None]
        out = np.zeros((self.n_dofs, cols.shape[2]))
        generalized_kernel(self.frame_ptr, self.frame_nodes, u, RPhi, np.ascontiguousarray(cols, dtype=np.float64), out)
        return out[:, 0] if f.ndim == 2 else out

    def geometric(self, state: SectionState, u: FloatArray, f: FloatArray) -> FloatArray:
        """G = ∂(J(q)ᵀ f)/∂q at fixed f (N, 3): block-diagonal over the frames, (n_q, n_q)."""
        G = np.zeros((self.n_dofs, self.n_dofs))
        geometric_kernel(self.frame_ptr, self.frame_nodes, np.ascontiguousarray(state.R), u, self.modes, f, G)
        return G


@njit(cache=True, parallel=True)
def project_csr(
    indptr, indices, data, row_of_node, node_of_col, comp_of_col, frame_of_node, frame_ptr, frame_nodes, L, T
):
    """T += Jᵀ K J for K in CSR over the free dofs and J's node blocks L (N, 3, D) (zero on frame 0),
    frame by frame (each frame writes its own rows of T: no races). Per node a of frame k:
    Y_s = Σ_b K_ab L_b over the neighbours b on frame k − 1 + s, then T_(k, k−1+s) += L_aᵀ Y_s.
    Returns the number of couplings beyond the neighbouring frames (the layering assumption)."""
    D = L.shape[2]
    nf = frame_ptr.shape[0] - 2  # free frames 1..nf
    bad = np.zeros(nf, dtype=np.int64)
    for k in prange(1, nf + 1):
        Y = np.zeros((3, 3, D))
        for idx in range(frame_ptr[k], frame_ptr[k + 1]):
            a = frame_nodes[idx]
            Y[:] = 0.0
            for al in range(3):
                i = row_of_node[a, al]
                for nz in range(indptr[i], indptr[i + 1]):
                    j = indices[nz]
                    b = node_of_col[j]
                    fb = frame_of_node[b]
                    if fb == 0:
                        continue
                    s = fb - k + 1
                    if s < 0 or s > 2:
                        bad[k - 1] += 1
                        continue
                    v = data[nz]
                    be = comp_of_col[j]
                    for q in range(D):
                        Y[s, al, q] += v * L[b, be, q]
            r0 = (k - 1) * D
            for s in range(3):
                f = k - 1 + s
                if f < 1 or f > nf:
                    continue
                c0 = (f - 1) * D
                for p in range(D):
                    l0, l1, l2 = L[a, 0, p], L[a, 1, p], L[a, 2, p]
                    for q in range(D):
                        T[r0 + p, c0 + q] += l0 * Y[s, 0, q] + l1 * Y[s, 1, q] + l2 * Y[s, 2, q]
    return bad.sum()


@njit(cache=True, parallel=True)
def arms_kernel(frame_of_node, offsets, modes, R, c, u, RPhi):
    """u_n = R_k (r_n + Φ_n c_k), RPhi_n = R_k Φ_n for every node (in place)."""
    M = modes.shape[2]
    for n in prange(offsets.shape[0]):
        k = frame_of_node[n]
        loc = np.empty(3)
        for i in range(3):
            v = offsets[n, i]
            for m in range(M):
                v += modes[n, i, m] * c[k, m]
            loc[i] = v
        for i in range(3):
            u[n, i] = R[k, i, 0] * loc[0] + R[k, i, 1] * loc[1] + R[k, i, 2] * loc[2]
            for m in range(M):
                RPhi[n, i, m] = R[k, i, 0] * modes[n, 0, m] + R[k, i, 1] * modes[n, 1, m] + R[k, i, 2] * modes[n, 2, m]


@njit(cache=True, parallel=True)
def generalized_kernel(frame_ptr, frame_nodes, u, RPhi, f, out):
    """out[(k−1)D : kD, j] = Σ_{n on frame k} J_nᵀ f_n[:, j] = (Σ f, Σ u × f, Σ (RΦ)ᵀ f) per free frame;
    f (N, 3, m), out (n_q, m) zeroed."""
    M = RPhi.shape[2]
    D = 6 + M
    nf = frame_ptr.shape[0] - 2
    for k in prange(1, nf + 1):
        r0 = (k - 1) * D
        for idx in range(frame_ptr[k], frame_ptr[k + 1]):
            n = frame_nodes[idx]
            for j in range(f.shape[2]):
                f0, f1, f2 = f[n, 0, j], f[n, 1, j], f[n, 2, j]
                out[r0, j] += f0
                out[r0 + 1, j] += f1
                out[r0 + 2, j] += f2
                out[r0 + 3, j] += u[n, 1] * f2 - u[n, 2] * f1
                out[r0 + 4, j] += u[n, 2] * f0 - u[n, 0] * f2
                out[r0 + 5, j] += u[n, 0] * f1 - u[n, 1] * f0
                for m in range(M):
                    out[r0 + 6 + m, j] += RPhi[n, 0, m] * f0 + RPhi[n, 1, m] * f1 + RPhi[n, 2, m] * f2


@njit(cache=True)
def band_lu(A, bw):
    """In-place LU without pivoting of a matrix whose entries vanish beyond `bw` off the diagonal
    (Jᵀ K J − G over neighbouring frames: bw = 2D − 1); n·bw² work instead of n³. Returns the
    smallest |pivot| relative to the largest diagonal entry (tiny: use a pivoting solver)."""
    n = A.shape[0]
    scale = 0.0
    for i in range(n):
        scale = max(scale, abs(A[i, i]))
    smallest = np.inf
    for k in range(n):
        piv = A[k, k]
        smallest = min(smallest, abs(piv) / scale)
        if piv == 0.0:
            return 0.0
        last = min(n, k + bw + 1)
        for i in range(k + 1, last):
            f = A[i, k] / piv
            A[i, k] = f
            if f != 0.0:
                for j in range(k + 1, last):
                    A[i, j] -= f * A[k, j]
    return smallest


@njit(cache=True)
def band_solve(LU, bw, B):
    """Solve A X = B from band_lu's factors; B (n, m), returns X (n, m)."""
    n = LU.shape[0]
    X = B.copy()
    for c in range(X.shape[1]):
        for i in range(n):
            s = X[i, c]
            for j in range(max(0, i - bw), i):
                s -= LU[i, j] * X[j, c]
            X[i, c] = s
        for i in range(n - 1, -1, -1):
            s = X[i, c]
            for j in range(i + 1, min(n, i + bw + 1)):
                s -= LU[i, j] * X[j, c]
            X[i, c] = s / LU[i, i]
    return X


MIN_RELATIVE_PIVOT = 1e-10  # below it the band LU without pivoting is not trusted (LAPACK's instead)


def banded_solve(T: FloatArray, bw: int, lu: tuple | None, b: FloatArray) -> tuple[FloatArray, tuple]:
    """(T⁻¹ b, the factors): T's band LU (n·bw² work) made if `lu` is None, LAPACK's pivoting LU if
    a pivot is tiny; pass the factors back in for the next solve with the same T."""
    if lu is None:
        LU = T.copy()
        ok = band_lu(LU, bw) > MIN_RELATIVE_PIVOT
        lu = ("band", LU) if ok else ("dense", sla.lu_factor(T, check_finite=False))
    B = np.ascontiguousarray(b, dtype=np.float64).reshape(len(b), -1)
    kind, factors = lu
    X = band_solve(factors, bw, B) if kind == "band" else sla.lu_solve(factors, B, check_finite=False)
    return X, lu


@njit(cache=True, parallel=True)
def geometric_kernel(frame_ptr, frame_nodes, R, u, modes, f, out):
    """out += G, the block-diagonal geometric term (module docstring) of forces f (N, 3)."""
    M = modes.shape[2]
    D = 6 + M
    nf = frame_ptr.shape[0] - 2
    for k in prange(1, nf + 1):
        r0 = (k - 1) * D
        Grr = np.zeros((3, 3))
        S = np.zeros((3, M))
        for idx in range(frame_ptr[k], frame_ptr[k + 1]):
            n = frame_nodes[idx]
            fu = u[n, 0] * f[n, 0] + u[n, 1] * f[n, 1] + u[n, 2] * f[n, 2]
            for i in range(3):
                for j in range(3):
                    Grr[i, j] += u[n, i] * f[n, j]
                Grr[i, i] -= fu
            w0 = R[k, 0, 0] * f[n, 0] + R[k, 1, 0] * f[n, 1] + R[k, 2, 0] * f[n, 2]  # w = Rᵀ f
            w1 = R[k, 0, 1] * f[n, 0] + R[k, 1, 1] * f[n, 1] + R[k, 2, 1] * f[n, 2]
            w2 = R[k, 0, 2] * f[n, 0] + R[k, 1, 2] * f[n, 1] + R[k, 2, 2] * f[n, 2]
            for m in range(M):  # S += w × Φ_n[:, m]
                p0, p1, p2 = modes[n, 0, m], modes[n, 1, m], modes[n, 2, m]
                S[0, m] += w1 * p2 - w2 * p1
                S[1, m] += w2 * p0 - w0 * p2
                S[2, m] += w0 * p1 - w1 * p0
        for i in range(3):
            for j in range(3):
                out[r0 + 3 + i, r0 + 3 + j] += Grr[i, j]
            for m in range(M):  # G_θc = −R S, G_cθ = its transpose
                v = -(R[k, i, 0] * S[0, m] + R[k, i, 1] * S[1, m] + R[k, i, 2] * S[2, m])
                out[r0 + 3 + i, r0 + 6 + m] += v
                out[r0 + 6 + m, r0 + 3 + i] += v
