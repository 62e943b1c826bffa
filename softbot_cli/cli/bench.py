"""`softbot bench table2 | control | plant | scaling`: the benchmarks of campaigns/bench.py and
campaigns/controlbench.py. `softbot bench` alone is `table2`. The flags that picked a benchmark in
earlier releases (--scaling, --plant, --control and their options) still work, with a deprecation
note on stderr."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from softbot_cli.cli.bench_text import plant_text, scaling_text, table2_text
from softbot_cli.cli.common import DEFAULT_REDUCED_KINEMATICS, ROBOT_HELP, ReducedKinematics, emit, robot_and_modules
from softbot_cli.errors import UserError
from softbot_cli.mesh.presets import EXPERIMENT_MESH

#: Longest benchmark: 10^6 control steps (the paper's is 1000).
MAX_BENCH_STEPS = 1_000_000
MAX_RIG_REPETITIONS = 100

#: The flags of earlier releases that picked a benchmark, and the options only that benchmark took.
DEPRECATED_FLAGS: dict[str, tuple[str, ...]] = {
    "scaling": ("scaling_mesh", "plot", "force"),
    "plant": ("laps", "reference"),
    "control": ("rig_repetitions",),
}

ModulesOpt = Annotated[
    int | None, typer.Option("--modules", help="1 or 2 modules (C40 / C80; default 1, or --robot's).")
]
RobotOpt = Annotated[str | None, typer.Option("--robot", help=ROBOT_HELP)]
MeshOpt = Annotated[
    str,
    typer.Option(
        "--mesh",
        help="Preset (coarse, medium, default, fine), preset spec or mesh file (default: medium, the experiments' mesh).",
    ),
]
SolverOpt = Annotated[
    str,
    typer.Option(
        "--solver",
        help="Full model sparse solver: auto (fastest by measurement), pardiso, pardiso-lu, superlu, superlu-colamd.",
    ),
]
ThreadsOpt = Annotated[
    int | None, typer.Option("--threads", help="Threads of the compiled kernels (default: all cores).")
]
RepeatOpt = Annotated[int, typer.Option("--repeat", help="Runs of each model (mean ± std over runs).")]
HyperOpt = Annotated[
    bool, typer.Option("--hyper", help="Also time the hyper-reduced model (an extra row; trains first).")
]
SectionsOpt = Annotated[
    bool,
    typer.Option(
        "--sections",
        help="Also time the deformable-section reduced model (an extra row, at its calibration's E; with --hyper its hyper-reduced variant too).",
    ),
]
PlotOpt = Annotated[Path, typer.Option("--plot", help="Scaling plot (PNG).")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Let --plot replace an existing file.")]
LapsOpt = Annotated[int, typer.Option("--laps", help="Laps of the closed-loop run.")]
ReferenceOpt = Annotated[
    bool,
    typer.Option(
        "--reference/--no-reference",
        help="Re-solve the run's pressures by plain Newton and report the tip difference.",
    ),
]
RigRepetitionsOpt = Annotated[
    int | None,
    typer.Option(
        "--rig-repetitions",
        help="Repetitions of the emulated-rig Experiment 1 closed loop timed for the loop's jitter (0: none; default 2, with a --robot design 0).",
    ),
]
QuietOpt = Annotated[bool, typer.Option("--quiet", help="No progress on stderr.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")]


def _deprecated(flag: str) -> Any:
    """A flag of earlier releases: still parsed, no longer in --help."""
    return typer.Option(flag, hidden=True)


# --- checks -------------------------------------------------------------------------------------------


def _check_modules(modules: int) -> None:
    if modules not in (1, 2):
        raise UserError(f"--modules must be 1 or 2, got {modules}")


def _robot(robot: str | None, modules: int | None, config: str | None = None):
    """(design, modules) of --robot and --modules (design None: the paper's robot); the
    benchmarks' scenarios are the experiments' (one or two modules), or --config's."""
    design, n = robot_and_modules(robot, modules)
    if design is not None and n not in (1, 2) and config is None:
        raise UserError(
            f"--robot: {design.name} has {n} modules; the benchmarks run robots of 1 or 2 modules "
            "(bench control: or --config, an experiment file of the design's)"
        )
    if config is None:
        _check_modules(n)
    return design, n


def _check_steps(steps: int) -> None:
    if not 1 <= steps <= MAX_BENCH_STEPS:
        raise UserError(f"--steps must be between 1 and {MAX_BENCH_STEPS}, got {steps}")


def _check_solver(solver: str) -> None:
    if solver == "auto":
        return
    from softbot_cli.numerics import linsolve

    try:
        linsolve.resolve(solver)
    except ValueError as e:
        raise UserError(f"--solver: {e}") from None


def _use_threads(threads: int | None) -> None:
    """Set the compiled kernels' thread count (None: leave all cores)."""
    if threads is None:
        return
    import numba

    most = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
    if not 1 <= threads <= most:
        raise UserError(f"--threads must be in 1 … {most}, got {threads}")
    numba.set_num_threads(threads)


def _say(quiet: bool):
    return None if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))


