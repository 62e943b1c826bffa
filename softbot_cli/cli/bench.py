"""`softbot bench`: the paper's Table II (full vs reduced model speed) and the mesh-scaling study."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from softbot_cli.cli.common import emit
from softbot_cli.mesh.presets import EXPERIMENT_MESH

#: Longest benchmark: 10^6 control steps (the paper's is 1000).
MAX_BENCH_STEPS = 1_000_000


def register(app: typer.Typer) -> None:
    @app.command()
    def bench(
        modules: Annotated[int, typer.Option("--modules", help="1 or 2 modules (C40 / C80).")] = 1,
        steps: Annotated[
            int | None, typer.Option("--steps", help="Control steps of 0.1 s (default 1000; --scaling: 100).")
        ] = None,
        mesh: Annotated[
            str,
            typer.Option(
                "--mesh",
                help="Preset (coarse, medium, default, fine), preset spec or mesh file (default: medium, the experiments' mesh).",
            ),
        ] = EXPERIMENT_MESH,
        repeat: Annotated[int, typer.Option("--repeat", help="Runs of each model (mean ± std over runs).")] = 1,
        scaling: Annotated[
            bool, typer.Option("--scaling", help="Both models over several meshes; fitted cost exponents and a plot.")
        ] = False,
        scaling_mesh: Annotated[
            list[str] | None,
            typer.Option(
                "--scaling-mesh", help="A mesh of the scaling study (repeatable; default: 4 meshes, ~10x in elements)."
            ),
        ] = None,
        plot: Annotated[Path, typer.Option("--plot", help="Scaling plot (PNG).")] = Path("bench-scaling.png"),
        solver: Annotated[
            str,
            typer.Option(
                "--solver",
                help="Full model sparse solver: auto (fastest by measurement), pardiso, pardiso-lu, superlu, superlu-colamd.",
            ),
        ] = "auto",
        threads: Annotated[
            int | None, typer.Option("--threads", help="Threads of the compiled kernels (default: all cores).")
        ] = None,
        hyper: Annotated[
            bool, typer.Option("--hyper", help="Also time the hyper-reduced model (an extra row; trains first).")
        ] = False,
        sections: Annotated[
            bool,
            typer.Option(
                "--sections",
                help="Also time the deformable-section reduced model (an extra row, at its calibration's E; with --hyper its hyper-reduced variant too).",
            ),
        ] = False,
        force: Annotated[bool, typer.Option("--force", help="Let --plot replace an existing file.")] = False,
        plant: Annotated[
            bool,
            typer.Option(
                "--plant",
                help="Time the full-FEM virtual rig's plant step instead: a short closed-loop run (C40; two modules C80).",
            ),
        ] = False,
        laps: Annotated[int, typer.Option("--laps", help="--plant: laps of the run.")] = 1,
        reference: Annotated[
            bool,
            typer.Option(
                "--reference/--no-reference",
                help="--plant: re-solve the run's pressures by plain Newton and report the tip difference.",
            ),
        ] = True,
        control: Annotated[
            bool,
            typer.Option(
                "--control",
                help="The controller's step (controller + linearisation + QP + solve) on the plain and the hyper-reduced model, 1 and 2 modules (--modules ignored; --steps default 500).",
            ),
        ] = False,
        rig_repetitions: Annotated[
            int,
            typer.Option(
                "--rig-repetitions",
                help="--control: repetitions of the emulated-rig Experiment 1 closed loop timed for the loop's jitter (0: none).",
            ),
        ] = 2,
        quiet: Annotated[bool, typer.Option("--quiet", help="No progress on stderr.")] = False,
        as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
    ) -> None:
        """Time open-loop inverse control (C40; two modules C80) on the full and the reduced model."""
        from softbot_cli.campaigns.bench import SCALING_MESHES, plant_bench
        from softbot_cli.campaigns.bench import bench as run_bench
        from softbot_cli.campaigns.bench import scaling as run_scaling
        from softbot_cli.errors import UserError
        from softbot_cli.numerics import linsolve
        from softbot_cli.outputs import check_output_file

        if modules not in (1, 2):
            raise UserError(f"--modules must be 1 or 2, got {modules}")
        if steps is not None and not 1 <= steps <= MAX_BENCH_STEPS:
            raise UserError(f"--steps must be between 1 and {MAX_BENCH_STEPS}, got {steps}")
        if not 1 <= repeat <= 1000:
            raise UserError(f"--repeat must be between 1 and 1000, got {repeat}")
        if solver != "auto":
            try:
                linsolve.resolve(solver)
            except ValueError as e:
                raise UserError(f"--solver: {e}") from None
        if plot.suffix.lower() != ".png":
            raise UserError(f"--plot: expected a .png file name, got {plot}")
        if scaling:
            check_output_file(plot, "--plot", force=force)
        if threads is not None:
            import numba

            most = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
            if not 1 <= threads <= most:
                raise UserError(f"--threads must be in 1 … {most}, got {threads}")
            numba.set_num_threads(threads)
        if laps < 1:
            raise UserError(f"--laps must be >= 1, got {laps}")
        if not 0 <= rig_repetitions <= 100:
            raise UserError(f"--rig-repetitions must be between 0 and 100, got {rig_repetitions}")
        if sum((plant, control, scaling or hyper or sections)) > 1:
            raise UserError("--plant, --control and --scaling/--hyper/--sections are separate benchmarks: choose one")
        progress = None if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
        if control:
            from softbot_cli.campaigns.controlbench import control_bench, human

            emit(
                control_bench((1, 2), steps or 500, mesh, progress=progress, rig_repetitions=rig_repetitions),
                as_json,
                human,
            )
        elif plant:
            emit(plant_bench(modules, laps, mesh, reference, progress), as_json, _human_plant)
        elif scaling:
            meshes = tuple(scaling_mesh) if scaling_mesh else SCALING_MESHES
            if len(meshes) < 2:
                raise UserError("--scaling needs at least two meshes to fit an exponent")
            result = run_scaling(modules, steps or 100, meshes, solver, plot, progress)
            emit(result, as_json, _human_scaling)
        else:
            result = run_bench(modules, steps or 1000, mesh, repeat, solver, progress, hyper=hyper, sections=sections)
            emit(result, as_json, _human)


def _pm(mean: float, std: float | None, fmt: str = "{:.2f}") -> str:
    return fmt.format(mean) + ("" if std is None else " ± " + fmt.format(std))


def _row(name: str, m: dict, paper: dict | None) -> str:
    line = f"{name:<10}{_pm(m['seconds'], m['seconds_std']):>20}{_pm(m['fps'], m['fps_std']):>20}"
    if paper is not None:
        line += f"{paper['seconds']:>12.2f}{paper['fps']:>15.2f}"
    return line


def _human(r: dict) -> str:
    p = r["paper"]
    models = r["models"]
    mesh = r["mesh"]
    head = (
        f"softbot bench: {r['modules']} module(s), {r['scenario']['trajectory']} open loop, {r['steps']} steps "
        f"x {r['repeat']} run(s); mesh '{mesh['spec']}' ({mesh['nodes']} nodes, {mesh['tetrahedra']} tets; "
        f"full {mesh['full_dofs']} dofs, reduced {mesh['reduced_dofs']} dofs); rtol {r['rtol']:g}"
    )
    lines = [
        head,
        "",
        f"{'':<10}{'seconds':>20}{'steps/s':>20}{'paper s':>12}{'paper steps/s':>15}",
        _row("full", models["full"], p["full"]),
        _row("reduced", models["reduced"], p["reduced"]),
    ]
    sp = r["speedup"]
    lines.append(f"{'speedup':<10}{'':>20}{_pm(sp['mean'], sp['std']):>20}{'':>12}{p['speedup']:>15.2f}")
    extra = {
        "hyper": lambda m: (
            f"{m['elements']} of {m['elements_total']} tets, speedup {r['speedup_hyper']['mean']:.1f}, "
            f"calibration tips within {max(m['tip_difference_to_plain_mm'].values()):.3g} mm of the plain model"
        ),
        "sections": lambda m: (
            f"{m['dofs']} dofs, {m['section_modes']} section modes per frame; median step "
            f"{r['sections_step_ratio_to_rigid']['median']:.2f}× the rigid model's"
        ),
        "sections_hyper": lambda m: (
            f"{m['elements']} of {m['elements_total']} tets; median step "
            f"{r['sections_hyper_step_ratio_to_rigid_hyper']['median']:.2f}× the rigid hyper-reduced model's"
        ),
    }
    for kind, note in extra.items():
        if kind in models:
            name = "sect.hyper" if kind == "sections_hyper" else kind
            lines.append(_row(name, models[kind], None) + f"   (extra mode: {note(models[kind])})")
    lines += [
        "(paper: 1000 steps; its seconds scale with the step count)",
        "",
        (
            f"per step [ms]{'force+stiff':>13}{'projection':>12}{'lin. solve':>12}{'QP':>8}{'other':>8}"
            f"{'median':>9}{'p99':>9}{'Newton it.':>12}{'tangents':>10}"
        ),
    ]
    for name, m in models.items():
        b = m["breakdown_ms_per_step"]
        lines.append(
            f"{name:<13}{b['force_stiffness']:>13.2f}{b['projection']:>12.2f}{b['linear_solve']:>12.2f}"
            f"{b['qp']:>8.2f}{b['other']:>8.2f}{m['step_ms']['median']:>9.2f}{m['step_ms']['p99']:>9.2f}"
            f"{m['newton_iterations']['mean']:>12.2f}{m['tangent_evaluations_per_step']:>10.2f}"
        )
    c = r["control_step"]
    mc = r["machine"]
    lines += [
        "",
        f"control step (reduced: linearization + QP + solve): median {c['median_ms']:.2f} ms, p99 {c['p99_ms']:.2f} ms",
        f"full model solver: {r['solver']} (measured: {models['full']['solver_selection_ms'] or 'not measured'})",
        (
            f"machine: {mc['cpu']}, {mc['logical_cores']} logical cores, {mc['numba_threads']} kernel threads "
            f"({mc['numba_threading_layer']}); numpy {mc['numpy']}, scipy {mc['scipy']}, numba {mc['numba']}; "
            f"load average {mc['load_average_before']} -> {mc['load_average']}"
        ),
    ]
    return "\n".join(lines)


def _human_plant(r: dict) -> str:
    sc, ms, mesh = r["scenario"], r["plant_step_ms"], r["mesh"]
    lines = [
        f"softbot bench --plant: {r['modules']} module(s), {sc['trajectory']} closed loop on the virtual rig, "
        f"{sc['steps']} steps; mesh '{mesh['spec']}' ({mesh['tetrahedra']} tets, {r['full_dofs']} dofs), "
        f"{r['material']}, rtol {r['rtol']:g}, solver {r['solver']}",
        f"plant step [ms]: median {ms['median']:.1f}, p90 {ms['p90']:.1f}, max {ms['max']:.1f} (mean {ms['mean']:.1f})",
        f"Newton iterations per step {r['newton_iterations_mean']:.2f}, factorisations per step "
        f"{r['factorizations_per_step']:.3f}, load-step retries {r['load_step_retries']}",
    ]
    ref = r.get("reference")
    if ref:
        d = ref["tip_difference_mm"]
        lines.append(
            f"tips against plain Newton (fresh factorisation every iteration, {ref['step_ms_median']:.0f} ms per step): "
            f"max {d['max']:.2e} mm, median {d['median']:.2e} mm"
        )
    mc = r["machine"]
    lines.append(f"load average {mc['load_average_before']} -> {mc['load_average']}")
    return "\n".join(lines)


def _human_scaling(r: dict) -> str:
    head = (
        f"softbot bench --scaling: {r['modules']} module(s), {r['steps']} steps per mesh, "
        f"elements span {r['element_span']:.1f}x"
    )
    lines = [head, f"{'mesh':<48}{'tets':>8}{'full ms/step':>14}{'reduced ms/step':>17}{'speedup':>9}"]
    for m in r["meshes"]:
        lines.append(
            f"{m['mesh']:<48}{m['tetrahedra']:>8}{m['full']['step_ms_mean']:>14.2f}"
            f"{m['reduced']['step_ms_mean']:>17.2f}{m['speedup']:>9.1f}"
        )
    f = r["fit"]
    lines.append(
        f"cost exponent (time per step ~ tets^b): full b = {f['full']['exponent']:.3f} (R² {f['full']['r2']:.3f}), "
        f"reduced b = {f['reduced']['exponent']:.3f} (R² {f['reduced']['r2']:.3f})"
    )
    if r.get("plot"):
        lines.append(f"plot: {r['plot']}")
    return "\n".join(lines)
