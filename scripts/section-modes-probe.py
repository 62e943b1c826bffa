"""Probe (not used by softbot): which section kinematics would free the reduced model of Poisson
locking? Small-load limit only.

The beam-reduced model carries every node of a mesh layer on one rigid frame. Here each layer's
nodes get, beside the six linearised rigid modes (translation, small rotation), one family of
section modes, and the full FEM's exact tangent at rest K (linear material, fibers, no gravity) is
projected on that subspace P: u = P (PᵀKP)⁻¹ Pᵀ f. The tip's response to a small pressure (pair 0:
bending; all pairs: elongation) is compared with the full solve K⁻¹f on the same mesh and E.

    rigid       the six rigid modes (the model as it is)
    affine      + uniform in-plane strain of the section (dilatation, two shears)
    quadratic   + the affine modes and quadratic fields in every direction (the Poisson modes of
                  beam bending: u_x ∝ x² − y², u_y ∝ xy)
    chambers    + the in-section shape of the full FEM's response to each pair's pressure, with the
                  layer's mean and linear part removed (snapshot modes: the chamber walls' own
                  deformation), three per layer
    affine+chambers

    .venv/bin/python scripts/section-modes-probe.py [--mesh coarse] [--poisson 0.45]
"""

from __future__ import annotations

import argparse

import numpy as np
import scipy.sparse.linalg as spla

from softbot.mesh.resolve import resolve_mesh
from softbot.models.full import FullModel
from softbot.models.system import MechanicsConfig
from softbot.units import KPA

KINDS = ("rigid", "affine", "quadratic", "chambers", "affine+chambers")


def layer_modes(d: np.ndarray, kind: str, snapshots: list[np.ndarray]) -> list[np.ndarray]:
    """Displacement fields (n, 3) of one layer's nodes at offsets `d` from the layer's centre."""
    n, dx, dy = len(d), d[:, 0], d[:, 1]

    def field(ux=0.0, uy=0.0, uz=0.0) -> np.ndarray:
        m = np.zeros((n, 3))
        m[:, 0], m[:, 1], m[:, 2] = ux, uy, uz
        return m

    modes = [field(ux=1.0), field(uy=1.0), field(uz=1.0)]
    modes += [np.cross(w, d) for w in np.eye(3)]
    if kind in ("affine", "quadratic", "affine+chambers"):
        modes += [field(ux=dx, uy=dy), field(ux=dx, uy=-dy), field(ux=dy, uy=dx)]
    if kind == "quadratic":
        for f in (dx * dx, dy * dy, dx * dy):
            modes += [field(ux=f), field(uy=f), field(uz=f)]
    if kind in ("chambers", "affine+chambers"):
        linear = np.column_stack([np.ones(n), dx, dy])
        for s in snapshots:
            modes.append(s - linear @ np.linalg.lstsq(linear, s, rcond=None)[0])
    return modes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mesh", default="coarse")
    ap.add_argument("--poisson", type=float, default=0.45)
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
    loads = {"bending (pair 0)": Ha[0], "elongation (all pairs)": Ha.sum(axis=0)}
    exact = {name: tip @ lu.solve(f) for name, f in loads.items()}
    per_pair = np.zeros((mesh.n_pairs, mesh.n_nodes * 3))
    per_pair[:, free] = np.array([lu.solve(h) for h in Ha])
    z = np.round(X[:, 2], 6)
    print(f"mesh {args.mesh}, ν = {args.poisson}: tip response of the subspace / of the full FEM")
    for kind in KINDS:
        cols = []
        for zz in np.unique(z):
            sel = np.flatnonzero(z == zz)
            snaps = [u.reshape(-1, 3)[sel] for u in per_pair]
            for m in layer_modes(X[sel] - X[sel].mean(axis=0), kind, snaps):
                v = np.zeros(mesh.n_nodes * 3)
                v.reshape(-1, 3)[sel] = m
                cols.append(v[free])
        P = np.array(cols).T
        P = P[:, np.linalg.norm(P, axis=0) > 1e-12]  # the clamped layer's modes vanish
        Kr = P.T @ (K @ P)
        ratios = [
            np.linalg.norm(tip @ (P @ np.linalg.lstsq(Kr, P.T @ f, rcond=None)[0])) / np.linalg.norm(exact[name])
            for name, f in loads.items()
        ]
        print(f"  {kind:<16} {P.shape[1]:>4} dofs  " + "  ".join(f"{n} {r:.3f}" for n, r in zip(loads, ratios)))


if __name__ == "__main__":
    main()