def _command_line() -> list[str] | None:
    """The command line of this process when it is the `softbot` program (else None: a test, a host)."""
    argv = sys.argv
    return ["softbot", *argv[1:]] if argv and argv[0].endswith("softbot") else None


# --- the benchmarks: check the options, then delegate -------------------------------------------------


def run_table2(
    modules: int | None,
    steps: int,
    mesh: str,
    repeat: int,
    solver: str,
    hyper: bool,
    sections: bool,
    threads: int | None,
    quiet: bool,
    as_json: bool,
    robot: str | None = None,
) -> None:
    design, modules = _robot(robot, modules)
    _check_steps(steps)
    if not 1 <= repeat <= 1000:
        raise UserError(f"--repeat must be between 1 and 1000, got {repeat}")
    _check_solver(solver)
    _use_threads(threads)
    from softbot_cli.campaigns.bench import bench

    result = bench(
        modules,
        steps,
        mesh,
        repeat,
        solver,
        _say(quiet),
        hyper=hyper,
        sections=sections,
        command=_command_line(),
        robot=design,
    )
    emit(result, as_json, table2_text)


def run_scaling(
    modules: int | None,
    steps: int,
    meshes: list[str] | None,
    solver: str,
    plot: Path,
    force: bool,
    threads: int | None,
    quiet: bool,
    as_json: bool,
    mesh_option: str = "--mesh",
    robot: str | None = None,
) -> None:
    from softbot_cli.campaigns import bench as campaign
    from softbot_cli.outputs import check_output_file

    design, modules = _robot(robot, modules)
    _check_steps(steps)
    _check_solver(solver)
    if plot.suffix.lower() != ".png":
        raise UserError(f"--plot: expected a .png file name, got {plot}")
    chosen = tuple(meshes) if meshes else campaign.SCALING_MESHES
    if len(chosen) < 2:
        raise UserError(f"{mesh_option}: the scaling study needs at least two meshes to fit an exponent")
    check_output_file(plot, "--plot", force=force)
    _use_threads(threads)
    emit(campaign.scaling(modules, steps, chosen, solver, plot, _say(quiet), design), as_json, scaling_text)


def run_plant(
    modules: int | None,
    laps: int,
    mesh: str,
    reference: bool,
    threads: int | None,
    quiet: bool,
    as_json: bool,
    robot: str | None = None,
) -> None:
    design, modules = _robot(robot, modules)
    if laps < 1:
        raise UserError(f"--laps must be >= 1, got {laps}")
    _use_threads(threads)
    from softbot_cli.campaigns.bench import plant_bench

    emit(plant_bench(modules, laps, mesh, reference, _say(quiet), robot=design), as_json, plant_text)


def run_control(
    modules: tuple[int, ...],
    steps: int,
    mesh: str,
    rig_repetitions: int | None,
    threads: int | None,
    quiet: bool,
    as_json: bool,
    robot: str | None = None,
    kinematics: str = DEFAULT_REDUCED_KINEMATICS.value,
    config: str | None = None,
) -> None:
    """`modules` () is the default: 1 and 2, or --robot's module count. `rig_repetitions` None is
    the default: 2 on the paper's robot, 0 for a design (the emulated rig drives the paper's robot).
    `config`: the experiment file of the timed trajectory (its first; one module count)."""
    design = None
    if robot is not None:
        if len(modules) > 1:
            raise UserError("--modules: give at most one module count with --robot (the design's)")
        design, n = _robot(robot, modules[0] if modules else None, config)
        modules = (n,)
    modules = modules or (1, 2)
    if config is not None and len(modules) > 1:
        raise UserError("--config: give one module count (--modules or --robot) with it")
    for n in modules:
        if config is None:
            _check_modules(n)
    _check_steps(steps)
    own = design is not None and not design.is_paper
    if own and rig_repetitions and design is not None:
        raise UserError(
            f"--rig-repetitions: the emulated rig's loop runs the paper's robot, not {design.name}; "
            "pass --rig-repetitions 0 with --robot"
        )
    rig_repetitions = (0 if own else 2) if rig_repetitions is None else rig_repetitions
    if not 0 <= rig_repetitions <= MAX_RIG_REPETITIONS:
        raise UserError(f"--rig-repetitions must be between 0 and {MAX_RIG_REPETITIONS}, got {rig_repetitions}")
    _use_threads(threads)
    from softbot_cli.campaigns.controlbench import control_bench, human

    result = control_bench(
        modules,
        steps,
        mesh,
        progress=_say(quiet),
        rig_repetitions=rig_repetitions,
        robot=design,
        kinematics=kinematics,
        config=config,
    )
    emit(result, as_json, human)


