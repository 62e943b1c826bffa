"""Beam mapping of the reduced model (paper §III-A, eqs. 1–10; docs/design.md §7): x = A(q), J = ∂A/∂q.

A beam of F rigid frames (t_k, R_k) along the robot axis; frame 0 is the clamp and never moves.
Every material point n is tied to the barycentric frame between frames k = k_n and k + 1 at its
rest parameter s = s_n (paper eqs. 2–5, rigid cross-sections):

    R_b = slerp(R_k, R_{k+1}, s) = R_k Exp(s φ_k),   φ_k = Log(R_kᵀ R_{k+1}),  θ_k = |φ_k|
    p_n = (1 − s) t_k + s t_{k+1} + R_b r_n,          r_n = X_n − (0, 0, z_b),
    z_b = (1 − s) z_k + s z_{k+1}   (rest rotations are I, so r_n is the rest offset in R_b).

Assignment from the rest height z of a point: z_k ≤ z < z_{k+1}, s = (z − z_k)/(z_{k+1} − z_k);
points below frame 0 (inside the clamp) take k = 0, s = 0 (rigid with the fixed frame); points at
(or above) the last frame take the last segment with s = 1 (rigid with the tip frame).

Degrees of freedom: 6 per free frame 1..F−1, ordered [frame 1: δt(3), δθ(3), frame 2: …],
n_dofs = 6(F − 1). An increment acts as t_k ← t_k + δt_k, R_k ← Exp(δθ_k) R_k (spatial, left).

Jacobian (a, b: the spatial rotation increments of frames k, k+1). From
Log(Exp(−R_kᵀa) Exp(φ) Exp(R_{k+1}ᵀb)) ≈ φ − J_l(φ)⁻¹R_kᵀ a + J_r(φ)⁻¹R_{k+1}ᵀ b and
J_l(φ)⁻¹ R_kᵀ = J_r(φ)⁻¹ Exp(φ)ᵀ R_kᵀ = J_r(φ)⁻¹ R_{k+1}ᵀ:
    δφ = J_r(φ)⁻¹ R_{k+1}ᵀ (b − a)
    ω_b = a + s R_b J_r(sφ) δφ = (I − B) a + B b,
    B = s R_b J_r(sφ) J_r(φ)⁻¹ R_{k+1}ᵀ = s R_k J_l(sφ) J_r(φ)⁻¹ R_{k+1}ᵀ,
    δp_n = (1 − s) δt_k + s δt_{k+1} − [u_n]^ ω_b,   u_n = R_b r_n.
So each point has one dense 3×12 block [ (1−s) I | −[u]^(I − B) | s I | −[u]^ B ] over the dofs
(t_k, θ_k, t_{k+1}, θ_{k+1}); columns of frame 0 are dropped. As J_l(sφ) = I + sα(sθ)Φ + s²β(sθ)Φ²,
B = s P0 + s² α P1 + s³ β P2 with per-segment matrices P_i = R_k Φ^i J_r(φ)⁻¹ R_{k+1}ᵀ.

Array layout of the per-point kernels: component axes first, point axis last ((3, N), (3, 3, N)),
so every numpy loop runs over N contiguous values (the (N, 3) layout runs inner loops of length 3
and is ~5× slower). Public methods take and return the usual (N, 3) / (N, 3, 12) layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from softbot_cli.errors import UserError
from softbot_cli.models.reduced.rotations import (
    coef_alpha,
    coef_beta,
    coef_dalpha_over_theta,
    coef_dbeta_over_theta,
    exp_so3,
    hat,
    left_jacobian_inv,
    log_so3,
    norm,
    right_jacobian_inv,
    sinc,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class BeamState:
    """Frame poses: t (F, 3) positions (mm), R (F, 3, 3) rotations (frame → experiment frame)."""

    t: FloatArray
    R: FloatArray

    @property
    def n_frames(self) -> int:
        return int(self.t.shape[0])

    def copy(self) -> BeamState:
        return BeamState(self.t.copy(), self.R.copy())


# --- point-last kernels: vectors (3, N), matrices (3, 3, N) or (3, m, N) ---------------------------


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a × b over the first axis; b may carry extra axes after it ((3, m, N): every column)."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _hat(v: FloatArray) -> FloatArray:
    """(3, N) -> (3, 3, N) skew matrices."""
    z = np.zeros_like(v[0])
    return np.stack([np.stack([z, -v[2], v[1]]), np.stack([v[2], z, -v[0]]), np.stack([-v[1], v[0], z])])


def _matvec(A: FloatArray, v: FloatArray) -> FloatArray:
    """A v: (3, 3, N) × (3, N) -> (3, N)."""
    return A[:, 0] * v[0] + A[:, 1] * v[1] + A[:, 2] * v[2]


def _matmul(A: FloatArray, C: FloatArray) -> FloatArray:
    """A C: (3, 3, N) × (3, m, N) -> (3, m, N)."""
    return A[:, 0, None] * C[0] + A[:, 1, None] * C[1] + A[:, 2, None] * C[2]


def _outer(a: FloatArray, b: FloatArray) -> FloatArray:
    """a bᵀ: (3, N), (3, N) -> (3, 3, N)."""
    return a[:, None] * b[None, :]


def _eye(n: int) -> FloatArray:
    return np.broadcast_to(np.eye(3)[:, :, None], (3, 3, n))


def _take(A: FloatArray, k: IntArray) -> FloatArray:
    """Per-segment/frame array with the segment axis LAST, gathered at the points' indices."""
    return np.take(A, k, axis=-1)


