"""Compiled projection kernels of the reduced model (numba, `cache=True`): element forces and
tangents projected onto rigid node groups (projection.py), without the 3N × 3N matrix.

The beam mapping moves every node n of a group γ (the nodes sharing one barycentric frame, i.e.
one rest plane of a layered mesh) rigidly: δx_n = v_γ + ω_γ × u_n, u_n = x_n − t_γ. Over one
element, with G_γ = Σ_{a∈γ} ∇N_a and U_γ = Σ_{a∈γ} u_a ∇N_aᵀ, the deformation gradient changes by
    dF = Σ_γ (v_γ G_γᵀ + [ω_γ]^ U_γ),
so the element's force and tangent in the twists (v_γ, ω_γ) of its ≤ 4 groups are
    force on γ:   V P G_γ                         (Σ_{a∈γ} f_a)
    M_γ:          V U_γ Pᵀ                        (Σ_{a∈γ} u_a f_aᵀ; moment = vee(M_γᵀ − M_γ))
    tangent:      K[(γ,c),(γ',c')] = V ⟨dF_(γ,c), dP[dF_(γ',c')]⟩
with dF_(γ, c) = e_c G_γᵀ (c < 3) or [e_{c−3}]^ U_γ (c ≥ 3). This is Lᵀ K_e L of the element
tangent K_e with the rigid maps L of its nodes, accumulated per ordered group pair — the reduced
tangent never forms the 3N × 3N matrix.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from softbot_cli.fem.material_kernels import (
    FASTMATH,
    MATERIAL_COROTATIONAL,
    MATERIAL_NEOHOOKEAN,
    column_features,
    material_state,
    material_tangent,
)


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def project_tets(
    material, x, u, tets, grad, vol, mu, lam, loc, nloc, gid, pair, n_chunks, with_tangent, F_out, M_out, K_out
):
    """Accumulate per chunk c: F_out[c, γ] (3), M_out[c, γ] (3×3) and, if with_tangent,
    K_out[c, p] (6×6) of every ordered group pair p. loc (M, 4): local group of each node;
    nloc (M,): groups of the element; gid (M, 4): global group of each local group (ascending);
    pair (M, 4, 4): global pair index of local groups (i, j). Consecutive elements with the same
    groups (a layer) are summed locally and flushed once. Returns the number of inverted
    elements (Neo-Hookean: the caller raises)."""
    M = tets.shape[0]
    nb = np.zeros(n_chunks, dtype=np.int64)
    for c in prange(n_chunks):
        xe = np.empty((4, 3))
        F = np.empty((3, 3))
        P = np.empty((3, 3))
        R = np.empty((3, 3))
        S = np.empty((3, 3))
        sig0 = np.empty((3, 3))
        Ainv = np.empty((3, 3))
        X = np.empty((3, 3))
        C = np.empty((3, 3))
        Gl = np.empty((4, 3))
        Ul = np.empty((4, 3, 3))
        DF = np.empty((24, 3, 3))
        DP = np.empty((24, 3, 3))
        Xc = np.empty((9, 24))
        Lf = np.empty((10, 24))
        Rf = np.empty((10, 24))
        Kacc = np.zeros((24, 24))
        Facc = np.zeros((4, 3))
        Macc = np.zeros((4, 3, 3))
        cur = -1  # element whose groups the accumulators hold
        e0 = c * M // n_chunks
        e1 = (c + 1) * M // n_chunks
        for e in range(e0, e1 + 1):
            # flush the accumulators when the group signature changes (and at the end)
            if cur >= 0:
                same = e < e1 and nloc[e] == nloc[cur]
                if same:
                    for g in range(nloc[cur]):
                        if gid[e, g] != gid[cur, g]:
                            same = False
                if not same:
                    _flush(c, cur, nloc, gid, pair, Kacc, Facc, Macc, F_out, M_out, K_out, with_tangent)
                    cur = -1
            if e == e1:
                break
            for a in range(4):
                n = tets[e, a]
                for i in range(3):
                    xe[a, i] = x[n, i]
            for i in range(3):
                for j in range(3):
                    F[i, j] = (
                        xe[0, i] * grad[e, 0, j]
                        + xe[1, i] * grad[e, 1, j]
                        + xe[2, i] * grad[e, 2, j]
                        + xe[3, i] * grad[e, 3, j]
                    )
            ok = material_state(material, F, mu, lam, P, R, S, sig0, Ainv, X, C, with_tangent)
            if material == MATERIAL_NEOHOOKEAN and not ok:
                nb[c] += 1
                continue
            if cur < 0:
                cur = e
            V = vol[e]
            ng = nloc[e]
            for g in range(ng):
                for i in range(3):
                    Gl[g, i] = 0.0
                    for j in range(3):
                        Ul[g, i, j] = 0.0
            for a in range(4):
                g = loc[e, a]
                n = tets[e, a]
                for j in range(3):
                    gj = grad[e, a, j]
                    Gl[g, j] += gj
                    for i in range(3):
                        Ul[g, i, j] += u[n, i] * gj
            for g in range(ng):
                for i in range(3):
                    Facc[g, i] += V * (P[i, 0] * Gl[g, 0] + P[i, 1] * Gl[g, 1] + P[i, 2] * Gl[g, 2])
                for i in range(3):
                    for k in range(3):
                        Macc[g, i, k] += V * (Ul[g, i, 0] * P[k, 0] + Ul[g, i, 1] * P[k, 1] + Ul[g, i, 2] * P[k, 2])
            if not with_tangent:
                continue
            ncol = 6 * ng
            if material == MATERIAL_COROTATIONAL:
                _corot_features(R, S, sig0, Ainv, mu, lam, Gl, Ul, ng, Xc, Lf, Rf)
                for ci in range(ncol):
                    l0, l1, l2, l3, l4 = V * Lf[0, ci], V * Lf[1, ci], V * Lf[2, ci], V * Lf[3, ci], V * Lf[4, ci]
                    l5, l6, l7, l8, l9 = V * Lf[5, ci], V * Lf[6, ci], V * Lf[7, ci], V * Lf[8, ci], V * Lf[9, ci]
                    for cj in range(ncol):  # (measured: the full block with register sums beats a triangle)
                        Kacc[ci, cj] += (
                            l0 * Rf[0, cj]
                            + l1 * Rf[1, cj]
                            + l2 * Rf[2, cj]
                            + l3 * Rf[3, cj]
                            + l4 * Rf[4, cj]
                            + l5 * Rf[5, cj]
                            + l6 * Rf[6, cj]
                            + l7 * Rf[7, cj]
                            + l8 * Rf[8, cj]
                            + l9 * Rf[9, cj]
                        )
                continue
            for g in range(ng):
                for cc in range(3):
                    D = DF[6 * g + cc]
                    for i in range(3):
                        for j in range(3):
                            D[i, j] = Gl[g, j] if i == cc else 0.0
                    # [e_c]^ U: e_c × (column of U)
                    D = DF[6 * g + 3 + cc]
                    i1 = (cc + 1) % 3
                    i2 = (cc + 2) % 3
                    for j in range(3):
                        D[cc, j] = 0.0
                        D[i1, j] = -Ul[g, i2, j]
                        D[i2, j] = Ul[g, i1, j]
            for col in range(ncol):
                material_tangent(material, mu, lam, R, S, sig0, Ainv, DF[col], DP[col], X, C)
            for ci in range(ncol):
                for cj in range(ncol):
                    v = 0.0
                    for i in range(3):
                        for j in range(3):
                            v += DF[ci, i, j] * DP[cj, i, j]
                    Kacc[ci, cj] += v * V
    return nb.sum()


@njit(cache=True)
def _flush(c, e, nloc, gid, pair, Kacc, Facc, Macc, F_out, M_out, K_out, with_tangent):
    """Add the accumulated group forces and twist block of elements with the groups of element e
    into the chunk's outputs; reset the accumulators."""
    ng = nloc[e]
    for g in range(ng):
        gg = gid[e, g]
        for i in range(3):
            F_out[c, gg, i] += Facc[g, i]
            Facc[g, i] = 0.0
            for k in range(3):
                M_out[c, gg, i, k] += Macc[g, i, k]
                Macc[g, i, k] = 0.0
    if not with_tangent:
        return
    for gi in range(ng):
        for gj in range(ng):
            p = pair[e, gi, gj]
            for ri in range(6):
                a = 6 * gi + ri
                for rj in range(6):
                    b = 6 * gj + rj
                    K_out[c, p, ri, rj] += Kacc[a, b]
    for a in range(6 * ng):
        for b in range(6 * ng):
            Kacc[a, b] = 0.0


