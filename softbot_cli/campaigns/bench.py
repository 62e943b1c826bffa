"""`softbot bench table2 | scaling | plant`: the paper's Table II as a benchmark (docs/design.md §17),
the mesh-scaling study and the virtual rig's plant step (`control`: campaigns/controlbench.py).

Scenario (paper §III-B-3): open-loop inverse control drawing C40 (two modules: Exp 3's C80), N
control steps of 0.1 s. Each step, on the model being timed: `linearization()` (W_ea, W_aa at the
current equilibrium), the inverse QP (`inverse.solve_pressures` with the experiment's QPSettings),
`solve(new pressures)`. The target sequence is the experiment's own (`experiments.targets`: the
20-step lead-in from home, then laps), repeated as needed. Both models run the same scenario on
the same mesh with the same Newton tolerance (MechanicsConfig.rtol) and the same QP; each is
controlled through its own linearisation, as a controller using that model would be.

The full FEM gets its best settings: compiled assembly, factorisation reuse across Newton
iterations and steps (solve.modified_newton), symbolic analysis kept per pattern, and the sparse
backend chosen by measuring a factorisation + solve of its own tangent (`select_solver`).

Timing: wall clock (time.perf_counter) around each step; the breakdown comes from the models'
own counters — force+stiffness (element passes), projection (reduced: group → q assembly and
the mapping's geometric term; the element-level projection is fused into the element pass),
linear solve (factorisations and solves), QP, other (the rest: Python glue, observers).
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from softbot_cli.campaigns.targets import TARGETS, as_dict
from softbot_cli.mesh.presets import EXPERIMENT_MESH
from softbot_cli.paper_results import PAPER

if TYPE_CHECKING:
    from softbot_cli.robot.description import Design

#: The paper's Table II (paper_results): its step count and, per module count, full and reduced rows.
PAPER_TABLE_II: dict[str, Any] = PAPER["table_ii"]
PAPER_STEPS: int = PAPER_TABLE_II["steps"]

# Meshes of the scaling study: ≥ 4 meshes spanning ≥ 8× in elements (one module: ~7k … ~70k tets).
SCALING_MESHES: tuple[str, ...] = (
    "coarse",
    "coarse:max_area=0.7,circle_segments=8,dz=3.5",
    "medium",
    "medium:max_area=0.16,circle_segments=14,dz=2.2",
)

Progress = Callable[[str], None]


def paper_table(n_modules: int) -> dict[str, Any]:
    """The paper's Table II row of `n_modules`, with its speedup."""
    row = PAPER_TABLE_II["one_module" if n_modules == 1 else "two_modules"]
    return {
        "steps": PAPER_STEPS,
        "full": dict(row["full"]),
        "reduced": dict(row["reduced"]),
        "speedup": row["reduced"]["fps"] / row["full"]["fps"],
    }


# --- machine --------------------------------------------------------------------------------------


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _physical_cores() -> int | None:
    try:
        ids = set()
        phys = core = None
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("physical id"):
                phys = line.split(":")[1].strip()
            elif line.startswith("core id"):
                core = line.split(":")[1].strip()
                ids.add((phys, core))
        return len(ids) or None
    except OSError:
        return None


