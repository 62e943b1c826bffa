"""Cavity geometry: volume of a closed triangulated surface and its derivatives.

V(x) = ⅓ Σ_tri c·n A = ⅙ Σ_tri x_a · (x_b × x_c)  (normals out of the cavity).
∂V/∂x_a = ⅙ x_b × x_c (cyclic). This one gradient is both the pressure load (f = p ∂V/∂x, a follower
load) and the actuator row H_a of the inverse problem; ∂²V/∂x² is the load's tangent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


def hat(v: NDArray[np.float64]) -> NDArray[np.float64]:
    W = np.zeros(v.shape[:-1] + (3, 3))
    W[..., 0, 1], W[..., 0, 2], W[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    W[..., 1, 0], W[..., 2, 0], W[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return W


def volume(x_tri: NDArray[np.float64]) -> float:
    """Enclosed volume (mm³) of the closed surface with triangle corners x_tri (T, 3, 3)."""
    a, b, c = x_tri[:, 0], x_tri[:, 1], x_tri[:, 2]
    return float(np.einsum("ti,ti->", a, np.cross(b, c)) / 6.0)


def volume_gradient(x_tri: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-triangle corner gradients ∂V/∂x (T, 3, 3)."""
    a, b, c = x_tri[:, 0], x_tri[:, 1], x_tri[:, 2]
    return np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=1) / 6.0


def volume_hessian(x_tri: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-triangle ∂²V/∂x² blocks (T, 9, 9): ∂(x_b × x_c)/∂x_c = [x_b]^ and cyclic."""
    T = len(x_tri)
    H = np.zeros((T, 3, 3, 3, 3))
    a, b, c = x_tri[:, 0], x_tri[:, 1], x_tri[:, 2]
    for (i, j, k), v in (((0, 1, 2), a), ((1, 2, 0), b), ((2, 0, 1), c)):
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
