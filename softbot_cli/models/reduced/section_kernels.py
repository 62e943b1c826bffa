"""Compiled element and surface passes of the hyper-reduced deformable-section model
(deformable_hyper.py; docs/design.md §7), straight in the reduced coordinates.

Elements. A tetrahedron of a layered mesh has its nodes on two neighbouring frames k, k + 1
(sections.py). With the rest tables of each part p (the element's nodes on frame f_p)

    s_p = Σ_a ∇N_a,    B_p0 = Σ_a r_a ∇N_aᵀ,    B_pm = Σ_a Φ_a,m ∇N_aᵀ    (a on frame f_p)

the deformation gradient is F = Σ_p [t_f s_pᵀ + U_p] with U_p = R_f (B_p0 + Σ_m c_f,m B_pm), so an
element pass reads the frames' poses and amplitudes, not node positions. Per part, with the element's
nodal forces g_a = V P ∇N_a (V: the ECSW-weighted volume) and M_p = Σ_a u_a g_aᵀ = V U_p Pᵀ:

    τ_t = V P s_p,   τ_θ = vee(M_p) (Σ u_a × g_a),   τ_c,m = V ⟨R_fᵀ P, B_pm⟩,
    geometric term: G_θθ = M_p − tr(M_p) I,   G_θc = −R_f S_p with S_p,m = Σ_a w_a × Φ_a,m
    (w_a = R_fᵀ g_a), i.e. (S_p,m)_i = ε_ijk (Q B_pmᵀ)_jk with Q = V R_fᵀ P,

the same sums as sections.generalized_kernel / geometric_kernel over the element's nodes. The
stiffness columns of a part are dF = e_i s_pᵀ (δt_i), [e_i]^ U_p (δθ_i), R_f B_pm (δc_m); the
element's 2D × 2D block V ⟨dF_i, dP[dF_j]⟩ = V Σ_r Lf[r, i] Rf[r, j] from the material's column
features (corotational: fem.material_kernels.column_features, 10 rows; otherwise Lf = dF,
Rf = dP, 9 rows), summed per pair of neighbouring frames into one block as they are made (the
features of all elements are never stored).

Surface. Fiber springs and cavity triangles are evaluated exactly at the positions of their own
nodes (from sections.SectionMapping on those nodes): spring forces, and each pair's volume
gradient scaled by the pair efficiency (so that the pressure force is −Σ_k p_k h_k); their
tangent blocks are summed into one CSR matrix over the surface nodes' coordinates.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from softbot_cli.fem.material_kernels import (
    FASTMATH,
    MATERIAL_COROTATIONAL,
    MATERIAL_NEOHOOKEAN,
    column_features,
    material_state,
    material_tangent,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

FEATURES = 10  # rows of an element's column features (corotational: 10; others use 9)


def element_tables(
    tets: IntArray,
    grad: FloatArray,
    frame_of_node: IntArray,
    offsets: FloatArray,
    modes: FloatArray,
    n_frames: int,
) -> tuple[IntArray, FloatArray, FloatArray]:
    """(frames (E, 2), s (E, 2, 3), B (E, 2, 9, 1 + M): B_p0, B_pm of the module docstring, entry
    (i, j) at row 3i + j, the amplitudes last): part 0 on the
    element's lower frame k, part 1 on k + 1 (empty for an element below the clamp, all on frame
    0). A ValueError if an element spans frames that are not neighbours."""
    k = frame_of_node[tets]  # (E, 4)
    lo, hi = k.min(axis=1), k.max(axis=1)
    if np.any(hi - lo > 1) or np.any(lo + 1 >= n_frames):
        raise ValueError("elements span frames that are not neighbours")
    frames = np.stack([lo, lo + 1], axis=1).astype(np.int64)
    E, M = len(tets), modes.shape[2]
    s = np.zeros((E, 2, 3))
    B = np.zeros((E, 2, 1 + M, 3, 3))
    for a in range(tets.shape[1]):
        n = tets[:, a]
        part = (k[:, a] != frames[:, 0]).astype(np.int64)
        g = grad[:, a]  # (E, 3)
        rows = np.arange(E)
        s[rows, part] += g
        B[rows, part, 0] += offsets[n][:, :, None] * g[:, None, :]
        B[rows, part, 1:] += np.einsum("eim,ej->emij", modes[n], g)
    return frames, s, np.ascontiguousarray(B.reshape(E, 2, 1 + M, 9).transpose(0, 1, 3, 2))


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def element_pass(material, t, R, c, frames, s, B, vol, mu, lam, with_tangent, n_chunks, ptr, tau, Gth, Sc, blocks):
    """Per element e and part p (module docstring): tau[e, p] (D,) the generalised elastic force
    on frame frames[e, p]; with_tangent also Gth[e, p] (3, 3) = G_θθ, Sc[e, p] (3, M) = S_p and
    blocks[g] (2D, 2D) = Σ_e V Lf_eᵀ Rf_e over the elements ptr[g]:ptr[g + 1] (those between one
    pair of neighbouring frames, one parallel task each: five rank-one updates per sweep over the
    block, measured 1.5× faster than one, and faster than register sums over all ten features or
    than the symmetric part on a triangle, which vectorise worse). Without
    the tangent the elements run in `n_chunks` parallel chunks. Returns the number of inverted
    elements (Neo-Hookean)."""
    E = frames.shape[0]
    M = c.shape[1]
    D = 6 + M
    n2 = 2 * D
    bad = np.zeros(E, dtype=np.int64)
    tasks = ptr.shape[0] - 1 if with_tangent else n_chunks
    for task in prange(tasks):
        F = np.empty((3, 3))
        P = np.empty((3, 3))
        Re = np.empty((3, 3))
        S = np.empty((3, 3))
        sig0 = np.empty((3, 3))
        Ainv = np.empty((3, 3))
        X = np.empty((3, 3))
        C = np.empty((3, 3))
        W = np.empty((3, 3))
        U = np.empty((2, 3, 3))
        DF = np.empty((9, n2))
        Xc = np.empty((9, n2))
        Lf = np.zeros((1, FEATURES, n2))
        Rf = np.zeros((1, FEATURES, n2))
        if with_tangent:
            e0, e1 = ptr[task], ptr[task + 1]
            acc = blocks[task]
            acc[:] = 0.0
        else:
            e0, e1 = task * E // n_chunks, (task + 1) * E // n_chunks
        for e in range(e0, e1):
            _element(
                material, e, t, R, c, frames, s, B, vol, mu, lam, with_tangent, M, D, tau, Gth, Sc, Lf, Rf, 0,
                F, P, Re, S, sig0, Ainv, X, C, W, U, DF, Xc, bad,
            )  # fmt: skip
            if with_tangent and bad[e] == 0:
                for r in range(0, FEATURES, 5):  # five rank-one updates per sweep over the block
                    for i in range(n2):
                        a, b, cc = Lf[0, r, i], Lf[0, r + 1, i], Lf[0, r + 2, i]
                        d, f = Lf[0, r + 3, i], Lf[0, r + 4, i]
                        for j in range(n2):
                            acc[i, j] += (
                                a * Rf[0, r, j]
                                + b * Rf[0, r + 1, j]
                                + cc * Rf[0, r + 2, j]
                                + d * Rf[0, r + 3, j]
                                + f * Rf[0, r + 4, j]
                            )
    return bad.sum()


@njit(cache=True, fastmath=FASTMATH)
def _element(
    material,
    e,
    t,
    R,
    c,
    frames,
    s,
    B,
    vol,
    mu,
    lam,
    with_tangent,
    M,
    D,
    tau,
    Gth,
    Sc,
    Lf,
    Rf,
    slot,
    F,
    P,
    Re,
    S,
    sig0,
    Ainv,
    X,
    C,
    W,
    U,
    DF,
    Xc,
    bad,
):
    """element_pass's work on element e (scratch arrays from the caller)."""
    F[:] = 0.0
    for p in range(2):
        f = frames[e, p]
        for i in range(3):
            for j in range(3):
                v = B[e, p, 3 * i + j, 0]
                for m in range(M):
                    v += c[f, m] * B[e, p, 3 * i + j, 1 + m]
                W[i, j] = v
        for i in range(3):
            for j in range(3):
                u = R[f, i, 0] * W[0, j] + R[f, i, 1] * W[1, j] + R[f, i, 2] * W[2, j]
                U[p, i, j] = u
                F[i, j] += t[f, i] * s[e, p, j] + u
    ok = material_state(material, F, mu, lam, P, Re, S, sig0, Ainv, X, C, with_tangent)
    if material == MATERIAL_NEOHOOKEAN and not ok:
        bad[e] = 1
        return
    V = vol[e]
    for p in range(2):
        f = frames[e, p]
        for i in range(3):
            tau[e, p, i] = V * (P[i, 0] * s[e, p, 0] + P[i, 1] * s[e, p, 1] + P[i, 2] * s[e, p, 2])
        # M_p = V U_p Pᵀ
        for i in range(3):
            for j in range(3):
                X[i, j] = V * (U[p, i, 0] * P[j, 0] + U[p, i, 1] * P[j, 1] + U[p, i, 2] * P[j, 2])
        tau[e, p, 3] = X[1, 2] - X[2, 1]
        tau[e, p, 4] = X[2, 0] - X[0, 2]
        tau[e, p, 5] = X[0, 1] - X[1, 0]
        # Q = V R_fᵀ P
        for i in range(3):
            for j in range(3):
                C[i, j] = V * (R[f, 0, i] * P[0, j] + R[f, 1, i] * P[1, j] + R[f, 2, i] * P[2, j])
        for m in range(M):
            tau[e, p, 6 + m] = 0.0
        for i in range(3):
            for j in range(3):
                cij = C[i, j]
                for m in range(M):
                    tau[e, p, 6 + m] += cij * B[e, p, 3 * i + j, 1 + m]
        if not with_tangent:
            continue
        tr = X[0, 0] + X[1, 1] + X[2, 2]
        for i in range(3):
            for j in range(3):
                Gth[e, p, i, j] = X[i, j]
            Gth[e, p, i, i] -= tr
        for m in range(M):  # A = Q B_mᵀ, S_i = ε_ijk A_jk
            a01 = a02 = a10 = a12 = a20 = a21 = 0.0
            for q in range(3):
                a01 += C[0, q] * B[e, p, 3 + q, 1 + m]
                a02 += C[0, q] * B[e, p, 6 + q, 1 + m]
                a10 += C[1, q] * B[e, p, q, 1 + m]
                a12 += C[1, q] * B[e, p, 6 + q, 1 + m]
                a20 += C[2, q] * B[e, p, q, 1 + m]
                a21 += C[2, q] * B[e, p, 3 + q, 1 + m]
            Sc[e, p, 0, m] = a12 - a21
            Sc[e, p, 1, m] = a20 - a02
            Sc[e, p, 2, m] = a01 - a10
    if with_tangent:
        _features(
            material, e, R, frames, s, B, U, Re, S, sig0, Ainv, mu, lam, V, M, D, Lf[slot], Rf[slot], DF, Xc, X, C
        )


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _features(material, e, R, frames, s, B, U, Re, S, sig0, Ainv, mu, lam, V, M, D, L, Rr, DF, Xc, X, Y):
    """Element e's column features L (times V), Rr (FEATURES, 2D) (module docstring); DF, Xc
    (9, 2D) and X, Y (3, 3) scratch."""
    ncol = 2 * D
    if material == MATERIAL_COROTATIONAL:
        # the rotated columns X = Reᵀ dF straight: r_c s_pᵀ, [r_c]^ (Reᵀ U_p), (Reᵀ R_f) B_pm, with
        # r_c = Reᵀ e_c (row c of Re)
        for p in range(2):
            f = frames[e, p]
            o = p * D
            for a in range(3):
                for b in range(3):
                    X[a, b] = Re[0, a] * U[p, 0, b] + Re[1, a] * U[p, 1, b] + Re[2, a] * U[p, 2, b]
                    Y[a, b] = Re[0, a] * R[f, 0, b] + Re[1, a] * R[f, 1, b] + Re[2, a] * R[f, 2, b]
            for cc in range(3):
                r0, r1, r2 = Re[cc, 0], Re[cc, 1], Re[cc, 2]
                for j in range(3):
                    sj = s[e, p, j]
                    Xc[j, o + cc] = r0 * sj
                    Xc[3 + j, o + cc] = r1 * sj
                    Xc[6 + j, o + cc] = r2 * sj
                    Xc[j, o + 3 + cc] = r1 * X[2, j] - r2 * X[1, j]
                    Xc[3 + j, o + 3 + cc] = r2 * X[0, j] - r0 * X[2, j]
                    Xc[6 + j, o + 3 + cc] = r0 * X[1, j] - r1 * X[0, j]
            for m in range(M):
                for a in range(3):
                    y0, y1, y2 = Y[a, 0], Y[a, 1], Y[a, 2]
                    for j in range(3):
                        Xc[3 * a + j, o + 6 + m] = (
                            y0 * B[e, p, j, 1 + m] + y1 * B[e, p, 3 + j, 1 + m] + y2 * B[e, p, 6 + j, 1 + m]
                        )
        column_features(S, sig0, Ainv, mu, lam, ncol, Xc, L, Rr)
        for r in range(FEATURES):
            for col in range(ncol):
                L[r, col] *= V
        return
    for p in range(2):
        f = frames[e, p]
        o = p * D
        for cc in range(3):
            for i in range(3):
                for j in range(3):
                    DF[3 * i + j, o + cc] = s[e, p, j] if i == cc else 0.0
            # [e_c]^ U: row cc zero, row c+1 = −U[c+2], row c+2 = U[c+1]
            i1 = (cc + 1) % 3
            i2 = (cc + 2) % 3
            for j in range(3):
                DF[3 * cc + j, o + 3 + cc] = 0.0
                DF[3 * i1 + j, o + 3 + cc] = -U[p, i2, j]
                DF[3 * i2 + j, o + 3 + cc] = U[p, i1, j]
        for m in range(M):
            for i in range(3):
                for j in range(3):
                    DF[3 * i + j, o + 6 + m] = (
                        R[f, i, 0] * B[e, p, j, 1 + m]
                        + R[f, i, 1] * B[e, p, 3 + j, 1 + m]
                        + R[f, i, 2] * B[e, p, 6 + j, 1 + m]
                    )
    dF = Xc[:3, :3]  # scratch: Xc is free on this branch
    dP = Xc[3:6, :3]
    for col in range(ncol):
        for i in range(3):
            for j in range(3):
                dF[i, j] = DF[3 * i + j, col]
        material_tangent(material, mu, lam, Re, S, sig0, Ainv, dF, dP, X, Y)
        for i in range(3):
            for j in range(3):
                L[3 * i + j, col] = V * dF[i, j]
                Rr[3 * i + j, col] = dP[i, j]
        L[9, col] = 0.0
        Rr[9, col] = 0.0


