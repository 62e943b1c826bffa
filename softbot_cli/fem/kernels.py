"""Compiled element kernels (numba, `cache=True`): the fast path of every hot force field.

The numpy kernels next to this module (corotational.py, neohookean.py, cavity.py) are the
reference formulation: readable, batched, FD-tested. The kernels here compute the same forces and
consistent tangents element by element, in registers, writing into preallocated arrays;
tests/test_perf_equivalence.py checks them against the reference to 1e-10 relative.

Both materials are written as a first Piola stress P(F) and its directional derivative dP[dF]:

- corotational (linear) — f_a = R K0 (Rᵀ x − X) equals V P ∇N_a with P = R σ(RᵀF − I),
  σ(E) = μ (E + Eᵀ) + λ tr(E) I, R the polar rotation of F (this is the 'fixed corotated'
  energy μ‖F − R‖² + λ/2 tr(RᵀF − I)², so the consistent tangent is symmetric). With
  F = R S, δR = R [w]^, w = A⁻¹ vee(X − Xᵀ), A = tr(S) I − S, X = Rᵀ dF:
      Rᵀ dP = [w]^ σ₀ + σ(X − [w]^ S),   σ₀ = σ(S − I).
- Neo-Hookean — P = μ (F − F⁻ᵀ) + λ ln J F⁻ᵀ,
      dP = μ dF + (μ − λ ln J) F⁻ᵀ dFᵀ F⁻ᵀ + λ tr(F⁻¹ dF) F⁻ᵀ.

The element tangent is then K[(a,i),(b,k)] = V (dP[e_k ∇N_bᵀ] ∇N_a)_i.

Polar decomposition: Higham's Newton iteration X ← ½(γX + γ⁻¹X⁻ᵀ), γ = |det X|^(−1/3), from
X = F, stopped when the update is below 1e-9 (the error is then ~1e-18: quadratic convergence);
det F ≤ 0 (an inverted element) falls back to the SVD with the reflection fix of the reference.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

MATERIAL_COROTATIONAL = 0
MATERIAL_NEOHOOKEAN = 1


# --- 3×3 helpers (scratch arrays passed in: no allocation inside element loops) ------------------


@njit(cache=True, inline="always")
def det3(A):
    return (A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
            - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
            + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]))


@njit(cache=True, inline="always")
def cofactor3(A, C):
    """C = cofactor matrix of A (A⁻ᵀ = C / det A)."""
    C[0, 0] = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    C[0, 1] = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    C[0, 2] = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    C[1, 0] = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    C[1, 1] = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    C[1, 2] = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    C[2, 0] = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    C[2, 1] = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    C[2, 2] = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]


@njit(cache=True, inline="always")
def polar3(F, R, X, C):
    """Rotation R of F = R U (det R = +1). X, C: 3×3 scratch. Returns False if F was inverted
    (det F ≤ 0; R then comes from the SVD with the reference's reflection fix)."""
    x0, x1, x2 = F[0, 0], F[0, 1], F[0, 2]
    x3, x4, x5 = F[1, 0], F[1, 1], F[1, 2]
    x6, x7, x8 = F[2, 0], F[2, 1], F[2, 2]
    d = x0 * (x4 * x8 - x5 * x7) - x1 * (x3 * x8 - x5 * x6) + x2 * (x3 * x7 - x4 * x6)
    if not d > 0.0:
        _polar_svd(F, R)
        return False
    for it in range(40):
        c0 = x4 * x8 - x5 * x7
        c1 = x5 * x6 - x3 * x8
        c2 = x3 * x7 - x4 * x6
        c3 = x2 * x7 - x1 * x8
        c4 = x0 * x8 - x2 * x6
        c5 = x1 * x6 - x0 * x7
        c6 = x1 * x5 - x2 * x4
        c7 = x2 * x3 - x0 * x5
        c8 = x0 * x4 - x1 * x3
        d = x0 * c0 + x1 * c1 + x2 * c2
        if it == 0:  # determinant scaling once: the iterate then has det ≈ 1
            g = np.cbrt(d)
            a = 0.5 / g
            b = 0.5 * g / d
        else:
            a = 0.5
            b = 0.5 / d
        y0 = a * x0 + b * c0
        y1 = a * x1 + b * c1
        y2 = a * x2 + b * c2
        y3 = a * x3 + b * c3
        y4 = a * x4 + b * c4
        y5 = a * x5 + b * c5
        y6 = a * x6 + b * c6
        y7 = a * x7 + b * c7
        y8 = a * x8 + b * c8
        diff = (abs(y0 - x0) + abs(y1 - x1) + abs(y2 - x2) + abs(y3 - x3) + abs(y4 - x4)
                + abs(y5 - x5) + abs(y6 - x6) + abs(y7 - x7) + abs(y8 - x8))
        x0, x1, x2, x3, x4, x5, x6, x7, x8 = y0, y1, y2, y3, y4, y5, y6, y7, y8
        if diff <= 1e-7 and it > 0:  # quadratic convergence: the error is now ≲ 1e-14
            break
    R[0, 0], R[0, 1], R[0, 2] = x0, x1, x2
    R[1, 0], R[1, 1], R[1, 2] = x3, x4, x5
    R[2, 0], R[2, 1], R[2, 2] = x6, x7, x8
    return True


@njit(cache=True)
def _polar_svd(F, R):
    U, _, Vt = np.linalg.svd(F)
    Rm = U @ Vt
    if det3(Rm) < 0.0:
        for i in range(3):
            U[i, 2] = -U[i, 2]
        Rm = U @ Vt
    for i in range(3):
        for j in range(3):
            R[i, j] = Rm[i, j]


@njit(cache=True, inline="always")
def inv3(A, Ainv):
    cofactor3(A, Ainv)  # cofactor (transposed below)
    d = det3(A)
    for i in range(3):
        for j in range(i + 1, 3):
            t = Ainv[i, j]
            Ainv[i, j] = Ainv[j, i] / d
            Ainv[j, i] = t / d
        Ainv[i, i] = Ainv[i, i] / d


# --- material state and tangent operator ---------------------------------------------------------


@njit(cache=True, inline="always")
def material_state(material, F, mu, lam, P, R, S, sig0, Ainv, X, C):
    """Stress P(F) and the per-element data its tangent needs. Returns False when the element is
    inverted (corotational: handled by the SVD branch; Neo-Hookean: det F ≤ 0 is an error).

    corotational: R (polar rotation), S = RᵀF, sig0 = σ(S − I), Ainv = (tr S I − S)⁻¹.
    Neo-Hookean: R ← F⁻ᵀ, S[0,0] ← ln J (only those are needed)."""
    if material == MATERIAL_COROTATIONAL:
        ok = polar3(F, R, X, C)
        for i in range(3):
            for j in range(3):
                S[i, j] = R[0, i] * F[0, j] + R[1, i] * F[1, j] + R[2, i] * F[2, j]
        tr = S[0, 0] + S[1, 1] + S[2, 2] - 3.0
        for i in range(3):
            for j in range(3):
                sig0[i, j] = mu * (S[i, j] + S[j, i])
            sig0[i, i] += lam * tr - 2.0 * mu
        trS = S[0, 0] + S[1, 1] + S[2, 2]
        for i in range(3):
            for j in range(3):
                X[i, j] = -S[i, j]
            X[i, i] += trS
        inv3(X, Ainv)
        for i in range(3):
            for j in range(3):
                P[i, j] = R[i, 0] * sig0[0, j] + R[i, 1] * sig0[1, j] + R[i, 2] * sig0[2, j]
        return True
    d = det3(F)
    if not d > 0.0:
        return False
    cofactor3(F, C)
    lnJ = np.log(d)
    for i in range(3):
        for j in range(3):
            R[i, j] = C[i, j] / d  # F⁻ᵀ
            P[i, j] = mu * (F[i, j] - R[i, j]) + lam * lnJ * R[i, j]
    S[0, 0] = lnJ
    return True


@njit(cache=True, inline="always")
def material_tangent(material, mu, lam, R, S, sig0, Ainv, dF, dP, X, Y):
    """dP = ∂P/∂F [dF] at the state from material_state (dF is not modified). X, Y: 3×3 scratch."""
    if material == MATERIAL_COROTATIONAL:
        # X = Rᵀ dF
        for i in range(3):
            for j in range(3):
                X[i, j] = R[0, i] * dF[0, j] + R[1, i] * dF[1, j] + R[2, i] * dF[2, j]
        v0 = X[2, 1] - X[1, 2]
        v1 = X[0, 2] - X[2, 0]
        v2 = X[1, 0] - X[0, 1]
        w0 = Ainv[0, 0] * v0 + Ainv[0, 1] * v1 + Ainv[0, 2] * v2
        w1 = Ainv[1, 0] * v0 + Ainv[1, 1] * v1 + Ainv[1, 2] * v2
        w2 = Ainv[2, 0] * v0 + Ainv[2, 1] * v1 + Ainv[2, 2] * v2
        # Y = X − [w]^ S, dP̃ = [w]^ sig0 + σ(Y), rows of [w]^: (0, −w2, w1), (w2, 0, −w0), (−w1, w0, 0)
        for j in range(3):
            X[0, j] -= -w2 * S[1, j] + w1 * S[2, j]
            X[1, j] -= w2 * S[0, j] - w0 * S[2, j]
            X[2, j] -= -w1 * S[0, j] + w0 * S[1, j]
        tr = X[0, 0] + X[1, 1] + X[2, 2]
        # Y = dP̃, then dP = R dP̃
        for j in range(3):
            a0 = -w2 * sig0[1, j] + w1 * sig0[2, j]
            a1 = w2 * sig0[0, j] - w0 * sig0[2, j]
            a2 = -w1 * sig0[0, j] + w0 * sig0[1, j]
            Y[0, j] = a0 + mu * (X[0, j] + X[j, 0])
            Y[1, j] = a1 + mu * (X[1, j] + X[j, 1])
            Y[2, j] = a2 + mu * (X[2, j] + X[j, 2])
        for i in range(3):
            Y[i, i] += lam * tr
        for i in range(3):
            for j in range(3):
                dP[i, j] = R[i, 0] * Y[0, j] + R[i, 1] * Y[1, j] + R[i, 2] * Y[2, j]
        return
    # Neo-Hookean, R = F⁻ᵀ, S[0,0] = ln J
    c = mu - lam * S[0, 0]
    # tr(F⁻¹ dF) = Σ_ij F⁻ᵀ_ij dF_ij
    t = 0.0
    for i in range(3):
        for j in range(3):
            t += R[i, j] * dF[i, j]
    # M = dFᵀ F⁻ᵀ, then F⁻ᵀ M
    for i in range(3):
        for j in range(3):
            X[i, j] = dF[0, i] * R[0, j] + dF[1, i] * R[1, j] + dF[2, i] * R[2, j]
    for i in range(3):
        for j in range(3):
            dP[i, j] = (mu * dF[i, j] + c * (R[i, 0] * X[0, j] + R[i, 1] * X[1, j] + R[i, 2] * X[2, j])
                        + lam * t * R[i, j])


# --- full model: element forces and tangents, scattered into CSR data -----------------------------


@njit(cache=True, inline="always")
def _tet_element(material, x, tets, grad, vol, mu, lam, e, xe, F, P, R, S, sig0, Ainv, X, C, dF, dP,
                 fe, Ke, with_tangent):
    """Force fe (4, 3) and, if asked, tangent Ke (12, 12) of tet e. Returns the state status."""
    for a in range(4):
        n = tets[e, a]
        for i in range(3):
            xe[a, i] = x[n, i]
    for i in range(3):
        for j in range(3):
            F[i, j] = (xe[0, i] * grad[e, 0, j] + xe[1, i] * grad[e, 1, j] + xe[2, i] * grad[e, 2, j]
                       + xe[3, i] * grad[e, 3, j])
    ok = material_state(material, F, mu, lam, P, R, S, sig0, Ainv, X, C)
    if material == MATERIAL_NEOHOOKEAN and not ok:
        return False
    V = vol[e]
    for a in range(4):
        for i in range(3):
            fe[a, i] = V * (P[i, 0] * grad[e, a, 0] + P[i, 1] * grad[e, a, 1] + P[i, 2] * grad[e, a, 2])
    if not with_tangent:
        return True
    for b in range(4):
        for k in range(3):
            for i in range(3):
                for j in range(3):
                    dF[i, j] = grad[e, b, j] if i == k else 0.0
            material_tangent(material, mu, lam, R, S, sig0, Ainv, dF, dP, X, C)
            col = 3 * b + k
            for a in range(4):
                for i in range(3):
                    Ke[3 * a + i, col] = V * (dP[i, 0] * grad[e, a, 0] + dP[i, 1] * grad[e, a, 1]
                                              + dP[i, 2] * grad[e, a, 2])
    return True


@njit(cache=True, parallel=True)
def tet_forces_tangents(material, x, tets, grad, vol, mu, lam, f_out, K_out, with_tangent):
    """Element forces f_out (M, 4, 3) and tangents K_out (M, 12, 12) (reference layout).
    Returns the number of inverted elements (Neo-Hookean: an error for the caller)."""
    M = tets.shape[0]
    bad = np.zeros(M, dtype=np.int64)
    nchunk = 64
    for c in prange(nchunk):
        xe = np.empty((4, 3))
        F = np.empty((3, 3)); P = np.empty((3, 3)); R = np.empty((3, 3)); S = np.empty((3, 3))
        sig0 = np.empty((3, 3)); Ainv = np.empty((3, 3)); X = np.empty((3, 3)); C = np.empty((3, 3))
        dF = np.empty((3, 3)); dP = np.empty((3, 3)); fe = np.empty((4, 3)); Ke = np.empty((12, 12))
        for e in range(c * M // nchunk, (c + 1) * M // nchunk):
            ok = _tet_element(material, x, tets, grad, vol, mu, lam, e, xe, F, P, R, S, sig0, Ainv, X, C,
                              dF, dP, fe, Ke, with_tangent)
            if not ok:
                bad[e] = 1
                continue
            for a in range(4):
                for i in range(3):
                    f_out[e, a, i] = fe[a, i]
            if with_tangent:
                for p in range(12):
                    for q in range(12):
                        K_out[e, p, q] = Ke[p, q]
    return bad.sum()


@njit(cache=True, parallel=True)
def tet_assemble(material, x, tets, grad, vol, mu, lam, color_ptr, color_elems, dof_scatter, K_scatter,
                 g_out, K_data, with_tangent):
    """Full-model assembly in one pass: nodal forces g_out (3N,) += Σ f_e and CSR data
    K_data[K_scatter[e, p, q]] += K_e[p, q] (slot −1: a fixed dof, dropped). Elements are processed
    colour by colour (no two elements of a colour share a node), so the scatter has no races.
    Returns the number of inverted elements."""
    bad = 0
    n_colors = color_ptr.shape[0] - 1
    for col in range(n_colors):
        lo = color_ptr[col]
        hi = color_ptr[col + 1]
        nchunk = 16
        nb = np.zeros(nchunk, dtype=np.int64)
        for c in prange(nchunk):
            xe = np.empty((4, 3))
            F = np.empty((3, 3)); P = np.empty((3, 3)); R = np.empty((3, 3)); S = np.empty((3, 3))
            sig0 = np.empty((3, 3)); Ainv = np.empty((3, 3)); X = np.empty((3, 3)); C = np.empty((3, 3))
            dF = np.empty((3, 3)); dP = np.empty((3, 3)); fe = np.empty((4, 3)); Ke = np.empty((12, 12))
            n = hi - lo
            for idx in range(lo + c * n // nchunk, lo + (c + 1) * n // nchunk):
                e = color_elems[idx]
                ok = _tet_element(material, x, tets, grad, vol, mu, lam, e, xe, F, P, R, S, sig0, Ainv, X,
                                  C, dF, dP, fe, Ke, with_tangent)
                if not ok:
                    nb[c] += 1
                    continue
                for a in range(4):
                    for i in range(3):
                        g_out[dof_scatter[e, 3 * a + i]] += fe[a, i]
                if with_tangent:
                    for p in range(12):
                        for q in range(12):
                            s = K_scatter[e, p, q]
                            if s >= 0:
                                K_data[s] += Ke[p, q]
        bad += nb.sum()
    return bad


@njit(cache=True)
def scatter_blocks(blocks, scatter, dofs, f, g_out, K_data, with_tangent):
    """Serial scatter of small-field element vectors f (E, m) into g_out[dofs] and blocks (E, m, m)
    into K_data[scatter] (slot −1 dropped): springs and pressure triangles."""
    E = f.shape[0]
    m = f.shape[1]
    for e in range(E):
        for p in range(m):
            g_out[dofs[e, p]] += f[e, p]
        if with_tangent:
            for p in range(m):
                for q in range(m):
                    s = scatter[e, p, q]
                    if s >= 0:
                        K_data[s] += blocks[e, p, q]


def greedy_coloring(conn: np.ndarray, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Colour elements so that no two elements of one colour share a node.
    Returns (color_ptr (n_colors + 1,), elements ordered by colour)."""
    colors = _greedy_coloring(np.ascontiguousarray(conn, dtype=np.int64), n_nodes)
    order = np.argsort(colors, kind="stable")
    counts = np.bincount(colors)
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return ptr, order.astype(np.int64)


@njit(cache=True)
def _greedy_coloring(conn, n_nodes):
    M = conn.shape[0]
    k = conn.shape[1]
    colors = np.empty(M, dtype=np.int64)
    # node_mask[n] = bit set of colours already used at node n (up to 63 colours; overflow → ext)
    used = np.zeros((n_nodes, 2), dtype=np.uint64)
    for e in range(M):
        m0 = np.uint64(0)
        m1 = np.uint64(0)
        for a in range(k):
            m0 |= used[conn[e, a], 0]
            m1 |= used[conn[e, a], 1]
        c = 0
        while c < 128:
            if c < 64:
                if not (m0 >> np.uint64(c)) & np.uint64(1):
                    break
            else:
                if not (m1 >> np.uint64(c - 64)) & np.uint64(1):
                    break
            c += 1
        colors[e] = c
        for a in range(k):
            if c < 64:
                used[conn[e, a], 0] |= np.uint64(1) << np.uint64(c)
            else:
                used[conn[e, a], 1] |= np.uint64(1) << np.uint64(c - 64)
    return colors


# --- reduced model: element forces and tangents projected onto rigid node groups ------------------
#
# The beam mapping moves every node n of a group γ (the nodes sharing one barycentric frame, i.e.
# one rest plane of a layered mesh) rigidly: δx_n = v_γ + ω_γ × u_n, u_n = x_n − t_γ. Over one
# element, with G_γ = Σ_{a∈γ} ∇N_a and U_γ = Σ_{a∈γ} u_a ∇N_aᵀ, the deformation gradient changes by
#     dF = Σ_γ (v_γ G_γᵀ + [ω_γ]^ U_γ),
# so the element's force and tangent in the twists (v_γ, ω_γ) of its ≤ 4 groups are
#     force on γ:   V P G_γ                         (Σ_{a∈γ} f_a)
#     M_γ:          V U_γ Pᵀ                        (Σ_{a∈γ} u_a f_aᵀ; moment = vee(M_γᵀ − M_γ))
#     tangent:      K[(γ,c),(γ',c')] = V ⟨dF_(γ,c), dP[dF_(γ',c')]⟩
# with dF_(γ, c) = e_c G_γᵀ (c < 3) or [e_{c−3}]^ U_γ (c ≥ 3). This is Lᵀ K_e L of the element
# tangent K_e with the rigid maps L of its nodes, accumulated per ordered group pair — the reduced
# tangent never forms the 3N × 3N matrix.


@njit(cache=True, parallel=True)
def project_tets(material, x, u, tets, grad, vol, mu, lam, loc, nloc, gid, pair, n_chunks, with_tangent,
                 F_out, M_out, K_out):
    """Accumulate per chunk c: F_out[c, γ] (3), M_out[c, γ] (3×3) and, if with_tangent,
    K_out[c, p] (6×6) of every ordered group pair p. loc (M, 4): local group of each node;
    nloc (M,): groups of the element; gid (M, 4): global group of each local group;
    pair (M, 4, 4): global pair index of local groups (i, j). Returns the number of inverted
    elements (Neo-Hookean: the caller raises)."""
    M = tets.shape[0]
    nb = np.zeros(n_chunks, dtype=np.int64)
    for c in prange(n_chunks):
        xe = np.empty((4, 3))
        F = np.empty((3, 3)); P = np.empty((3, 3)); R = np.empty((3, 3)); S = np.empty((3, 3))
        sig0 = np.empty((3, 3)); Ainv = np.empty((3, 3)); X = np.empty((3, 3)); C = np.empty((3, 3))
        Gl = np.empty((4, 3)); Ul = np.empty((4, 3, 3))
        DF = np.empty((24, 3, 3)); DP = np.empty((24, 3, 3))
        for e in range(c * M // n_chunks, (c + 1) * M // n_chunks):
            for a in range(4):
                n = tets[e, a]
                for i in range(3):
                    xe[a, i] = x[n, i]
            for i in range(3):
                for j in range(3):
                    F[i, j] = (xe[0, i] * grad[e, 0, j] + xe[1, i] * grad[e, 1, j]
                               + xe[2, i] * grad[e, 2, j] + xe[3, i] * grad[e, 3, j])
            ok = material_state(material, F, mu, lam, P, R, S, sig0, Ainv, X, C)
            if material == MATERIAL_NEOHOOKEAN and not ok:
                nb[c] += 1
                continue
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
                gg = gid[e, g]
                for i in range(3):
                    F_out[c, gg, i] += V * (P[i, 0] * Gl[g, 0] + P[i, 1] * Gl[g, 1] + P[i, 2] * Gl[g, 2])
                for i in range(3):
                    for k in range(3):
                        M_out[c, gg, i, k] += V * (Ul[g, i, 0] * P[k, 0] + Ul[g, i, 1] * P[k, 1]
                                                   + Ul[g, i, 2] * P[k, 2])
            if not with_tangent:
                continue
            ncol = 6 * ng
            for g in range(ng):
                for cc in range(3):
                    D = DF[6 * g + cc]
                    for i in range(3):
                        for j in range(3):
                            D[i, j] = Gl[g, j] if i == cc else 0.0
                    # [e_c]^ U: rows of [e_0]^ = (0,0,0),(0,0,−1),(0,1,0); etc.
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
                gi = ci // 6
                ri = ci % 6
                for cj in range(ci, ncol):
                    gj = cj // 6
                    rj = cj % 6
                    v = 0.0
                    for i in range(3):
                        for j in range(3):
                            v += DF[ci, i, j] * DP[cj, i, j]
                    v *= V
                    K_out[c, pair[e, gi, gj], ri, rj] += v
                    if cj != ci:
                        K_out[c, pair[e, gj, gi], rj, ri] += v
    return nb.sum()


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
                H[0, 0] = 0.0; H[0, 1] = -sgn * v[2]; H[0, 2] = sgn * v[1]
                H[1, 0] = sgn * v[2]; H[1, 1] = 0.0; H[1, 2] = -sgn * v[0]
                H[2, 0] = -sgn * v[1]; H[2, 1] = sgn * v[0]; H[2, 2] = 0.0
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
