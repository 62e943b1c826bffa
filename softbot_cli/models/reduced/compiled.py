"""Compiled per-group kernels of the beam mapping (numba, `cache=True`), for the hyper-reduced
model's control step: the group poses and twist maps of a state, the retraction and its inverse,
the reduced stiffness and the mapping's geometric term assembled into the n_q × n_q tangent, and
the generalised forces.

They compute what projection.RigidGroups (frames, stiffness, geometric, generalized), beam.py
(_segments, _point_frames, _velocity_map, _geometric_blocks_grouped) and rotations.py compute
with numpy, group by group in registers: the numpy formulation stays the reference and the plain
reduced model's code path (tests/test_hyper_controller.py compares the two to round-off). With
~20–40 groups the numpy versions are all call overhead (≈ 0.2–1 ms each on the control step);
these take microseconds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from softbot_cli.models.reduced import rotations as _rot

SERIES_THRESHOLD = _rot.SERIES_THRESHOLD
_SINC = np.array(_rot._SINC)
_BETA = np.array(_rot._BETA)
_GAMMA = np.array(_rot._GAMMA)
_DALPHA = np.array(_rot._DALPHA)
_DBETA = np.array(_rot._DBETA)


# --- scalar coefficient functions of θ (rotations.py: series below the threshold, closed form above)


@njit(cache=True, inline="always")
def _horner(x, c):
    out = c[-1]
    for i in range(c.shape[0] - 2, -1, -1):
        out = out * x + c[i]
    return out


@njit(cache=True)
def sinc(t):
    return _horner(t * t, _SINC) if t < SERIES_THRESHOLD else math.sin(t) / t


@njit(cache=True)
def alpha(t):
    c = sinc(0.5 * t)
    return 0.5 * c * c


@njit(cache=True)
def beta(t):
    return _horner(t * t, _BETA) if t < SERIES_THRESHOLD else (t - math.sin(t)) / t**3


@njit(cache=True)
def gamma(t):
    return _horner(t * t, _GAMMA) if t < SERIES_THRESHOLD else 1.0 / t**2 - 0.5 / (t * math.tan(0.5 * t))


@njit(cache=True)
def dalpha(t):
    if t < SERIES_THRESHOLD:
        return _horner(t * t, _DALPHA)
    h = math.sin(0.5 * t)
    return (t * math.sin(t) - 4.0 * h * h) / t**4


@njit(cache=True)
def dbeta(t):
    if t < SERIES_THRESHOLD:
        return _horner(t * t, _DBETA)
    h = math.sin(0.5 * t)
    return (2.0 * h * h * t - 3.0 * (t - math.sin(t))) / t**5


# --- small 3-vector / 3×3 helpers ---------------------------------------------------------------------


@njit(cache=True, inline="always")
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True, inline="always")
def _poly(phi, c0, c1, c2, out):
    """out = c0 I + c1 Φ + c2 Φ² (Φ = hat(φ), Φ² = φφᵀ − |φ|² I)."""
    t2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    for i in range(3):
        for j in range(3):
            out[i, j] = c2 * phi[i] * phi[j]
        out[i, i] += c0 - c2 * t2
    out[0, 1] -= c1 * phi[2]
    out[0, 2] += c1 * phi[1]
    out[1, 0] += c1 * phi[2]
    out[1, 2] -= c1 * phi[0]
    out[2, 0] -= c1 * phi[1]
    out[2, 1] += c1 * phi[0]


@njit(cache=True, inline="always")
def _mm(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True)
def log_so3(R, out):
    """φ = Log(R) through the unit quaternion (Shepperd's branch), as rotations.log_so3."""
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    Q = np.empty((4, 4))
    Q[0, 0], Q[0, 1], Q[0, 2], Q[0, 3] = 1 + r00 + r11 + r22, r21 - r12, r02 - r20, r10 - r01
    Q[1, 0], Q[1, 1], Q[1, 2], Q[1, 3] = r21 - r12, 1 + r00 - r11 - r22, r01 + r10, r02 + r20
    Q[2, 0], Q[2, 1], Q[2, 2], Q[2, 3] = r02 - r20, r01 + r10, 1 - r00 + r11 - r22, r12 + r21
    Q[3, 0], Q[3, 1], Q[3, 2], Q[3, 3] = r10 - r01, r02 + r20, r12 + r21, 1 - r00 - r11 + r22
    i = 0
    for j in range(1, 4):
        if Q[j, j] > Q[i, i]:
            i = j
    d = 2.0 * math.sqrt(Q[i, i])
    q = np.empty(4)
    for j in range(4):
        q[j] = Q[j, i] / d
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for j in range(4):
        q[j] /= n
    if q[0] < 0:
        for j in range(4):
            q[j] = -q[j]
    w = q[0]
    nv = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if nv < 1e-4:
        scale = 2.0 / w * (1.0 - nv**2 / (3.0 * w**2))
    else:
        scale = 2.0 * math.atan2(nv, w) / nv
    for j in range(3):
        out[j] = scale * q[j + 1]


@njit(cache=True)
def exp_so3(phi, out):
    t = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    _poly(phi, 1.0, sinc(t), alpha(t), out)


# --- per-segment data and the groups' frames ------------------------------------------------------------


@njit(cache=True)
def segments(t, R, phi, theta, Mseg, P):
    """Per segment k: φ_k = Log(R_kᵀ R_{k+1}), θ_k, M_k = J_r(φ_k)⁻¹ R_{k+1}ᵀ and
    P_i = R_k Φ^i M_k (P (F−1, 3, 3, 3)), as beam._segments."""
    A = np.empty((3, 3))
    J = np.empty((3, 3))
    Phi = np.empty((3, 3))
    X = np.empty((3, 3))
    Y = np.empty((3, 3))
    for k in range(t.shape[0] - 1):
        for i in range(3):
            for j in range(3):
                A[i, j] = R[k, 0, i] * R[k + 1, 0, j] + R[k, 1, i] * R[k + 1, 1, j] + R[k, 2, i] * R[k + 1, 2, j]
        log_so3(A, phi[k])
        th = math.sqrt(phi[k, 0] ** 2 + phi[k, 1] ** 2 + phi[k, 2] ** 2)
        theta[k] = th
        _poly(phi[k], 1.0, 0.5, gamma(th), J)
        for i in range(3):
            for j in range(3):
                Mseg[k, i, j] = J[i, 0] * R[k + 1, j, 0] + J[i, 1] * R[k + 1, j, 1] + J[i, 2] * R[k + 1, j, 2]
        _poly(phi[k], 0.0, 1.0, 0.0, Phi)
        _mm(R[k], Mseg[k], P[k, 0])
        _mm(Phi, Mseg[k], X)
        _mm(R[k], X, P[k, 1])
        _mm(Phi, X, Y)
        _mm(R[k], Y, P[k, 2])


@njit(cache=True)
def group_frames(t, R, kg, sg, phi, theta, P, t_g, R_g, B_g, T_g):
    """Pose (t_g, R_g), velocity map B_g (ω = (I − B) a + B b) and twist map T_g (6 × 12) of every
    group at its (k, s), from the segment data of `segments` (projection.RigidGroups.frames)."""
    psi = np.empty(3)
    E = np.empty((3, 3))
    for g in range(kg.shape[0]):
        k, s = kg[g], sg[g]
        for i in range(3):
            psi[i] = s * phi[k, i]
            t_g[g, i] = (1.0 - s) * t[k, i] + s * t[k + 1, i]
        exp_so3(psi, E)
        _mm(R[k], E, R_g[g])
        th = s * theta[k]
        c1 = s * s * alpha(th)
        c2 = s * s * s * beta(th)
        for i in range(3):
            for j in range(3):
                B_g[g, i, j] = s * P[k, 0, i, j] + c1 * P[k, 1, i, j] + c2 * P[k, 2, i, j]
        for i in range(6):
            for j in range(12):
                T_g[g, i, j] = 0.0
        for i in range(3):
            T_g[g, i, i] = 1.0 - s
            T_g[g, i, i + 6] = s
            for j in range(3):
                T_g[g, 3 + i, 3 + j] = (1.0 if i == j else 0.0) - B_g[g, i, j]
                T_g[g, 3 + i, 9 + j] = B_g[g, i, j]


@njit(cache=True)
def rigid_points(group, offsets, t_g, R_g, x, u):
    """u_n = R_γ r_n, x_n = t_γ + u_n for the given points (projection.rigid_positions)."""
    for n in range(offsets.shape[0]):
        g = group[n]
        for i in range(3):
            ui = R_g[g, i, 0] * offsets[n, 0] + R_g[g, i, 1] * offsets[n, 1] + R_g[g, i, 2] * offsets[n, 2]
            u[n, i] = ui
            x[n, i] = t_g[g, i] + ui


@njit(cache=True)
def retract(t, R, dq, t_out, R_out):
    """q ⊕ δq: t_k ← t_k + δt_k, R_k ← Exp(δθ_k) R_k for frames 1…F−1 (beam.BeamMapping.retract)."""
    E = np.empty((3, 3))
    w = np.empty(3)
    t_out[0] = t[0]
    R_out[0] = R[0]
    for k in range(1, t.shape[0]):
        for i in range(3):
            t_out[k, i] = t[k, i] + dq[6 * (k - 1) + i]
            w[i] = dq[6 * (k - 1) + 3 + i]
        exp_so3(w, E)
        _mm(E, R[k], R_out[k])


@njit(cache=True)
def increment(ta, Ra, tb, Rb, out):
    """δq with retract(a, δq) = b (ReducedModel._increment)."""
    A = np.empty((3, 3))
    w = np.empty(3)
    for k in range(1, ta.shape[0]):
        for i in range(3):
            out[6 * (k - 1) + i] = tb[k, i] - ta[k, i]
            for j in range(3):
                A[i, j] = Rb[k, i, 0] * Ra[k, j, 0] + Rb[k, i, 1] * Ra[k, j, 1] + Rb[k, i, 2] * Ra[k, j, 2]
        log_so3(A, w)
        for i in range(3):
            out[6 * (k - 1) + 3 + i] = w[i]


# --- assembly into the reduced coordinates -------------------------------------------------------------


@njit(cache=True)
def minus_pressure_terms(a, V, p, out):
    """out = a − Σ_k p_k V_k over flattened arrays (a, out (m,), V (n_pairs, m)): the group loads
    and the tangent at the current pressures from their pressure-independent parts."""
    for i in range(a.shape[0]):
        s = a[i]
        for k in range(V.shape[0]):
            s -= p[k] * V[k, i]
        out[i] = s


@njit(cache=True)
def gravity(R_g, mass, mass_offset, g, F_out, M_out):
    """Group force −m_γ g and moment term −(R_γ Σ m u) ⊗ g of gravity g (RigidGroups.gravity)."""
    for k in range(R_g.shape[0]):
        c = np.zeros(3)
        for i in range(3):
            for j in range(3):
                c[i] += R_g[k, i, j] * mass_offset[k, j]
        for i in range(3):
            F_out[k, i] = -mass[k] * g[i]
            for j in range(3):
                M_out[k, i, j] = -c[i] * g[j]


@njit(cache=True)
def generalized(T_g, cols, F, M, out):
    """out (n_q,) = Σ_γ T_γᵀ (F_γ, vee(M_γᵀ − M_γ)) (RigidGroups.generalized)."""
    out[:] = 0.0
    w = np.empty(6)
    for g in range(T_g.shape[0]):
        w[0], w[1], w[2] = F[g, 0], F[g, 1], F[g, 2]
        w[3] = M[g, 1, 2] - M[g, 2, 1]
        w[4] = M[g, 2, 0] - M[g, 0, 2]
        w[5] = M[g, 0, 1] - M[g, 1, 0]
        for j in range(12):
            c = cols[g, j]
            if c < 0:
                continue
            s = 0.0
            for i in range(6):
                s += T_g[g, i, j] * w[i]
            out[c] += s


@njit(cache=True)
def stiffness(T_g, cols, pairs, K, out):
    """out (n_q, n_q) += Σ_(γ,γ') T_γᵀ K_γγ' T_γ' (RigidGroups.stiffness)."""
    KT = np.empty((6, 12))
    for p in range(pairs.shape[0]):
        gi, gj = pairs[p, 0], pairs[p, 1]
        for i in range(6):
            for j in range(12):
                s = 0.0
                for m in range(6):
                    s += K[p, i, m] * T_g[gj, m, j]
                KT[i, j] = s
        for a in range(12):
            ca = cols[gi, a]
            if ca < 0:
                continue
            for b in range(12):
                cb = cols[gj, b]
                if cb < 0:
                    continue
                s = 0.0
                for i in range(6):
                    s += T_g[gi, i, a] * KT[i, b]
                out[ca, cb] += s


@njit(cache=True, inline="always")
def _jacobian_derivative(phi, v, c1, dc1, c2, dc2, out):
    """∂(J(φ) v)/∂φ for J = I + c1 Φ + c2 Φ² (beam._jacobian_derivative)."""
    u = np.empty(3)
    w = np.empty(3)
    _cross(phi, v, u)
    _cross(phi, u, w)
    phiv = phi[0] * v[0] + phi[1] * v[1] + phi[2] * v[2]
    for i in range(3):
        for j in range(3):
            out[i, j] = dc1 * u[i] * phi[j] + dc2 * w[i] * phi[j] + c2 * (phi[i] * v[j] - 2.0 * v[i] * phi[j])
        out[i, i] += c2 * phiv
    out[0, 1] += c1 * v[2]
    out[0, 2] -= c1 * v[1]
    out[1, 0] -= c1 * v[2]
    out[1, 2] += c1 * v[0]
    out[2, 0] += c1 * v[1]
    out[2, 1] -= c1 * v[0]


@njit(cache=True)
def geometric(R, kg, sg, phi, theta, Mseg, B_g, rot_dofs, M, out):
    """out (n_q, n_q) += the mapping's geometric term from the group moments M_γ = Σ u gᵀ
    (RigidGroups.geometric: beam._geometric_blocks_grouped and _geometric_tail, group by group)."""
    dom = np.empty((3, 6))
    dm = np.empty((3, 6))
    dv = np.empty((3, 6))
    dz = np.empty((3, 6))
    dy = np.empty((3, 6))
    dphi = np.empty((3, 6))
    Jl = np.empty((3, 3))
    Dr = np.empty((3, 3))
    Dl = np.empty((3, 3))
    Pz = np.empty((3, 3))
    m = np.empty(3)
    v = np.empty(3)
    z = np.empty(3)
    y = np.empty(3)
    tb = np.empty(3)
    psi = np.empty(3)
    col = np.empty(3)
    tmp = np.empty(3)
    blk = np.empty((6, 6))
    for g in range(kg.shape[0]):
        k, s = kg[g], sg[g]
        for i in range(3):
            psi[i] = s * phi[k, i]
        th = s * theta[k]
        al, be = alpha(th), beta(th)
        da, db = dalpha(th), dbeta(th)
        for i in range(3):
            for j in range(3):
                dom[i, j] = (1.0 if i == j else 0.0) - B_g[g, i, j]
                dom[i, j + 3] = B_g[g, i, j]
        Mg = M[g]
        m[0] = Mg[1, 2] - Mg[2, 1]
        m[1] = Mg[2, 0] - Mg[0, 2]
        m[2] = Mg[0, 1] - Mg[1, 0]
        tr = Mg[0, 0] + Mg[1, 1] + Mg[2, 2]
        for i in range(3):
            for c in range(6):
                s_ = 0.0
                for j in range(3):
                    s_ += (Mg[i, j] - (tr if i == j else 0.0)) * dom[j, c]
                dm[i, c] = s_
        # tail: d_phi = [−M_k, M_k]; v = R_kᵀ m; dv = R_kᵀ (dm + [m]^ a)
        for i in range(3):
            for j in range(3):
                dphi[i, j] = -Mseg[k, i, j]
                dphi[i, j + 3] = Mseg[k, i, j]
        for i in range(3):
            v[i] = R[k, 0, i] * m[0] + R[k, 1, i] * m[1] + R[k, 2, i] * m[2]
        dm[0, 1] -= m[2]
        dm[0, 2] += m[1]
        dm[1, 0] += m[2]
        dm[1, 2] -= m[0]
        dm[2, 0] -= m[1]
        dm[2, 1] += m[0]
        for i in range(3):
            for c in range(6):
                dv[i, c] = R[k, 0, i] * dm[0, c] + R[k, 1, i] * dm[1, c] + R[k, 2, i] * dm[2, c]
        # restore dm (the block uses dm without the [m]^ a term)
        dm[0, 1] += m[2]
        dm[0, 2] -= m[1]
        dm[1, 0] -= m[2]
        dm[1, 2] += m[0]
        dm[2, 0] += m[1]
        dm[2, 1] -= m[0]
        _poly(psi, 1.0, -al, be, Pz)  # z = J_r(sφ) v
        for i in range(3):
            z[i] = Pz[i, 0] * v[0] + Pz[i, 1] * v[1] + Pz[i, 2] * v[2]
        _jacobian_derivative(psi, v, -al, -da, be, db, Dr)
        for i in range(3):
            for c in range(6):
                dz[i, c] = (
                    s * (Dr[i, 0] * dphi[0, c] + Dr[i, 1] * dphi[1, c] + Dr[i, 2] * dphi[2, c])
                    + Pz[i, 0] * dv[0, c]
                    + Pz[i, 1] * dv[1, c]
                    + Pz[i, 2] * dv[2, c]
                )
        thk = theta[k]
        _poly(phi[k], 1.0, -0.5, gamma(thk), Jl)
        for i in range(3):
            y[i] = Jl[i, 0] * z[0] + Jl[i, 1] * z[1] + Jl[i, 2] * z[2]
        _jacobian_derivative(phi[k], y, alpha(thk), dalpha(thk), beta(thk), dbeta(thk), Dl)
        for c in range(6):
            for i in range(3):
                col[i] = dz[i, c] - (Dl[i, 0] * dphi[0, c] + Dl[i, 1] * dphi[1, c] + Dl[i, 2] * dphi[2, c])
            for i in range(3):
                tmp[i] = Jl[i, 0] * col[0] + Jl[i, 1] * col[1] + Jl[i, 2] * col[2]
            for i in range(3):
                dy[i, c] = tmp[i]
        for i in range(3):
            tb[i] = s * (R[k + 1, i, 0] * y[0] + R[k + 1, i, 1] * y[1] + R[k + 1, i, 2] * y[2])
        for i in range(3):
            for c in range(6):
                d = s * (R[k + 1, i, 0] * dy[0, c] + R[k + 1, i, 1] * dy[1, c] + R[k + 1, i, 2] * dy[2, c])
                blk[3 + i, c] = d
        # dτ_b[:, 3:6] −= [τ_b]^
        blk[3, 4] += tb[2]
        blk[3, 5] -= tb[1]
        blk[4, 3] -= tb[2]
        blk[4, 5] += tb[0]
        blk[5, 3] += tb[1]
        blk[5, 4] -= tb[0]
        for i in range(3):
            for c in range(6):
                blk[i, c] = dm[i, c] - blk[3 + i, c]
        for a in range(6):
            ra = rot_dofs[g, a]
            if ra < 0:
                continue
            for b in range(6):
                rb = rot_dofs[g, b]
                if rb >= 0:
                    out[ra, rb] += blk[a, b]


# --- effectors as weighted group points ---------------------------------------------------------------


@njit(cache=True)
def group_point(t_g, R_g, groups, weights, offsets, constant, out):
    """out (3,) = c + Σ_i w_i (t_γi + R_γi r_i)."""
    for i in range(3):
        out[i] = constant[i]
    for p in range(groups.shape[0]):
        g = groups[p]
        for i in range(3):
            out[i] += weights[p] * (
                t_g[g, i] + R_g[g, i, 0] * offsets[p, 0] + R_g[g, i, 1] * offsets[p, 1] + R_g[g, i, 2] * offsets[p, 2]
            )


@njit(cache=True)
def group_point_rows(T_g, R_g, cols, groups, weights, offsets, out):
    """out (3, n_q) = Σ_i w_i [I, −[u_i]^] T_γi, u_i = R_γi r_i (RigidGroups.rows_of_points)."""
    out[:] = 0.0
    L = np.zeros((3, 6))
    u = np.empty(3)
    for p in range(groups.shape[0]):
        g = groups[p]
        for i in range(3):
            u[i] = R_g[g, i, 0] * offsets[p, 0] + R_g[g, i, 1] * offsets[p, 1] + R_g[g, i, 2] * offsets[p, 2]
        for i in range(3):
            L[i, i] = 1.0
        L[0, 4], L[0, 5] = u[2], -u[1]
        L[1, 3], L[1, 5] = -u[2], u[0]
        L[2, 3], L[2, 4] = u[1], -u[0]
        w = weights[p]
        for j in range(12):
            c = cols[g, j]
            if c < 0:
                continue
            for i in range(3):
                s = 0.0
                for m in range(6):
                    s += L[i, m] * T_g[g, m, j]
                out[i, c] += w * s