def machine_info() -> dict[str, Any]:
    import numba
    import scipy

    try:
        load = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        load = None
    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel region has run yet
        layer = None
    return {
        "cpu": _cpu_model(),
        "logical_cores": os.cpu_count(),
        "physical_cores": _physical_cores(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "numba_threads": numba.get_num_threads(),
        "numba_threading_layer": layer,
        "load_average": load,
    }


# --- solver choice for the full model ----------------------------------------------------------------


def select_solver(
    model, candidates: list[str] | None = None, progress: Progress | None = None, superlu_mmd_max_dofs: int = 6000
) -> tuple[str, dict[str, float | str]]:
    """Time one factorisation + solve of the model's own tangent (rest shape, 100 kPa in pair 0)
    with each sparse backend; return the fastest and the measurements (ms). SuperLU's MMD ordering
    is only tried up to `superlu_mmd_max_dofs` free dofs (on the medium mesh one factorisation
    measured > 100 s, far behind the others)."""
    from softbot_cli.numerics import linsolve

    names = candidates or linsolve.available()
    p = np.zeros(model.mesh.n_pairs)
    p[0] = 100.0
    saved = model.system.pressures_kpa.copy()
    model.system.set_pressures(p)
    _, K = model.evaluate(model.mesh.nodes)
    model.system.set_pressures(saved)
    b = np.ones(K.shape[0])
    out: dict[str, float | str] = {}
    for name in names:
        if name == "superlu" and K.shape[0] > superlu_mmd_max_dofs:
            out[name] = f"skipped (> {superlu_mmd_max_dofs} dofs)"
            continue
        solver = linsolve.SparseSolver(name)
        solver.factorize(K)  # symbolic analysis and first factorisation (once per run)
        t0 = time.perf_counter()
        solve = solver.factorize(K)
        solve(b)
        out[name] = round(1e3 * (time.perf_counter() - t0), 2)
        if progress:
            progress(f"  solver {name}: {out[name]} ms per factorisation + solve")
    timed = {k: v for k, v in out.items() if isinstance(v, float)}
    return min(timed, key=lambda k: timed[k]), out


# --- one timed run ------------------------------------------------------------------------------------


@dataclass
class RunStats:
    seconds: float
    step_s: np.ndarray  # (N,) wall time per step
    parts_s: dict[str, float]  # summed over the run
    iterations: np.ndarray  # (N,) Newton iterations per step
    tangents: np.ndarray  # (N,) tangent evaluations (factorisations) inside Newton per step
    tip_error_mm: np.ndarray  # (N,) |model tip − target|
    unconverged: int
    load_step_retries: int  # solves that fell back to load steps
    cpu_seconds: float  # process CPU time of the run (all threads): a load-independent cross-check


def scenario(n_modules: int, steps: int, config: str | None = None):
    """(experiment file, trajectory name, targets (steps, 3)) of the benchmark: Exp 2's C40 (one
    module) or Exp 3's C80 (two), or the first trajectory of the experiment file `config`."""
    from softbot_cli.errors import UserError
    from softbot_cli.experiment.protocol import TrajectoryExperimentConfig, load_experiment, targets

    exp = load_experiment(config or ("exp2" if n_modules == 1 else "exp3"))
    if not isinstance(exp.protocol, TrajectoryExperimentConfig) or exp.protocol.modules != n_modules:
        raise UserError(f"--config: {config} is not a trajectory experiment of {n_modules} module(s)")
    name = exp.protocol.trajectories[0].name if config else ("C40" if n_modules == 1 else "C80")
    laps = max(1, math.ceil(steps / len(exp.protocol.samples(name).points)) + 1)
    ys = [t.desired for t in targets(exp, name, laps)]
    while len(ys) < steps:
        ys += ys[exp.protocol.lead_in_steps :]
    return exp, name, np.asarray(ys[:steps])


def run_open_loop(model, ys: np.ndarray, qp_settings, progress: Progress | None = None, label: str = "") -> RunStats:
    """The benchmark loop on one model (reset to rest first; the rest solve is not timed)."""
    from softbot_cli.control.qp import solve_pressures

    n = len(ys)
    model.reset()
    retries0 = getattr(model, "load_step_retries", 0)
    lam = np.zeros(model.mesh.n_pairs)
    model.solve(lam)
    for k in model.timings:
        model.timings[k] = 0.0
    step_s = np.zeros(n)
    its = np.zeros(n, dtype=np.int64)
    tans = np.zeros(n, dtype=np.int64)
    err = np.zeros(n)
    qp_s = 0.0
    unconverged = 0
    t_report = time.perf_counter()
    t_run = time.perf_counter()
    cpu0 = time.process_time()
    for k in range(n):
        t0 = time.perf_counter()
        lin = model.linearization()
        t1 = time.perf_counter()
        qp = solve_pressures(lin.tip, lin.W_ea, lin.W_aa, lam, ys[k], qp_settings)
        t2 = time.perf_counter()
        lam = qp.pressures
        res = model.solve(lam)
        t3 = time.perf_counter()
        qp_s += t2 - t1
        step_s[k] = t3 - t0
        its[k] = res.iterations
        nl = getattr(model, "last_newton", None)
        tans[k] = getattr(nl, "tangents", 0) if nl is not None else 0
        err[k] = float(np.linalg.norm(res.tip - ys[k]))
        unconverged += int(not res.converged)
        if progress and (time.perf_counter() - t_report > 2.0 or k == n - 1):
            t_report = time.perf_counter()
            progress(f"  {label}: step {k + 1}/{n}, {(k + 1) / (t_report - t_run):.2f} steps/s")
    cpu = time.process_time() - cpu0
    seconds = float(step_s.sum())
    tm = dict(model.timings)
    parts = {
        "force_stiffness": tm.get("elements", 0.0),
        "projection": tm.get("projection", 0.0),
        "linear_solve": tm.get("linear_solve", 0.0) + tm.get("factorization", 0.0),
        "qp": qp_s,
    }
    parts["other"] = max(seconds - sum(parts.values()), 0.0)
    retries = getattr(model, "load_step_retries", 0) - retries0
    return RunStats(seconds, step_s, parts, its, tans, err, unconverged, retries, cpu)


def _summary(runs: list[RunStats], steps: int) -> dict[str, Any]:
    secs = np.array([r.seconds for r in runs])
    fps = steps / secs
    all_steps = np.concatenate([r.step_s for r in runs])
    parts = {k: float(np.mean([r.parts_s[k] for r in runs])) for k in runs[0].parts_s}
    its = np.concatenate([r.iterations for r in runs])
    tans = np.concatenate([r.tangents for r in runs])
    err = np.concatenate([r.tip_error_mm for r in runs])
    std = lambda a: float(np.std(a, ddof=1)) if len(a) > 1 else None
    return {
        "seconds": float(secs.mean()),
        "seconds_std": std(secs),
        "seconds_runs": secs.round(6).tolist(),
        "cpu_seconds": float(np.mean([r.cpu_seconds for r in runs])),
        "fps": float(fps.mean()),
        "fps_std": std(fps),
        "fps_runs": fps.round(4).tolist(),
        "step_ms": {
            "mean": 1e3 * float(all_steps.mean()),
            "median": 1e3 * float(np.median(all_steps)),
            "p99": 1e3 * float(np.percentile(all_steps, 99)),
            "max": 1e3 * float(all_steps.max()),
        },
        "breakdown_ms_per_step": {k: 1e3 * v / steps for k, v in parts.items()},
        "breakdown_share": {k: v / max(sum(parts.values()), 1e-12) for k, v in parts.items()},
        "newton_iterations": {
            "mean": float(its.mean()),
            "max": int(its.max()),
            "total_per_run": int(its.sum() / len(runs)),
        },
        "tangent_evaluations_per_step": float(tans.mean()),
        "unconverged_steps": int(sum(r.unconverged for r in runs)),
        "load_step_retries": int(sum(r.load_step_retries for r in runs)),
        "tip_error_mm": {"median": float(np.median(err)), "max": float(err.max())},
    }


def _geometry(robot: Design | None):
    """The geometry to mesh: a design's (None: the paper's robot of the module count)."""
    return None if robot is None or robot.is_paper else robot.geometry


def _robot(robot: Design | None) -> dict[str, Any]:
    """What a benchmark's result says of its robot: the design's name and hashes (none: the paper's)."""
    if robot is None:
        return {}
    return {"robot": {"name": robot.name, "file": str(robot.path), "sha256": robot.sha256}}


def _models(n_modules: int, mesh, solver: str, progress: Progress | None, robot: Design | None = None):
    from softbot_cli.calibration.setup import model_setup
    from softbot_cli.models.full import FullModel
    from softbot_cli.models.reduced.model import ReducedModel

    full_setup = model_setup("full", n_modules, robot=robot)
    red_setup = model_setup("reduced", n_modules, robot=robot)
    mech_full, src_full = full_setup.mechanics, full_setup.young_source
    mech_red, src_red = red_setup.mechanics, red_setup.young_source
    mech_red = replace(mech_red, rtol=mech_full.rtol)
    full = FullModel(mesh, mech_full, solver="auto" if solver == "auto" else solver)
    selection: dict[str, Any] = {}
    if solver == "auto":
        if progress:
            progress("choosing the full model's sparse solver by measurement")
        best, selection = select_solver(full, progress=progress)
        full = FullModel(mesh, mech_full, solver=best)
    reduced = ReducedModel(mesh, mech_red)
    info = {
        "full": {
            "young_kpa": mech_full.young_kpa,
            "young_source": src_full,
            "solver": full.solver,
            "solver_selection_ms": selection,
            "dofs": int(full.assembler.n_free),
        },
        "reduced": {
            "young_kpa": mech_red.young_kpa,
            "young_source": src_red,
            "dofs": int(reduced.n_dofs),
            "frames": len(reduced.frame_z),
            "node_groups": int(reduced.groups.n_groups),
            "group_pairs": int(reduced.groups.n_pairs),
        },
    }
    return full, reduced, info, mech_full


def bench(
    n_modules: int = 1,
    steps: int = 1000,
    mesh: str = EXPERIMENT_MESH,
    repeat: int = 1,
    solver: str = "auto",
    progress: Progress | None = None,
    hyper: bool = False,
    sections: bool = False,
    command: list[str] | None = None,
    robot: Design | None = None,
) -> dict[str, Any]:
    """Table II: both models on one mesh; every field of the JSON output. `hyper` adds the
    hyper-reduced model (reduced/hyper.py), `sections` the deformable-section model
    (reduced/deformable.py, at its own calibration's E) as further rows — additions, not the default.
    `command`: the command line that asked for the result (recorded as `command`; None: not known).
    `robot`: a robot design (None: the paper's robot), its mesh, material and calibration."""
    from softbot_cli.mesh.presets import get_preset, is_preset
    from softbot_cli.mesh.resolve import resolve_mesh

    t_start = time.perf_counter()
    machine_before = machine_info()
    m = resolve_mesh(n_modules, mesh, _geometry(robot))
    exp, traj, ys = scenario(n_modules, steps)
    full, reduced, info, mech = _models(n_modules, m, solver, progress, robot)
    results: dict[str, list[RunStats]] = {"full": [], "reduced": []}
    runs = [("reduced", reduced), ("full", full)]
    if hyper:
        from softbot_cli.models.reduced.hyper import HyperReducedModel, compare_to_plain

        if progress:
            progress("hyper-reduced model: training (plain-model equilibria, NNLS weights)")
        hm = HyperReducedModel(m, reduced.config)
        red = hm.reduction
        tips = compare_to_plain(reduced, hm)
        info["hyper"] = {
            "young_kpa": info["reduced"]["young_kpa"],
            "young_source": info["reduced"]["young_source"],
            "dofs": info["reduced"]["dofs"],
            "elements": len(red.elements),
            "elements_total": red.n_elements_total,
            "candidates": red.n_candidates,
            "training_states": red.n_training_states,
            "fit_relative_residual": red.relative_residual,
            "training_seconds": red.info.get("training_seconds", red.seconds),
            "tip_difference_to_plain_mm": tips,
            "within_0_1_mm": bool(max(tips.values()) <= 0.1),
        }
        results["hyper"] = []
        runs.append(("hyper", hm))
    if sections:
        from softbot_cli.calibration.setup import ControllerModel, model_setup

        setup = model_setup("reduced", n_modules, kinematics="sections", robot=robot)
        setup = replace(setup, mechanics=replace(setup.mechanics, rtol=mech.rtol))
        kinds: tuple[tuple[str, ControllerModel], ...] = (("sections", "plain"), ("sections_hyper", "hyper"))
        for kind, controller_model in kinds[: 1 + hyper]:
            if progress and controller_model == "hyper":
                progress("hyper-reduced sections model: training (plain-model equilibria, NNLS weights) on first use")
            sm = replace(setup, controller_model=controller_model).build(m)
            info[kind] = {"young_kpa": setup.mechanics.young_kpa, "young_source": setup.young_source, **sm.describe()}
            results[kind] = []
            runs.append((kind, sm))
    for r in range(repeat):
        for kind, model in runs:
            if progress:
                progress(f"{kind} model, run {r + 1}/{repeat}, {steps} steps")
            results[kind].append(run_open_loop(model, ys, exp.controller.qp, progress, kind))
    out_models = {k: {**_summary(v, steps), **info[k]} for k, v in results.items()}
    sp_runs = np.array([rf.seconds / rr.seconds for rf, rr in zip(results["full"], results["reduced"])])
    extra = {}
    if hyper:
        sh = np.array([rf.seconds / rh.seconds for rf, rh in zip(results["full"], results["hyper"])])
        extra["speedup_hyper"] = {
            "mean": float(sh.mean()),
            "std": float(np.std(sh, ddof=1)) if repeat > 1 else None,
            "runs": sh.round(3).tolist(),
        }
    if sections:
        ratio = out_models["sections"]["step_ms"]["median"] / out_models["reduced"]["step_ms"]["median"]
        extra["sections_step_ratio_to_rigid"] = {"median": float(ratio), "target": TARGETS.sections_step_ratio}
    if sections and hyper:
        ratio = out_models["sections_hyper"]["step_ms"]["median"] / out_models["hyper"]["step_ms"]["median"]
        extra["sections_hyper_step_ratio_to_rigid_hyper"] = {
            "median": float(ratio),
            "target": TARGETS.sections_step_ratio,
        }
    plain = out_models["reduced"]
    control = {
        "what": "one control step on the reduced model: linearization + QP + solve (the PI update, "
        "measured separately, adds the 'pi_update_us' below)",
        "median_ms": plain["step_ms"]["median"],
        "p99_ms": plain["step_ms"]["p99"],
        "max_ms": plain["step_ms"]["max"],
        "pi_update_us": _pi_update_us(exp),
    }
    preset = get_preset(mesh) if is_preset(mesh) else None
    return {
        "benchmark": "table_ii",
        "modules": n_modules,
        **_robot(robot),
        "steps": steps,
        "repeat": repeat,
        "scenario": {
            "experiment": exp.experiment,
            "trajectory": traj,
            "dt_s": exp.protocol.dt,
            "lead_in_steps": exp.protocol.lead_in_steps,
            "loop": "open",
            "qp": _qp_dict(exp.controller.qp),
        },
        "mesh": {
            "spec": mesh,
            "preset": None if preset is None else vars(preset),
            "nodes": int(m.n_nodes),
            "tetrahedra": len(m.tets),
            "full_dofs": info["full"]["dofs"],
            "reduced_dofs": info["reduced"]["dofs"],
        },
        "rtol": mech.rtol,
        "material": mech.material,
        "models": out_models,
        "speedup": {
            "mean": float(sp_runs.mean()),
            "std": float(np.std(sp_runs, ddof=1)) if repeat > 1 else None,
            "runs": sp_runs.round(3).tolist(),
        },
        "control_step": control,
        "targets": as_dict(TARGETS.table_ii[n_modules]),
        "paper": paper_table(n_modules),
        "machine": {**machine_info(), "load_average_before": machine_before["load_average"]},
        "solver": info["full"]["solver"],
        "wall_seconds": time.perf_counter() - t_start,
        "command": " ".join(command) if command else None,
        **extra,
    }


def _qp_dict(qp) -> dict[str, Any]:
    from softbot_cli.config import to_dict

    return to_dict(qp)


def _pi_update_us(exp) -> float:
    from softbot_cli.experiment.protocol import make_controller

    ctrl = make_controller(exp.controller, exp.protocol.dt, "closed")
    y = np.array([1.0, 2.0, 55.0])
    t0 = time.perf_counter()
    for _ in range(200):
        ctrl.update(y, y + 0.1, False)
    return 1e6 * (time.perf_counter() - t0) / 200


# --- scaling ------------------------------------------------------------------------------------------


def fit_exponent(elements: np.ndarray, cost: np.ndarray) -> dict[str, float]:
    """Least-squares fit cost = c · elements^b in log-log; returns b, c and R²."""
    x = np.log(np.asarray(elements, float))
    y = np.log(np.asarray(cost, float))
    A = np.column_stack([x, np.ones_like(x)])
    (b, a), *_ = np.linalg.lstsq(A, y, rcond=None)
    pred = A @ np.array([b, a])
    ss = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum((y - pred) ** 2)) / ss if ss > 0 else 1.0
    return {"exponent": float(b), "coefficient": float(math.exp(a)), "r2": r2}