@njit(cache=True, inline="always")
def _corot_features(R, S, sig0, Ainv, mu, lam, Gl, Ul, ng, Xc, Lf, Rf):
    """Left/right features of the 6·ng twist columns of a corotational element, so that
    K_ij / V = Σ_k Lf[k, i] Rf[k, j]  (= ⟨X_i, Rᵀ dP[dF_j]⟩; fem.material_kernels.column_features).

    In the rotated frame X = Rᵀ dF: v column c: r_c G_γᵀ, ω column c: [r_c]^ Rᵀ U_γ with r_c the
    row c of R. Xc (9, 24): the columns X, row-major entries; column loops are branch-free
    (vectorisable)."""
    for g in range(ng):
        # Ũ = Rᵀ U
        u00 = R[0, 0] * Ul[g, 0, 0] + R[1, 0] * Ul[g, 1, 0] + R[2, 0] * Ul[g, 2, 0]
        u01 = R[0, 0] * Ul[g, 0, 1] + R[1, 0] * Ul[g, 1, 1] + R[2, 0] * Ul[g, 2, 1]
        u02 = R[0, 0] * Ul[g, 0, 2] + R[1, 0] * Ul[g, 1, 2] + R[2, 0] * Ul[g, 2, 2]
        u10 = R[0, 1] * Ul[g, 0, 0] + R[1, 1] * Ul[g, 1, 0] + R[2, 1] * Ul[g, 2, 0]
        u11 = R[0, 1] * Ul[g, 0, 1] + R[1, 1] * Ul[g, 1, 1] + R[2, 1] * Ul[g, 2, 1]
        u12 = R[0, 1] * Ul[g, 0, 2] + R[1, 1] * Ul[g, 1, 2] + R[2, 1] * Ul[g, 2, 2]
        u20 = R[0, 2] * Ul[g, 0, 0] + R[1, 2] * Ul[g, 1, 0] + R[2, 2] * Ul[g, 2, 0]
        u21 = R[0, 2] * Ul[g, 0, 1] + R[1, 2] * Ul[g, 1, 1] + R[2, 2] * Ul[g, 2, 1]
        u22 = R[0, 2] * Ul[g, 0, 2] + R[1, 2] * Ul[g, 1, 2] + R[2, 2] * Ul[g, 2, 2]
        g0, g1, g2 = Gl[g, 0], Gl[g, 1], Gl[g, 2]
        for cc in range(3):
            r0, r1, r2 = R[cc, 0], R[cc, 1], R[cc, 2]
            col = 6 * g + cc  # X = r gᵀ
            Xc[0, col], Xc[1, col], Xc[2, col] = r0 * g0, r0 * g1, r0 * g2
            Xc[3, col], Xc[4, col], Xc[5, col] = r1 * g0, r1 * g1, r1 * g2
            Xc[6, col], Xc[7, col], Xc[8, col] = r2 * g0, r2 * g1, r2 * g2
            col += 3  # X = [r]^ Ũ: column j = r × Ũ[:, j]
            Xc[0, col] = r1 * u20 - r2 * u10
            Xc[3, col] = r2 * u00 - r0 * u20
            Xc[6, col] = r0 * u10 - r1 * u00
            Xc[1, col] = r1 * u21 - r2 * u11
            Xc[4, col] = r2 * u01 - r0 * u21
            Xc[7, col] = r0 * u11 - r1 * u01
            Xc[2, col] = r1 * u22 - r2 * u12
            Xc[5, col] = r2 * u02 - r0 * u22
            Xc[8, col] = r0 * u12 - r1 * u02
    column_features(S, sig0, Ainv, mu, lam, 6 * ng, Xc, Lf, Rf)


