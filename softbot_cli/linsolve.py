"""Sparse direct solvers for the full FEM, chosen by measurement (see README, 'Linear solver').

Backends: 'superlu' (SciPy, always available; column ordering configurable) and 'pardiso'
(Intel MKL PARDISO through pypardiso, when installed). `auto` picks pardiso if importable, else
SuperLU with the ordering that measured fastest on our meshes.
"""

from __future__ import annotations

import weakref
from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

Solve = Callable[[np.ndarray], np.ndarray]

SUPERLU_ORDERING = "MMD_AT_PLUS_A"  # measured fastest for our symmetric FEM patterns


def _have_pardiso() -> bool:
    try:
        import pypardiso  # noqa: F401
    except ImportError:
        return False
    return True


def available() -> list[str]:
    out = ["superlu", "superlu-colamd"]
    if _have_pardiso():
        out.append("pardiso")
    return out


def resolve(name: str) -> str:
    if name == "auto":
        return "pardiso" if _have_pardiso() else "superlu"
    if name not in ("superlu", "superlu-colamd", "pardiso"):
        raise ValueError(f"unknown linear solver {name!r}")
    if name == "pardiso" and not _have_pardiso():
        raise ValueError("linear solver 'pardiso' needs the pypardiso package")
    return name


def factorize(K: sp.csr_matrix, name: str = "auto") -> Solve:
    """Factorise K once; return a function that solves K u = b."""
    name = resolve(name)
    if name == "pardiso":
        import pypardiso

        solver = pypardiso.PyPardisoSolver(mtype=11)
        Kc = sp.csr_matrix(K)
        solver.factorize(Kc)

        def solve(b: np.ndarray) -> np.ndarray:
            return solver.solve(Kc, np.asarray(b, dtype=float))

        # PyPardisoSolver has no destructor: without this, every factorisation's MKL memory leaks
        # (measured: >10 GB after one calibration on the default mesh).
        weakref.finalize(solve, solver.free_memory, True)
        return solve
    perm = "COLAMD" if name == "superlu-colamd" else SUPERLU_ORDERING
    lu = spla.splu(sp.csc_matrix(K), permc_spec=perm, options={"SymmetricMode": True})
    return lu.solve
