"""`softbot run`: the paper's experiments on a virtual, reduced or hardware rig."""

from __future__ import annotations

import sys
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from softbot_cli.cli.common import (
    ADDRESS_HELP,
    DEFAULT_REDUCED_KINEMATICS,
    KINEMATICS_HELP,
    Backend,
    ReducedKinematics,
    emit,
)
from softbot_cli.paper_results import PAPER, paper_median


class ExperimentName(str, Enum):
    exp1 = "exp1"
    exp2 = "exp2"
    exp3 = "exp3"


class ControllerModelKind(str, Enum):
    plain = "plain"
    hyper = "hyper"


class PlantKind(str, Enum):
    virtual = "virtual"
    reduced = "reduced"
    hardware = "hardware"


def register(app: typer.Typer) -> None:
    @app.command()
    def run(
        experiment: Annotated[
            ExperimentName, typer.Argument(help="exp1 (points), exp2 (one-module trajectories), exp3 (two modules).")
        ],
        closed_loop: Annotated[
            Optional[bool],
            typer.Option(
                "--closed-loop/--open-loop",
                help="Closed loop (--controller) or open loop (default: the experiment file's).",
            ),
        ] = None,
        controller: Annotated[
            Optional[str],
            typer.Option(
                "--controller", help="Closed-loop controller: ilc (learned per lap; the default) | pi (the paper's)."
            ),
        ] = None,
        trajectory: Annotated[
            Optional[str], typer.Option("--trajectory", help="Run one trajectory only (e.g. C40).")
        ] = None,
        laps: Annotated[
            Optional[int], typer.Option("--laps", help="Laps per trajectory (exp1: repetitions of the point table).")
        ] = None,
        trajectory_file: Annotated[
            Optional[Path],
            typer.Option(
                "--trajectory-file",
                help="Run this recorded path (CSV: x,y,z in mm, t in s optional) as the one trajectory (exp2, exp3).",
            ),
        ] = None,
        speed: Annotated[
            Optional[float],
            typer.Option(
                "--speed", help="With --trajectory-file: resample the path by arc length to this speed (mm/s)."
            ),
        ] = None,
        allow_unreachable: Annotated[
            bool,
            typer.Option(
                "--allow-unreachable",
                help="Run a path that leaves the controller model's reach (checked before the first command) anyway.",
            ),
        ] = False,
        plant: Annotated[
            PlantKind, typer.Option("--plant", help="virtual (full FEM robot), reduced (fast), hardware (real rig).")
        ] = PlantKind.virtual,
        rig: Annotated[
            Optional[str],
            typer.Option(
                "--rig",
                help="Rig file or shipped rig name: a hardware rig (rig-emulated, rig-example), or a virtual-rig file replacing rig-virtual.",
            ),
        ] = None,
        config: Annotated[
            Optional[str],
            typer.Option("--config", help="Experiment YAML or shipped protocol name (default: the shipped <exp>)."),
        ] = None,
        calibration: Annotated[
            Optional[str],
            typer.Option(
                "--calibration",
                help="Calibration of the controller's model (default: ./calibration/reduced-<n>module.yaml, else the shipped one).",
            ),
        ] = None,
        robot: Annotated[
            Optional[str],
            typer.Option(
                "--robot",
                help="Robot description file or shipped design with the protocol's module count (e.g. three-chamber; docs/robots.md). Default: the experiment file's robot, else the paper's.",
            ),
        ] = None,
        seed: Annotated[int, typer.Option("--seed", help="Seed of the tracker noise.")] = 0,
        out: Annotated[Optional[Path], typer.Option("--out", help="Log file (default: a new file in logs/).")] = None,
        force: Annotated[bool, typer.Option("--force", help="Overwrite --out if it exists.")] = False,
        mesh: Annotated[
            Optional[str],
            typer.Option("--mesh", help="Mesh of the simulated plant (default: the rig file's, 'medium')."),
        ] = None,
        model_mesh: Annotated[
            Optional[str],
            typer.Option(
                "--model-mesh", help="Mesh of the controller's reduced model (default: the mesh of its calibration)."
            ),
        ] = None,
        jobs: Annotated[
            Optional[int],
            typer.Option(
                "--jobs",
                help="Trajectories run at the same time, one process and one log each (default: the number of cores; on a Ray cluster: all; 1: one process, one log).",
            ),
        ] = None,
        backend: Annotated[
            Backend,
            typer.Option(
                "--backend",
                help="Where the parallel jobs run: local (process pool) or ray (a Ray cluster, or a local Ray instance).",
            ),
        ] = Backend.local,
        address: Annotated[Optional[str], typer.Option("--address", help=ADDRESS_HELP)] = None,
        controller_model: Annotated[
            Optional[ControllerModelKind],
            typer.Option(
                "--controller-model",
                help="The controller's reduced model: hyper (hyper-reduced, the default with rigid sections; its fit is shipped or cached, with deformable sections on one module) or plain (every element, the default with --reduced-kinematics sections).",
            ),
        ] = None,
        reduced_kinematics: Annotated[
            ReducedKinematics, typer.Option("--reduced-kinematics", help=KINEMATICS_HELP)
        ] = DEFAULT_REDUCED_KINEMATICS,
        no_progress: Annotated[bool, typer.Option("--no-progress", help="No progress line on stderr.")] = False,
        live: Annotated[
            bool,
            typer.Option("--live", help="Stream the run to the Foxglove app (WebSocket on localhost; softbot[live])."),
        ] = False,
        port: Annotated[int, typer.Option("--port", help="Port of --live (0: any free port).")] = 8765,
        as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
    ) -> None:
        """Run an experiment; write an MCAP log; print the error summary."""
        from softbot_cli.campaigns import parallel
        from softbot_cli.cli.common import check_number, check_seed, exit_after_result
        from softbot_cli.errors import UserError
        from softbot_cli.experiment.protocol import (
            count_steps,
            load_experiment,
            with_controller,
            with_robot,
            with_trajectory_file,
        )
        from softbot_cli.experiment.runner import RunOptions
        from softbot_cli.outputs import check_output_file
        from softbot_cli.signals import interrupt_exit_code

        exp = with_controller(
            load_experiment(config if config is not None else experiment.value, experiment.value), controller
        )
        if speed is not None and trajectory_file is None:
            raise UserError("--speed: only with --trajectory-file")
        check_number(speed, "--speed", 1e-3, 1e4)
        if trajectory_file is not None:
            if trajectory is not None:
                raise UserError("--trajectory and --trajectory-file: give one of them")
            exp = with_trajectory_file(exp, trajectory_file, speed)
        exp = with_robot(exp, robot)
        if laps is not None and laps < 1:
            raise UserError(f"--laps must be >= 1, got {laps}")
        count_steps(exp, trajectory, laps)  # --trajectory and --laps fit the protocol
        check_seed(seed)
        check_number(port, "--port", 0, 65535)
        if out is not None:
            check_output_file(out, "--out", force=force, suffixes=(".mcap",))
        loop = exp.controller.loop if closed_loop is None else ("closed" if closed_loop else "open")
        opts = RunOptions(
            loop=loop,
            trajectory=trajectory,
            laps=laps,
            seed=seed,
            out=out,
            force=force,
            mesh=model_mesh,
            calibration=calibration,
            controller_model=controller_model.value if controller_model is not None else None,
            reduced_kinematics=reduced_kinematics.value,
            progress=not no_progress and not as_json,
            live_port=port if live else None,
            reachability="allow" if allow_unreachable else "refuse",
        )
        say = None if no_progress or as_json else parallel.stderr_say
        n_jobs = parallel.default_jobs(backend == Backend.ray and address is not None) if jobs is None else jobs
        names = parallel.parallel_trajectories(exp, plant.value, opts.trajectory, n_jobs)
        parallel.check_backend(names, backend.value, address)
        reach = _check_parallel(exp, plant.value, opts, n_jobs)
        # announced once every input is checked: which calibration the controller's model uses
        summary = parallel.run(
            exp, plant.value, opts, rig, mesh, n_jobs, say, parallel.stderr_note, backend.value, address
        )
        if reach is not None:
            summary["reachability"] = reach
        emit(summary, as_json, _human)
        if summary.get("fault"):  # the summary is the one JSON object on stdout: no second one
            exit_after_result(f"failed: {summary['fault']} (the other trajectories' logs are complete)", 1)
        if summary["interrupted"]:
            sys.exit(interrupt_exit_code())


