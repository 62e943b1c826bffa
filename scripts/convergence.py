"""Mesh convergence study of the full FEM model (not run by the tests).

Tip displacement for 200 kPa in pair 0 of a one-module robot, reached in load steps 50/100/150/200
kPa (warm-started Newton; measured on coarse with the linear material a single 200 kPa step from
rest also converges, in 29 iterations against 56 for the four steps, but the Neo-Hookean material
does not converge in one step), linear (corotational) material, E = 100 kPa, ν = 0.45, fibers
100 N/mm per segment (see Fibers below), gravity on,
for the mesh presets coarse, medium, default and fine. Prints a markdown table: nodes, tets, Newton
iterations per load step, wall time, tip displacement and its relative difference from the finest
preset run, ‖u − u_ref‖ / ‖u_ref‖ (u = tip − rest tip); also the small-load limit, the tip
sensitivity to the pair's pressure at rest (the W_ea column of FullModel.linearization()), which
separates the discretisation error from the large-deflection nonlinearity.

    .venv/bin/python scripts/convergence.py [--presets coarse,medium,default,fine] [--modules 1]
        [--pressure 200] [--steps 4] [--pair 0] [--solver auto] [--fibers per-segment|per-length]
        [--linear-only] [--versus NAME=UX,UY,UZ[,W]] [--json FILE]

A preset is a name (coarse, medium, default, fine) or a custom resolution MAX_AREA:CIRCLE_SEGMENTS:DZ
(mm², count, mm; min_angle 28°), e.g. 0.25:12:1.5 = medium's section with default's layers, or a
preset spec of `softbot --mesh`, e.g. medium:equal_area=1 (equal-area chamber polygons).
`--linear-only` computes only the small-load column (one factorisation per mesh).
`--versus NAME=UX,UY,UZ[,W]` compares every row with a result already known instead of the last row:
its tip − rest (mm) and optionally its ‖W_ea‖ at rest (mm/kPa), e.g. fine's from docs/convergence.md
§1, `--versus fine=-30.670,-0.000,-10.352,0.18763`, so that `fine` need not be solved again (with W
the small-load column compares the norms ‖W_ea‖).

Fibers. The model's fiber stiffness is per spring segment (100 N/mm). A chamber loop of n segments
in layers dz apart then has the hoop line stiffness k_line = k · 2 sin(π/n) / dz (N/mm²: hoop
tension per unit axial length per unit strain), which depends on the mesh: 20.0 N/mm² on coarse
(n = 6, dz = 5 mm), 20.7 on medium (12, 2.5 mm), 27.8 on default (18, 1.25 mm), 48.6 on fine
(18, 5/7 mm). So with
`--fibers per-segment` (the model as it is) the presets differ in their fibers as well as in their
discretisation. `--fibers per-length` instead gives every preset the medium preset's k_line
(k = k_line · dz / (2 sin(π/n)) per segment), which isolates the discretisation error.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numpy as np

from softbot_cli.mesh.presets import MeshPreset, get_preset, is_preset
from softbot_cli.mesh.resolve import build_mesh
from softbot_cli.models.full import FullModel
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.robot.geometry import RobotGeometry


def parse_preset(name: str) -> str | MeshPreset:
    if is_preset(name):  # a name or a spec such as medium:equal_area=1
        return get_preset(name)
    area, segments, dz = name.split(":")
    return MeshPreset(max_area=float(area), min_angle=28.0, circle_segments=int(segments), dz=float(dz))


def fiber_loop(mesh) -> tuple[int, float]:
    """(segments per chamber loop, layer spacing in mm) at the middle of module 1's chambers."""
    g = mesh.geometry
    mid = mesh.nodes[mesh.fibers].mean(axis=1)
    planes = np.unique(np.round(mid[:, 2], 9))
    z0, z1 = g.chamber_z_range(0)
    i = int(np.argmin(np.abs(planes - 0.5 * (z0 + z1))))
    on_plane = np.abs(mid[:, 2] - planes[i]) < 1e-9
    return int(on_plane.sum()) // g.chambers_per_module, float(planes[i + 1] - planes[i])


def line_stiffness(k_segment: float, n: int, dz: float) -> float:
    return k_segment * 2 * np.sin(np.pi / n) / dz