# --- `softbot bench` alone: Table II, or a benchmark picked by a deprecated flag ---------------------


def _given(ctx: typer.Context) -> list[str]:
    """The names of the options given on the command line (the source's name: typer may carry its own click)."""
    given = []
    for p in ctx.command.params:
        source = ctx.get_parameter_source(p.name) if p.name else None
        if source is not None and source.name == "COMMANDLINE":
            given.append(p.name)
    return given


def _option(ctx: typer.Context, name: str) -> str:
    return next(p.opts[0] for p in ctx.command.params if p.name == name)


def _refuse_options_before(ctx: typer.Context) -> None:
    """`softbot bench --json control`: the options belong after the benchmark's name."""
    given = _given(ctx)
    if given:
        flag = _option(ctx, given[0])
        raise UserError(f"{flag}: options go after the benchmark: softbot bench {ctx.invoked_subcommand} {flag} …")


def _deprecated_choice(ctx: typer.Context) -> str | None:
    """The benchmark a deprecated flag picks (None: Table II); UserError on a mix."""
    p = ctx.params
    flags = [name for name in DEPRECATED_FLAGS if p[name]]
    if sum((p["plant"], p["control"], p["scaling"] or p["hyper"] or p["sections"])) > 1:
        raise UserError("--plant, --control and --scaling/--hyper/--sections are separate benchmarks: choose one")
    given = _given(ctx)
    for name, options in DEPRECATED_FLAGS.items():
        stray = [o for o in options if o in given and name not in flags]
        if stray:
            raise UserError(f"{_option(ctx, stray[0])}: an option of `softbot bench {name}`")
    if flags:
        typer.echo(
            f"softbot: warning: `softbot bench --{flags[0]}` is deprecated and goes in the next release; "
            f"use `softbot bench {flags[0]}`" + (" (--scaling-mesh is its --mesh)" if "scaling_mesh" in given else ""),
            err=True,
        )
    return flags[0] if flags else None