def _check_parallel(exp, plant: str, opts, jobs: int) -> list | None:
    """The reachability check of a run whose trajectories go to parallel jobs (each job runs
    unchecked): on the controller model, here, before any job starts. None for a run in one
    process (run_experiment checks it)."""
    from dataclasses import asdict

    from softbot_cli.campaigns import parallel
    from softbot_cli.experiment.reachability import check_trajectories, refuse_unreachable
    from softbot_cli.experiment.runner import controller_model

    if not parallel.parallel_trajectories(exp, plant, opts.trajectory, jobs):
        return None
    from softbot_cli.robot.description import resolve_design

    n = exp.protocol.modules
    robot = None if exp.robot is None else resolve_design(exp.robot, n)
    model, _ = controller_model(n, opts.mesh, opts.calibration, opts.controller_model, opts.reduced_kinematics, robot)
    reach = [asdict(r) for r in check_trajectories(exp, model, opts.trajectory, opts.laps)]
    refuse_unreachable(reach, opts.reachability == "refuse")
    return reach


def _human(s: dict) -> str:
    from softbot_cli.experiment.timing import describe as timing_lines

    lines = [
        f"{s['experiment']} {s['loop']} loop"
        + (f" ({s['controller']})" if s.get("controller") else "")
        + f" on the {s['plant']} plant: {s['steps']} steps in {s['seconds']:.1f} s"
        + (" (interrupted)" if s["interrupted"] else "")
    ]
    lines.append(f"{'trajectory':<12}{'median':>9}{'p25':>9}{'p75':>9}{'max':>9}{'n':>7}{'paper':>9}   [mm]")
    for name, t in s["trajectories"].items():
        if name == "points":
            ref = PAPER["experiment_1"]
            paper = f"  (paper: mean {ref['mean_error_mm'][s['loop']]}, max {ref['max_error_mm'][s['loop']]})"
            lines.append(f"{'all points':<12} mean {t['mean_mm']:.2f}  max {t['max_mm']:.2f}  (n = {t['n']}){paper}")
            continue
        median = paper_median(s["experiment"], name, s["loop"])
        label = name + ("*" if name in s.get("partial", ()) else "")
        cells = [t["median_mm"], t["p25_mm"], t["p75_mm"], t["max_mm"]]
        lines.append(  # a space before every cell: large values never run into each other
            f"{label:<11} "
            + "".join(f" {v:8.2f}" for v in cells)
            + f" {t['n']:6d}"
            + (f" {median:8.2f}" if median is not None else f"{'-':>9}")
        )
    if s.get("partial"):
        lines.append("* partial: cut short by the interrupt (its log holds the steps that ran)")
    if s.get("not_run"):
        lines.append(f"not run (interrupted before they started): {', '.join(s['not_run'])}")
    if s.get("points"):
        lines.append(
            "exp1 mean error per point [mm]: " + ", ".join(f"{p['point']}:{p['mean_mm']:.2f}" for p in s["points"])
        )
    for r in s.get("reachability") or []:
        if r["unreachable"]:
            lines.append(
                f"{r['trajectory']}: {r['unreachable']} of {r['samples']} samples out of the controller model's reach, "
                f"the first: sample {r['first_index']} ({r['reason']}); run with --allow-unreachable"
            )
    parts = s.get("correction")
    if parts:
        used = ", ".join(
            f"{name} {p['steps']} steps (mean {p['mean_mm']:.2f} mm)" for name, p in parts.items() if p["steps"]
        )
        lines.append(
            f"correction: {used}" + ("" if parts["table"]["steps"] else "; no learned table (no phase came back)")
        )
    if s["unreachable_steps"]:
        lines.append(f"{s['unreachable_steps']} steps flagged unreachable by the QP (see /events)")
    lines += timing_lines(s.get("timing"))
    for job in s.get("jobs", []):
        failed = f" ({job['error']})" if job["error"] else ""
        lines.append(f"{job['trajectory']}: {job['status']}{failed}, log: {job['log']}")
    if s["log"] is not None:
        lines.append(f"log: {s['log']}")
    return "\n".join(lines)
