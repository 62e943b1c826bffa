"""Tetrahedra: rest shape-function gradients and volumes (per integration point), deformation gradients.

Linear tets here; the 10-node ones in quadratic.py fill the same TetRest."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class TetRest:
    """Rest data of all tetrahedra, one row per integration point ("sub-element").

    Linear tets (points = 1): grad (M, 4, 3) ∂N_a/∂X (constant per element), volume (M,) mm³.
    Quadratic tets (fem/quadratic.py, points = 4): row e·4 + q is point q of element e, grad
    (4M, 10, 3) and volume (4M,) its quadrature weight (mm³); the element is the sum of its rows.
    """

    grad: NDArray[np.float64]
    volume: NDArray[np.float64]
    rest: NDArray[np.float64]  # (rows, n, 3) rest node positions of each row's element
    shape: NDArray[np.float64]  # (rows, n) shape-function values N_a at each row's point
    points: int = 1

    def expand(self, x_elem: NDArray[np.float64]) -> NDArray[np.float64]:
        """Element node positions (M, n, 3) -> one copy per row (rows, n, 3)."""
        return x_elem if self.points == 1 else np.repeat(x_elem, self.points, axis=0)

    def nodal_volumes(self, tets: NDArray[np.int64], n_nodes: int) -> NDArray[np.float64]:
        """∫ N_a dV per node (N,): the nodal share of a uniform body load. Linear tets: a quarter
        of each tet's volume to each node (lumping); 10-node tets: −V/20 at the corners and V/5 at
        the mid nodes of a straight element (consistent; they sum to the volume)."""
        w = self.reduce(self.volume[:, None] * self.shape)
        return np.asarray(np.bincount(tets.ravel(), weights=w.ravel(), minlength=n_nodes), dtype=np.float64)

    def reduce(self, per_row: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per-row forces or tangents (rows, …) -> per element (M, …): sum over the points."""
        if self.points == 1:
            return per_row
        return per_row.reshape(-1, self.points, *per_row.shape[1:]).sum(axis=1)


def tet_rest(nodes: NDArray[np.float64], tets: NDArray[np.int64]) -> TetRest:
    X = nodes[tets]  # (M,4,3)
    Dm = np.swapaxes(X[:, 1:] - X[:, :1], 1, 2)  # columns X_a - X_0
    det = np.linalg.det(Dm)
    if np.any(det <= 0):
        raise ValueError(f"{int(np.sum(det <= 0))} tetrahedra have non-positive volume")
    Dinv = np.linalg.inv(Dm)  # rows: ∂N_a/∂X for a = 1..3
    grad = np.empty((len(tets), 4, 3))
    grad[:, 1:] = Dinv
    grad[:, 0] = -Dinv.sum(axis=1)
    return TetRest(grad=grad, volume=det / 6.0, rest=X, shape=np.full((len(tets), 4), 0.25))


def deformation_gradient(x_elem: NDArray[np.float64], grad: NDArray[np.float64]) -> NDArray[np.float64]:
    """F = Σ_a x_a ⊗ ∂N_a/∂X, (M, 3, 3) from element node positions (M, n, 3)."""
    return np.einsum("mai,maj->mij", x_elem, grad)


def lame(young: float, poisson: float) -> tuple[float, float]:
    """(μ, λ) from Young's modulus and Poisson's ratio."""
    mu = young / (2.0 * (1.0 + poisson))
    lam = young * poisson / ((1.0 + poisson) * (1.0 - 2.0 * poisson))
    return mu, lam


def isotropic_stiffness(
    grad: NDArray[np.float64], volume: NDArray[np.float64], mu: float, lam: float
) -> NDArray[np.float64]:
    """Small-strain stiffness K0 (M, 3n, 3n) of elements with constant gradients (M, n, 3) (n = 4 for
    the tets), dof order (node a, component i).

    K0[a i, b k] = V (μ δ_ik ∇N_a·∇N_b + μ ∂_k N_a ∂_i N_b + λ ∂_i N_a ∂_k N_b).
    """
    M = len(volume)
    dd = np.einsum("maj,mbj->mab", grad, grad)
    K = np.einsum("mab,ik->maibk", mu * dd, np.eye(3))
    K += mu * np.einsum("mbi,mak->maibk", grad, grad)
    K += lam * np.einsum("mai,mbk->maibk", grad, grad)
    n = grad.shape[1]
    return (K * volume[:, None, None, None, None]).reshape(M, 3 * n, 3 * n)
