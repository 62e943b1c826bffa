"""Markdown tables for the README from `softbot bench --json` outputs (so every number there comes
from a run): python scripts/bench_tables.py docs/bench/bench-1module.json docs/bench/bench-2module.json
docs/bench/bench-scaling.json"""

from __future__ import annotations

import json
import sys


def table_ii(d: dict) -> str:
    m, p = d["models"], d["paper"]
    n = d["modules"]
    key = "one_module" if n == 1 else "two_modules"
    lines = [
        f"`{d['command']}` — {n} module(s), mesh `{d['mesh']['spec']}` ({d['mesh']['tetrahedra']:,} tets, "
        f"{d['mesh']['full_dofs']:,} full dofs, {d['mesh']['reduced_dofs']} reduced dofs), {d['steps']} steps, "
        f"rtol {d['rtol']:g}, material {d['material']}, full-model solver {d['solver']}; paper: {p['steps']} steps "
        f"({key.replace('_', ' ')})",
        "",
        "| model | seconds | CPU s | steps/s | median / p99 step (ms) | Newton it./step | paper seconds | paper steps/s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for kind in ("full", "reduced", "hyper"):
        if kind not in m:
            continue
        r = m[kind]
        pp = p.get(kind, {})
        spread = f" ± {r['fps_std']:.2f}" if r.get("fps_std") else ""
        lines.append(
            f"| {kind} | {r['seconds']:.1f} | {r['cpu_seconds']:.1f} | {r['fps']:.2f}{spread} | "
            f"{r['step_ms']['median']:.0f} / {r['step_ms']['p99']:.0f} | {r['newton_iterations']['mean']:.2f} | "
            f"{pp.get('seconds', '')} | {pp.get('fps', '')} |"
        )
    lines.append(f"| speedup reduced/full | {d['speedup']['mean']:.1f}× | | | | | | {p['speedup']:.1f}× |")
    if "speedup_hyper" in d:
        lines.append(f"| speedup hyper/full | {d['speedup_hyper']['mean']:.1f}× | | | | | | |")
    lines += [
        "",
        "Per-step breakdown (ms, mean):",
        "",
        "| model | force+stiffness | projection | linear solve | QP | other |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for kind in ("full", "reduced", "hyper"):
        if kind in m:
            b = m[kind]["breakdown_ms_per_step"]
            lines.append(
                f"| {kind} | {b['force_stiffness']:.1f} | {b['projection']:.1f} | {b['linear_solve']:.1f} | "
                f"{b['qp']:.2f} | {b['other']:.1f} |"
            )
    c = d["control_step"]
    lines += [
        "",
        f"One control step on the reduced model (linearisation + QP + solve): median {c['median_ms']:.1f} ms, "
        f"p99 {c['p99_ms']:.1f} ms (PI update {c['pi_update_us']:.0f} µs).",
        f"Tip difference full vs reduced along the path: median {m['reduced']['tip_error_mm']['median']:.2f} mm.",
        f"Machine: {d['machine']['cpu']}, {d['machine']['logical_cores']} cores, Python {d['machine']['python']}, "
        f"numpy {d['machine']['numpy']}, scipy {d['machine']['scipy']}, numba {d['machine']['numba']}; "
        f"load average before/after {d['machine']['load_average_before'][0]:.2f} / {d['machine']['load_average'][0]:.2f}.",
    ]
    return "\n".join(lines)


def scaling(d: dict) -> str:
    lines = [
        f"`softbot bench scaling` — {d['modules']} module(s), {d['steps']} steps per mesh, element span "
        f"{d['element_span']:.1f}×",
        "",
        "| mesh | tets | full steps/s | reduced steps/s | speedup | full ms/step | reduced ms/step |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in d["meshes"]:
        lines.append(
            f"| `{r['mesh']}` | {r['tetrahedra']:,} | {r['full']['fps']:.2f} | {r['reduced']['fps']:.2f} | "
            f"{r['speedup']:.1f}× | {r['full']['step_ms_mean']:.0f} | {r['reduced']['step_ms_mean']:.1f} |"
        )
    f, fe = d["fit"], d["fit_force_stiffness"]
    lines += [
        "",
        f"Fitted cost exponent (time per step ∝ tets^b): full b = {f['full']['exponent']:.2f} "
        f"(R² {f['full']['r2']:.3f}), reduced b = {f['reduced']['exponent']:.2f} (R² {f['reduced']['r2']:.3f}); "
        f"element passes alone: full {fe['full']['exponent']:.2f}, reduced {fe['reduced']['exponent']:.2f}.",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    for path in sys.argv[1:]:
        d = json.load(open(path))
        print(scaling(d) if d.get("benchmark") == "scaling" else table_ii(d))
        print()