def per_length_fiber_stiffness(mesh, geom: RobotGeometry) -> float:
    """Per-segment fiber stiffness (N/mm) that gives `mesh` the medium preset's hoop line stiffness."""
    n, dz = fiber_loop(mesh)
    k_line = line_stiffness(MechanicsConfig().fiber_stiffness_n_per_mm, *fiber_loop(build_mesh(geom, "medium")))
    return k_line * dz / (2 * np.sin(np.pi / n))


def run_preset(
    preset: str,
    modules: int,
    pressure: float,
    steps: int,
    pair: int,
    solver: str,
    fibers: str,
    linear_only: bool = False,
) -> dict:
    geom = RobotGeometry(n_modules=modules)
    t0 = time.perf_counter()
    mesh = build_mesh(geom, parse_preset(preset))
    t_mesh = time.perf_counter() - t0
    k = MechanicsConfig().fiber_stiffness_n_per_mm
    n, dz = fiber_loop(mesh)
    if fibers == "per-length":
        k = per_length_fiber_stiffness(mesh, geom)
    model = FullModel(mesh, MechanicsConfig(material="linear", gravity=True, fiber_stiffness_n_per_mm=k), solver=solver)
    rest_tip = np.array([0.0, 0.0, geom.tip_z])
    # small-load limit: tip sensitivity at rest (no nonlinearity, only the discretisation)
    w_rest = model.linearization().W_ea[:, pair]
    iterations, residuals = [], []
    t1 = time.perf_counter()
    for step in range(1, 0 if linear_only else steps + 1):
        p = np.zeros(mesh.n_pairs)
        p[pair] = pressure * step / steps
        res = model.solve(p)
        iterations.append(res.iterations)
        residuals.append(res.residual / res.tolerance)
        print(
            f"  {preset}: {p[pair]:.0f} kPa, {res.iterations} iterations, {res.seconds:.1f} s, "
            f"tip − rest {np.round(res.tip - rest_tip, 3).tolist()} mm",
            file=sys.stderr,
            flush=True,
        )
    seconds = time.perf_counter() - t1
    tip = res.tip if iterations else rest_tip
    u = tip - rest_tip
    return {
        "preset": preset,
        "fiber_segment_n_per_mm": k,
        "fiber_line_n_per_mm2": line_stiffness(k, n, dz),
        "loop_segments": n,
        "layer_mm": dz,
        "nodes": mesh.n_nodes,
        "tets": len(mesh.tets),
        "dofs_free": model.assembler.n_free,
        "iterations": iterations,
        "residual_over_tol": residuals,
        "mesh_seconds": t_mesh,
        "solve_seconds": seconds,
        "W_ea_rest_mm_per_kpa": w_rest.tolist(),
        "factorizations": model.factorizations,
        "tip": tip.tolist(),
        "displacement": u.tolist(),
        "bend_angle_deg": float(np.degrees(np.arctan2(u[1], u[0])) % 360),
    }


def parse_versus(text: str) -> tuple[str, np.ndarray, float | None]:
    """NAME=UX,UY,UZ[,W]: a known result's tip − rest (mm) and optionally its ‖W_ea‖ (mm/kPa)."""
    name, _, numbers = text.partition("=")
    values = [float(v) for v in numbers.split(",")]
    if not name or len(values) not in (3, 4):
        raise SystemExit(f"--versus: expected NAME=UX,UY,UZ[,W], got {text!r}")
    return name, np.array(values[:3]), values[3] if len(values) == 4 else None


