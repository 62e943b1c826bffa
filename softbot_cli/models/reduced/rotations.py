"""Rotations SO(3): hat/vee, exponential and logarithm, Jacobians of the exponential, slerp.

Every function is batched over leading axes: vectors are (..., 3), matrices (..., 3, 3).

Conventions (θ = |φ|, Φ = hat(φ)):

- Exp(φ) = I + (sin θ / θ) Φ + ((1 − cos θ) / θ²) Φ²                       (Rodrigues)
- right Jacobian:  Exp(φ + δ) ≈ Exp(φ) Exp(J_r(φ) δ),
      J_r(φ) = I − ((1 − cos θ)/θ²) Φ + ((θ − sin θ)/θ³) Φ²
- left Jacobian:   Exp(φ + δ) ≈ Exp(J_l(φ) δ) Exp(φ),  J_l(φ) = J_r(−φ) = Exp(φ) J_r(φ) = J_r(φ)ᵀ
- J_r(φ)⁻¹ = I + ½ Φ + (1/θ² − (1 + cos θ)/(2 θ sin θ)) Φ²     (regular for θ < 2π)
- slerp(R0, R1, s) = R0 · Exp(s · Log(R0ᵀ R1))

The scalar coefficient functions of θ all cancel badly near θ = 0; each is evaluated from its
Taylor series in θ² below θ = 0.5 (9 terms: truncation < 1e-17 relative there) and from the closed
form above, where the closed form is accurate to ~1e-14. Log goes through a unit quaternion
(Shepperd's branch choice), so it stays accurate up to θ = π, where the axis sign is arbitrary.
"""

from __future__ import annotations

from collections.abc import Callable
from math import factorial

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

SERIES_THRESHOLD = 0.5  # below this angle (rad) the coefficient functions use their Taylor series
_N_TERMS = 9

# Taylor coefficients c_j of f(θ) = Σ c_j θ^(2j)
_SINC = [(-1) ** j / factorial(2 * j + 1) for j in range(_N_TERMS)]  # sin θ / θ
_ALPHA = [(-1) ** j / factorial(2 * j + 2) for j in range(_N_TERMS + 1)]  # (1 − cos θ)/θ²
_BETA = [(-1) ** j / factorial(2 * j + 3) for j in range(_N_TERMS + 1)]  # (θ − sin θ)/θ³
# 1/θ² − cot(θ/2)/(2θ) = Σ_{n≥1} |B_2n| θ^(2n−2) / (2n)!, B_2n the Bernoulli numbers
_BERNOULLI_ABS = [1 / 6, 1 / 30, 1 / 42, 1 / 30, 5 / 66, 691 / 2730, 7 / 6, 3617 / 510, 43867 / 798]
_GAMMA = [b / factorial(2 * j + 2) for j, b in enumerate(_BERNOULLI_ABS)]
# derivatives divided by θ: f'(θ)/θ = Σ_{j≥1} 2j c_j θ^(2j−2)
_DALPHA = [2 * j * _ALPHA[j] for j in range(1, _N_TERMS + 1)]
_DBETA = [2 * j * _BETA[j] for j in range(1, _N_TERMS + 1)]


def _horner(x: FloatArray, coefficients: list[float]) -> FloatArray:
    """Σ c_j x^j (Horner), elementwise."""
    out = np.full(x.shape, coefficients[-1])
    for c in coefficients[-2::-1]:
        out *= x
        out += c
    return out


def _coefficient(theta: ArrayLike, series: list[float], closed: Callable[[FloatArray], FloatArray]) -> FloatArray:
    """f(θ): Taylor series in θ² below SERIES_THRESHOLD, closed form (only evaluated there) above."""
    theta = np.asarray(theta, dtype=np.float64)
    out = _horner(theta * theta, series)
    big = theta >= SERIES_THRESHOLD
    if np.any(big):
        out[big] = closed(theta[big])
    return out


def sinc(theta: ArrayLike) -> FloatArray:
    """sin θ / θ."""
    return _coefficient(theta, _SINC, lambda t: np.sin(t) / t)


def coef_alpha(theta: ArrayLike) -> FloatArray:
    """α(θ) = (1 − cos θ)/θ² = ½ sinc(θ/2)² (no cancellation in this form)."""
    return 0.5 * sinc(0.5 * np.asarray(theta, dtype=np.float64)) ** 2


def coef_beta(theta: ArrayLike) -> FloatArray:
    """β(θ) = (θ − sin θ)/θ³."""
    return _coefficient(theta, _BETA, lambda t: (t - np.sin(t)) / t**3)


