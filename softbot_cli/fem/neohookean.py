"""Compressible Neo-Hookean: ψ = μ/2 (I1 − 3) − μ ln J + λ/2 (ln J)², with its consistent tangent.

P = μ (F − F⁻ᵀ) + λ ln J F⁻ᵀ; element force f_a = V P ∇N_a.
With g_a = F⁻ᵀ ∇N_a: K[a i, b k] = V (μ δ_ik ∇N_a·∇N_b + (μ − λ ln J) g_b,i g_a,k + λ g_a,i g_b,k).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softbot_cli.errors import ConvergenceError
from softbot_cli.fem.tet import TetRest, deformation_gradient, lame


@dataclass
class NeoHookean:
    rest: TetRest
    young: float  # N/mm²
    poisson: float

    def __post_init__(self) -> None:
        self.mu, self.lam = lame(self.young, self.poisson)
        self._dd = np.einsum("maj,mbj->mab", self.rest.grad, self.rest.grad)

    def force(self, x_elem: NDArray[np.float64], with_stiffness: bool = True):
        rest = self.rest
        x_elem = rest.expand(x_elem)
        F = deformation_gradient(x_elem, rest.grad)
        J = np.linalg.det(F)
        if np.any(J <= 0):
            raise ConvergenceError("Neo-Hookean element inverted (det F ≤ 0)")
        Finv = np.linalg.inv(F)
        FinvT = np.swapaxes(Finv, 1, 2)
        lnJ = np.log(J)
        P = self.mu * (F - FinvT) + (self.lam * lnJ)[:, None, None] * FinvT
        V = rest.volume
        f = np.einsum("mij,maj->mai", P, rest.grad) * V[:, None, None]
        if not with_stiffness:
            return rest.reduce(f), None
        g = np.einsum("mji,maj->mai", Finv, rest.grad)  # F⁻ᵀ ∇N_a
        M, n = g.shape[:2]
        K = np.einsum("mab,ik->maibk", self.mu * self._dd, np.eye(3))
        K += np.einsum("m,mbi,mak->maibk", self.mu - self.lam * lnJ, g, g)
        K += self.lam * np.einsum("mai,mbk->maibk", g, g)
        K *= V[:, None, None, None, None]
        return rest.reduce(f), rest.reduce(K.reshape(M, 3 * n, 3 * n))