@njit(cache=True)
def project_triangles(x, u, tris, tri_pair, tri_eff, loc, nloc, gid, pair, with_tangent, F_out, M_out, K_out):
    """Cavity volume gradients and Hessians per actuator pair k, projected like project_tets:
    F_out[k, γ] = Σ ∂V_k/∂x_a, M_out[k, γ] = Σ u_a (∂V_k/∂x_a)ᵀ, K_out[k, p] = Σ L_aᵀ ∂²V_k/∂x_a∂x_b L_b
    (each scaled by the pair efficiency). The pressure load is then −Σ_k p_k times these."""
    T = tris.shape[0]
    dV = np.empty((3, 3))
    H = np.empty((3, 3))
    B = np.empty((6, 6))
    for t in range(T):
        k = tri_pair[t]
        w = tri_eff[t] / 6.0
        for a in range(3):
            b = (a + 1) % 3
            cc = (a + 2) % 3
            xb = x[tris[t, b]]
            xc = x[tris[t, cc]]
            dV[a, 0] = w * (xb[1] * xc[2] - xb[2] * xc[1])
            dV[a, 1] = w * (xb[2] * xc[0] - xb[0] * xc[2])
            dV[a, 2] = w * (xb[0] * xc[1] - xb[1] * xc[0])
        for a in range(3):
            gg = gid[t, loc[t, a]]
            n = tris[t, a]
            for i in range(3):
                F_out[k, gg, i] += dV[a, i]
                for j in range(3):
                    M_out[k, gg, i, j] += u[n, i] * dV[a, j]
        if not with_tangent:
            continue
        # ∂(⅙ x_b × x_c)/∂x_b = −⅙[x_c]^, ∂/∂x_c = ⅙[x_b]^ (a, b, c cyclic)
        for a in range(3):
            for bb in range(3):
                if bb == a:
                    continue
                if bb == (a + 1) % 3:
                    v = x[tris[t, (a + 2) % 3]]
                    sgn = -w
                else:
                    v = x[tris[t, (a + 1) % 3]]
                    sgn = w
                # H = sgn [v]^
                H[0, 0] = 0.0
                H[0, 1] = -sgn * v[2]
                H[0, 2] = sgn * v[1]
                H[1, 0] = sgn * v[2]
                H[1, 1] = 0.0
                H[1, 2] = -sgn * v[0]
                H[2, 0] = -sgn * v[1]
                H[2, 1] = sgn * v[0]
                H[2, 2] = 0.0
                ua = u[tris[t, a]]
                ub = u[tris[t, bb]]
                _rigid_block(H, ua, ub, B)
                p = pair[t, loc[t, a], loc[t, bb]]
                for i in range(6):
                    for j in range(6):
                        K_out[k, p, i, j] += B[i, j]


