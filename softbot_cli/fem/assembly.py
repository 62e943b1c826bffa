"""Sparse assembly over a fixed pattern: element blocks are scattered with one bincount.

The CSR pattern of the free dofs is computed once from every field's connectivity; each later
assembly only recomputes the data array.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from softbot_cli.fem.material_kernels import MATERIAL_COROTATIONAL, MATERIAL_NEOHOOKEAN, readonly
from softbot_cli.fem.tet import lame


def element_dofs(conn: NDArray[np.int64]) -> NDArray[np.int64]:
    """(E, n_loc) node indices -> (E, 3 n_loc) dof indices (node-major, xyz)."""
    return (3 * conn[:, :, None] + np.arange(3)).reshape(len(conn), 3 * conn.shape[1])


class Assembler:
    def __init__(self, n_nodes: int, fixed_nodes: NDArray[np.int64], conns: list[NDArray[np.int64]]):
        self.n_dofs = 3 * n_nodes
        free = np.ones(self.n_dofs, dtype=bool)
        free[element_dofs(np.asarray(fixed_nodes).reshape(-1, 1)).ravel()] = False
        self.free = np.flatnonzero(free)
        self.n_free = len(self.free)
        dof_to_free = -np.ones(self.n_dofs, dtype=np.int64)
        dof_to_free[self.free] = np.arange(self.n_free)
        self.dof_to_free = dof_to_free
        self.conns = conns
        keys = []
        for c in conns:
            d = dof_to_free[element_dofs(c)]  # (E, m)
            r = np.repeat(d, d.shape[1], axis=1).ravel()
            col = np.tile(d, (1, d.shape[1])).ravel()
            k = np.where((r >= 0) & (col >= 0), r * self.n_free + col, -1)
            keys.append(k)
        allk = np.concatenate(keys)
        valid = allk >= 0
        uniq, inv = np.unique(allk[valid], return_inverse=True)
        self.nnz = len(uniq)
        scatter = np.full(len(allk), self.nnz, dtype=np.int64)  # invalid -> dummy slot
        scatter[valid] = inv
        self.scatter = scatter
        self.indices = (uniq % self.n_free).astype(np.int32)
        rows = uniq // self.n_free
        self.indptr = np.zeros(self.n_free + 1, dtype=np.int32)
        np.cumsum(np.bincount(rows, minlength=self.n_free), out=self.indptr[1:])

    def vector(self, locals_: list[NDArray[np.float64]]) -> NDArray[np.float64]:
        """Sum element vectors (E, n_loc, 3) of each field into a nodal array (N, 3)."""
        out = np.zeros(self.n_dofs)
        for c, f in zip(self.conns, locals_):
            if f is not None:
                out += np.bincount(element_dofs(c).ravel(), weights=f.ravel(), minlength=self.n_dofs)
        return out.reshape(-1, 3)

    def matrix(self, blocks: list[NDArray[np.float64] | None]) -> sp.csr_matrix:
        """Sum element matrices (E, m, m) of each field into the free-dof CSR matrix."""
        w = np.concatenate(
            [
                b.ravel() if b is not None else np.zeros(len(c) * (3 * c.shape[1]) ** 2)
                for c, b in zip(self.conns, blocks)
            ]
        )
        data = np.bincount(self.scatter, weights=w, minlength=self.nnz + 1)[: self.nnz]
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n_free, self.n_free))


class CompiledAssembly:
    """One-pass assembly of a ForceSystem with the compiled kernels (fem/kernels.py).

    The tetrahedra (the bulk of the work) are computed and scattered straight into the CSR data of
    the fixed pattern: the mesh is cut along z into one chunk per thread, the chunks' interior
    elements run in parallel without races and the few elements on the cuts follow serially (one
    parallel region per assembly). Fiber springs and pressure triangles (few)
    use the reference kernels and a compiled serial scatter. Same result as
    `Assembler.vector/matrix` over `ForceSystem.local` to round-off (tests/test_perf_equivalence.py).
    """

    def __init__(self, assembler: Assembler, system) -> None:  # system: fem.system.ForceSystem
        from softbot_cli.fem import kernels, material_kernels

        self.assembler = assembler
        self.system = system
        self._kernels = kernels
        sizes = [len(c) * (3 * c.shape[1]) ** 2 for c in assembler.conns]
        offsets = np.concatenate([[0], np.cumsum(sizes)])
        self.scatter = []
        self.dofs = []
        for i, c in enumerate(assembler.conns):
            m = 3 * c.shape[1]
            s = assembler.scatter[offsets[i] : offsets[i + 1]].reshape(len(c), m, m)
            self.scatter.append(np.ascontiguousarray(np.where(s >= assembler.nnz, -1, s)).astype(np.int64))
            self.dofs.append(np.ascontiguousarray(element_dofs(c)).astype(np.int64))
        import numba

        tets = assembler.conns[0]
        self.tets = material_kernels.readonly(tets.astype(np.int64, copy=False))
        zc = system.mesh.nodes[self.tets, 2].mean(axis=1)
        threads = max(1, numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
        self.chunk_ptr, self.chunk_elems, self.boundary = kernels.partition_chunks(
            self.tets, zc, threads, assembler.n_dofs // 3
        )

    def _tet_assemble(self, kn, code, xc, mu, lam, g, data, with_tangent):
        sysm = self.system
        return kn.tet_assemble(
            code,
            xc,
            self.tets,
            sysm.rest.grad,
            sysm.rest.volume,
            mu,
            lam,
            self.chunk_ptr,
            self.chunk_elems,
            self.boundary,
            self.dofs[0],
            self.scatter[0],
            g,
            data,
            with_tangent,
        )

    def assemble(self, x: NDArray[np.float64], with_tangent: bool = True):
        """(g, K): nodal generalised forces g (N, 3) of every field (weights not included) and the
        free-dof CSR tangent (None without tangent)."""
        kn = self._kernels
        sysm = self.system
        a = self.assembler
        g = np.zeros(a.n_dofs)
        data = np.zeros(a.nnz) if with_tangent else np.zeros(0)
        mat = sysm.material
        code = MATERIAL_COROTATIONAL if sysm.config.material == "linear" else MATERIAL_NEOHOOKEAN
        mu, lam = lame(mat.young, sysm.config.poisson)
        xc = readonly(np.asarray(x, dtype=np.float64))
        if not with_tangent and code == MATERIAL_NEOHOOKEAN and self.tets.shape[1] == 4:
            bad = kn.neohookean_forces4(
                xc,
                self.tets,
                sysm.rest.grad,
                sysm.rest.volume,
                mu,
                lam,
                self.chunk_ptr,
                self.chunk_elems,
                self.boundary,
                g,
            )
        else:
            bad = self._tet_assemble(kn, code, xc, mu, lam, g, data, with_tangent)
        if bad:
            from softbot_cli.errors import ConvergenceError

            raise ConvergenceError("Neo-Hookean element inverted (det F ≤ 0)")
        fields = []
        if sysm.springs is not None:
            fields.append(sysm.springs.force(xc[sysm.mesh.fibers], with_tangent))
        fields.append(sysm.pressure.force(xc[sysm.triangles], with_tangent))
        for i, (f, k) in enumerate(fields, start=1):
            E = len(f)
            fk = np.ascontiguousarray(f.reshape(E, -1))
            kk = np.ascontiguousarray(k) if k is not None else np.zeros((1, 1, 1))
            kn.scatter_blocks(kk, self.scatter[i], self.dofs[i], fk, g, data, with_tangent)
        K = sp.csr_matrix((data, a.indices, a.indptr), shape=(a.n_free, a.n_free)) if with_tangent else None
        return g.reshape(-1, 3), K
