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

Polar decomposition: Higham's Newton iteration X ← ½(γX + γ⁻¹X⁻ᵀ) from X = F (γ = |det X|^(−1/3)
on the first step when det F is far from 1), stopped when the update is below 1e-6 in the sum of
absolute entries (quadratic convergence: the error is then ~½·1e-12, and the element forces
agree with the SVD reference to ≲ 1e-12 relative);
det F ≤ 0 (an inverted element) falls back to the SVD with the reflection fix of the reference.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

MATERIAL_COROTATIONAL = 0
MATERIAL_NEOHOOKEAN = 1
# LLVM may contract to FMA and reassociate sums (≈1e-16 relative changes); no nnan/ninf, so the
# det F ≤ 0 and non-finite checks keep their meaning.
FASTMATH = {"contract", "reassoc", "nsz", "arcp"}


def readonly(a: np.ndarray) -> np.ndarray:
    """A read-only, C-contiguous view of `a` (no copy when `a` is contiguous). numba compiles a kernel
    once per argument type, and a writable and a read-only array are different types: the cached
    meshes are read-only, Newton iterates are not, and each extra specialisation of the assembly
    kernels costs about a minute of compiling on a cold cache. Kernel inputs go through this."""
    view = np.ascontiguousarray(a).view()
    view.flags.writeable = False
    return view


# --- 3×3 helpers (scratch arrays passed in: no allocation inside element loops) ------------------


@njit(cache=True, inline="always")
def det3(A):
    return (
        A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
        - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
        + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])
    )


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
        if it == 0 and abs(d - 1.0) > 0.2:  # determinant scaling once, for large volume change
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
        diff = (
            abs(y0 - x0)
            + abs(y1 - x1)
            + abs(y2 - x2)
            + abs(y3 - x3)
            + abs(y4 - x4)
            + abs(y5 - x5)
            + abs(y6 - x6)
            + abs(y7 - x7)
            + abs(y8 - x8)
        )
        x0, x1, x2, x3, x4, x5, x6, x7, x8 = y0, y1, y2, y3, y4, y5, y6, y7, y8
        if diff <= 1e-6:  # quadratic convergence: the error of X is now ~½ diff² ≲ 1e-12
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
    d = 1.0 / det3(A)
    for i in range(3):
        for j in range(i + 1, 3):
            t = Ainv[i, j]
            Ainv[i, j] = Ainv[j, i] * d
            Ainv[j, i] = t * d
        Ainv[i, i] = Ainv[i, i] * d


# --- material state and tangent operator ---------------------------------------------------------


@njit(cache=True, inline="always")
def material_state(material, F, mu, lam, P, R, S, sig0, Ainv, X, C, with_tangent=True):
    """Stress P(F) and the per-element data its tangent needs. Returns False when the element is
    inverted (corotational: handled by the SVD branch; Neo-Hookean: det F ≤ 0 is an error).

    corotational: R (polar rotation), S = RᵀF, sig0 = σ(S − I), Ainv = (tr S I − S)⁻¹ (only
    with_tangent).
    Neo-Hookean: R ← F⁻ᵀ, S[0,0] ← ln J (only those are needed)."""
    if material == MATERIAL_COROTATIONAL:
        polar3(F, R, X, C)  # inverted elements: the SVD branch with the reference's reflection fix
        for i in range(3):
            for j in range(3):
                S[i, j] = R[0, i] * F[0, j] + R[1, i] * F[1, j] + R[2, i] * F[2, j]
        tr = S[0, 0] + S[1, 1] + S[2, 2] - 3.0
        for i in range(3):
            for j in range(3):
                sig0[i, j] = mu * (S[i, j] + S[j, i])
            sig0[i, i] += lam * tr - 2.0 * mu
        if with_tangent:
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
            dP[i, j] = (
                mu * dF[i, j] + c * (R[i, 0] * X[0, j] + R[i, 1] * X[1, j] + R[i, 2] * X[2, j]) + lam * t * R[i, j]
            )