def register(app: typer.Typer) -> None:
    bench_app = typer.Typer(
        help="Benchmarks: the paper's Table II (the default), the controller's step, the virtual rig's plant step, the mesh-scaling study."
    )
    app.add_typer(bench_app, name="bench")

    @bench_app.callback(invoke_without_command=True)
    def bench(
        ctx: typer.Context,
        modules: ModulesOpt = None,
        robot: RobotOpt = None,
        steps: Annotated[int | None, typer.Option("--steps", help="Control steps of 0.1 s (default 1000).")] = None,
        mesh: MeshOpt = EXPERIMENT_MESH,
        repeat: RepeatOpt = 1,
        solver: SolverOpt = "auto",
        threads: ThreadsOpt = None,
        hyper: HyperOpt = False,
        sections: SectionsOpt = False,
        quiet: QuietOpt = False,
        as_json: JsonOpt = False,
        scaling: Annotated[bool, _deprecated("--scaling")] = False,
        scaling_mesh: Annotated[list[str] | None, _deprecated("--scaling-mesh")] = None,
        plot: Annotated[Path, _deprecated("--plot")] = Path("bench-scaling.png"),
        force: Annotated[bool, _deprecated("--force")] = False,
        plant: Annotated[bool, _deprecated("--plant")] = False,
        laps: Annotated[int, _deprecated("--laps")] = 1,
        reference: Annotated[bool, _deprecated("--reference/--no-reference")] = True,
        control: Annotated[bool, _deprecated("--control")] = False,
        rig_repetitions: Annotated[int | None, _deprecated("--rig-repetitions")] = None,
    ) -> None:
        """Benchmarks; without a name, `table2` (its options may then go right after `bench`)."""
        if ctx.invoked_subcommand is not None:
            _refuse_options_before(ctx)
            return
        chosen = _deprecated_choice(ctx)
        # --steps 0 reaches the check (it is not "not given")
        n_steps = {"control": 500, "scaling": 100}.get(chosen or "table2", 1000) if steps is None else steps
        if chosen == "control":
            run_control((), n_steps, mesh, rig_repetitions, threads, quiet, as_json, robot)
        elif chosen == "plant":
            run_plant(modules, laps, mesh, reference, threads, quiet, as_json, robot)
        elif chosen == "scaling":
            run_scaling(
                modules, n_steps, scaling_mesh, solver, plot, force, threads, quiet, as_json, "--scaling-mesh", robot
            )
        else:
            run_table2(modules, n_steps, mesh, repeat, solver, hyper, sections, threads, quiet, as_json, robot)

    @bench_app.command("table2")
    def table2(
        modules: ModulesOpt = None,
        robot: RobotOpt = None,
        steps: Annotated[int, typer.Option("--steps", help="Control steps of 0.1 s (the paper's: 1000).")] = 1000,
        mesh: MeshOpt = EXPERIMENT_MESH,
        repeat: RepeatOpt = 1,
        solver: SolverOpt = "auto",
        threads: ThreadsOpt = None,
        hyper: HyperOpt = False,
        sections: SectionsOpt = False,
        quiet: QuietOpt = False,
        as_json: JsonOpt = False,
    ) -> None:
        """The paper's Table II: open-loop C40 (two modules C80) on the full and the reduced model (the default)."""
        run_table2(modules, steps, mesh, repeat, solver, hyper, sections, threads, quiet, as_json, robot)

    @bench_app.command("control")
    def control_cmd(
        modules: Annotated[
            list[int] | None,
            typer.Option("--modules", help="A module count to time (repeatable; default: 1 and 2, or --robot's)."),
        ] = None,
        robot: RobotOpt = None,
        steps: Annotated[int, typer.Option("--steps", help="Control steps per loop.")] = 500,
        mesh: MeshOpt = EXPERIMENT_MESH,
        rig_repetitions: RigRepetitionsOpt = None,
        reduced_kinematics: Annotated[
            ReducedKinematics,
            typer.Option(
                "--reduced-kinematics",
                help="The controller model's cross-sections: rigid or sections (deformable; its calibration "
                "and hyper-reduction fit; the emulated rig keeps softbot run's model); "
                f"default {DEFAULT_REDUCED_KINEMATICS.value}.",
            ),
        ] = DEFAULT_REDUCED_KINEMATICS,
        config: Annotated[
            str | None,
            typer.Option(
                "--config",
                help="Experiment file (or shipped name) whose first trajectory is timed, e.g. exp3-three-module "
                "(default: Exp 2's C40, two modules Exp 3's C80).",
            ),
        ] = None,
        threads: ThreadsOpt = None,
        quiet: QuietOpt = False,
        as_json: JsonOpt = False,
    ) -> None:
        """The controller's step on the plain and the hyper-reduced model; the loop's jitter on the emulated rig."""
        chosen = tuple(sorted(set(modules))) if modules else ()
        run_control(
            chosen, steps, mesh, rig_repetitions, threads, quiet, as_json, robot, reduced_kinematics.value, config
        )

    @bench_app.command("plant")
    def plant_cmd(
        modules: ModulesOpt = None,
        robot: RobotOpt = None,
        laps: LapsOpt = 1,
        mesh: MeshOpt = EXPERIMENT_MESH,
        reference: ReferenceOpt = True,
        threads: ThreadsOpt = None,
        quiet: QuietOpt = False,
        as_json: JsonOpt = False,
    ) -> None:
        """The full-FEM virtual rig's plant step along a short closed-loop run (C40; two modules C80)."""
        run_plant(modules, laps, mesh, reference, threads, quiet, as_json, robot)

    @bench_app.command("scaling")
    def scaling_cmd(
        modules: ModulesOpt = None,
        robot: RobotOpt = None,
        steps: Annotated[int, typer.Option("--steps", help="Control steps per mesh.")] = 100,
        meshes: Annotated[
            list[str] | None,
            typer.Option("--mesh", help="A mesh of the study (repeatable; default: 4 meshes, ~10x in elements)."),
        ] = None,
        solver: SolverOpt = "auto",
        plot: PlotOpt = Path("bench-scaling.png"),
        force: ForceOpt = False,
        threads: ThreadsOpt = None,
        quiet: QuietOpt = False,
        as_json: JsonOpt = False,
    ) -> None:
        """Both models over several meshes: cost per step against element count, fitted exponents, a plot."""
        run_scaling(modules, steps, meshes, solver, plot, force, threads, quiet, as_json, robot=robot)
