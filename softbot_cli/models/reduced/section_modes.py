"""The section modes Φ of the deformable-section kinematics (sections.py; docs/design.md §7).

Each mode is an in-plane-and-axial displacement field of a cross-section, the same at every
layer (by nearest node in the section plane), named by the mode sets of `basis`:

- `affine`: the uniform in-plane strain of the section (dilatation, two shears) — what a
  ν = 0.45 material needs under elongation and what rigid sections forbid (Poisson locking);
- `anticlastic`: the in-plane field of bending's Poisson strain about either axis
  (u_x = xy, u_y = (y² − x²)/2 and its rotation by 90°);
- `chambers`, `chambers@P`: one shape per pair, the full FEM's tangent response to that pair's
  pressure at the layer nearest z = L/2 (in module 1's chambers) — at rest, or at the equilibrium under P kPa in every
  pair — its mean and linear part removed;
- `podK`: the K leading POD modes of what the pairs' rest responses leave in each layer once the
  layer's rigid motion and the modes listed before them are taken out.

The full-FEM responses use the linear material with fibers and no gravity; they depend on the
mesh and ν only (not on E: a response per kPa scales as 1/E and every mode is normalised to a
largest component of 1). A basis is cached as .npz under the hyper-reduction cache directory,
keyed by the mesh arrays, ν, the fiber stiffness and the basis names.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from softbot_cli.errors import UserError
from softbot_cli.mesh.tetmesh import TetMesh, mesh_digest
from softbot_cli.models.reduced.sections import LAYER_DECIMALS
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.units import KPA

FloatArray = NDArray[np.float64]

FORMAT_VERSION = 1  # of the cached basis; a change of the construction below bumps it
# per robot size, the basis the measurements of docs/design.md §7 chose
DEFAULT_BASIS = {
    1: ("affine", "anticlastic", "chambers", "pod3", "chambers@100", "chambers@200"),
    2: ("affine", "anticlastic", "chambers", "pod3"),
}
MODE_SETS = ("affine", "anticlastic", "chambers", "chambers@P", "podK")


def _nearest(X: FloatArray, ref: NDArray[np.int64]) -> NDArray[np.int64]:
    """Each node's nearest node of the layer `ref` in the section plane."""
    return np.argmin(((X[:, None, :2] - X[None, ref, :2]) ** 2).sum(axis=-1), axis=1)


def _layers(mesh: TetMesh) -> list[NDArray[np.int64]]:
    """Node indices of each layer above the clamp (z > 0)."""
    z = np.round(mesh.nodes[:, 2], LAYER_DECIMALS)
    return [np.flatnonzero(z == h) for h in np.unique(z[z > 0])]


def pair_responses(mesh: TetMesh, config: MechanicsConfig, level_kpa: float = 0.0) -> list[FloatArray]:
    """The full FEM's tangent response (N, 3) to each pair's pressure (per kPa), at rest or at the
    equilibrium under `level_kpa` in every pair (linear material, fibers, no gravity)."""
    from softbot_cli.models.full import FullModel

    full = FullModel(
        mesh,
        MechanicsConfig(
            material="linear",
            poisson=config.poisson,
            gravity=False,
            fiber_stiffness_n_per_mm=config.fiber_stiffness_n_per_mm,
        ),
    )
    if level_kpa > 0:
        from softbot_cli.models.base import solve_ramped

        solve_ramped(full, np.full(mesh.n_pairs, level_kpa))
    x, free = full.x.copy(), full.assembler.free
    _, K = full.evaluate(x)
    lu = spla.splu(K.tocsc())
    out = []
    for h in full.system.pair_volume_gradients(x).reshape(mesh.n_pairs, -1)[:, free] * KPA:
        u = np.zeros(mesh.n_nodes * 3)
        u[free] = lu.solve(h)
        out.append(u.reshape(-1, 3))
    return out


def chamber_shapes(mesh: TetMesh, responses: list[FloatArray]) -> list[FloatArray]:
    """Module 1's pairs' in-section response shapes (N, 3) at the layer nearest z = L/2 (in module
    1's chambers), mean and linear
    part removed, largest component 1, at every node by nearest node in plane."""
    X = mesh.nodes
    layers = _layers(mesh)
    ref = min(layers, key=lambda idx: abs(X[idx[0], 2] - 0.5 * mesh.geometry.module_length))
    d = X[ref] - X[ref].mean(axis=0)
    linear = np.column_stack([np.ones(len(ref)), d[:, 0], d[:, 1]])
    nearest = _nearest(X, ref)
    shapes = []
    for u in responses[:3]:
        sh = u[ref] - linear @ np.linalg.lstsq(linear, u[ref], rcond=None)[0]
        shapes.append((sh / np.abs(sh).max())[nearest])
    return shapes