@njit(cache=True, inline="always")
def _rigid_block(H, ua, ub, B):
    """B = L_aᵀ H L_b with L = [I, −[u]^]: [[H, −H[u_b]^], [[u_a]^H, −[u_a]^H[u_b]^]]."""
    # HU = H [u_b]^ ; columns of [u]^: (0, u2, −u1), (−u2, 0, u0), (u1, −u0, 0)
    for i in range(3):
        h0, h1, h2 = H[i, 0], H[i, 1], H[i, 2]
        B[i, 0], B[i, 1], B[i, 2] = h0, h1, h2
        B[i, 3] = -(h1 * ub[2] - h2 * ub[1])
        B[i, 4] = -(-h0 * ub[2] + h2 * ub[0])
        B[i, 5] = -(h0 * ub[1] - h1 * ub[0])
    # rows 3..5: [u_a]^ times rows 0..2 (rows of [u]^: (0, −u2, u1), (u2, 0, −u0), (−u1, u0, 0))
    for j in range(6):
        r0, r1, r2 = B[0, j], B[1, j], B[2, j]
        B[3, j] = -ua[2] * r1 + ua[1] * r2
        B[4, j] = ua[2] * r0 - ua[0] * r2
        B[5, j] = -ua[1] * r0 + ua[0] * r1


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def element_group_wrenches(material, x, u, tets, grad, vol, mu, lam, loc, nloc, F_out, M_out):
    """Per element and local group γ: V P G_γ (F_out (M, 4, 3)) and V U_γ Pᵀ (M_out (M, 4, 3, 3)),
    the element's share of project_tets' group forces (for hyper-reduction training).
    Returns the number of inverted elements."""
    M = tets.shape[0]
    bad = np.zeros(M, dtype=np.int64)
    for e in prange(M):
        F = np.empty((3, 3))
        P = np.empty((3, 3))
        R = np.empty((3, 3))
        S = np.empty((3, 3))
        sig0 = np.empty((3, 3))
        Ainv = np.empty((3, 3))
        X = np.empty((3, 3))
        C = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                s = 0.0
                for a in range(4):
                    s += x[tets[e, a], i] * grad[e, a, j]
                F[i, j] = s
        ok = material_state(material, F, mu, lam, P, R, S, sig0, Ainv, X, C, False)
        if material == MATERIAL_NEOHOOKEAN and not ok:
            bad[e] = 1
            continue
        V = vol[e]
        for g in range(4):
            for i in range(3):
                F_out[e, g, i] = 0.0
                for k in range(3):
                    M_out[e, g, i, k] = 0.0
        for a in range(4):
            g = loc[e, a]
            n = tets[e, a]
            # f_a = V P ∇N_a; M += u_a f_aᵀ
            f0 = V * (P[0, 0] * grad[e, a, 0] + P[0, 1] * grad[e, a, 1] + P[0, 2] * grad[e, a, 2])
            f1 = V * (P[1, 0] * grad[e, a, 0] + P[1, 1] * grad[e, a, 1] + P[1, 2] * grad[e, a, 2])
            f2 = V * (P[2, 0] * grad[e, a, 0] + P[2, 1] * grad[e, a, 1] + P[2, 2] * grad[e, a, 2])
            F_out[e, g, 0] += f0
            F_out[e, g, 1] += f1
            F_out[e, g, 2] += f2
            for i in range(3):
                ui = u[n, i]
                M_out[e, g, i, 0] += ui * f0
                M_out[e, g, i, 1] += ui * f1
                M_out[e, g, i, 2] += ui * f2
    return bad.sum()
