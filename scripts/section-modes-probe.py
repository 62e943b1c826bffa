"""Probe (not used by softbot): which section kinematics would free the reduced model of Poisson
locking? Small-load limit only.

The beam-reduced model carries every node of a mesh layer on one rigid frame. Here the nodes get,
beside the six linearised rigid modes (translation, small rotation), families of section modes,
and the full FEM's exact tangent at rest K (linear material, fibers, no gravity) is projected on
that subspace P: u = P (PᵀKP)⁻¹ Pᵀ f. The tip's response to a small pressure (pair 0: bending;
all pairs: elongation; pair 0 and half of pair 1: a combination) is compared with the full solve
K⁻¹f on the same mesh and E.

    rigid       the six rigid modes (the model as it is)
    affine      + uniform in-plane strain of the section (dilatation, two shears)
    chambers    + the in-section shape of the full FEM's response to each pair's pressure at
                  the mid-height layer, with its mean and linear part removed (snapshot modes:
                  the chamber walls' own deformation), three; the same shape at every layer
    affine+chambers

Amplitudes either per mesh layer (`--per layer`) or, as a reduced model would have them, per beam
frame (every 5 mm from the clamp face) and linearly interpolated to the layers between
(`--per frame`, the default; on `coarse` the layers are the frames).

    .venv/bin/python scripts/section-modes-probe.py [--mesh coarse] [--poisson 0.45] [--per frame]
"""

from __future__ import annotations

import argparse

import numpy as np
import scipy.sparse.linalg as spla

from softbot_cli.mesh.resolve import resolve_mesh
from softbot_cli.models.full import FullModel
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.units import KPA

KINDS = ("rigid", "affine", "chambers", "affine+chambers")
FRAME_DZ = 5.0


def section_snapshots(X: np.ndarray, sel: np.ndarray, responses: np.ndarray) -> list[np.ndarray]:
    """Each response's displacement at nodes `sel`, its mean and linear part in (x, y) removed."""
    d = X[sel] - X[sel].mean(axis=0)
    linear = np.column_stack([np.ones(len(sel)), d[:, 0], d[:, 1]])
    out = []
    for u in responses:
        s = u.reshape(-1, 3)[sel]
        out.append(s - linear @ np.linalg.lstsq(linear, s, rcond=None)[0])
    return out


def layer_modes(d: np.ndarray, kind: str, shapes: list[np.ndarray]) -> list[np.ndarray]:
    """Displacement fields (n, 3) of one layer's nodes at offsets `d` from the layer's centre."""
    n, dx, dy = len(d), d[:, 0], d[:, 1]

    def field(ux=0.0, uy=0.0, uz=0.0) -> np.ndarray:
        m = np.zeros((n, 3))
        m[:, 0], m[:, 1], m[:, 2] = ux, uy, uz
        return m

    modes = [field(ux=1.0), field(uy=1.0), field(uz=1.0)]
    modes += [np.cross(w, d) for w in np.eye(3)]
    if "affine" in kind:
        modes += [field(ux=dx, uy=dy), field(ux=dx, uy=-dy), field(ux=dy, uy=dx)]
    if "chambers" in kind:
        modes += shapes
    return modes


def weights(z: float, top: float, per: str) -> list[tuple[float, float]]:
    """(amplitude key, weight) of a layer at height z: its own, or its two frames'."""
    if per == "layer" or z <= 0.0:
        return [(z, 1.0)]
    fz = np.append(np.arange(0.0, top, FRAME_DZ), top)
    k = min(int(np.searchsorted(fz, z, side="right")) - 1, len(fz) - 2)
    s = (z - fz[k]) / (fz[k + 1] - fz[k])
    return [(fz[k], 1.0 - s), (fz[k + 1], s)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mesh", default="coarse")
    ap.add_argument("--poisson", type=float, default=0.45)
    ap.add_argument("--per", choices=("frame", "layer"), default="frame")
    args = ap.parse_args()
    mesh = resolve_mesh(1, args.mesh)
    cfg = MechanicsConfig(material="linear", young_kpa=100.0, poisson=args.poisson, gravity=False)
    full = FullModel(mesh, cfg)
    X, free = mesh.nodes, full.assembler.free
    full.system.set_pressures(np.zeros(mesh.n_pairs))
    _, K = full.evaluate(X.copy())
    lu = spla.splu(K.tocsc())
    Ha = full.system.pair_volume_gradients(X).reshape(mesh.n_pairs, -1)[:, free] * KPA
    tip = full.observers["tip"].matrix(mesh.n_nodes)[:, free]
    loads = {"bending": Ha[0], "elongation": Ha.sum(axis=0), "combined": Ha[0] + 0.5 * Ha[1]}
    exact = {name: tip @ lu.solve(f) for name, f in loads.items()}
    per_pair = np.zeros((mesh.n_pairs, mesh.n_nodes * 3))
    per_pair[:, free] = np.array([lu.solve(h) for h in Ha])
    z = np.round(X[:, 2], 6)
    layers = np.unique(z)
    ref = np.flatnonzero(z == layers[np.argmin(abs(layers - 0.5 * layers.max()))])
    ref_shapes = section_snapshots(X, ref, per_pair)
    print(f"mesh {args.mesh}, ν = {args.poisson}, amplitudes per {args.per}: tip response / full FEM's")
    for kind in KINDS:
        columns: dict[tuple[float, int], np.ndarray] = {}
        for zz in layers:
            sel = np.flatnonzero(z == zz)
            nearest = np.argmin(((X[sel, None, :2] - X[None, ref, :2]) ** 2).sum(axis=-1), axis=1)
            modes = layer_modes(X[sel] - X[sel].mean(axis=0), kind, [s[nearest] for s in ref_shapes])
            for j, m in enumerate(modes):
                for key, w in weights(zz, layers.max(), args.per):
                    v = columns.setdefault((key, j), np.zeros(mesh.n_nodes * 3))
                    v.reshape(-1, 3)[sel] += w * m
        P = np.array([v[free] for v in columns.values()]).T
        P = P[:, np.linalg.norm(P, axis=0) > 1e-12]  # the clamped layers' modes vanish
        Kr = P.T @ (K @ P)
        ratios = [
            np.linalg.norm(tip @ (P @ np.linalg.lstsq(Kr, P.T @ f, rcond=None)[0])) / np.linalg.norm(exact[name])
            for name, f in loads.items()
        ]
        print(f"  {kind:<16} {P.shape[1]:>4} dofs  " + "  ".join(f"{n} {r:.3f}" for n, r in zip(loads, ratios)))


if __name__ == "__main__":
    main()