def _poly_apply(psi: FloatArray, c1: FloatArray, c2: FloatArray, v: FloatArray) -> FloatArray:
    """(I + c1 Ψ + c2 Ψ²) v with Ψ = hat(ψ); v (3, N) or (3, m, N)."""
    x = _cross(psi, v)
    return v + c1 * x + c2 * _cross(psi, x)


def _jacobian_derivative(
    phi: FloatArray, v: FloatArray, c1: FloatArray, dc1: FloatArray, c2: FloatArray, dc2: FloatArray
) -> FloatArray:
    """∂(J(φ) v)/∂φ (3, 3, N) for J = I + c1(θ) Φ + c2(θ) Φ², v fixed; dc = c'(θ)/θ.

    With u = φ × v, w = φ × u = φ(φ·v) − θ² v:
        ∂(J v)/∂φ = −c1 [v]^ + (c1'/θ) u φᵀ + c2 ((φ·v) I + φ vᵀ − 2 v φᵀ) + (c2'/θ) w φᵀ.
    """
    u = _cross(phi, v)
    w = _cross(phi, u)
    phiv = phi[0] * v[0] + phi[1] * v[1] + phi[2] * v[2]
    out = -c1 * _hat(v) + dc1 * _outer(u, phi) + dc2 * _outer(w, phi)
    out += c2 * (_outer(phi, v) - 2.0 * _outer(v, phi))
    idx = np.arange(3)
    out[idx, idx] += c2 * phiv
    return out


# --- per-segment quantities (few frames: the usual leading-batch layout) --------------------------


def segment_parameters(z: FloatArray, frame_z: FloatArray) -> tuple[IntArray, FloatArray]:
    """(k_n, s_n) of rest heights z: z_k ≤ z < z_{k+1}, s = (z − z_k)/(z_{k+1} − z_k) ∈ [0, 1];
    below frame 0: k = 0, s = 0; at or above the last frame: last segment, s = 1."""
    n_seg = frame_z.shape[0] - 1
    k = np.clip(np.searchsorted(frame_z, z, side="right") - 1, 0, n_seg - 1).astype(np.int64)
    s = np.clip((z - frame_z[k]) / (frame_z[k + 1] - frame_z[k]), 0.0, 1.0)
    return k, s


def segment_angles(R: FloatArray) -> FloatArray:
    """φ_k = Log(R_kᵀ R_{k+1}), (F − 1, 3)."""
    return log_so3(np.swapaxes(R[:-1], -1, -2) @ R[1:])


@dataclass(frozen=True)
class _Segments:
    """Per-segment data of a state, every array with the segment (or frame) axis last."""

    t: FloatArray  # (3, F) frame positions
    R: FloatArray  # (3, 3, F) frame rotations
    phi: FloatArray  # (3, F−1) φ_k
    theta: FloatArray  # (F−1,) θ_k
    P: FloatArray  # (3, 3, 3, F−1): P_i = R_k Φ^i J_r(φ)⁻¹ R_{k+1}ᵀ, i = 0, 1, 2
    M: FloatArray  # (3, 3, F−1): J_r(φ)⁻¹ R_{k+1}ᵀ