# --- full model: element forces and tangents, scattered into CSR data -----------------------------


@njit(cache=True, inline="always")
def _tet_element(
    material, x, tets, grad, vol, mu, lam, e, xe, F, P, R, S, sig0, Ainv, X, C, dF, dP, fe, Ke, with_tangent, Xc, Lf, Rf
):
    """Force fe (n, 3) and, if asked, tangent Ke (3n, 3n) of element e with n = tets.shape[1] nodes,
    integrated over its Q = len(grad) // len(tets) quadrature points (linear tets: Q = 1; the
    rest data of point q of element e is at row e·Q + q of grad (·, n, 3) and vol (·,): its shape
    gradients and weight). Returns the state status."""
    n = tets.shape[1]
    nq = grad.shape[0] // tets.shape[0]
    for a in range(n):
        nd = tets[e, a]
        for i in range(3):
            xe[a, i] = x[nd, i]
    for qp in range(nq):  # the first point assigns fe and Ke, the others add to them
        s = e * nq + qp
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for a in range(n):
                    acc += xe[a, i] * grad[s, a, j]
                F[i, j] = acc
        ok = material_state(material, F, mu, lam, P, R, S, sig0, Ainv, X, C, with_tangent)
        if material == MATERIAL_NEOHOOKEAN and not ok:
            return False
        V = vol[s]
        for a in range(n):
            for i in range(3):
                v = V * (P[i, 0] * grad[s, a, 0] + P[i, 1] * grad[s, a, 1] + P[i, 2] * grad[s, a, 2])
                fe[a, i] = v if qp == 0 else fe[a, i] + v
        if not with_tangent:
            continue
        if material == MATERIAL_COROTATIONAL:
            # columns dF = e_k ∇N_bᵀ: in the rotated frame X = r_k ∇N_bᵀ (r_k: row k of R)
            for b in range(n):
                g0, g1, g2 = grad[s, b, 0], grad[s, b, 1], grad[s, b, 2]
                for k in range(3):
                    col = 3 * b + k
                    r0, r1, r2 = R[k, 0], R[k, 1], R[k, 2]
                    Xc[0, col], Xc[1, col], Xc[2, col] = r0 * g0, r0 * g1, r0 * g2
                    Xc[3, col], Xc[4, col], Xc[5, col] = r1 * g0, r1 * g1, r1 * g2
                    Xc[6, col], Xc[7, col], Xc[8, col] = r2 * g0, r2 * g1, r2 * g2
            _column_features(S, sig0, Ainv, mu, lam, 3 * n, Xc, Lf, Rf)
            for ci in range(3 * n):
                l0, l1, l2, l3, l4 = V * Lf[0, ci], V * Lf[1, ci], V * Lf[2, ci], V * Lf[3, ci], V * Lf[4, ci]
                l5, l6, l7, l8, l9 = V * Lf[5, ci], V * Lf[6, ci], V * Lf[7, ci], V * Lf[8, ci], V * Lf[9, ci]
                for cj in range(3 * n):
                    v = (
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
                    Ke[ci, cj] = v if qp == 0 else Ke[ci, cj] + v
            continue
        for b in range(n):
            for k in range(3):
                for i in range(3):
                    for j in range(3):
                        dF[i, j] = grad[s, b, j] if i == k else 0.0
                material_tangent(material, mu, lam, R, S, sig0, Ainv, dF, dP, X, C)
                col = 3 * b + k
                for a in range(n):
                    for i in range(3):
                        v = V * (dP[i, 0] * grad[s, a, 0] + dP[i, 1] * grad[s, a, 1] + dP[i, 2] * grad[s, a, 2])
                        Ke[3 * a + i, col] = v if qp == 0 else Ke[3 * a + i, col] + v
    return True


@njit(cache=True)
def _element_scratch(n):
    """Scratch arrays of _tet_element for elements of n nodes."""
    m = 3 * n
    return (
        np.empty((n, 3)),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((n, 3)),
        np.empty((m, m)),
        np.empty((9, m)),
        np.empty((10, m)),
        np.empty((10, m)),
    )


@njit(cache=True, parallel=True)
def tet_forces_tangents(material, x, tets, grad, vol, mu, lam, f_out, K_out, with_tangent):
    """Element forces f_out (M, n, 3) and tangents K_out (M, 3n, 3n) (reference layout).
    Returns the number of inverted elements (Neo-Hookean: an error for the caller)."""
    M, n = tets.shape
    bad = np.zeros(M, dtype=np.int64)
    nchunk = 64
    for c in prange(nchunk):
        xe, F, P, R, S, sig0, Ainv, X, C, dF, dP, fe, Ke, Xc, Lf, Rf = _element_scratch(n)
        for e in range(c * M // nchunk, (c + 1) * M // nchunk):
            ok = _tet_element(
                material,
                x,
                tets,
                grad,
                vol,
                mu,
                lam,
                e,
                xe,
                F,
                P,
                R,
                S,
                sig0,
                Ainv,
                X,
                C,
                dF,
                dP,
                fe,
                Ke,
                with_tangent,
                Xc,
                Lf,
                Rf,
            )
            if not ok:
                bad[e] = 1
                continue
            for a in range(n):
                for i in range(3):
                    f_out[e, a, i] = fe[a, i]
            if with_tangent:
                for p in range(3 * n):
                    for q in range(3 * n):
                        K_out[e, p, q] = Ke[p, q]
    return bad.sum()


@njit(cache=True, fastmath=FASTMATH)
def _assemble_one(
    material,
    x,
    tets,
    grad,
    vol,
    mu,
    lam,
    e,
    dof_scatter,
    K_scatter,
    g_out,
    K_data,
    with_tangent,
    xe,
    F,
    P,
    R,
    S,
    sig0,
    Ainv,
    X,
    C,
    dF,
    dP,
    fe,
    Ke,
    Xc,
    Lf,
    Rf,
):
    ok = _tet_element(
        material,
        x,
        tets,
        grad,
        vol,
        mu,
        lam,
        e,
        xe,
        F,
        P,
        R,
        S,
        sig0,
        Ainv,
        X,
        C,
        dF,
        dP,
        fe,
        Ke,
        with_tangent,
        Xc,
        Lf,
        Rf,
    )
    if not ok:
        return False
    n = tets.shape[1]
    for a in range(n):
        for i in range(3):
            g_out[dof_scatter[e, 3 * a + i]] += fe[a, i]
    if with_tangent:
        for p in range(3 * n):
            for q in range(3 * n):
                s = K_scatter[e, p, q]
                if s >= 0:
                    K_data[s] += Ke[p, q]
    return True


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def tet_assemble(
    material,
    x,
    tets,
    grad,
    vol,
    mu,
    lam,
    chunk_ptr,
    chunk_elems,
    boundary,
    dof_scatter,
    K_scatter,
    g_out,
    K_data,
    with_tangent,
):
    """Full-model assembly in one pass: nodal forces g_out (3N,) += Σ f_e and CSR data
    K_data[K_scatter[e, p, q]] += K_e[p, q] (slot −1: a fixed dof, dropped). The elements of
    chunk c (chunk_elems[chunk_ptr[c]:chunk_ptr[c + 1]]) touch no node of another chunk, so the
    chunks run in parallel without races; the `boundary` elements between chunks follow serially.
    Returns the number of inverted elements."""
    n_chunks = chunk_ptr.shape[0] - 1
    nb = np.zeros(n_chunks + 1, dtype=np.int64)
    for c in prange(n_chunks + 1):
        xe, F, P, R, S, sig0, Ainv, X, C, dF, dP, fe, Ke, Xc, Lf, Rf = _element_scratch(tets.shape[1])
        if c < n_chunks:
            for idx in range(chunk_ptr[c], chunk_ptr[c + 1]):
                if not _assemble_one(
                    material,
                    x,
                    tets,
                    grad,
                    vol,
                    mu,
                    lam,
                    chunk_elems[idx],
                    dof_scatter,
                    K_scatter,
                    g_out,
                    K_data,
                    with_tangent,
                    xe,
                    F,
                    P,
                    R,
                    S,
                    sig0,
                    Ainv,
                    X,
                    C,
                    dF,
                    dP,
                    fe,
                    Ke,
                    Xc,
                    Lf,
                    Rf,
                ):
                    nb[c] += 1
    xe, F, P, R, S, sig0, Ainv, X, C, dF, dP, fe, Ke, Xc, Lf, Rf = _element_scratch(tets.shape[1])
    for idx in range(boundary.shape[0]):
        if not _assemble_one(
            material,
            x,
            tets,
            grad,
            vol,
            mu,
            lam,
            boundary[idx],
            dof_scatter,
            K_scatter,
            g_out,
            K_data,
            with_tangent,
            xe,
            F,
            P,
            R,
            S,
            sig0,
            Ainv,
            X,
            C,
            dF,
            dP,
            fe,
            Ke,
            Xc,
            Lf,
            Rf,
        ):
            nb[n_chunks] += 1
    return nb.sum()


@njit(cache=True, inline="always", fastmath=FASTMATH)
def _neohookean_force4(e, x, tets, grad, vol, mu, lam, g_out):
    """Force of linear Neo-Hookean tet e added into g_out (3N,), in registers (the residual-only
    pass of the full model: no tangent, no scratch arrays). Returns 1 if det F ≤ 0, else 0."""
    n0, n1, n2, n3 = tets[e, 0], tets[e, 1], tets[e, 2], tets[e, 3]
    f00 = x[n0, 0] * grad[e, 0, 0] + x[n1, 0] * grad[e, 1, 0] + x[n2, 0] * grad[e, 2, 0] + x[n3, 0] * grad[e, 3, 0]
    f01 = x[n0, 0] * grad[e, 0, 1] + x[n1, 0] * grad[e, 1, 1] + x[n2, 0] * grad[e, 2, 1] + x[n3, 0] * grad[e, 3, 1]
    f02 = x[n0, 0] * grad[e, 0, 2] + x[n1, 0] * grad[e, 1, 2] + x[n2, 0] * grad[e, 2, 2] + x[n3, 0] * grad[e, 3, 2]
    f10 = x[n0, 1] * grad[e, 0, 0] + x[n1, 1] * grad[e, 1, 0] + x[n2, 1] * grad[e, 2, 0] + x[n3, 1] * grad[e, 3, 0]
    f11 = x[n0, 1] * grad[e, 0, 1] + x[n1, 1] * grad[e, 1, 1] + x[n2, 1] * grad[e, 2, 1] + x[n3, 1] * grad[e, 3, 1]
    f12 = x[n0, 1] * grad[e, 0, 2] + x[n1, 1] * grad[e, 1, 2] + x[n2, 1] * grad[e, 2, 2] + x[n3, 1] * grad[e, 3, 2]
    f20 = x[n0, 2] * grad[e, 0, 0] + x[n1, 2] * grad[e, 1, 0] + x[n2, 2] * grad[e, 2, 0] + x[n3, 2] * grad[e, 3, 0]
    f21 = x[n0, 2] * grad[e, 0, 1] + x[n1, 2] * grad[e, 1, 1] + x[n2, 2] * grad[e, 2, 1] + x[n3, 2] * grad[e, 3, 1]
    f22 = x[n0, 2] * grad[e, 0, 2] + x[n1, 2] * grad[e, 1, 2] + x[n2, 2] * grad[e, 2, 2] + x[n3, 2] * grad[e, 3, 2]
    c00 = f11 * f22 - f12 * f21
    c01 = f12 * f20 - f10 * f22
    c02 = f10 * f21 - f11 * f20
    d = f00 * c00 + f01 * c01 + f02 * c02
    if not d > 0.0:
        return 1
    c10 = f02 * f21 - f01 * f22
    c11 = f00 * f22 - f02 * f20
    c12 = f01 * f20 - f00 * f21
    c20 = f01 * f12 - f02 * f11
    c21 = f02 * f10 - f00 * f12
    c22 = f00 * f11 - f01 * f10
    k = (lam * np.log(d) - mu) / d  # P = μ F + (λ ln J − μ) F⁻ᵀ, F⁻ᵀ = C / J
    V = vol[e]
    p00, p01, p02 = V * (mu * f00 + k * c00), V * (mu * f01 + k * c01), V * (mu * f02 + k * c02)
    p10, p11, p12 = V * (mu * f10 + k * c10), V * (mu * f11 + k * c11), V * (mu * f12 + k * c12)
    p20, p21, p22 = V * (mu * f20 + k * c20), V * (mu * f21 + k * c21), V * (mu * f22 + k * c22)
    for a in range(4):
        nd = tets[e, a]
        g0, g1, g2 = grad[e, a, 0], grad[e, a, 1], grad[e, a, 2]
        g_out[3 * nd] += p00 * g0 + p01 * g1 + p02 * g2
        g_out[3 * nd + 1] += p10 * g0 + p11 * g1 + p12 * g2
        g_out[3 * nd + 2] += p20 * g0 + p21 * g1 + p22 * g2
    return 0


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def neohookean_forces4(x, tets, grad, vol, mu, lam, chunk_ptr, chunk_elems, boundary, g_out):
    """Residual-only pass of tet_assemble for linear Neo-Hookean tets: g_out (3N,) += Σ f_e, the
    same chunks without races. Measured on `medium` (35,676 tets, with springs and pressure): a
    residual in 3.0 ms of CPU against 13.4 ms through the general kernel. Returns the number of
    inverted elements."""
    n_chunks = chunk_ptr.shape[0] - 1
    nb = np.zeros(n_chunks + 1, dtype=np.int64)
    for c in prange(n_chunks):
        for idx in range(chunk_ptr[c], chunk_ptr[c + 1]):
            nb[c] += _neohookean_force4(chunk_elems[idx], x, tets, grad, vol, mu, lam, g_out)
    for idx in range(boundary.shape[0]):
        nb[n_chunks] += _neohookean_force4(boundary[idx], x, tets, grad, vol, mu, lam, g_out)
    return nb.sum()


def partition_chunks(conn: np.ndarray, key: np.ndarray, n_chunks: int, n_nodes: int):
    """Split elements (ordered by `key`, e.g. the centroid height) into n_chunks contiguous chunks
    and keep in each only the elements none of whose nodes another chunk touches.
    Returns (chunk_ptr (n_chunks + 1,), chunk elements, boundary elements)."""
    M = len(conn)
    order = np.argsort(key, kind="stable")
    chunk = np.empty(M, dtype=np.int64)
    chunk[order] = np.arange(M) * n_chunks // max(M, 1)
    lo = np.full(n_nodes, n_chunks, dtype=np.int64)
    hi = np.full(n_nodes, -1, dtype=np.int64)
    for a in range(conn.shape[1]):
        np.minimum.at(lo, conn[:, a], chunk)
        np.maximum.at(hi, conn[:, a], chunk)
    interior = np.all((lo[conn] == chunk[:, None]) & (hi[conn] == chunk[:, None]), axis=1)
    elems = order[interior[order]]
    ptr = np.concatenate([[0], np.cumsum(np.bincount(chunk[elems], minlength=n_chunks))]).astype(np.int64)
    return ptr, elems.astype(np.int64), order[~interior[order]].astype(np.int64)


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
    K_ij / V = Σ_k Lf[k, i] Rf[k, j]  (= ⟨X_i, Rᵀ dP[dF_j]⟩).

    In the rotated frame X = Rᵀ dF (v column c: r_c G_γᵀ, ω column c: [r_c]^ Rᵀ U_γ with r_c the
    row c of R) and Rᵀ dP = [w]^σ₀ + σ(X − [w]^S), so
        ⟨X_i, Rᵀ dP_j⟩ = 2μ ⟨E_i, E_j⟩ + λ t_i t_j + h_i · w_j,
    E = sym X, t = tr X, w = A⁻¹ vee(X − Xᵀ), h = vee(Xσ₀ − σ₀Xᵀ) − vee(σ(X)S − Sσ(X)):
    Lf = (√2μ E, √λ t, h), Rf = (√2μ E, √λ t, w) with E's off-diagonals weighted by √2.
    Xc (9, 24): the columns X, row-major entries; column loops are branch-free (vectorisable)."""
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
    _column_features(S, sig0, Ainv, mu, lam, 6 * ng, Xc, Lf, Rf)


@njit(cache=True, inline="always")
def _column_features(S, sig0, Ainv, mu, lam, ncol, Xc, Lf, Rf):
    """Features (Lf, Rf) of rotated-frame columns X = Xc[:, col] (see _corot_features)."""
    a = np.sqrt(2.0 * mu)
    b = np.sqrt(2.0) * a
    sl = np.sqrt(lam)
    m2 = 2.0 * mu
    q00, q01, q02, q10, q11, q12, q20, q21, q22 = (
        sig0[0, 0],
        sig0[0, 1],
        sig0[0, 2],
        sig0[1, 0],
        sig0[1, 1],
        sig0[1, 2],
        sig0[2, 0],
        sig0[2, 1],
        sig0[2, 2],
    )
    p00, p01, p02, p10, p11, p12, p20, p21, p22 = (
        S[0, 0],
        S[0, 1],
        S[0, 2],
        S[1, 0],
        S[1, 1],
        S[1, 2],
        S[2, 0],
        S[2, 1],
        S[2, 2],
    )
    i00, i01, i02, i10, i11, i12, i20, i21, i22 = (
        Ainv[0, 0],
        Ainv[0, 1],
        Ainv[0, 2],
        Ainv[1, 0],
        Ainv[1, 1],
        Ainv[1, 2],
        Ainv[2, 0],
        Ainv[2, 1],
        Ainv[2, 2],
    )
    for col in range(ncol):
        x00, x01, x02 = Xc[0, col], Xc[1, col], Xc[2, col]
        x10, x11, x12 = Xc[3, col], Xc[4, col], Xc[5, col]
        x20, x21, x22 = Xc[6, col], Xc[7, col], Xc[8, col]
        e01 = 0.5 * (x01 + x10)
        e02 = 0.5 * (x02 + x20)
        e12 = 0.5 * (x12 + x21)
        t = x00 + x11 + x22
        v0 = a * x00
        v1 = a * x11
        v2 = a * x22
        v3 = b * e01
        v4 = b * e02
        v5 = b * e12
        v6 = sl * t
        Lf[0, col] = v0
        Lf[1, col] = v1
        Lf[2, col] = v2
        Lf[3, col] = v3
        Lf[4, col] = v4
        Lf[5, col] = v5
        Lf[6, col] = v6
        Rf[0, col] = v0
        Rf[1, col] = v1
        Rf[2, col] = v2
        Rf[3, col] = v3
        Rf[4, col] = v4
        Rf[5, col] = v5
        Rf[6, col] = v6
        n0 = x21 - x12
        n1 = x02 - x20
        n2 = x10 - x01
        Rf[7, col] = i00 * n0 + i01 * n1 + i02 * n2
        Rf[8, col] = i10 * n0 + i11 * n1 + i12 * n2
        Rf[9, col] = i20 * n0 + i21 * n1 + i22 * n2
        # Z = X σ₀ (off-diagonal entries)
        z01 = x00 * q01 + x01 * q11 + x02 * q21
        z02 = x00 * q02 + x01 * q12 + x02 * q22
        z10 = x10 * q00 + x11 * q10 + x12 * q20
        z12 = x10 * q02 + x11 * q12 + x12 * q22
        z20 = x20 * q00 + x21 * q10 + x22 * q20
        z21 = x20 * q01 + x21 * q11 + x22 * q21
        # σ(X) (symmetric) and Y = σ(X) S (off-diagonal entries)
        lt = lam * t
        s00 = m2 * x00 + lt
        s11 = m2 * x11 + lt
        s22 = m2 * x22 + lt
        s01 = m2 * e01
        s02 = m2 * e02
        s12 = m2 * e12
        y01 = s00 * p01 + s01 * p11 + s02 * p21
        y02 = s00 * p02 + s01 * p12 + s02 * p22
        y10 = s01 * p00 + s11 * p10 + s12 * p20
        y12 = s01 * p02 + s11 * p12 + s12 * p22
        y20 = s02 * p00 + s12 * p10 + s22 * p20
        y21 = s02 * p01 + s12 * p11 + s22 * p21
        Lf[7, col] = (z21 - z12) - (y21 - y12)
        Lf[8, col] = (z02 - z20) - (y02 - y20)
        Lf[9, col] = (z10 - z01) - (y10 - y01)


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


# --- small dense linear algebra (the reduced tangent, n_q ≤ a few hundred) -----------------------------
# Compiled here rather than through numpy/scipy LAPACK: with a multi-threaded OpenBLAS next to the
# kernels' OpenMP threads, a 120 × 120 np.linalg.solve measured 0.1 ms alone but ~100 ms inside
# the control loop (thread hand-off under load), and scipy's lu_solve 3–8 ms even at n = 60.


@njit(cache=True)
def lu_factor_dense(A):
    """LU with partial pivoting of a square matrix: (LU, piv) with P A = L U, L unit lower."""
    n = A.shape[0]
    LU = A.copy()
    piv = np.arange(n)
    for k in range(n):
        p = k
        m = abs(LU[k, k])
        for i in range(k + 1, n):
            v = abs(LU[i, k])
            if v > m:
                m = v
                p = i
        if p != k:
            for j in range(n):
                t = LU[k, j]
                LU[k, j] = LU[p, j]
                LU[p, j] = t
            t2 = piv[k]
            piv[k] = piv[p]
            piv[p] = t2
        d = LU[k, k]
        if d == 0.0:
            continue
        inv = 1.0 / d
        rk = LU[k, k + 1 :]  # row views: the update loop vectorises (1.5x faster at n = 126)
        for i in range(k + 1, n):
            f = LU[i, k] * inv
            LU[i, k] = f
            if f != 0.0:
                ri = LU[i, k + 1 :]
                for j in range(rk.shape[0]):
                    ri[j] -= f * rk[j]
    return LU, piv


@njit(cache=True)
def lu_solve_dense(LU, piv, B):
    """Solve A X = B (B: (n,) or (n, m)) from lu_factor_dense. A zero pivot gives non-finite X."""
    n = LU.shape[0]
    X = np.empty_like(B)
    X2 = X.reshape(n, -1)
    B2 = B.reshape(n, -1)
    m = B2.shape[1]
    for i in range(n):
        for c in range(m):
            X2[i, c] = B2[piv[i], c]
    for c in range(m):
        for i in range(n):
            s = X2[i, c]
            for j in range(i):
                s -= LU[i, j] * X2[j, c]
            X2[i, c] = s
        for i in range(n - 1, -1, -1):
            s = X2[i, c]
            for j in range(i + 1, n):
                s -= LU[i, j] * X2[j, c]
            X2[i, c] = s / LU[i, i]
    return X


@njit(cache=True)
def broyden_update(T, d, dr):
    """T + (dr − T d) dᵀ / dᵀd (a new array)."""
    n = T.shape[0]
    dd = 0.0
    for j in range(n):
        dd += d[j] * d[j]
    out = T.copy()
    if dd <= 0.0:
        return out
    for i in range(n):
        s = dr[i]
        for j in range(n):
            s -= T[i, j] * d[j]
        s /= dd
        for j in range(n):
            out[i, j] += s * d[j]
    return out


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