@njit(cache=True)
def gather_elements(frames, tau, D, out):
    """out (n_q,) += Σ_e,p tau[e, p] on frame frames[e, p]'s coordinates (frame 0 has none)."""
    for e in range(frames.shape[0]):
        for p in range(2):
            f = frames[e, p]
            if f == 0:
                continue
            r0 = (f - 1) * D
            for i in range(D):
                out[r0 + i] += tau[e, p, i]


@njit(cache=True)
def element_geometric(frames, R, Gth, Sc, D, out):
    """out += the elements' geometric term G(g_el) (block-diagonal over the frames)."""
    M = D - 6
    for e in range(frames.shape[0]):
        for p in range(2):
            f = frames[e, p]
            if f == 0:
                continue
            r0 = (f - 1) * D
            for i in range(3):
                for j in range(3):
                    out[r0 + 3 + i, r0 + 3 + j] += Gth[e, p, i, j]
                for m in range(M):
                    v = -(R[f, i, 0] * Sc[e, p, 0, m] + R[f, i, 1] * Sc[e, p, 1, m] + R[f, i, 2] * Sc[e, p, 2, m])
                    out[r0 + 3 + i, r0 + 6 + m] += v
                    out[r0 + 6 + m, r0 + 3 + i] += v


def element_stiffness(lower: IntArray, blocks: FloatArray, D: int, T: FloatArray) -> None:
    """T += the elements' blocks (element_pass) of the pairs of neighbouring frames (lower[g], lower[g] + 1);
    frame 0's rows and columns dropped."""
    for g, k in enumerate(lower):
        if k == 0:
            T[:D, :D] += blocks[g, D:, D:]
        else:
            r0 = (int(k) - 1) * D
            T[r0 : r0 + 2 * D, r0 : r0 + 2 * D] += blocks[g]