def _segments(state: BeamState) -> _Segments:
    phi = segment_angles(state.R)
    Rk, Rk1 = state.R[:-1], state.R[1:]
    M = right_jacobian_inv(phi) @ np.swapaxes(Rk1, -1, -2)
    Phi = hat(phi)
    P = np.stack([Rk @ M, Rk @ Phi @ M, Rk @ Phi @ Phi @ M])
    return _Segments(
        t=np.ascontiguousarray(state.t.T),
        R=np.ascontiguousarray(state.R.transpose(1, 2, 0)),
        phi=np.ascontiguousarray(phi.T),
        theta=norm(phi),
        P=np.ascontiguousarray(P.transpose(0, 2, 3, 1)),
        M=np.ascontiguousarray(M.transpose(1, 2, 0)),
    )


@dataclass(frozen=True)
class _PointFrames:
    """Barycentric frames of the points (point axis last)."""

    t_b: FloatArray  # (3, N) (1 − s) t_k + s t_{k+1}
    u: FloatArray  # (3, N) arm R_b r
    psi: FloatArray  # (3, N) s φ_k
    theta: FloatArray  # (N,) s θ_k
    alpha: FloatArray  # (N,) α(sθ)
    beta: FloatArray  # (N,) β(sθ)


def _point_frames(seg: _Segments, k: IntArray, s: FloatArray, r: FloatArray) -> _PointFrames:
    """t_b and u = R_k Exp(sφ) r with Exp(ψ) r = r + sinc(θ) ψ×r + α(θ) ψ×(ψ×r)."""
    t_b = (1.0 - s) * _take(seg.t, k) + s * _take(seg.t, k + 1)
    psi = s * _take(seg.phi, k)
    theta = s * _take(seg.theta, k)
    alpha = coef_alpha(theta)
    c = _cross(psi, r)
    w = r + sinc(theta) * c + alpha * _cross(psi, c)
    u = _matvec(_take(seg.R, k), w)
    return _PointFrames(t_b, u, psi, theta, alpha, coef_beta(theta))


def _velocity_map(seg: _Segments, k: IntArray, s: FloatArray, pf: _PointFrames) -> FloatArray:
    """B (3, 3, N) with ω_b = (I − B) a + B b:  B = s P0 + s² α(sθ) P1 + s³ β(sθ) P2."""
    Pk = _take(seg.P, k)
    s2 = s * s
    return s * Pk[0] + (s2 * pf.alpha) * Pk[1] + (s2 * s * pf.beta) * Pk[2]


def _rotation_columns(seg: _Segments, k: IntArray, s: FloatArray, r: FloatArray) -> FloatArray:
    """Rotational columns (3, 6, N) of the point blocks: [ −[u]^ (I − B) | −[u]^ B ]."""
    pf = _point_frames(seg, k, s, r)
    uB = _cross(pf.u, _velocity_map(seg, k, s, pf))
    return np.concatenate([uB - _hat(pf.u), -uB], axis=1)


def _geometric_blocks(seg: _Segments, k: IntArray, s: FloatArray, r: FloatArray, f: FloatArray) -> FloatArray:
    """(6, 6, N): derivative of the rotational generalised forces (τ_a, τ_b) of frames k, k+1 w.r.t.
    their rotation increments (a, b), at fixed point forces f (3, N).

    With u = R_b r, m = u × f:  τ_b = Bᵀ m = s R_{k+1} J_l(φ)⁻¹ J_r(sφ) R_kᵀ m,  τ_a = m − τ_b
    (using J_r(φ)⁻ᵀ = J_l(φ)⁻¹, J_l(sφ)ᵀ = J_r(sφ); the translational forces (1−s) f, s f do not
    depend on q). Chain rule with δφ = M (b − a), M = J_r(φ)⁻¹ R_{k+1}ᵀ:
        dm = [f]^[u]^ ω_b,                      ω_b = (I − B) a + B b
        v = R_kᵀ m:        dv = R_kᵀ [m]^ a + R_kᵀ dm
        z = J_r(sφ) v:     dz = D_r(sφ, v) s δφ + J_r(sφ) dv
        y = J_l(φ)⁻¹ z:    dy = J_l(φ)⁻¹ (dz − D_l(φ, y) δφ)      (d(J⁻¹) = −J⁻¹ dJ J⁻¹)
        τ_b = s R_{k+1} y: dτ_b = −[τ_b]^ b + s R_{k+1} dy
    where D(φ, v) = ∂(J(φ) v)/∂φ (see _jacobian_derivative), J_r = I − αΦ + βΦ², J_l = I + αΦ + βΦ².
    """
    pf = _point_frames(seg, k, s, r)
    B = _velocity_map(seg, k, s, pf)
    d_omega = np.concatenate([_eye(k.shape[0]) - B, B], axis=1)  # ∂ω_b/∂(a, b), (3, 6, N)
    m = _cross(pf.u, f)
    dm = _cross(f, _cross(pf.u, d_omega))
    return _geometric_tail(seg, k, s, pf, B, m, dm)


