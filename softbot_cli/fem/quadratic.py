"""Quadratic (10-node) tetrahedra and 6-node triangles: shape functions, quadrature, rest data.

Node order is VTK's (meshio 'tetra10' / 'triangle6'): the corners, then the mid-edge nodes of
TET10_EDGES / TRI6_EDGES. The elements are isoparametric: mid-edge nodes on the robot's circles
make the walls curved (quadratic_mesh.py), so the rest data are computed per quadrature point
from the Jacobian of the element map.

The rest data use the sub-element layout of fem.tet.TetRest with `points` = 4: row e·4 + q holds
the shape-function gradients ∂N_a/∂X (10, 3) and the weight w_q det J of point q of element e,
and the material kernels integrate f_a = Σ_q w_q det J P(F_q) ∂N_a/∂X(q). The 4-point rule
(degree 2) is exact for the straight element's stiffness, the standard choice for this element.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.typing import NDArray

from softbot_cli.fem.tet import TetRest

TET10_EDGES = ((0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3))
TRI6_EDGES = ((0, 1), (1, 2), (2, 0))

_A, _B = 0.5854101966249685, 0.1381966011250105
TET_POINTS = np.array([[_B, _B, _B], [_A, _B, _B], [_B, _A, _B], [_B, _B, _A]])  # (ξ, η, ζ)
TET_WEIGHTS = np.full(4, 1.0 / 24.0)  # reference volume 1/6


def _p2_shape(p: NDArray[np.float64], edges) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Quadratic Lagrange shape functions of the simplex of dimension d = p.shape[1] (corners, then
    the mid nodes of `edges`): N (Q, n) and ∂N/∂ξ (Q, n, d) at reference points p (Q, d)."""
    Q, d = p.shape
    L = np.column_stack([1.0 - p.sum(axis=1), p])  # barycentric (Q, d + 1)
    dL = np.vstack([-np.ones(d), np.eye(d)])  # ∂L_i/∂ξ (d + 1, d)
    n = d + 1 + len(edges)
    N = np.empty((Q, n))
    dN = np.empty((Q, n, d))
    N[:, : d + 1] = L * (2 * L - 1)
    dN[:, : d + 1] = (4 * L - 1)[:, :, None] * dL[None]
    for k, (i, j) in enumerate(edges):
        N[:, d + 1 + k] = 4 * L[:, i] * L[:, j]
        dN[:, d + 1 + k] = 4 * (L[:, i, None] * dL[j] + L[:, j, None] * dL[i])
    return N, dN


TET_N, TET_DN = _p2_shape(TET_POINTS, TET10_EDGES)


def _bernstein_jacobian_map() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """det ∂x/∂ξ of a 10-node tet is a cubic in ξ: its values at the 20 points of the cubic lattice
    determine it, and (20, 20) maps them to its Bernstein coefficients. Returns (∂N/∂ξ at the
    lattice points, the map)."""
    alphas = [a for a in itertools.product(range(4), repeat=4) if sum(a) == 3]
    bary = np.array(alphas, dtype=float) / 3.0  # lattice points in barycentric coordinates
    coef = np.array([6.0 / np.prod([math.factorial(k) for k in a]) for a in alphas])
    B = coef * np.prod(bary[:, None, :] ** np.array(alphas)[None], axis=2)  # B_α(λ_p)
    return _p2_shape(bary[:, 1:], TET10_EDGES)[1], np.linalg.inv(B)


_LATTICE_DN, _TO_BERNSTEIN = _bernstein_jacobian_map()


def jacobian_ratio_bound(X: NDArray[np.float64]) -> NDArray[np.float64]:
    """A lower bound of min over the element of det J / det J_straight for 10-node tets X (M, 10, 3):
    the smallest Bernstein coefficient of the cubic det J (the polynomial lies in their convex hull),
    over the determinant of the straight tet on the corners. 1 for a straight element; > 0
    guarantees a one-to-one element map."""
    det = np.linalg.det(np.einsum("mai,qaj->mqij", X, _LATTICE_DN))
    straight = np.linalg.det(X[:, 1:4] - X[:, :1])  # det of the corner edge vectors = det J_straight
    return (det @ _TO_BERNSTEIN.T).min(axis=1) / straight


def tet10_rest(nodes: NDArray[np.float64], tets: NDArray[np.int64]) -> TetRest:
    """Rest data of 10-node tetrahedra (M, 10), sub-element layout with 4 points per element."""
    X = nodes[tets]  # (M, 10, 3)
    J = np.einsum("mai,qaj->mqij", X, TET_DN)  # ∂X/∂ξ at each point
    det = np.linalg.det(J)
    if np.any(det <= 0):
        raise ValueError(f"{int(np.sum(np.any(det <= 0, axis=1)))} quadratic tetrahedra are inverted")
    grad = np.einsum("qaj,mqji->mqai", TET_DN, np.linalg.inv(J))  # ∂N_a/∂X = ∂N_a/∂ξ J⁻¹
    M = len(tets)
    return TetRest(
        grad=grad.reshape(M * 4, 10, 3),
        volume=(det * TET_WEIGHTS).ravel(),
        rest=np.repeat(X, 4, axis=0),
        shape=np.tile(TET_N, (M, 1)),
        points=4,
    )


# --- 6-node triangles (cavity surfaces) -------------------------------------------------------

# Dunavant's 6-point rule of degree 4 (x · (x_ξ × x_η) is of degree 4 on a 6-node triangle):
# barycentric (a, a, 1 − 2a) and permutations, weights for the reference area ½
_RULE = ((0.44594849091596488632, 0.22338158967801146570), (0.09157621350977074346, 0.10995174365532186764))
TRI_POINTS = np.array([q for a, _ in _RULE for q in ([a, a], [1 - 2 * a, a], [a, 1 - 2 * a])])  # (ξ, η)
TRI_WEIGHTS = np.array([0.5 * w for _, w in _RULE for _ in range(3)])


TRI_N, TRI_DN = _p2_shape(TRI_POINTS, TRI6_EDGES)
