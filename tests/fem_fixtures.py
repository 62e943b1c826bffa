"""Small hand-made meshes for kernel tests (independent of the robot mesher)."""

from __future__ import annotations

import numpy as np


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