def _geometric_blocks_grouped(seg: _Segments, k: IntArray, s: FloatArray, M: FloatArray) -> FloatArray:
    """_geometric_blocks for rigid groups of points sharing (k, s): with M_γ = Σ_{n∈γ} u_n f_nᵀ
    (3, 3, G) the group's moment is m = Σ u × f = vee(Mᵀ − M) and Σ [f]^[u]^ = M − tr(M) I, which
    is all the point sums need (dm = Σ [f]^[u]^ ω_b)."""
    pf = _point_frames(seg, k, s, np.zeros((3, k.shape[0])))
    B = _velocity_map(seg, k, s, pf)
    d_omega = np.concatenate([_eye(k.shape[0]) - B, B], axis=1)
    m = np.stack([M[1, 2] - M[2, 1], M[2, 0] - M[0, 2], M[0, 1] - M[1, 0]])
    FU = M.copy()
    tr = M[0, 0] + M[1, 1] + M[2, 2]
    idx = np.arange(3)
    FU[idx, idx] -= tr
    return _geometric_tail(seg, k, s, pf, B, m, _matmul(FU, d_omega))


def _geometric_tail(
    seg: _Segments, k: IntArray, s: FloatArray, pf: _PointFrames, B: FloatArray, m: FloatArray, dm: FloatArray
) -> FloatArray:
    """The chain rule of _geometric_blocks from the moment m (3, N) and its derivative dm (3, 6, N)
    at fixed forces on."""
    Mk = _take(seg.M, k)
    phi_k = _take(seg.phi, k)
    theta_k = _take(seg.theta, k)
    Rk, Rk1 = _take(seg.R, k), _take(seg.R, k + 1)
    RkT = Rk.transpose(1, 0, 2)
    # J_l(φ)⁻¹ = I − ½Φ + γΦ², per segment
    Jl_inv = np.ascontiguousarray(left_jacobian_inv(seg.phi.T).transpose(1, 2, 0))
    Jl_inv_k = _take(Jl_inv, k)

    d_phi = np.concatenate([-Mk, Mk], axis=1)  # ∂φ/∂(a, b)
    v = _matvec(RkT, m)
    dm_a = dm.copy()
    dm_a[:, 0:3] += _hat(m)
    dv = _matmul(RkT, dm_a)  # R_kᵀ (dm + [m]^ a)
    alpha, beta = pf.alpha, pf.beta
    da, db = coef_dalpha_over_theta(pf.theta), coef_dbeta_over_theta(pf.theta)
    z = _poly_apply(pf.psi, -alpha, beta, v)
    D_r = _jacobian_derivative(pf.psi, v, -alpha, -da, beta, db)
    dz = s * _matmul(D_r, d_phi) + _poly_apply(pf.psi, -alpha, beta, dv)
    y = _matvec(Jl_inv_k, z)
    D_l = _jacobian_derivative(
        phi_k,
        y,
        coef_alpha(theta_k),
        coef_dalpha_over_theta(theta_k),
        coef_beta(theta_k),
        coef_dbeta_over_theta(theta_k),
    )
    dy = _matmul(Jl_inv_k, dz - _matmul(D_l, d_phi))
    tau_b = s * _matvec(Rk1, y)
    dtau_b = s * _matmul(Rk1, dy)
    dtau_b[:, 3:6] -= _hat(tau_b)
    return np.concatenate([dm - dtau_b, dtau_b], axis=0)


# --- the mapping --------------------------------------------------------------------------------


