"""Small hand-made meshes for kernel tests (independent of the robot mesher)."""

from __future__ import annotations

import numba
import numpy as np

from softbot_cli.fem import kernels
from softbot_cli.fem.material_kernels import readonly


def box_mesh(n: int = 3, size: float = 2.0, jitter: float = 0.0, seed: int = 0):
    """Structured cube [0,size]³ of n³ cells, each split into 6 tets (Kuhn split, conforming)."""
    g = np.linspace(0.0, size, n + 1)
    X = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    idx = np.arange((n + 1) ** 3).reshape(n + 1, n + 1, n + 1)
    tets = []
    perms = [(0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)]
    for i in range(n):
        for j in range(n):
            for k in range(n):
                base = np.array([i, j, k])
                for p in perms:
                    path = [base.copy()]
                    cur = base.copy()
                    for ax in p:
                        cur = cur.copy()
                        cur[ax] += 1
                        path.append(cur)
                    tets.append([idx[tuple(v)] for v in path])
    tets = np.array(tets)
    if jitter:
        rng = np.random.default_rng(seed)
        interior = np.all((X > 1e-9) & (X < size - 1e-9), axis=1)
        X = X + interior[:, None] * rng.uniform(-jitter, jitter, X.shape) * size / n
    # orient positively
    D = np.linalg.det(np.swapaxes(X[tets[:, 1:]] - X[tets[:, :1]], 1, 2))
    tets[D < 0] = tets[D < 0][:, [0, 2, 1, 3]]
    return X, tets


def boundary_triangles(tets: np.ndarray) -> np.ndarray:
    """Outward-oriented boundary faces of a positively oriented tet mesh."""
    faces = np.concatenate([tets[:, [1, 2, 3]], tets[:, [0, 3, 2]], tets[:, [0, 1, 3]], tets[:, [0, 2, 1]]])
    key = np.sort(faces, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return faces[cnt[inv.ravel()] == 1]


def element_forces_tangents(material: int, x, tets, rest, mu: float, lam: float, with_tangent: bool = True):
    """Each element's force (M, n, 3) and tangent (M, 3n, 3n) from the full model's assembly kernel
    (fem.kernels.tet_assemble), every element on nodes of its own so nothing is summed; and the
    number of inverted elements (left at zero in the outputs)."""
    M, n = tets.shape
    m = 3 * n
    own = np.arange(M * n, dtype=np.int64).reshape(M, n)
    chunks = kernels.partition_chunks(own, np.arange(M, dtype=float), max(1, numba.config.NUMBA_NUM_THREADS), M * n)
    f, K = np.zeros(M * m), np.zeros(M * m * m)
    bad = kernels.tet_assemble(
        material, readonly(np.asarray(x, float)[tets].reshape(-1, 3)), readonly(own), rest.grad, rest.volume, mu, lam,
        *chunks, np.arange(M * m, dtype=np.int64).reshape(M, m), np.arange(M * m * m, dtype=np.int64).reshape(M, m, m),
        f, K, with_tangent,
    )  # fmt: skip
    return f.reshape(M, n, 3), K.reshape(M, m, m), bad
