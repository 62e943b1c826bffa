"""Independent trajectories of one `softbot run` as parallel jobs.

Exp 2's four trajectories and Exp 3's two do not depend on each other: each starts from rest with
its own lead-in. `run_jobs` runs each as a job of its own — exactly a
`softbot run … --trajectory T` (same plant, controller model, calibration, seed, options) — on the
sweeps' local process pool (campaigns/pool.py running sweep_worker.execute_run), at most `jobs` at
a time, or as Ray tasks (`--backend ray`: sweep_backends.run_ray, the sweeps' Ray backend; on a
cluster a campaign takes the time of its slowest trajectory), with one BLAS/OpenMP/numba thread per job when more than one runs
(sweep_backends.thread_env). Each job writes its own log: the --out stem with `-<trajectory>`
appended (`run.mcap` → `run-C40.mcap`), or the default name of a one-trajectory run in the log
folder. The result is one summary in the shape of
`RunSummary` (errors per trajectory, steps and unreachable steps summed, the wall time of the
whole), plus each job's status, error and log. A failed job, or one whose worker process died,
is named there; the other jobs run to their end and their logs are complete.

The jobs' processes belong to this one (campaigns/pool.py): SIGINT or SIGTERM stops every job
(each vents and closes its log), the summary then holds what ran — `partial` names the
trajectories cut short, `not_run` those never started — and `interrupted` is True; no worker
outlives this process.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from softbot_cli.campaigns.pool import run_pool
from softbot_cli.campaigns.sweep_backends import run_ray, thread_env
from softbot_cli.campaigns.sweep_index import atomic_write
from softbot_cli.campaigns.sweep_runs import RunSpec
from softbot_cli.campaigns.sweep_worker import execute_run, failed_result
from softbot_cli.config import to_dict
from softbot_cli.errors import UserError
from softbot_cli.experiment.protocol import Exp1Config, ExperimentFile, experiment_to_dict, select_trajectories
from softbot_cli.experiment.runner import RunOptions
from softbot_cli.logs.mcap import new_log_path
from softbot_cli.resources import file_record
from softbot_cli.signals import sigterm_as_interrupt

Say = Callable[[str], None]


def parallel_trajectories(exp: ExperimentFile, plant_kind: str, trajectory: str | None, jobs: int) -> tuple[str, ...]:
    """The trajectories to run as separate jobs, or () when the run stays one process: one
    trajectory (or Exp 1's point table), `jobs` = 1, or the hardware rig (one robot)."""
    if isinstance(exp.protocol, Exp1Config) or plant_kind == "hardware" or jobs < 2:
        return ()
    names = select_trajectories(exp, trajectory)
    return names if len(names) > 1 else ()


def check_backend(names: tuple[str, ...], backend: str, address: str | None) -> None:
    """--backend and --address fit the run: Ray only for a run with parallel jobs (`names`)."""
    if address is not None and backend != "ray":
        raise UserError("--address needs --backend ray")
    if backend == "ray" and not names:
        raise UserError(
            "--backend ray: this run is one process (one trajectory, Exp 1's point table, the hardware rig "
            "or --jobs 1): nothing to send to Ray"
        )


def job_logs(exp: ExperimentFile, opts: RunOptions, plant_kind: str, names: tuple[str, ...]) -> dict[str, Path]:
    """Each trajectory's log: `<out stem>-<T><suffix>` (refused if one exists, unless force), else
    a fresh default name in the log folder."""
    if opts.out is not None:
        out = Path(opts.out)
        paths = {n: out.with_name(f"{out.stem}-{n}{out.suffix}") for n in names}
        taken = [str(p) for p in paths.values() if p.exists()]
        if taken and not opts.force:
            raise UserError(f"--out: {', '.join(taken)} exist(s) (use --force to overwrite)")
        return paths
    return {n: new_log_path(opts.log_dir, f"{exp.experiment}-{opts.loop}-{plant_kind}-{n}") for n in names}


def job_specs(
    exp: ExperimentFile,
    plant_kind: str,
    plant_config: Any,
    opts: RunOptions,
    names: tuple[str, ...],
    controller_mesh: str,
    controller_young_kpa: float,
) -> list[RunSpec]:
    """One RunSpec per trajectory: `plant_config` the VirtualRigConfig with the plant's mesh,
    the controller model resolved as `softbot run` resolves it (mesh, E of its calibration)."""
    logs = job_logs(exp, opts, plant_kind, names)
    experiment = experiment_to_dict(exp)
    plant = to_dict(plant_config)
    return [
        RunSpec(
            index=i,
            id=name,
            params={},
            seed=opts.seed,
            experiment=experiment,
            plant_kind=plant_kind,
            plant=plant,
            loop=opts.loop,
            trajectory=name,
            laps=opts.laps,
            mesh=controller_mesh,
            young_kpa=controller_young_kpa,
            log=str(logs[name]),
            command=tuple(opts.command),
            standalone=True,
            calibration=opts.calibration,
            force=opts.force,
            controller_model=opts.controller_model,
            reduced_kinematics=opts.reduced_kinematics,
            inputs=opts.inputs,
        )
        for i, name in enumerate(names)
    ]


def run_jobs(
    specs: list[RunSpec], jobs: int, say: Say | None = None, backend: str = "local", address: str | None = None
) -> dict[str, Any]:
    """Run the jobs on the local pool, or as Ray tasks (`backend` "ray": on the cluster at
    `address`, else a local Ray instance; the logs come back to their paths here); the combined
    summary (see the module docstring)."""
    results: dict[str, dict[str, Any]] = {}

    def on_result(spec: RunSpec, result: dict[str, Any]) -> None:
        data = result.pop("log_bytes", None)  # a Ray task's log, shipped back
        if data is not None:
            atomic_write(Path(spec.log), data)
        results[spec.id] = result
        if say:
            state = result["status"] + (f": {result['error']}" if result["error"] else "")
            say(f"{spec.id}: {state}; {result['steps']} steps in {result['seconds'] or 0.0:.1f} s; log {spec.log}")

    workers = min(jobs, len(specs))
    env = thread_env(1, explicit=True) if workers > 1 else thread_env(1, explicit=False)
    t0 = time.perf_counter()
    interrupted = False
    if say:
        where = f"on Ray ({address or 'a local instance'})" if backend == "ray" else f"{workers} at a time"
        say(f"{len(specs)} trajectories as parallel jobs, {where}")
    try:
        with sigterm_as_interrupt():
            if backend == "ray":
                run_ray(specs, workers, 1, thread_env(1, explicit=True), on_result, address)
            else:
                run_pool(specs, execute_run, workers, env, on_result, failed_result, lambda s: s.id, say or _quiet)
    except KeyboardInterrupt:
        interrupted = True
    return combine(specs, results, time.perf_counter() - t0, interrupted)


def _quiet(text: str) -> None:
    pass


def combine(
    specs: list[RunSpec], results: dict[str, dict[str, Any]], seconds: float, interrupted: bool
) -> dict[str, Any]:
    """One summary of the jobs, in RunSummary's fields plus `jobs` (status, error, log, steps,
    seconds of each) and `logs` (trajectory → log)."""
    first = specs[0]
    jobs = []
    trajectories: dict[str, Any] = {}
    for spec in specs:
        r = results.get(spec.id, {"status": "not started", "error": None, "steps": 0, "seconds": None, "errors": {}})
        trajectories.update(r.get("errors") or {})
        jobs.append(
            {
                "trajectory": spec.id,
                "status": r["status"],
                "error": r["error"],
                "log": spec.log,
                "steps": r["steps"],
                "seconds": r["seconds"],
            }
        )
    failed = [j for j in jobs if j["status"] == "failed"]
    loop = first.loop or first.experiment["controller"]["loop"]
    return {
        "log": None,
        "logs": {j["trajectory"]: j["log"] for j in jobs},
        "experiment": first.experiment.get("experiment"),
        "loop": loop,
        "plant": first.plant_kind,
        "steps": sum(int(j["steps"] or 0) for j in jobs),
        "seconds": seconds,
        "interrupted": interrupted or any(j["status"] == "interrupted" for j in jobs),
        "fault": "; ".join(f"{j['trajectory']}: {j['error']}" for j in failed) or None,
        "trajectories": trajectories,
        "unreachable_steps": sum(int(results.get(s.id, {}).get("unreachable_steps", 0)) for s in specs),
        "points": None,
        "timing": None,  # per job, in each log's /solver
        "controller": first.experiment["controller"]["kind"] if loop == "closed" else None,
        "partial": [j["trajectory"] for j in jobs if j["status"] == "interrupted"],
        "not_run": [j["trajectory"] for j in jobs if j["status"] == "not started"],
        "jobs": jobs,
    }


def default_jobs(on_cluster: bool = False) -> int:
    """The default of --jobs: the number of cores; on a Ray cluster no cap (every trajectory at once)."""
    import os

    return sys.maxsize if on_cluster else os.cpu_count() or 1


def run(
    exp: ExperimentFile,
    plant_kind: str,
    opts: RunOptions,
    rig: str | None = None,
    mesh: str | None = None,
    jobs: int = 1,
    say: Say | None = None,
    announce: Say | None = None,
    backend: str = "local",
    address: str | None = None,
) -> dict[str, Any]:
    """`softbot run`: the experiment on a `plant_kind` plant (rig file, plant mesh), in one process
    (run_experiment; its RunSummary as a dict), or with its trajectories as parallel jobs
    (`parallel_trajectories`). Raises RuntimeFault for a fault of a one-process run, as
    run_experiment does; a parallel run reports its failed jobs in the summary. `announce` gets
    the line naming the controller model's calibration (`Calibration.line`) once every input is
    checked, before the run starts. `backend` "ray" sends the parallel jobs to Ray (`run_jobs`);
    a run that stays one process is refused there (nothing to distribute)."""
    from dataclasses import asdict, replace

    from softbot_cli.calibration.setup import controller_setup
    from softbot_cli.calibration.store import find_calibration
    from softbot_cli.experiment.runner import run_experiment
    from softbot_cli.mesh.resolve import resolve_mesh
    from softbot_cli.plants import make_plant, virtual_rig_config
    from softbot_cli.robot.description import resolve_design

    n_modules = exp.protocol.modules
    if jobs < 1:
        raise UserError(f"--jobs must be >= 1, got {jobs}")
    opts = replace(opts, inputs={**input_files(exp, plant_kind, rig), **opts.inputs})
    names = parallel_trajectories(exp, plant_kind, opts.trajectory, jobs)
    check_backend(names, backend, address)
    robot = None if exp.robot is None else resolve_design(exp.robot, n_modules)
    if not names:
        cal = find_calibration(n_modules, opts.calibration, opts.reduced_kinematics, robot)
        plant = make_plant(plant_kind, n_modules, opts.seed, rig, mesh=mesh, robot=exp.robot)
        if announce:
            announce(cal.line())
        return asdict(run_experiment(exp, plant, opts))
    setup = controller_setup(
        n_modules, opts.mesh, opts.calibration, opts.controller_model, opts.reduced_kinematics, robot=robot
    )
    config = virtual_rig_config(rig)
    config = replace(config, mesh=mesh or config.mesh)
    resolve_mesh(n_modules, config.mesh, setup.geometry)  # a bad --mesh is an error here, not in every job
    specs = job_specs(exp, plant_kind, config, opts, names, setup.mesh, setup.mechanics.young_kpa)
    if announce and setup.calibration is not None:
        announce(setup.calibration.line())
    summary = run_jobs(specs, jobs, say, backend, address)
    summary["calibration"] = setup.calibration.summary() if setup.calibration is not None else None
    return summary


def input_files(exp: ExperimentFile, plant_kind: str, rig: str | None) -> dict[str, Any]:
    """The experiment file and the rig file a run reads, as its /meta records them (absolute path
    and SHA-256; resources.file_record)."""
    from softbot_cli.plants import rig_file

    files: dict[str, Any] = {}
    if Path(exp.source).is_file():
        files["experiment"] = file_record(exp.source)
    rig_path = rig_file(plant_kind, rig)
    if rig_path is not None:
        files["rig"] = file_record(rig_path)
    return files


def stderr_say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def stderr_note(text: str) -> None:
    """A line of `softbot run` shown also without progress lines: `softbot: <text>` on stderr."""
    print(f"softbot: {text}", file=sys.stderr, flush=True)