def coef_gamma(theta: ArrayLike) -> FloatArray:
    """γ(θ) = 1/θ² − (1 + cos θ)/(2 θ sin θ) = 1/θ² − cot(θ/2)/(2θ)."""
    return _coefficient(theta, _GAMMA, lambda t: 1.0 / t**2 - 0.5 / (t * np.tan(0.5 * t)))


def coef_dalpha_over_theta(theta: ArrayLike) -> FloatArray:
    """α'(θ)/θ = (θ sin θ − 2(1 − cos θ))/θ⁴."""
    return _coefficient(theta, _DALPHA, lambda t: (t * np.sin(t) - 4.0 * np.sin(0.5 * t) ** 2) / t**4)


def coef_dbeta_over_theta(theta: ArrayLike) -> FloatArray:
    """β'(θ)/θ = ((1 − cos θ) θ − 3(θ − sin θ))/θ⁵."""
    return _coefficient(theta, _DBETA, lambda t: (2.0 * np.sin(0.5 * t) ** 2 * t - 3.0 * (t - np.sin(t))) / t**5)


def norm(v: FloatArray) -> FloatArray:
    """|v| over the last axis."""
    return np.sqrt(np.einsum("...i,...i->...", v, v))


def hat(v: ArrayLike) -> FloatArray:
    """(..., 3) -> (..., 3, 3) skew matrix with hat(v) w = v × w."""
    v = np.asarray(v, dtype=np.float64)
    W = np.zeros(v.shape + (3,))
    W[..., 0, 1] = -v[..., 2]
    W[..., 0, 2] = v[..., 1]
    W[..., 1, 0] = v[..., 2]
    W[..., 1, 2] = -v[..., 0]
    W[..., 2, 0] = -v[..., 1]
    W[..., 2, 1] = v[..., 0]
    return W


def vee(W: ArrayLike) -> FloatArray:
    """(..., 3, 3) -> (..., 3): inverse of hat on the skew part, vee(W) = vee((W − Wᵀ)/2)."""
    W = np.asarray(W, dtype=np.float64)
    return 0.5 * np.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], axis=-1
    )


def _poly_hat(phi: FloatArray, c0: float, c1: FloatArray, c2: FloatArray) -> FloatArray:
    """c0 I + c1 Φ + c2 Φ² with Φ = hat(φ); c1, c2 of shape phi.shape[:-1]."""
    Phi = hat(phi)
    return c0 * np.eye(3) + c1[..., None, None] * Phi + c2[..., None, None] * (Phi @ Phi)


def exp_so3(phi: ArrayLike) -> FloatArray:
    """Exp(φ) = I + sinc(θ) Φ + α(θ) Φ² (Rodrigues), (..., 3) -> (..., 3, 3)."""
    phi = np.asarray(phi, dtype=np.float64)
    theta = norm(phi)
    return _poly_hat(phi, 1.0, sinc(theta), coef_alpha(theta))


