"""Sparse direct solvers for the full FEM, chosen by measurement (`softbot bench` reports which).

Backends:
- 'pardiso' — Intel MKL PARDISO (through the MKL runtime pypardiso loads). The tangent is
  symmetric (every field derives from a potential: the corotational force is the gradient of the
  fixed-corotated energy, pressure is p·∂V/∂x, springs and gravity are conservative), so the
  default is the symmetric-indefinite mode (mtype −2, upper triangle: half the factor). The
  symbolic analysis (ordering) runs once per sparsity pattern; every later factorisation is
  numeric only (phase 22). No iterative refinement unless a pivot was perturbed. 'pardiso-lu'
  keeps the unsymmetric mode (mtype 11) for comparison.
- 'superlu' — SciPy SuperLU (always available), MMD on AᵀA+A with symmetric mode;
  'superlu-colamd' — COLAMD ordering. SuperLU redoes the ordering at every factorisation.
`auto` picks pardiso when MKL is importable, else SuperLU.

Precision: `single=True` factorises in single precision (PARDISO iparm(28) = 1; SuperLU on the
float32 matrix), solves returning float64. For an iteration that only uses the factor as its
preconditioner (modified Newton: convergence is decided by the exact double-precision residual)
it is nearly as good as the double factor: one solve's relative residual is 4e-4 … 4e-3 on the
virtual rig's tangent (a stale double factor's is of order 1), and the closed-loop replay of
docs/performance.md §9.2 takes 4.1 Newton iterations per step instead of 3.8. Not for solves
that must be exact (sensitivities): refined against the exact tangent, such a solve's residual
falls by only ≈ 0.07 per refinement. Measured on `medium` (20,736 dofs, one thread, loaded
machine): factorisation 155 ms instead of 266 ms, a solve 8.3 ms instead of 11.2 ms.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

Solve = Callable[[np.ndarray], np.ndarray]

SUPERLU_ORDERING = "MMD_AT_PLUS_A"  # measured faster than COLAMD for our symmetric FEM patterns
BACKENDS = ("superlu", "superlu-colamd", "pardiso", "pardiso-lu")


def _have_pardiso() -> bool:
    try:
        import pypardiso  # noqa: F401
    except ImportError:
        return False
    return True


def available() -> list[str]:
    out = ["superlu", "superlu-colamd"]
    if _have_pardiso():
        out += ["pardiso", "pardiso-lu"]
    return out


def resolve(name: str) -> str:
    if name == "auto":
        return "pardiso" if _have_pardiso() else "superlu"
    if name not in BACKENDS:
        raise ValueError(f"unknown linear solver {name!r} (choose auto, {', '.join(BACKENDS)})")
    if name.startswith("pardiso") and not _have_pardiso():
        raise ValueError(f"linear solver {name!r} needs the pypardiso package")
    return name


class StaleFactorization(RuntimeError):
    """A solve was asked of a factorisation that the solver has since replaced."""


class _Pardiso:
    """One PARDISO handle for matrices of a fixed pattern: analysis once, then numeric factorisations."""

    def __init__(self, symmetric: bool, single: bool = False):
        import pypardiso

        self._ps = pypardiso.PyPardisoSolver(mtype=-2 if symmetric else 11)
        self.dtype = np.float32 if single else np.float64
        ip = self._ps.iparm  # 0-based copy of PARDISO's 1-based iparm
        ip[0] = 1  # our settings below (the rest 0 = default)
        ip[1] = 2  # nested-dissection (METIS) ordering
        ip[7] = 0  # no iterative refinement unless pivots were perturbed (then 2, see factorize):
        #            measured 3x faster solves at the same 3e-11 residual on the robot's tangent
        ip[9] = 8 if symmetric else 13  # pivot perturbation 1e-8 / 1e-13
        ip[10] = 0 if symmetric else 1  # scaling and weighted matching (unsymmetric only)
        ip[12] = 0 if symmetric else 1
        ip[20] = 1  # Bunch-Kaufman pivoting (symmetric indefinite)
        ip[27] = 1 if single else 0  # single-precision factorisation and solves
        self.symmetric = symmetric
        self._pattern: tuple[np.ndarray, np.ndarray] | None = None  # analysed (indptr, indices), 1-based int32
        self._key: tuple[np.ndarray, np.ndarray] | None = None
        self._upper: np.ndarray | None = None
        self.generation = 0

    def _call(self, phase: int, data: np.ndarray, b: np.ndarray) -> np.ndarray:
        ps = self._ps
        assert self._pattern is not None  # analysed before any call
        ia, ja = self._pattern
        assert data.dtype == self.dtype and b.dtype == self.dtype
        x = np.zeros_like(b)
        err = ctypes.c_int32(0)
        i32 = ctypes.POINTER(ctypes.c_int32)
        f64 = ctypes.POINTER(ctypes.c_float if self.dtype == np.float32 else ctypes.c_double)
        ps._mkl_pardiso(
            ps.pt.ctypes.data_as(ctypes.POINTER(ps._pt_type[0])),
            ctypes.byref(ctypes.c_int32(1)),
            ctypes.byref(ctypes.c_int32(1)),
            ctypes.byref(ctypes.c_int32(ps.mtype)),
            ctypes.byref(ctypes.c_int32(phase)),
            ctypes.byref(ctypes.c_int32(len(ia) - 1)),
            data.ctypes.data_as(f64),
            ia.ctypes.data_as(i32),
            ja.ctypes.data_as(i32),
            ps.perm.ctypes.data_as(i32),
            ctypes.byref(ctypes.c_int32(1 if b.ndim == 1 else b.shape[1])),
            ps.iparm.ctypes.data_as(i32),
            ctypes.byref(ctypes.c_int32(0)),
            b.ctypes.data_as(f64),
            x.ctypes.data_as(f64),
            ctypes.byref(err),
        )
        if err.value != 0:
            raise np.linalg.LinAlgError(f"PARDISO error {err.value} (phase {phase})")
        return x

    def factorize(self, K: sp.csr_matrix) -> Solve:
        K = sp.csr_matrix(K)
        if not K.has_sorted_indices:
            K.sort_indices()
        key = (K.indptr, K.indices)
        if (
            self._pattern is None
            or self._key is None
            or self._key is not key
            and not (np.array_equal(self._key[0], key[0]) and np.array_equal(self._key[1], key[1]))
        ):
            self._key = key
            if self.symmetric:
                rows = np.repeat(np.arange(K.shape[0]), np.diff(K.indptr))
                upper = np.flatnonzero(K.indices >= rows)
                U = sp.csr_matrix(
                    (
                        K.data[upper],
                        K.indices[upper],
                        np.concatenate([[0], np.cumsum(np.bincount(rows[upper], minlength=K.shape[0]))]),
                    ),
                    shape=K.shape,
                )
                self._upper = upper
                self._pattern = ((U.indptr + 1).astype(np.int32), (U.indices + 1).astype(np.int32))
            else:
                self._upper = None
                self._pattern = ((K.indptr + 1).astype(np.int32), (K.indices + 1).astype(np.int32))
            data = self._data(K)
            self._call(11, data, np.zeros(K.shape[0], self.dtype))
        data = self._data(K)
        self._ps.iparm[7] = 0
        self._call(22, data, np.zeros(K.shape[0], self.dtype))
        if self._ps.iparm[13] > 0:  # perturbed pivots: let the solves refine
            self._ps.iparm[7] = 2
        self.generation += 1
        gen = self.generation

        def solve(b: np.ndarray) -> np.ndarray:
            if gen != self.generation:
                raise StaleFactorization("this PARDISO factorisation was replaced by a newer one")
            bb = np.asfortranarray(np.asarray(b, dtype=self.dtype))
            return np.ascontiguousarray(self._call(33, data, bb), dtype=np.float64)

        return solve

    def _data(self, K: sp.csr_matrix) -> np.ndarray:
        return np.ascontiguousarray(K.data[self._upper] if self._upper is not None else K.data, dtype=self.dtype)

    def __del__(self):  # release PARDISO's memory
        try:
            if self._pattern is not None:
                self._call(-1, np.zeros(1, self.dtype), np.zeros(len(self._pattern[0]) - 1, self.dtype))
        except (np.linalg.LinAlgError, OSError, AttributeError, TypeError, ImportError):  # at shutdown
            return


class SparseSolver:
    """Repeated factorisations of matrices with one sparsity pattern (the FEM tangent).

    `factorize(K)` returns a solve function; with PARDISO the symbolic analysis is reused and only
    the newest factorisation stays valid (an older solve function raises StaleFactorization).
    `single`: factorise in single precision (see the module's note; solves return float64)."""

    def __init__(self, name: str = "auto", single: bool = False):
        self.name = resolve(name)
        self.single = single
        pardiso = self.name.startswith("pardiso")
        self._pardiso = _Pardiso(self.name == "pardiso", single) if pardiso else None

    def factorize(self, K: sp.csr_matrix) -> Solve:
        if self._pardiso is not None:
            return self._pardiso.factorize(K)
        perm = "COLAMD" if self.name == "superlu-colamd" else SUPERLU_ORDERING
        A = sp.csc_matrix(K, dtype=np.float32 if self.single else np.float64)
        lu = spla.splu(A, permc_spec=perm, options={"SymmetricMode": True})
        if not self.single:
            return lu.solve
        return lambda b: lu.solve(np.asarray(b, np.float32)).astype(np.float64)


def factorize(K: sp.csr_matrix, name: str = "auto") -> Solve:
    """Factorise K once; return a function that solves K u = b (a fresh solver each call)."""
    return SparseSolver(name).factorize(K)