def scaling(
    n_modules: int = 1,
    steps: int = 100,
    meshes: tuple[str, ...] = SCALING_MESHES,
    solver: str = "auto",
    plot: str | Path | None = "bench-scaling.png",
    progress: Progress | None = None,
    robot: Design | None = None,
) -> dict[str, Any]:
    """Both models over several meshes: steps/s and cost per step; the fitted exponent of cost
    against element count for each model; a log-log plot. `robot`: a robot design (None: the
    paper's robot)."""
    from softbot_cli.mesh.resolve import resolve_mesh

    t_start = time.perf_counter()
    rows = []
    for spec in meshes:
        m = resolve_mesh(n_modules, spec, _geometry(robot))
        if progress:
            progress(f"mesh {spec}: {m.n_nodes} nodes, {len(m.tets)} tetrahedra")
        exp, _, ys = scenario(n_modules, steps)
        full, reduced, info, _ = _models(n_modules, m, solver, progress, robot)
        row: dict[str, Any] = {"mesh": spec, "nodes": int(m.n_nodes), "tetrahedra": len(m.tets)}
        for kind, model in (("reduced", reduced), ("full", full)):
            st = run_open_loop(model, ys, exp.controller.qp, progress, f"{spec} {kind}")
            s = _summary([st], steps)
            row[kind] = {
                "seconds": s["seconds"],
                "fps": s["fps"],
                "step_ms_mean": s["step_ms"]["mean"],
                "step_ms_median": s["step_ms"]["median"],
                "newton_iterations_mean": s["newton_iterations"]["mean"],
                "breakdown_ms_per_step": s["breakdown_ms_per_step"],
                **info[kind],
            }
        row["speedup"] = row["full"]["seconds"] / row["reduced"]["seconds"]
        rows.append(row)
    el = np.array([r["tetrahedra"] for r in rows])
    fits = {kind: fit_exponent(el, np.array([r[kind]["step_ms_mean"] for r in rows])) for kind in ("full", "reduced")}
    # the element-pass share alone (force + stiffness), the part that must scale with the mesh
    fits_elements = {
        kind: fit_exponent(el, np.array([r[kind]["breakdown_ms_per_step"]["force_stiffness"] for r in rows]))
        for kind in ("full", "reduced")
    }
    out = {
        "benchmark": "scaling",
        "modules": n_modules,
        **_robot(robot),
        "steps": steps,
        "meshes": rows,
        "element_span": float(el.max() / el.min()),
        "exponent": {k: v["exponent"] for k, v in fits.items()},
        "fit": fits,
        "fit_force_stiffness": fits_elements,
        "targets": as_dict(TARGETS.scaling),
        "machine": machine_info(),
        "wall_seconds": time.perf_counter() - t_start,
        "plot": None,
    }
    if plot:
        out["plot"] = str(plot_scaling(out, plot))
    return out