def rotate_exp(phi: ArrayLike, r: ArrayLike) -> FloatArray:
    """Exp(φ) r without forming the matrix: r + sinc(θ) φ×r + α(θ) φ×(φ×r)."""
    phi = np.asarray(phi, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    theta = norm(phi)
    c = np.cross(phi, r)
    return r + sinc(theta)[..., None] * c + coef_alpha(theta)[..., None] * np.cross(phi, c)


def rotation_to_quaternion(R: ArrayLike) -> FloatArray:
    """Unit quaternion (w, x, y, z), w ≥ 0, of rotation matrices (..., 3, 3) -> (..., 4).

    Shepperd: the symmetric matrix Q = 4 q qᵀ is built from the entries of R; the column with the
    largest diagonal (≥ 1) gives q = Q[:, i] / (2 √Q_ii) without cancellation for any angle.
    """
    R = np.asarray(R, dtype=np.float64)
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    r10, r11, r12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    r20, r21, r22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    Q = np.stack(
        [
            np.stack([1 + r00 + r11 + r22, r21 - r12, r02 - r20, r10 - r01], axis=-1),
            np.stack([r21 - r12, 1 + r00 - r11 - r22, r01 + r10, r02 + r20], axis=-1),
            np.stack([r02 - r20, r01 + r10, 1 - r00 + r11 - r22, r12 + r21], axis=-1),
            np.stack([r10 - r01, r02 + r20, r12 + r21, 1 - r00 - r11 + r22], axis=-1),
        ],
        axis=-1,
    )
    diag = np.einsum("...ii->...i", Q)
    i = np.argmax(diag, axis=-1)[..., None]
    col = np.take_along_axis(Q, i[..., None], axis=-1)[..., 0]
    q = col / (2.0 * np.sqrt(np.take_along_axis(diag, i, axis=-1)))
    q = q / norm(q)[..., None]  # tolerate slightly non-orthonormal input
    return np.where(q[..., :1] < 0, -q, q)


def log_so3(R: ArrayLike) -> FloatArray:
    """Log(R) = φ with Exp(φ) = R, |φ| ∈ [0, π], (..., 3, 3) -> (..., 3).

    From the quaternion (w, v), w ≥ 0: θ = 2 atan2(|v|, w), φ = (θ/|v|) v, where
    θ/|v| = 2 atan2(|v|, w)/|v| ≈ (2/w)(1 − |v|²/(3w²)) for |v| < 1e-4.
    """
    q = rotation_to_quaternion(R)
    w, v = q[..., 0], q[..., 1:]
    n = norm(v)
    small = n < 1e-4
    scale = np.empty_like(n)
    scale[small] = 2.0 / w[small] * (1.0 - n[small] ** 2 / (3.0 * w[small] ** 2))
    big = ~small
    scale[big] = 2.0 * np.arctan2(n[big], w[big]) / n[big]
    return scale[..., None] * v


def right_jacobian(phi: ArrayLike) -> FloatArray:
    """J_r(φ) = I − α(θ) Φ + β(θ) Φ², with Exp(φ + δ) ≈ Exp(φ) Exp(J_r(φ) δ)."""
    phi = np.asarray(phi, dtype=np.float64)
    theta = norm(phi)
    return _poly_hat(phi, 1.0, -coef_alpha(theta), coef_beta(theta))


def left_jacobian(phi: ArrayLike) -> FloatArray:
    """J_l(φ) = I + α(θ) Φ + β(θ) Φ² = J_r(φ)ᵀ, with Exp(φ + δ) ≈ Exp(J_l(φ) δ) Exp(φ)."""
    phi = np.asarray(phi, dtype=np.float64)
    theta = norm(phi)
    return _poly_hat(phi, 1.0, coef_alpha(theta), coef_beta(theta))


def right_jacobian_inv(phi: ArrayLike) -> FloatArray:
    """J_r(φ)⁻¹ = I + ½ Φ + γ(θ) Φ², γ = 1/θ² − (1 + cos θ)/(2θ sin θ) (singular only at θ = 2π)."""
    phi = np.asarray(phi, dtype=np.float64)
    theta = norm(phi)
    return _poly_hat(phi, 1.0, np.full(theta.shape, 0.5), coef_gamma(theta))


def left_jacobian_inv(phi: ArrayLike) -> FloatArray:
    """J_l(φ)⁻¹ = I − ½ Φ + γ(θ) Φ² = J_r(φ)⁻ᵀ."""
    phi = np.asarray(phi, dtype=np.float64)
    theta = norm(phi)
    return _poly_hat(phi, 1.0, np.full(theta.shape, -0.5), coef_gamma(theta))


def slerp(R0: ArrayLike, R1: ArrayLike, s: ArrayLike) -> FloatArray:
    """slerp(R0, R1, s) = R0 · Exp(s · Log(R0ᵀ R1)); s broadcast over the leading axes."""
    R0 = np.asarray(R0, dtype=np.float64)
    R1 = np.asarray(R1, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    phi = log_so3(np.swapaxes(R0, -1, -2) @ R1)
    return R0 @ exp_so3(s[..., None] * phi)


def right_jacobian_derivative(phi: ArrayLike, m: ArrayLike) -> FloatArray:
    """∂(J_r(φ) m)/∂φ at fixed m, (..., 3, 3). With J_r(φ) m = m − α φ×m + β φ×(φ×m):
    −(φ×m) (α'/θ) φᵀ + α [m]^ + (φ×(φ×m)) (β'/θ) φᵀ + β ((φ·m) I + φ mᵀ − 2 m φᵀ)."""
    phi = np.asarray(phi, dtype=np.float64)
    m = np.asarray(m, dtype=np.float64)
    theta = norm(phi)
    a, b = coef_alpha(theta)[..., None, None], coef_beta(theta)[..., None, None]
    da, db = coef_dalpha_over_theta(theta)[..., None, None], coef_dbeta_over_theta(theta)[..., None, None]
    pm = np.cross(phi, m)
    ppm = np.cross(phi, pm)
    outer = lambda u, v: u[..., :, None] * v[..., None, :]  # noqa: E731
    dot = np.einsum("...i,...i->...", phi, m)[..., None, None]
    return (
        -da * outer(pm, phi)
        + a * hat(m)
        + db * outer(ppm, phi)
        + b * (dot * np.eye(3) + outer(phi, m) - 2.0 * outer(m, phi))
    )