def pod_shapes(mesh: TetMesh, responses: list[FloatArray], modes: FloatArray, k: int) -> list[FloatArray]:
    """The k leading POD modes (N, 3) of what every response leaves in each layer once the layer's
    rigid motion (linearised) and `modes` (N, 3, M) are taken out; shared by every layer."""
    X = mesh.nodes
    offsets = X * np.array([1.0, 1.0, 0.0])
    layers = _layers(mesh)
    ref = max(layers, key=len)  # the fullest layer (the caps'), so every node has its own place
    nearest = _nearest(X, ref)
    rows = []
    for u in responses:
        for idx in layers:
            rot = np.stack([np.cross(np.eye(3)[a], offsets[idx]).ravel() for a in range(3)], axis=1)
            A = np.hstack([np.tile(np.eye(3), (len(idx), 1)), rot, modes[idx].reshape(3 * len(idx), -1)])
            b = u[idx].ravel()
            v = np.zeros((len(ref), 3))
            v[nearest[idx]] = (b - A @ np.linalg.lstsq(A, b, rcond=None)[0]).reshape(-1, 3)
            rows.append(v.ravel())
    pod = np.linalg.svd(np.asarray(rows), full_matrices=False)[2][:k].reshape(k, len(ref), 3)
    pod = pod / np.abs(pod).max(axis=(1, 2))[:, None, None]
    return [m[nearest] for m in pod]


def check_basis(basis: tuple[str, ...]) -> None:
    for name in basis:
        ok = name in ("affine", "anticlastic", "chambers")
        ok |= name.startswith("chambers@") and name[9:].replace(".", "", 1).isdigit()
        ok |= name.startswith("pod") and name[3:].isdigit() and int(name[3:]) > 0
        if not ok:
            raise UserError(f"unknown section mode set {name!r} (known: {', '.join(MODE_SETS)})")


def build_modes(mesh: TetMesh, config: MechanicsConfig, basis: tuple[str, ...]) -> FloatArray:
    """Φ (N, 3, M): the modes of `basis` in order; each pressure level's responses solved once."""
    check_basis(basis)
    a, b = mesh.nodes[:, 0] / 5.0, mesh.nodes[:, 1] / 5.0  # in-plane coordinates, O(1) on the section
    modes: list[FloatArray] = []
    responses: dict[float, list[FloatArray]] = {}

    def planar(ux: FloatArray, uy: FloatArray) -> None:
        m = np.zeros((mesh.n_nodes, 3))
        m[:, 0], m[:, 1] = ux, uy
        modes.append(m)

    def at(level: float) -> list[FloatArray]:
        if level not in responses:
            responses[level] = pair_responses(mesh, config, level)
        return responses[level]

    for name in basis:
        if name == "affine":
            for ux, uy in ((a / 2, b / 2), (a / 2, -b / 2), (b / 2, a / 2)):
                planar(ux, uy)
        elif name == "anticlastic":
            for ux, uy in ((a * b, 0.5 * (b * b - a * a)), (0.5 * (a * a - b * b), a * b)):
                planar(ux, uy)
        elif name.startswith("chambers"):
            modes += chamber_shapes(mesh, at(float(name.partition("@")[2] or 0.0)))
        else:
            prior = np.stack(modes, axis=2) if modes else np.zeros((mesh.n_nodes, 3, 0))
            modes += pod_shapes(mesh, at(0.0), prior, int(name[3:]))
    return np.stack(modes, axis=2) if modes else np.zeros((mesh.n_nodes, 3, 0))


def basis_key(mesh: TetMesh, config: MechanicsConfig, basis: tuple[str, ...]) -> str:
    meta = json.dumps([FORMAT_VERSION, config.poisson, config.fiber_stiffness_n_per_mm, list(basis)])
    return mesh_digest(mesh, (mesh.fibers,), meta)


def section_modes(mesh: TetMesh, config: MechanicsConfig, basis: tuple[str, ...], cache: Path | None) -> FloatArray:
    """Φ of `basis` on `mesh`, read from `cache` (a directory) when built before, else built and
    written there (no cache: built every time)."""
    check_basis(basis)
    path = None if cache is None else Path(cache) / f"sections-{basis_key(mesh, config, basis)}.npz"
    if path is not None and path.exists():
        with np.load(path) as data:
            return np.asarray(data["modes"])
    modes = build_modes(mesh, config, basis)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, modes=modes, basis=np.array(basis))
        tmp.replace(path)
    return modes
