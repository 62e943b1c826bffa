"""Mesh convergence study of the full FEM model (not run by the tests).

Tip displacement for 200 kPa in pair 0 of a one-module robot, reached in load steps 50/100/150/200
kPa (warm-started Newton: a single 200 kPa step from rest needs many iterations because of the stiff
fiber springs), linear (corotational) material, E = 100 kPa, ν = 0.45, fibers 100 N/mm, gravity on,
for the mesh presets coarse, default and fine. Prints a markdown table: nodes, tets, Newton
iterations per load step, wall time, tip displacement and its relative difference from the finest
preset run, ‖u − u_ref‖ / ‖u_ref‖ (u = tip − rest tip).

    .venv/bin/python scripts/convergence.py [--presets coarse,default,fine] [--modules 1]
        [--pressure 200] [--steps 4] [--pair 0] [--solver auto] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numpy as np

from softbot_cli.fem.system import MechanicsConfig
from softbot_cli.full import FullModel
from softbot_cli.geometry import RobotGeometry
from softbot_cli.mesh import build_mesh


def run_preset(preset: str, modules: int, pressure: float, steps: int, pair: int, solver: str) -> dict:
    geom = RobotGeometry(n_modules=modules)
    t0 = time.perf_counter()
    mesh = build_mesh(geom, preset)
    t_mesh = time.perf_counter() - t0
    model = FullModel(mesh, MechanicsConfig(material="linear", gravity=True), solver=solver)
    rest_tip = np.array([0.0, 0.0, geom.tip_z])
    iterations, residuals = [], []
    t1 = time.perf_counter()
    for k in range(1, steps + 1):
        p = np.zeros(mesh.n_pairs)
        p[pair] = pressure * k / steps
        res = model.solve(p)
        iterations.append(res.iterations)
        residuals.append(res.residual / res.tolerance)
        print(f"  {preset}: {p[pair]:.0f} kPa, {res.iterations} iterations, {res.seconds:.1f} s", file=sys.stderr, flush=True)
    seconds = time.perf_counter() - t1
    u = res.tip - rest_tip
    return {"preset": preset, "nodes": mesh.n_nodes, "tets": len(mesh.tets), "dofs_free": model.assembler.n_free,
            "iterations": iterations, "residual_over_tol": residuals, "mesh_seconds": t_mesh,
            "solve_seconds": seconds, "factorizations": model.factorizations, "tip": res.tip.tolist(),
            "displacement": u.tolist(), "bend_angle_deg": float(np.degrees(np.arctan2(u[1], u[0])) % 360)}


def table(rows: list[dict], pressure: float, pair: int) -> str:
    ref = np.asarray(rows[-1]["displacement"])
    lines = [
        f"| preset | nodes | tets | Newton iterations ({'/'.join('%g' % (pressure * (i + 1) / len(rows[0]['iterations'])) for i in range(len(rows[0]['iterations'])))} kPa) "
        f"| solve time (s) | tip − rest (mm) | ‖u‖ (mm) | rel. diff. vs {rows[-1]['preset']} |",
        "|---|---:|---:|---|---:|---|---:|---:|",
    ]
    for r in rows:
        u = np.asarray(r["displacement"])
        rel = float(np.linalg.norm(u - ref) / np.linalg.norm(ref))
        r["relative_difference_vs_ref"] = rel
        lines.append(
            f"| {r['preset']} | {r['nodes']} | {r['tets']} | {' + '.join(map(str, r['iterations']))} = {sum(r['iterations'])} "
            f"| {r['solve_seconds']:.1f} | [{u[0]:.3f}, {u[1]:.3f}, {u[2]:.3f}] | {np.linalg.norm(u):.3f} | {100 * rel:.2f} % |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="coarse,default,fine")
    ap.add_argument("--modules", type=int, default=1)
    ap.add_argument("--pressure", type=float, default=200.0, help="final pressure in kPa")
    ap.add_argument("--steps", type=int, default=4, help="equal load steps up to --pressure")
    ap.add_argument("--pair", type=int, default=0)
    ap.add_argument("--solver", default="auto", help="linear solver: auto, superlu, superlu-colamd, pardiso")
    ap.add_argument("--json", default=None, help="also write the raw results to this file")
    args = ap.parse_args(argv)
    rows = [run_preset(p, args.modules, args.pressure, args.steps, args.pair, args.solver) for p in args.presets.split(",")]
    print(f"Full FEM, {args.modules} module(s), {args.pressure:g} kPa in pair {args.pair} "
          f"(load steps of {args.pressure / args.steps:g} kPa), linear material, E = 100 kPa, ν = 0.45, "
          f"fibers 100 N/mm, gravity on, rtol 1e-6, solver {args.solver}; "
          f"{platform.processor() or platform.machine()}, Python {platform.python_version()}.\n")
    print(table(rows, args.pressure, args.pair))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