class BeamMapping:
    """x = A(q) for a fixed set of material points; frame 0 fixed (clamp).

    Attributes: rest_nodes X (N, 3), frame_z (F,), frame_of_node k_n (N,), s_of_node s_n (N,),
    offsets r_n (N, 3), n_nodes, n_frames, n_dofs = 6(F − 1), columns (N, 12): global dof index of
    each block column (−1 for the dropped columns of frame 0).
    """

    def __init__(self, rest_nodes: ArrayLike, frame_z: ArrayLike) -> None:
        X = np.asarray(rest_nodes, dtype=np.float64)
        zf = np.asarray(frame_z, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != 3 or not np.all(np.isfinite(X)):
            raise UserError(f"rest nodes must be a finite (N, 3) array, got shape {X.shape}")
        if zf.ndim != 1 or zf.shape[0] < 2 or not np.all(np.diff(zf) > 0):
            raise UserError("frame_z must hold at least two strictly increasing heights")
        self.rest_nodes = X
        self.frame_z = zf
        self.n_nodes = int(X.shape[0])
        self.n_frames = int(zf.shape[0])
        self.n_dofs = 6 * (self.n_frames - 1)
        k, s = segment_parameters(X[:, 2], zf)
        self.frame_of_node = k
        self.s_of_node = s
        z_b = (1.0 - s) * zf[k] + s * zf[k + 1]
        self.offsets = X - z_b[:, None] * np.array([0.0, 0.0, 1.0])
        self._offsets_t = np.ascontiguousarray(self.offsets.T)

        # global dof of each of the 12 block columns: frame j owns 6(j − 1) … 6(j − 1) + 5
        local = np.arange(6)
        cols = np.concatenate([6 * (k[:, None] - 1) + local, 6 * k[:, None] + local], axis=1)
        cols[k == 0, :6] = -1
        self.columns: IntArray = cols.astype(np.int64)
        self._build_pattern()

        # per-segment sums over points, and the rotational dofs of each segment's two frames
        n_seg = self.n_frames - 1
        self._segment_sum = sp.csr_matrix(
            (np.ones(self.n_nodes), (k, np.arange(self.n_nodes))), shape=(n_seg, self.n_nodes)
        )
        seg = np.arange(n_seg)[:, None]
        rot = np.concatenate([6 * (seg - 1) + 3 + np.arange(3), 6 * seg + 3 + np.arange(3)], axis=1)
        rot[0, :3] = -1
        self._segment_rot_dofs: IntArray = rot.astype(np.int64)

    def _build_pattern(self) -> None:
        """Fixed CSR pattern of J: row 3n + i holds node n's kept block columns (ascending: frame k's
        six, then frame k+1's; only frame 1's six next to frame 0). The translational entries are
        constant ((1 − s), s); the rotational entries are gathered from the (3, 6, N) kernel output."""
        N = self.n_nodes
        kept = self.columns >= 0
        row_len = np.repeat(kept.sum(axis=1), 3)
        if 3 * 12 * N >= np.iinfo(np.int32).max:
            raise UserError(f"too many points for the Jacobian pattern: {N}")
        self._indptr = np.concatenate([[0], np.cumsum(row_len)]).astype(np.int32)
        kept3 = np.broadcast_to(kept[:, None, :], (N, 3, 12))
        self._indices = np.broadcast_to(self.columns[:, None, :], (N, 3, 12))[kept3].astype(np.int32)
        node, row, col = np.nonzero(kept3)  # C order = CSR data order
        is_rot = (col % 6) >= 3
        self._rot_slots = np.flatnonzero(is_rot)
        rot_col = (col // 6) * 3 + col % 6 - 3  # 0..5 in the (3, 6, N) rotational columns
        self._rot_gather = ((row * 6 + rot_col) * N + node)[is_rot]
        trans = np.where(col[~is_rot] // 6 == 0, 1.0 - self.s_of_node[node[~is_rot]], self.s_of_node[node[~is_rot]])
        self._data_template = np.zeros(node.shape[0])
        self._data_template[~is_rot] = np.where(col[~is_rot] % 6 == row[~is_rot], trans, 0.0)

    # --- states ---------------------------------------------------------------------------------
    def rest_state(self) -> BeamState:
        """t_k = (0, 0, z_k), R_k = I."""
        t = np.zeros((self.n_frames, 3))
        t[:, 2] = self.frame_z
        return BeamState(t, np.broadcast_to(np.eye(3), (self.n_frames, 3, 3)).copy())

    def retract(self, state: BeamState, dq: ArrayLike) -> BeamState:
        """q ⊕ δq: t_k ← t_k + δt_k, R_k ← Exp(δθ_k) R_k for the free frames 1..F−1."""
        d = np.asarray(dq, dtype=np.float64).reshape(self.n_frames - 1, 6)
        t = state.t.copy()
        R = state.R.copy()
        t[1:] += d[:, :3]
        R[1:] = exp_so3(d[:, 3:]) @ state.R[1:]
        return BeamState(t, R)

    def point_mapping(self, points_rest: ArrayLike) -> BeamMapping:
        """The same beam mapping for other material points (e.g. the tip point on the axis)."""
        return BeamMapping(points_rest, self.frame_z)

    # --- mapping and Jacobian -------------------------------------------------------------------
    def positions(self, state: BeamState) -> FloatArray:
        """x = A(q): p_n = (1 − s) t_k + s t_{k+1} + R_k Exp(s φ_k) r_n, (N, 3)."""
        pf = _point_frames(_segments(state), self.frame_of_node, self.s_of_node, self._offsets_t)
        return (pf.t_b + pf.u).T.copy()

    def node_blocks(self, state: BeamState) -> tuple[FloatArray, IntArray]:
        """Dense per-node blocks (N, 3, 12) of ∂p_n/∂(δt_k, δθ_k, δt_{k+1}, δθ_{k+1}) and the global
        dof index of each column (N, 12), −1 where the column belongs to the fixed frame 0:
        [ (1−s) I | −[u]^ (I − B) | s I | −[u]^ B ]."""
        rot = _rotation_columns(_segments(state), self.frame_of_node, self.s_of_node, self._offsets_t)
        blocks = np.zeros((self.n_nodes, 3, 12))
        idx = np.arange(3)
        blocks[:, idx, idx] = (1.0 - self.s_of_node)[:, None]
        blocks[:, idx, idx + 6] = self.s_of_node[:, None]
        rot_n = rot.transpose(2, 0, 1)
        blocks[:, :, 3:6] = rot_n[:, :, 0:3]
        blocks[:, :, 9:12] = rot_n[:, :, 3:6]
        return blocks, self.columns

    def jacobian(self, state: BeamState) -> sp.csr_matrix:
        """J = ∂A/∂q (3N × n_dofs, CSR, row 3n + i = component i of node n). The sparsity pattern is
        fixed at construction (explicit zeros kept where s = 0 or 1); only the data are recomputed."""
        rot = _rotation_columns(_segments(state), self.frame_of_node, self.s_of_node, self._offsets_t)
        data = self._data_template.copy()
        data[self._rot_slots] = rot.reshape(-1)[self._rot_gather]
        return sp.csr_matrix((data, self._indices, self._indptr), shape=(3 * self.n_nodes, self.n_dofs), copy=False)

    def generalized_forces(self, state: BeamState, f: ArrayLike) -> FloatArray:
        """τ = Jᵀ f (n_dofs,) for point forces f (N, 3) (paper eq. 9)."""
        return np.asarray(self.jacobian(state).T @ np.asarray(f, dtype=np.float64).reshape(-1))

    def geometric_stiffness(self, state: BeamState, f: ArrayLike) -> FloatArray:
        """G = ∂(J(q)ᵀ f)/∂q at fixed point forces f (N, 3): dense (n_dofs × n_dofs), analytic.

        Column j is d/dε J(q ⊕ ε e_j)ᵀ f at ε = 0 (increments as in retract). Only the rotation ×
        rotation entries of the two frames of each segment are non-zero (formulas in
        _geometric_blocks). G is not symmetric in general: it is a derivative along the left
        increments, not the Hessian of a potential (its skew part vanishes only at equilibrium-like
        balance of the moments)."""
        fn = np.ascontiguousarray(np.asarray(f, dtype=np.float64).reshape(self.n_nodes, 3).T)
        G_nodes = _geometric_blocks(_segments(state), self.frame_of_node, self.s_of_node, self._offsets_t, fn)
        G_seg = np.asarray(self._segment_sum @ G_nodes.reshape(36, self.n_nodes).T).reshape(-1, 6, 6)
        dofs = self._segment_rot_dofs  # (F − 1, 6)
        rows = np.broadcast_to(dofs[:, :, None], G_seg.shape)
        cols = np.broadcast_to(dofs[:, None, :], G_seg.shape)
        keep = (rows >= 0) & (cols >= 0)
        G = np.zeros(self.n_dofs * self.n_dofs)
        np.add.at(G, rows[keep] * self.n_dofs + cols[keep], G_seg[keep])
        return G.reshape(self.n_dofs, self.n_dofs)


__all__ = ["BeamMapping", "BeamState", "segment_angles", "segment_parameters"]