def plot_scaling(result: dict[str, Any], path: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = result["meshes"]
    el = np.array([r["tetrahedra"] for r in rows], float)
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    xs = np.geomspace(el.min(), el.max(), 50)
    for kind, color in (("full", "tab:red"), ("reduced", "tab:blue")):
        cost = np.array([r[kind]["step_ms_mean"] for r in rows])
        f = result["fit"][kind]
        ax.loglog(el, cost, "o", color=color, label=f"{kind} (exponent {f['exponent']:.2f})")
        ax.loglog(xs, f["coefficient"] * xs ** f["exponent"], "-", color=color, lw=1)
    ax.axhline(100.0, color="0.5", ls="--", lw=0.8)
    ax.text(el.min(), 105.0, "10 Hz control period", color="0.4", fontsize=8)
    ax.set_xlabel("tetrahedra")
    ax.set_ylabel("time per control step [ms]")
    ax.set_title(
        f"softbot bench scaling ({result['modules']} module{'s' if result['modules'] > 1 else ''}, "
        f"{result['steps']} steps)"
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# --- the virtual rig's plant step -------------------------------------------------------------------


def plant_bench(
    n_modules: int = 1,
    laps: int = 1,
    mesh: str = EXPERIMENT_MESH,
    reference: bool = True,
    progress: Progress | None = None,
    seed: int = 0,
    robot: Design | None = None,
) -> dict[str, Any]:
    """A short closed-loop run on the full-FEM virtual rig (exp2 C40; two modules exp3 C80): the
    plant's step time per control step from the log's /solver step_ms.plant (median, p90, max),
    its Newton iterations and factorisations. With `reference`, the run's applied pressures are
    solved again by plain Newton (FullModel.solve_reference: a fresh factorisation at every
    iteration) and the largest tip difference to the run's noiseless tips is reported. `robot`: a
    robot design (None: the paper's robot) for the plant and the controller."""
    import tempfile

    from softbot_cli.experiment.protocol import load_experiment
    from softbot_cli.experiment.runner import RunOptions, run_experiment
    from softbot_cli.logs.mcap import read_log
    from softbot_cli.plants.simulated import SimulatedPlant

    t_start = time.perf_counter()
    machine_before = machine_info()
    exp = load_experiment("exp2" if n_modules == 1 else "exp3")
    traj = "C40" if n_modules == 1 else "C80"
    design = None if robot is None else str(robot.path)
    exp = replace(exp, robot=design) if design is not None else exp
    plant = SimulatedPlant("virtual", n_modules, seed, mesh=mesh, robot=design)
    with tempfile.TemporaryDirectory(prefix="softbot-bench-") as tmp:
        path = Path(tmp) / "plant.mcap"
        opts = RunOptions(
            loop="closed", trajectory=traj, laps=laps, seed=seed, out=path, force=True, progress=progress is not None
        )
        if progress:
            progress(f"closed-loop {traj} on the virtual rig ({mesh}), {laps} lap(s)")
        summary = run_experiment(exp, plant, opts)
        log = read_log(path)
    solver = log.messages["/solver"]
    n = len(solver)
    plant_ms = np.array([m["step_ms"]["plant"] for m in solver])
    iterations = np.array([m.get("plant_newton_iterations", 0) for m in solver])
    applied = np.array([m["kpa"] for m in log.messages["/pressure/applied"][:n]])
    truth = log.positions["/truth"].xyz[:n]
    model = plant.model
    out: dict[str, Any] = {
        "benchmark": "plant",
        "modules": n_modules,
        **_robot(robot),
        "scenario": {"experiment": exp.experiment, "trajectory": traj, "loop": "closed", "laps": laps, "steps": n},
        "mesh": {"spec": mesh, "nodes": int(plant.mesh.n_nodes), "tetrahedra": len(plant.mesh.tets)},
        "full_dofs": int(model.assembler.n_free),
        "material": model.config.material,
        "rtol": model.config.rtol,
        "solver": model.solver,
        "plant_step_ms": {
            "median": float(np.median(plant_ms)),
            "p90": float(np.percentile(plant_ms, 90)),
            "max": float(plant_ms.max()),
            "mean": float(plant_ms.mean()),
        },
        "newton_iterations_mean": float(iterations.mean()),
        "factorizations_per_step": model.factorizations / max(n + 1, 1),
        "load_step_retries": model.load_step_retries,
        "tracking_error_mm": summary.trajectories.get(traj, {}),
        "reference": None,
    }
    if reference:
        out["reference"] = _plant_reference(plant, applied, truth, progress)
    out["machine"] = {**machine_info(), "load_average_before": machine_before["load_average"]}
    out["wall_seconds"] = time.perf_counter() - t_start
    return out


def _plant_reference(plant, applied: np.ndarray, truth: np.ndarray, progress: Progress | None) -> dict[str, Any]:
    """The run's applied pressures re-solved by plain Newton from rest; tip differences (mm)."""
    model = plant.model
    model.solve_reference(np.zeros(plant.n_pairs), warm_start=False)
    seconds = np.zeros(len(applied))
    diff = np.zeros(len(applied))
    for k, p in enumerate(applied):
        res = model.solve_reference(p)
        seconds[k] = res.seconds
        diff[k] = float(np.linalg.norm(plant.R_tilt @ res.tip - truth[k]))
        if progress and (k + 1) % 20 == 0:
            progress(f"  reference (plain Newton): step {k + 1}/{len(applied)}")
    return {
        "what": "plain Newton (fresh factorisation every iteration) on the run's applied pressures",
        "tip_difference_mm": {"max": float(diff.max()), "median": float(np.median(diff))},
        "step_ms_median": 1e3 * float(np.median(seconds)),
    }
