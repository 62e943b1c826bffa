"""Compiled element kernels of the full model (numba, `cache=True`): element forces and consistent
tangents, and the one-pass assembly that scatters them into the CSR data of the fixed pattern.

The numpy kernels next to this module (corotational.py, neohookean.py, cavity.py) are the
reference formulation: readable, batched, FD-tested. The kernels here compute the same forces and
consistent tangents element by element, in registers, writing into preallocated arrays;
tests/test_perf_equivalence.py checks them against the reference to 1e-10 relative. The material
law P(F), dP[dF] they integrate is in material_kernels.py; the element tangent is
K[(a,i),(b,k)] = V (dP[e_k ∇N_bᵀ] ∇N_a)_i.

The element loop passes two structs (namedtuples, native to numba) instead of two dozen
arguments: TetElements (the element set and its material) and ElementScratch (a chunk's scratch
arrays, allocated in the parallel region). The structs are unpacked in compiled functions of
their own, not inside a prange loop (numba's parallel array analysis fails on that):
`_assemble_one` per element — the shape the assembly had with positional arguments, so its
compiled arithmetic and results are the same.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from softbot_cli.fem.material_kernels import (
    FASTMATH,
    MATERIAL_COROTATIONAL,
    MATERIAL_NEOHOOKEAN,
    column_features,
    material_state,
    material_tangent,
)


class TetElements(NamedTuple):
    """The elements a kernel runs over: material code (MATERIAL_*), positions x (N, 3),
    connectivity tets (M, n), rest shape gradients grad (M·Q, n, 3) and weights vol (M·Q,) of the
    Q quadrature points per element, Lamé parameters mu, lam."""

    material: int
    x: np.ndarray
    tets: np.ndarray
    grad: np.ndarray
    vol: np.ndarray
    mu: float
    lam: float


class ElementScratch(NamedTuple):
    """Scratch arrays of _tet_element for elements of n nodes (m = 3n): node positions xe (n, 3),
    3×3 work matrices of the material law, element force fe (n, 3) and tangent Ke (m, m), and the
    corotational column features Xc (9, m), Lf and Rf (10, m)."""

    xe: np.ndarray
    F: np.ndarray
    P: np.ndarray
    R: np.ndarray
    S: np.ndarray
    sig0: np.ndarray
    Ainv: np.ndarray
    X: np.ndarray
    C: np.ndarray
    dF: np.ndarray
    dP: np.ndarray
    fe: np.ndarray
    Ke: np.ndarray
    Xc: np.ndarray
    Lf: np.ndarray
    Rf: np.ndarray


@njit(cache=True, inline="always")
def _tet_element(el, e, ws, with_tangent):
    """Force ws.fe (n, 3) and, if asked, tangent ws.Ke (3n, 3n) of element e of `el` (TetElements)
    with n = tets.shape[1] nodes, integrated over its Q = len(grad) // len(tets) quadrature points
    (linear tets: Q = 1; the rest data of point q of element e is at row e·Q + q of grad (·, n, 3)
    and vol (·,): its shape gradients and weight). ws: ElementScratch. Returns the state status."""
    material, x, tets, grad, vol, mu, lam = el
    xe, F, P, R, S, sig0, Ainv, X, C, dF, dP, fe, Ke, Xc, Lf, Rf = ws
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
            column_features(S, sig0, Ainv, mu, lam, 3 * n, Xc, Lf, Rf)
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
    """ElementScratch for elements of n nodes."""
    m = 3 * n
    return ElementScratch(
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


@njit(cache=True, fastmath=FASTMATH)
def _assemble_one(el, e, ws, dof_scatter, K_scatter, g_out, K_data, with_tangent):
    """Element e of `el` (TetElements) added into the nodal forces g_out and the CSR data K_data
    (see tet_assemble), on the chunk's scratch ws. Returns False if the element is inverted."""
    if not _tet_element(el, e, ws, with_tangent):
        return False
    fe, Ke = ws.fe, ws.Ke
    n = el.tets.shape[1]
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
    el = TetElements(material, x, tets, grad, vol, mu, lam)
    n_chunks = chunk_ptr.shape[0] - 1
    nb = np.zeros(n_chunks + 1, dtype=np.int64)
    for c in prange(n_chunks):
        ws = _element_scratch(tets.shape[1])
        for idx in range(chunk_ptr[c], chunk_ptr[c + 1]):
            if not _assemble_one(el, chunk_elems[idx], ws, dof_scatter, K_scatter, g_out, K_data, with_tangent):
                nb[c] += 1
    ws = _element_scratch(tets.shape[1])
    for idx in range(boundary.shape[0]):
        if not _assemble_one(el, boundary[idx], ws, dof_scatter, K_scatter, g_out, K_data, with_tangent):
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
