"""Rigid and deformable-section reduced models against the full FEM along a run's pressures.

The full FEM at E = 100 kPa (fibers, linear, gravity) is the reference; each reduced model runs at
its calibration's E (`--young-rigid`, `--young-sections` override) on the same mesh. Prints

- the small-load W_ea (tip per kPa at rest, 5 kPa steps) of each model, relative to the full FEM's;
- each model's tip distance to the full FEM's in the calibration's three tests (load-ramped);
- the tip distance to the full FEM along the commanded pressures of a run log (every `--every`-th
  step), every model warm-started along the path: median, p90, max.

    .venv/bin/python scripts/sections-compare.py LOG.mcap [--every 4] [--mesh medium] [--hyper] [--json]

`--hyper` adds the hyper-reduced deformable-section model (its fit shipped or cached, else trained).

LOG: e.g. `softbot run exp2 --open-loop --trajectory C40 --laps 1 --plant reduced --out C40.mcap`
(one module) or `softbot run exp3 --open-loop --trajectory C80 --laps 1 --plant reduced` (two).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np

from softbot_cli.calibration.setup import model_setup
from softbot_cli.logs.mcap import read_log
from softbot_cli.mesh.resolve import resolve_mesh
from softbot_cli.models.base import FULL_YOUNG_KPA, solve_from_rest
from softbot_cli.models.loadcases import calibration_cases


def calibration_tests(models: dict, mesh) -> dict[str, dict[str, float]]:
    """Each reduced model's tip distance to the full FEM's in the calibration's three tests, every
    model load-ramped from rest (models.base.solve_from_rest)."""
    cases = calibration_cases(mesh.geometry.n_modules, mesh.n_pairs)
    tips = {name: {case: solve_from_rest(model, p).tip for case, p in cases.items()} for name, model in models.items()}
    return {
        name: {case: float(np.linalg.norm(tip - tips["full"][case])) for case, tip in cases.items()}
        for name, cases in tips.items()
        if name != "full"
    }


def small_load_W(model, n_pairs: int, step_kpa: float = 5.0) -> np.ndarray:
    model.reset()
    rest = model.solve(np.zeros(n_pairs), warm_start=False).tip
    cols = []
    for e in np.eye(n_pairs):
        model.reset()
        cols.append((model.solve(step_kpa * e, warm_start=False).tip - rest) / step_kpa)
    model.reset()
    return np.array(cols).T


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("log")
    ap.add_argument("--every", type=int, default=4)
    ap.add_argument("--mesh", default="medium")
    ap.add_argument("--young-rigid", type=float)
    ap.add_argument("--young-sections", type=float)
    ap.add_argument("--hyper", action="store_true", help="also the hyper-reduced deformable-section model")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    log = read_log(args.log)
    n_modules = int(log.meta.get("n_modules", 1))
    mesh = resolve_mesh(n_modules, args.mesh)
    models = {"full": model_setup("full", n_modules, FULL_YOUNG_KPA, mesh=args.mesh).build(mesh)}
    kinds = [("rigid", "rigid", "plain", args.young_rigid), ("sections", "sections", "plain", args.young_sections)]
    if args.hyper:
        kinds.append(("sections_hyper", "sections", "hyper", args.young_sections))
    for name, kin, controller_model, young in kinds:
        setup = model_setup("reduced", n_modules, young, mesh=args.mesh, kinematics=kin)
        setup = replace(setup, mechanics=replace(setup.mechanics, rtol=models["full"].config.rtol))
        models[name] = replace(setup, controller_model=controller_model).build(mesh)
    reduced = [k for k in models if k != "full"]
    W = {name: small_load_W(m, mesh.n_pairs) for name, m in models.items()}
    out: dict = {
        "log": args.log,
        "modules": n_modules,
        "mesh": args.mesh,
        "young_kpa": {k: m.system.young_kpa for k, m in models.items()},
        "W_ea_relative_difference": {
            k: float(np.linalg.norm(W[k] - W["full"]) / np.linalg.norm(W["full"])) for k in reduced
        },
    }
    out["calibration_tests_mm"] = calibration_tests(models, mesh)
    pressures = np.array([m["kpa"] for m in log.messages["/pressure/command"]])[:: args.every]
    dist: dict[str, list[float]] = {k: [] for k in reduced}
    for p in pressures:
        ref = models["full"].solve(p).tip
        for k in dist:
            dist[k].append(float(np.linalg.norm(models[k].solve(p).tip - ref)))
    out["points"] = len(pressures)
    out["path_mm"] = {
        k: {"median": float(np.median(d)), "p90": float(np.percentile(d, 90)), "max": float(np.max(d))}
        for k, d in dist.items()
    }
    if args.json:
        print(json.dumps(out, indent=1))
        return
    print(f"{args.log}: {len(pressures)} points, E {out['young_kpa']}")
    for k in reduced:
        path = out["path_mm"][k]
        print(
            f"{k:>14}: W_ea {out['W_ea_relative_difference'][k]:.4f} relative; tip − full FEM median "
            f"{path['median']:.3f} mm, p90 {path['p90']:.3f}, max {path['max']:.3f}; calibration tests "
            + " / ".join(f"{d:.3f}" for d in out["calibration_tests_mm"][k].values())
            + " mm"
        )


if __name__ == "__main__":
    main()
