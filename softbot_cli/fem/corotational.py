"""Corotational linear elasticity (SOFA TetrahedronFEMForceField, method 'polar').

Per element: F = R S (polar decomposition), corotated displacement u = Rᵀ x_e − X_e,
internal force f = R K0 u.

Tangent: `tangent="approximate"` is SOFA's R K0 Rᵀ, which drops ∂R/∂x. It is exact for rigid motions
and in the small-strain limit, but it misses the stress stiffness of the highly stressed chamber
walls: measured on the robot, Newton then converges only linearly (ratio ≈ 0.5 at 20 kPa) and stalls
from 50 kPa on. The default `"consistent"` tangent adds the rotation derivative
δR = R [w]^, w = (tr(S) I − S)⁻¹ vee(Rᵀ δF − δFᵀ R), giving
K_ac = R (K0_ac + Q_a A⁻¹ [∇N_c]^) Rᵀ, Q_a = −[(K0 u)_a]^ + Σ_b K0_ab [Rᵀ x_b]^, A = tr(S) I − S.
With K0 the isotropic small-strain stiffness, f_a = V R σ(RᵀF − I) ∇N_a (σ(E) = μ(E + Eᵀ) +
λ tr(E) I): the force is the gradient of the 'fixed corotated' energy V (μ‖F − R‖² +
λ/2 tr(RᵀF − I)²), so this consistent tangent is symmetric (to round-off; checked in
tests/test_perf_equivalence.py). This numpy kernel is the reference; fem/kernels.py computes
the same force and tangent compiled, through P(F) and dP[dF].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softbot_cli.fem.cavity import hat
from softbot_cli.fem.tet import TetRest, deformation_gradient, isotropic_stiffness, lame


def polar_rotation(F: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation factor R of F = R U for a batch (M, 3, 3), by SVD with reflection fix."""
    U, _, Vt = np.linalg.svd(F)
    R = U @ Vt
    neg = np.linalg.det(R) < 0
    if np.any(neg):
        U[neg, :, 2] *= -1
        R[neg] = U[neg] @ Vt[neg]
    return R


def block_rotate(R: NDArray[np.float64], K0: NDArray[np.float64]) -> NDArray[np.float64]:
    """R_e K0 R_eᵀ with R_e = diag(R, …, R): (M, 3n, 3n)."""
    M, m = len(R), K0.shape[1] // 3
    K = K0.reshape(M, m, 3, m, 3)
    K = np.einsum("mij,majbk,mlk->maibl", R, K, R, optimize=True)
    return K.reshape(M, 3 * m, 3 * m)


@dataclass
class Corotational:
    rest: TetRest
    young: float  # N/mm²
    poisson: float
    tangent: str = "consistent"  # or "approximate" (R K0 Rᵀ)

    def __post_init__(self) -> None:
        mu, lam = lame(self.young, self.poisson)
        self.K0 = isotropic_stiffness(self.rest.grad, self.rest.volume, mu, lam)

    def force(self, x_elem: NDArray[np.float64], with_stiffness: bool = True):
        """Element forces (M, n, 3) and, optionally, tangents (M, 3n, 3n); quadratic tets: the
        corotational energy at each integration point (rows of the rest data), summed."""
        rest = self.rest
        x_elem = rest.expand(x_elem)
        F = deformation_gradient(x_elem, rest.grad)
        R = polar_rotation(F)
        M, n = x_elem.shape[:2]
        u = np.einsum("mji,maj->mai", R, x_elem) - rest.rest  # Rᵀ x − X
        fl = np.einsum("mpq,mq->mp", self.K0, u.reshape(M, 3 * n)).reshape(M, n, 3)
        f = np.einsum("mij,maj->mai", R, fl)
        if not with_stiffness:
            return rest.reduce(f), None
        if self.tangent == "approximate":
            return rest.reduce(f), rest.reduce(block_rotate(R, self.K0))
        S = np.einsum("mji,mjk->mik", R, F)
        A = np.einsum("m,ij->mij", np.trace(S, axis1=1, axis2=2), np.eye(3)) - S
        Ainv = np.linalg.inv(A)
        y = np.einsum("mji,maj->mai", R, x_elem)
        K0 = self.K0.reshape(M, n, 3, n, 3)
        Q = -hat(fl) + np.einsum("maibj,mbjk->maik", K0, hat(y), optimize=True)
        G = hat(rest.grad)
        Kb = K0 + np.einsum("maij,mjk,mckl->maicl", Q, Ainv, G, optimize=True)
        K = np.einsum("mij,majbk,mlk->maibl", R, Kb, R, optimize=True)
        return rest.reduce(f), rest.reduce(K.reshape(M, 3 * n, 3 * n))