@njit(cache=True)
def surface_forces(x, fibers, rest_length, stiffness, tris, tri_pair, tri_eff, f_out, h_out):
    """Fiber spring forces f_out (n, 3) (W = ½ k (l − l0)², k per segment, as fem.springs.Springs) and each pair's
    efficiency-weighted volume gradient h_out (n, 3, n_pairs) (fem.cavity.volume_gradient) at the
    surface nodes' positions x (n, 3); outputs zeroed here."""
    f_out[:] = 0.0
    h_out[:] = 0.0
    for e in range(fibers.shape[0]):
        i, j = fibers[e, 0], fibers[e, 1]
        d0, d1, d2 = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1], x[j, 2] - x[i, 2]
        length = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        T = stiffness[e] * (length - rest_length[e]) / length
        f_out[i, 0] -= T * d0
        f_out[i, 1] -= T * d1
        f_out[i, 2] -= T * d2
        f_out[j, 0] += T * d0
        f_out[j, 1] += T * d1
        f_out[j, 2] += T * d2
    for t in range(tris.shape[0]):
        k = tri_pair[t]
        w = tri_eff[t] / 6.0
        for a in range(3):
            b = tris[t, (a + 1) % 3]
            cc = tris[t, (a + 2) % 3]
            n = tris[t, a]
            h_out[n, 0, k] += w * (x[b, 1] * x[cc, 2] - x[b, 2] * x[cc, 1])
            h_out[n, 1, k] += w * (x[b, 2] * x[cc, 0] - x[b, 0] * x[cc, 2])
            h_out[n, 2, k] += w * (x[b, 0] * x[cc, 1] - x[b, 1] * x[cc, 0])


