"""Compiled material law (numba, `cache=True`): the pointwise stress, its tangent and the 3×3 algebra
the element kernels share (fem/kernels.py for the full model, models/reduced/projection_kernels.py
for the reduced one).

Both materials are written as a first Piola stress P(F) and its directional derivative dP[dF]:

- corotational (linear) — f_a = R K0 (Rᵀ x − X) equals V P ∇N_a with P = R σ(RᵀF − I),
  σ(E) = μ (E + Eᵀ) + λ tr(E) I, R the polar rotation of F (this is the 'fixed corotated'
  energy μ‖F − R‖² + λ/2 tr(RᵀF − I)², so the consistent tangent is symmetric). With
  F = R S, δR = R [w]^, w = A⁻¹ vee(X − Xᵀ), A = tr(S) I − S, X = Rᵀ dF:
      Rᵀ dP = [w]^ σ₀ + σ(X − [w]^ S),   σ₀ = σ(S − I).
- Neo-Hookean — P = μ (F − F⁻ᵀ) + λ ln J F⁻ᵀ,
      dP = μ dF + (μ − λ ln J) F⁻ᵀ dFᵀ F⁻ᵀ + λ tr(F⁻¹ dF) F⁻ᵀ.

Polar decomposition: Higham's Newton iteration X ← ½(γX + γ⁻¹X⁻ᵀ) from X = F (γ = |det X|^(−1/3)
on the first step when det F is far from 1), stopped when the update is below 1e-6 in the sum of
absolute entries (quadratic convergence: the error is then ~½·1e-12, and the element forces
agree with the SVD reference to ≲ 1e-12 relative);
det F ≤ 0 (an inverted element) falls back to the SVD with the reflection fix of the reference.
"""

from __future__ import annotations

import numpy as np
from numba import njit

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


@njit(cache=True, inline="always")
def column_features(S, sig0, Ainv, mu, lam, ncol, Xc, Lf, Rf):
    """Left/right features (Lf, Rf) of rotated-frame columns X = Xc[:, col] (9 row-major entries
    each) of a corotational element, so that ⟨X_i, Rᵀ dP[R X_j]⟩ = Σ_k Lf[k, i] Rf[k, j].

    With Rᵀ dP = [w]^σ₀ + σ(X − [w]^S):
        ⟨X_i, Rᵀ dP_j⟩ = 2μ ⟨E_i, E_j⟩ + λ t_i t_j + h_i · w_j,
    E = sym X, t = tr X, w = A⁻¹ vee(X − Xᵀ), h = vee(Xσ₀ − σ₀Xᵀ) − vee(σ(X)S − Sσ(X)):
    Lf = (√2μ E, √λ t, h), Rf = (√2μ E, √λ t, w) with E's off-diagonals weighted by √2. The column
    loop is branch-free (vectorisable)."""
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