def table(
    rows: list[dict],
    pressure: float,
    linear_only: bool = False,
    versus: tuple[str, np.ndarray, float | None] | None = None,
) -> str:
    """Markdown table; relative differences are against the last row, or `versus` (parse_versus)."""
    ref = np.asarray(rows[-1]["displacement"])
    w_ref = np.asarray(rows[-1]["W_ea_rest_mm_per_kpa"])
    vs = rows[-1]["preset"]
    w_norm_ref = None  # compare ‖W_ea‖ with a known norm instead of the vectors
    if versus is not None:
        vs, ref, w_norm_ref = versus
    head = "| preset | nodes | tets | loop segments; layer (mm) | fiber k/segment (N/mm); k_line (N/mm²) "
    rule = "|---|---:|---:|---|---|"
    if not linear_only:
        n_steps = len(rows[0]["iterations"])
        steps = "/".join(f"{pressure * (i + 1) / n_steps:g}" for i in range(n_steps))
        head += f"| Newton iterations ({steps} kPa) | solve time (s) | tip − rest (mm) | ‖u‖ (mm) | rel. diff. vs {vs} "
        rule += "---|---:|---|---:|---:|"
    head += f"| ‖W_ea‖ at rest (mm/kPa) | rel. diff. vs {vs} |"
    rule += "---:|---:|"
    lines = [head, rule]
    for r in rows:
        u = np.asarray(r["displacement"])
        w = np.asarray(r["W_ea_rest_mm_per_kpa"])
        if w_norm_ref is not None:
            w_rel = abs(float(np.linalg.norm(w)) - w_norm_ref) / w_norm_ref
        elif versus is not None:
            w_rel = float("nan")
        else:
            w_rel = float(np.linalg.norm(w - w_ref) / np.linalg.norm(w_ref))
        r["W_ea_relative_difference_vs_ref"] = w_rel
        line = (
            f"| {r['preset']} | {r['nodes']} | {r['tets']} | {r['loop_segments']}; {r['layer_mm']:g} "
            f"| {r['fiber_segment_n_per_mm']:.1f}; {r['fiber_line_n_per_mm2']:.1f} "
        )
        if not linear_only:
            rel = float(np.linalg.norm(u - ref) / np.linalg.norm(ref))
            r["relative_difference_vs_ref"] = rel
            line += (
                f"| {' + '.join(map(str, r['iterations']))} = {sum(r['iterations'])} | {r['solve_seconds']:.1f} "
                f"| [{u[0]:.3f}, {u[1]:.3f}, {u[2]:.3f}] | {np.linalg.norm(u):.3f} | {100 * rel:.2f} % "
            )
        line += f"| {np.linalg.norm(w):.5f} | {100 * w_rel:.2f} % |"
        lines.append(line)
    return "\n".join(lines)


def presets(words: list[str]) -> list[str]:
    return [p for w in words for p in ([w] if "=" in w else w.split(","))]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--presets",
        nargs="+",
        default=["coarse,medium,default,fine"],
        help="presets, comma-separated or as separate words; a spec with '=' is one word "
        "(e.g. --presets coarse:order=2 medium:dz=1.5,order=2)",
    )
    ap.add_argument("--modules", type=int, default=1)
    ap.add_argument("--pressure", type=float, default=200.0, help="final pressure in kPa")
    ap.add_argument("--steps", type=int, default=4, help="equal load steps up to --pressure")
    ap.add_argument("--pair", type=int, default=0)
    ap.add_argument("--solver", default="auto", help="linear solver: auto, superlu, superlu-colamd, pardiso")
    ap.add_argument(
        "--fibers",
        choices=("per-segment", "per-length"),
        default="per-segment",
        help="per-segment: 100 N/mm on every mesh (the model); per-length: medium's hoop line stiffness",
    )
    ap.add_argument("--linear-only", action="store_true", help="only the small-load W_ea at rest")
    ap.add_argument(
        "--versus",
        default=None,
        help="NAME=UX,UY,UZ[,W]: compare with this known tip − rest (mm) and ‖W_ea‖ (mm/kPa), not the last row",
    )
    ap.add_argument("--json", default=None, help="also write the raw results to this file")
    args = ap.parse_args(argv)
    versus = None if args.versus is None else parse_versus(args.versus)
    rows = [
        run_preset(p, args.modules, args.pressure, args.steps, args.pair, args.solver, args.fibers, args.linear_only)
        for p in presets(args.presets)
    ]
    load = (
        f"small-load limit only (W_ea at rest, pair {args.pair})"
        if args.linear_only
        else f"{args.pressure:g} kPa in pair {args.pair} (load steps of {args.pressure / args.steps:g} kPa)"
    )
    print(
        f"Full FEM, {args.modules} module(s), {load}, linear material, E = 100 kPa, ν = 0.45, "
        f"fibers {args.fibers} (see the docstring), gravity on, rtol 1e-6, solver {args.solver}; "
        f"{platform.processor() or platform.machine()}, Python {platform.python_version()}.\n"
    )
    print(table(rows, args.pressure, args.linear_only, versus))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
