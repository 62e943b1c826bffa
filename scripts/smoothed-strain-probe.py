"""Probe (not used by softbot): would a face-based smoothed-strain linear tet (FS-FEM, Nguyen-Thoi et al.
2009) converge faster than the standard one on the robot? Small-load limit only.

For each mesh: the tip sensitivity to pair 0's pressure at rest, ‖W_ea‖ = ‖H_e K⁻¹ ∂V/∂x‖ (mm/kPa),
with K the full model's exact tangent at rest (linear material, fibers per-length as in
scripts/convergence.py) — once as it is (standard linear tets), once with the tets' small-strain
stiffness replaced by FS-FEM's: every face gets a smoothing cell made of the two tets beside it (one on
the boundary), with volume Σ V_e / 4 and the volume-weighted mean of their constant gradients, so a cell
couples 5 nodes (4 on the boundary). Same nodes, loads, fibers and clamp: only the strain field differs.

    .venv/bin/python scripts/smoothed-strain-probe.py [--presets coarse,medium,default]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from convergence import parse_preset, per_length_fiber_stiffness

from softbot_cli.fem.assembly import Assembler
from softbot_cli.fem.tet import isotropic_stiffness, lame, tet_rest
from softbot_cli.mesh.resolve import build_mesh
from softbot_cli.models.full import FullModel
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.numerics.linsolve import SparseSolver, resolve
from softbot_cli.robot.geometry import RobotGeometry
from softbot_cli.units import KPA


def face_cells(tets, grad, vol):
    """FS-FEM smoothing cells: (C, 5) nodes, (C, 5, 3) smoothed gradients, (C,) volumes. Boundary faces
    repeat their 4th node in slot 5 with a zero gradient."""
    faces = np.stack([np.sort(np.delete(tets, i, axis=1), axis=1) for i in range(4)], 1).reshape(-1, 3)
    uniq, inv, count = np.unique(faces, axis=0, return_inverse=True, return_counts=True)
    order = np.argsort(inv.ravel(), kind="stable")
    first = np.concatenate([[0], np.cumsum(count)[:-1]])
    second = np.minimum(first + 1, len(order) - 1)
    two = count == 2
    e1, o1 = np.divmod(order[first], 4)
    e2, o2 = np.divmod(order[second], 4)
    e2, o2 = np.where(two, e2, e1), np.where(two, o2, o1)
    cells = np.column_stack([uniq, tets[e1, o1], tets[e2, o2]])
    w1 = np.where(two, vol[e1] / (vol[e1] + vol[e2]), 1.0)
    g = np.zeros((len(uniq), 5, 3))
    for e, w, slots in ((e1, w1, range(4)), (e2, 1 - w1, (0, 1, 2, 4))):
        for a in range(4):  # node a of tet e lands in the cell slot holding the same node
            hit = cells[:, list(slots)] == tets[e, a][:, None]
            rows, k = np.nonzero(hit)
            np.add.at(g, (rows, np.asarray(list(slots))[k]), w[rows, None] * grad[e[rows], a])
    return cells, g, np.where(two, vol[e1] + vol[e2], vol[e1]) / 4


def probe(preset: str) -> dict:
    geom = RobotGeometry(n_modules=1)
    mesh = build_mesh(geom, parse_preset(preset))
    cfg = MechanicsConfig(material="linear", fiber_stiffness_n_per_mm=per_length_fiber_stiffness(mesh, geom))
    model = FullModel(mesh, cfg)
    free = model.assembler.free
    _, K_model = model.compiled.assemble(mesh.nodes.copy(), True)  # at rest: tets' K0 + fiber springs
    rest = tet_rest(mesh.nodes, mesh.tets)
    mu, lam = lame(cfg.young_kpa * KPA, cfg.poisson)
    K_p1 = Assembler(mesh.n_nodes, mesh.fixed, [mesh.tets]).matrix(
        [isotropic_stiffness(rest.grad, rest.volume, mu, lam)]
    )
    cells, g, V = face_cells(mesh.tets, rest.grad, rest.volume)
    K_fs = Assembler(mesh.n_nodes, mesh.fixed, [cells]).matrix([isotropic_stiffness(g, V, mu, lam)])
    H_a = model.system.pair_volume_gradients(mesh.nodes)[0].ravel()[free]
    H_e = model.observers["tip"].matrix(mesh.n_nodes)[:, free]
    out = {"preset": preset, "tets": len(mesh.tets), "cells": len(cells)}
    solver = SparseSolver(resolve("auto"))
    for name, K in (("p1", K_model), ("fs", (K_model - K_p1 + K_fs).tocsr())):
        t0 = time.perf_counter()
        w = np.asarray(H_e @ solver.factorize(K)(H_a)).ravel() * KPA
        out[name] = float(np.linalg.norm(w))
        out[f"{name}_seconds"] = time.perf_counter() - t0
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="coarse,medium,default")
    rows = [probe(p) for p in ap.parse_args().presets.split(",")]
    print("| mesh | tets | FS cells | ‖W_ea‖ linear tets (mm/kPa) | ‖W_ea‖ FS-FEM (mm/kPa) | FS / linear |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['preset']} | {r['tets']} | {r['cells']} | {r['p1']:.5f} | {r['fs']:.5f} | {r['fs'] / r['p1']:.3f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
