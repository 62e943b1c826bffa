"""Cavity geometry: volume of a closed triangulated surface and its derivatives.

V(x) = ⅓ Σ_tri c·n A = ⅙ Σ_tri x_a · (x_b × x_c)  (normals out of the cavity).
∂V/∂x_a = ⅙ x_b × x_c (cyclic). This one gradient is both the pressure load (f = p ∂V/∂x, a follower
load) and the actuator row H_a of the inverse problem; ∂²V/∂x² is the load's tangent.

6-node (curved) triangles of quadratic meshes, x(ξ, η) = Σ N_a x_a, s = x_ξ × x_η:
V = ⅓ ∫ x·s dξdη (exact by the degree-4 rule of fem/quadratic.py),
∂V/∂x_a = ⅓ ∫ N_a s + ∂_ξN_a (x_η × x) + ∂_ηN_a (x × x_ξ),
∂²V/∂x_a∂x_b = ⅓ ∫ (N_a ∂_ηN_b − ∂_ηN_a N_b)[x_ξ]^ + (∂_ξN_a N_b − N_a ∂_ξN_b)[x_η]^
               + (∂_ηN_a ∂_ξN_b − ∂_ξN_a ∂_ηN_b)[x]^.
Each function takes the corners (T, 3, 3) or the 6-node triangles (T, 6, 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softbot_cli.fem.quadratic import TRI_DN, TRI_N, TRI_WEIGHTS


def hat(v: NDArray[np.float64]) -> NDArray[np.float64]:
    W = np.zeros(v.shape[:-1] + (3, 3))
    W[..., 0, 1], W[..., 0, 2], W[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    W[..., 1, 0], W[..., 2, 0], W[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return W


def _tri6_fields(x_tri: NDArray[np.float64]):
    """x, x_ξ, x_η (T, Q, 3) at the quadrature points of 6-node triangles."""
    x = np.einsum("qa,tai->tqi", TRI_N, x_tri)
    t1 = np.einsum("qa,tai->tqi", TRI_DN[:, :, 0], x_tri)
    t2 = np.einsum("qa,tai->tqi", TRI_DN[:, :, 1], x_tri)
    return x, t1, t2


def volume(x_tri: NDArray[np.float64]) -> float:
    """Enclosed volume (mm³) of the closed surface with triangles x_tri (T, 3 or 6, 3)."""
    if x_tri.shape[1] == 6:
        x, t1, t2 = _tri6_fields(x_tri)
        return float(np.einsum("q,tqi,tqi->", TRI_WEIGHTS, x, np.cross(t1, t2)) / 3.0)
    a, b, c = x_tri[:, 0], x_tri[:, 1], x_tri[:, 2]
    return float(np.einsum("ti,ti->", a, np.cross(b, c)) / 6.0)


def volume_gradient(x_tri: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-triangle node gradients ∂V/∂x (T, 3 or 6, 3)."""
    if x_tri.shape[1] == 6:
        x, t1, t2 = _tri6_fields(x_tri)
        w = TRI_WEIGHTS / 3.0
        return (
            np.einsum("q,qa,tqi->tai", w, TRI_N, np.cross(t1, t2))
            + np.einsum("q,qa,tqi->tai", w, TRI_DN[:, :, 0], np.cross(t2, x))
            + np.einsum("q,qa,tqi->tai", w, TRI_DN[:, :, 1], np.cross(x, t1))
        )
    a, b, c = x_tri[:, 0], x_tri[:, 1], x_tri[:, 2]
    return np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=1) / 6.0


def volume_hessian(x_tri: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-triangle ∂²V/∂x² blocks (T, 3n, 3n): for corners ∂(x_b × x_c)/∂x_c = [x_b]^ and cyclic."""
    T, n = x_tri.shape[:2]
    if n == 6:
        x, t1, t2 = _tri6_fields(x_tri)
        N, Nx, Ny = TRI_N, TRI_DN[:, :, 0], TRI_DN[:, :, 1]
        w = TRI_WEIGHTS / 3.0
        c1 = np.einsum("qa,qb->qab", N, Ny) - np.einsum("qa,qb->qab", Ny, N)
        c2 = np.einsum("qa,qb->qab", Nx, N) - np.einsum("qa,qb->qab", N, Nx)
        c3 = np.einsum("qa,qb->qab", Ny, Nx) - np.einsum("qa,qb->qab", Nx, Ny)
        H = (
            np.einsum("q,qab,tqij->taibj", w, c1, hat(t1))
            + np.einsum("q,qab,tqij->taibj", w, c2, hat(t2))
            + np.einsum("q,qab,tqij->taibj", w, c3, hat(x))
        )
        return H.reshape(T, 18, 18)
    H = np.zeros((T, 3, 3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        # grad_i = ⅙ x_j × x_k: ∂/∂x_j = −⅙[x_k]^, ∂/∂x_k = ⅙[x_j]^
        H[:, i, :, j, :] = -hat(x_tri[:, k]) / 6.0
        H[:, i, :, k, :] = hat(x_tri[:, j]) / 6.0
    return H.reshape(T, 9, 9)


@dataclass
class CavityPressure:
    """Follower pressure load on all cavities: g = −p ∂V/∂x, K = −p ∂²V/∂x².

    pressure_per_tri: (T,) N/mm² of each triangle's cavity (set before each solve).
    """

    pressure_per_tri: NDArray[np.float64]

    def force(self, x_elem: NDArray[np.float64], with_stiffness: bool = True):
        p = self.pressure_per_tri
        f = -p[:, None, None] * volume_gradient(x_elem)
        if not with_stiffness:
            return f, None
        return f, -p[:, None, None] * volume_hessian(x_elem)