def surface_pattern(fibers: IntArray, tris: IntArray, n_nodes: int) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """(indptr, indices, slot, n_entries): the CSR pattern over the surface nodes' 3n coordinates of
    the spring and triangle blocks, and for each block entry (in surface_blocks' order) its slot."""
    rows, cols = [], []
    for conn in (fibers, tris):
        m = conn.shape[1]
        dof = (3 * conn[:, :, None] + np.arange(3)).reshape(len(conn), 3 * m)  # (E, 3m)
        rows.append(np.broadcast_to(dof[:, :, None], (len(conn), 3 * m, 3 * m)).ravel())
        cols.append(np.broadcast_to(dof[:, None, :], (len(conn), 3 * m, 3 * m)).ravel())
    r, c = np.concatenate(rows), np.concatenate(cols)
    nd = 3 * n_nodes
    keys, slot = np.unique(r * nd + c, return_inverse=True)
    indptr = np.searchsorted(keys // nd, np.arange(nd + 1)).astype(np.int64)
    return indptr, (keys % nd).astype(np.int64), slot.astype(np.int64), np.int64(len(r))


@njit(cache=True)
def surface_blocks(x, fibers, rest_length, stiffness, tris, tri_pressure, out):
    """The spring tangents (6 × 6, fem.springs) and the pressure tangents −p ∂²V/∂x² (9 × 9,
    fem.cavity.volume_hessian; tri_pressure per triangle in N/mm², efficiency included), row-major
    one after the other into out."""
    o = 0
    for e in range(fibers.shape[0]):
        i, j = fibers[e, 0], fibers[e, 1]
        d = np.empty(3)
        for q in range(3):
            d[q] = x[j, q] - x[i, q]
        length = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        for q in range(3):
            d[q] /= length
        k = stiffness[e]
        T = k * (length - rest_length[e])
        for a in range(2):
            for q in range(3):
                for b in range(2):
                    for r in range(3):
                        v = k * d[q] * d[r] + T / length * ((1.0 if q == r else 0.0) - d[q] * d[r])
                        out[o + (3 * a + q) * 6 + 3 * b + r] = v if a == b else -v
        o += 36
    for t in range(tris.shape[0]):
        w = -tri_pressure[t] / 6.0
        for q in range(81):
            out[o + q] = 0.0
        for i in range(3):
            j = (i + 1) % 3
            k = (i + 2) % 3
            # H[i, j] = −[x_k]^ / 6, H[i, k] = [x_j]^ / 6
            for side in range(2):
                blk = j if side == 0 else k
                v = tris[t, k] if side == 0 else tris[t, j]
                s = -w if side == 0 else w
                base = o + (3 * i) * 9 + 3 * blk
                out[base + 1] = -s * x[v, 2]
                out[base + 2] = s * x[v, 1]
                out[base + 9] = s * x[v, 2]
                out[base + 11] = -s * x[v, 0]
                out[base + 18] = -s * x[v, 1]
                out[base + 19] = s * x[v, 0]
        o += 81


@njit(cache=True)
def band_update_solve(X, P, Dd):
    """Apply the Broyden updates' inverses to the band solve X (n, m): for each update j in order,
    X ← X + P[j] (Dd[j] · X) (Sherman–Morrison, deformable_hyper's secant tangent)."""
    n, m = X.shape
    for j in range(P.shape[0]):
        for col in range(m):
            v = 0.0
            for i in range(n):
                v += Dd[j, i] * X[i, col]
            for i in range(n):
                X[i, col] += P[j, i] * v
    return X


@njit(cache=True, fastmath=True)
def node_jacobians_z(frame_of_node, u, RPhi, Bt, out):
    """out (n, 3, r): each node's ∂x/∂z = J_n B_k = B_t − [u_n]^ B_θ + R Φ_n B_c on its frame k
    (Bt (F, r, D): B's rows of each frame, transposed; zero on frame 0)."""
    r = Bt.shape[1]
    M = RPhi.shape[2]
    for n in range(frame_of_node.shape[0]):
        f = frame_of_node[n]
        for s in range(r):
            b = Bt[f, s]
            # −[u]^ b_θ = b_θ × u
            out[n, 0, s] = b[0] + b[4] * u[n, 2] - b[5] * u[n, 1]
            out[n, 1, s] = b[1] + b[5] * u[n, 0] - b[3] * u[n, 2]
            out[n, 2, s] = b[2] + b[3] * u[n, 1] - b[4] * u[n, 0]
            for k in range(3):
                v = 0.0
                for m in range(M):
                    v += RPhi[n, k, m] * b[6 + m]
                out[n, k, s] += v


@njit(cache=True, fastmath=True)
def csr_times_dense(indptr, indices, data, X, out):
    """out = K X for K in CSR (n × n) and X (n, r) (scipy's product with several columns is
    slower for r of a few tens)."""
    r = X.shape[1]
    for i in range(indptr.shape[0] - 1):
        for s in range(r):
            out[i, s] = 0.0
        for nz in range(indptr[i], indptr[i + 1]):
            v = data[nz]
            j = indices[nz]
            for s in range(r):
                out[i, s] += v * X[j, s]
