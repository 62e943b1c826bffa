"""Exact reduced cavity terms from per-group moment tensors: no per-triangle work per step.

A cavity's volume is V = ⅙ Σ_t x_a · (x_b × x_c) over its wall triangles. In the reduced model
every node rides rigidly on its group (projection.py): x_n = t_γ + R_γ r_n = A_γ r̂_n with
A_γ = [t_γ | R_γ] (3 × 4) and r̂_n = (1, r_n). Each triangle term is linear in each of r̂_a, r̂_b,
r̂_c, so the triangles whose corners lie in the groups (γ₁, γ₂, γ₃) sum to

    V_γ₁γ₂γ₃ = Σ_lmn C_lmn X₁_l · (X₂_m × X₃_n),   C = ⅙ Σ_t r̂_a ⊗ r̂_b ⊗ r̂_c   (4 × 4 × 4),

with the virtual points X_s,0 = t_γs, X_s,l = R_γs e_l (and arms u_s,0 = 0, u_s,l = R_γs e_l).
C is computed once from the rest mesh. Every quantity the triangle kernel projects
(projection_kernels.project_triangles: F_k,γ = Σ ∂V_k/∂x, M_k,γ = Σ u (∂V_k/∂x)ᵀ, the twist blocks
Σ L_aᵀ ∂²V_k/∂x_a∂x_b L_b with L = [I, −[u]^]) is linear in each corner's (x, u) and so is the
same sum over the virtual points — with the translation part of L weighted by r̂⁰ (1 for X_0,
0 for the directions X_l). The result equals the triangle kernel's to round-off, at a cost that
grows with the number of group triples (≈ two per mesh layer and pair), not with the mesh.

Triangles are rotated cyclically (orientation kept) to a canonical corner order, so a layer's
triangles share few triples.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from numba import njit
from numpy.typing import NDArray


def moment_tensors(
    triangles: NDArray[np.int64],
    tri_pair: NDArray[np.int64],
    efficiency: NDArray[np.float64],
    group_of_node: NDArray[np.int64],
    offsets: NDArray[np.float64],
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """(pair (T,), groups (T, 3), C (T, 4, 4, 4)) of every (pair, group triple) T, with the pair
    efficiency and the ⅙ folded into C."""
    g = group_of_node[triangles]  # (n, 3)
    tris = np.asarray(triangles, np.int64).copy()
    for rot in (1, 2):  # cyclic rotation to the smallest group tuple (orientation kept)
        rg = np.roll(g, -rot, axis=1)
        better = (rg[:, 0] < g[:, 0]) | ((rg[:, 0] == g[:, 0]) & (rg[:, 1] < g[:, 1]))
        better |= (rg[:, 0] == g[:, 0]) & (rg[:, 1] == g[:, 1]) & (rg[:, 2] < g[:, 2])
        g = np.where(better[:, None], rg, g)
        tris = np.where(better[:, None], np.roll(tris, -rot, axis=1), tris)
    rh = np.concatenate([np.ones((len(offsets), 1)), offsets], axis=1)  # r̂_n
    index: dict[tuple[int, int, int, int], list[int]] = defaultdict(list)
    for t, (k, (g0, g1, g2)) in enumerate(zip(tri_pair.tolist(), g.tolist())):
        index[(int(k), int(g0), int(g1), int(g2))].append(t)
    keys = sorted(index)
    C = np.zeros((len(keys), 4, 4, 4))
    for i, key in enumerate(keys):
        sel = np.asarray(index[key])
        a, b, c = rh[tris[sel, 0]], rh[tris[sel, 1]], rh[tris[sel, 2]]
        C[i] = np.einsum("tl,tm,tn->lmn", a, b, c) * (efficiency[key[0]] / 6.0)
    arr = np.asarray(keys, dtype=np.int64).reshape(-1, 4)
    return np.ascontiguousarray(arr[:, 0]), np.ascontiguousarray(arr[:, 1:]), C


@njit(cache=True, inline="always")
def _virtual(t_g, R_g, g, X, U):
    """Virtual points X (4, 3) and arms U (4, 3) of group g."""
    for i in range(3):
        X[0, i] = t_g[g, i]
        U[0, i] = 0.0
    for l in range(1, 4):
        for i in range(3):
            X[l, i] = R_g[g, i, l - 1]
            U[l, i] = R_g[g, i, l - 1]


@njit(cache=True, inline="always")
def _contract(C, X, axis, Z):
    """Z[p, q] = Σ_j C[…j…] X[j] with j at `axis` (0, 1, 2) and (p, q) the other two in order."""
    for p in range(4):
        for q in range(4):
            z0 = 0.0
            z1 = 0.0
            z2 = 0.0
            for j in range(4):
                if axis == 0:
                    c = C[j, p, q]
                elif axis == 1:
                    c = C[p, j, q]
                else:
                    c = C[p, q, j]
                z0 += c * X[j, 0]
                z1 += c * X[j, 1]
                z2 += c * X[j, 2]
            Z[p, q, 0] = z0
            Z[p, q, 1] = z1
            Z[p, q, 2] = z2


@njit(cache=True, inline="always")
def _gradient(X, Z, transpose, Y):
    """Y[l] = Σ_m X[m] × Z[l, m] (Z[m, l] if transpose)."""
    for l in range(4):
        y0 = 0.0
        y1 = 0.0
        y2 = 0.0
        for m in range(4):
            if transpose:
                z0, z1, z2 = Z[m, l, 0], Z[m, l, 1], Z[m, l, 2]
            else:
                z0, z1, z2 = Z[l, m, 0], Z[l, m, 1], Z[l, m, 2]
            y0 += X[m, 1] * z2 - X[m, 2] * z1
            y1 += X[m, 2] * z0 - X[m, 0] * z2
            y2 += X[m, 0] * z1 - X[m, 1] * z0
        Y[l, 0] = y0
        Y[l, 1] = y1
        Y[l, 2] = y2


@njit(cache=True, inline="always")
def _add_force(k, g, Y, U, F_out, M_out):
    for i in range(3):
        F_out[k, g, i] += Y[0, i]
        for j in range(3):
            M_out[k, g, i, j] += U[1, i] * Y[1, j] + U[2, i] * Y[2, j] + U[3, i] * Y[3, j]


@njit(cache=True, inline="always")
def _block(sigma, Z, transpose, Ua, Ub, B):
    """B = Σ_lm L_a,lᵀ (σ [Z_lm]^) L_b,m with L_l = [δ_l0 I, −[u_l]^] (Z_lm = Z[m, l] if transpose)."""
    for i in range(6):
        for j in range(6):
            B[i, j] = 0.0
    for l in range(4):
        for m in range(4):
            if transpose:
                z0, z1, z2 = sigma * Z[m, l, 0], sigma * Z[m, l, 1], sigma * Z[m, l, 2]
            else:
                z0, z1, z2 = sigma * Z[l, m, 0], sigma * Z[l, m, 1], sigma * Z[l, m, 2]
            if l == 0 and m == 0:  # [z]^
                B[0, 1] -= z2
                B[0, 2] += z1
                B[1, 0] += z2
                B[1, 2] -= z0
                B[2, 0] -= z1
                B[2, 1] += z0
            elif l == 0:  # −[z]^[u_m]^ = −(u zᵀ − (z·u) I)
                u0, u1, u2 = Ub[m, 0], Ub[m, 1], Ub[m, 2]
                zu = z0 * u0 + z1 * u1 + z2 * u2
                B[0, 3] -= u0 * z0 - zu
                B[0, 4] -= u0 * z1
                B[0, 5] -= u0 * z2
                B[1, 3] -= u1 * z0
                B[1, 4] -= u1 * z1 - zu
                B[1, 5] -= u1 * z2
                B[2, 3] -= u2 * z0
                B[2, 4] -= u2 * z1
                B[2, 5] -= u2 * z2 - zu
            elif m == 0:  # [u_l]^[z]^ = z uᵀ − (u·z) I
                u0, u1, u2 = Ua[l, 0], Ua[l, 1], Ua[l, 2]
                uz = z0 * u0 + z1 * u1 + z2 * u2
                B[3, 0] += z0 * u0 - uz
                B[3, 1] += z0 * u1
                B[3, 2] += z0 * u2
                B[4, 0] += z1 * u0
                B[4, 1] += z1 * u1 - uz
                B[4, 2] += z1 * u2
                B[5, 0] += z2 * u0
                B[5, 1] += z2 * u1
                B[5, 2] += z2 * u2 - uz
            else:  # −[a]^[z]^[b]^ = −((a × b) zᵀ − (z·b) [a]^)
                a0, a1, a2 = Ua[l, 0], Ua[l, 1], Ua[l, 2]
                b0, b1, b2 = Ub[m, 0], Ub[m, 1], Ub[m, 2]
                c0 = a1 * b2 - a2 * b1
                c1 = a2 * b0 - a0 * b2
                c2 = a0 * b1 - a1 * b0
                zb = z0 * b0 + z1 * b1 + z2 * b2
                B[3, 3] -= c0 * z0
                B[3, 4] -= c0 * z1 + zb * a2
                B[3, 5] -= c0 * z2 - zb * a1
                B[4, 3] -= c1 * z0 - zb * a2
                B[4, 4] -= c1 * z1
                B[4, 5] -= c1 * z2 + zb * a0
                B[5, 3] -= c2 * z0 + zb * a1
                B[5, 4] -= c2 * z1 - zb * a0
                B[5, 5] -= c2 * z2


@njit(cache=True, inline="always")
def _add_block(K_out, k, pab, pba, B):
    for i in range(6):
        for j in range(6):
            K_out[k, pab, i, j] += B[i, j]
            K_out[k, pba, j, i] += B[i, j]


@njit(cache=True)
def cavity_terms(t_g, R_g, pair_k, groups, C, pair_of, with_tangent, F_out, M_out, K_out):
    """Add every triple's F_k,γ (3), M_k,γ (3 × 3) and, if with_tangent, its twist blocks K_k,p
    (6 × 6, p the ordered group pair) — what project_triangles adds for the triangles it stands for."""
    X1 = np.empty((4, 3))
    X2 = np.empty((4, 3))
    X3 = np.empty((4, 3))
    U1 = np.empty((4, 3))
    U2 = np.empty((4, 3))
    U3 = np.empty((4, 3))
    Z1 = np.empty((4, 4, 3))  # Σ_l C_lmn X1_l  (m, n)
    Z2 = np.empty((4, 4, 3))  # Σ_m C_lmn X2_m  (l, n)
    Z3 = np.empty((4, 4, 3))  # Σ_n C_lmn X3_n  (l, m)
    Y = np.empty((4, 3))
    B = np.empty((6, 6))
    for t in range(C.shape[0]):
        k = pair_k[t]
        g1, g2, g3 = groups[t, 0], groups[t, 1], groups[t, 2]
        Ct = C[t]
        _virtual(t_g, R_g, g1, X1, U1)
        _virtual(t_g, R_g, g2, X2, U2)
        _virtual(t_g, R_g, g3, X3, U3)
        _contract(Ct, X1, 0, Z1)
        _contract(Ct, X2, 1, Z2)
        _contract(Ct, X3, 2, Z3)
        _gradient(X2, Z3, False, Y)  # ∂V/∂X1_l = Σ_m X2_m × Z3[l, m]
        _add_force(k, g1, Y, U1, F_out, M_out)
        _gradient(X3, Z1, False, Y)  # ∂V/∂X2_m = Σ_n X3_n × Z1[m, n]
        _add_force(k, g2, Y, U2, F_out, M_out)
        _gradient(X1, Z2, True, Y)  # ∂V/∂X3_n = Σ_l X1_l × Z2[l, n]
        _add_force(k, g3, Y, U3, F_out, M_out)
        if not with_tangent:
            continue
        # ∂²V/∂X1∂X2 = −[X3]^, ∂²V/∂X1∂X3 = [X2]^, ∂²V/∂X2∂X3 = −[X1]^; (b, a) blocks are transposes
        _block(-1.0, Z3, False, U1, U2, B)
        _add_block(K_out, k, pair_of[g1, g2], pair_of[g2, g1], B)
        _block(1.0, Z2, False, U1, U3, B)
        _add_block(K_out, k, pair_of[g1, g3], pair_of[g3, g1], B)
        _block(-1.0, Z1, False, U2, U3, B)
        _add_block(K_out, k, pair_of[g2, g3], pair_of[g3, g2], B)


class GroupCavities:
    """The cavities of a mesh as per-group moment tensors (see the module docstring)."""

    def __init__(self, groups, triangles, tri_pair, efficiency, n_pairs: int):
        self.pair_k, self.groups, self.C = moment_tensors(
            np.asarray(triangles, np.int64),
            np.asarray(tri_pair, np.int64),
            np.asarray(efficiency, np.float64),
            groups.group_of_node,
            groups.offsets,
        )
        G = groups.n_groups
        pair_of = np.full((G, G), -1, dtype=np.int64)
        pair_of[groups.pairs[:, 0], groups.pairs[:, 1]] = np.arange(groups.n_pairs)
        if np.any(pair_of[self.groups[:, [0, 0, 1]], self.groups[:, [1, 2, 2]]] < 0):
            raise ValueError("a cavity triple spans a group pair the projection tables do not hold")
        self.pair_of = pair_of
        self.n_pairs = n_pairs
        self.n_groups = G
        self.n_group_pairs = groups.n_pairs

    @property
    def n_triples(self) -> int:
        return len(self.C)

    def evaluate(self, t_g, R_g, with_tangent: bool):
        """(F (n_pairs, G, 3), M (n_pairs, G, 3, 3), K (n_pairs, P, 6, 6) or None)."""
        F = np.zeros((self.n_pairs, self.n_groups, 3))
        M = np.zeros((self.n_pairs, self.n_groups, 3, 3))
        K = np.zeros((self.n_pairs, self.n_group_pairs, 6, 6)) if with_tangent else np.zeros((1, 1, 6, 6))
        cavity_terms(t_g, R_g, self.pair_k, self.groups, self.C, self.pair_of, with_tangent, F, M, K)
        return F, M, (K if with_tangent else None)
