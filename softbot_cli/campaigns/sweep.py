"""Campaigns and sweeps (`softbot sweep`): many runs of one experiment over a grid or a
random sample of its parameters, on a local process pool or a Ray cluster.

A sweep file (YAML; `experiments/sweep-gains.yaml` is an example):

    name: gains                     # optional: default the file's stem; the output folder's name
    base:                           # what every run does (the `softbot run` options)
      experiment: exp2              # exp1 | exp2 | exp3, or an experiment YAML (relative to this file)
      plant: reduced                # virtual | reduced (a sweep never drives hardware)
      loop: closed                  # open | closed (default: the experiment file's controller.loop)
      trajectory: C40               # optional: one trajectory
      laps: 1                       # optional: laps (exp1: repetitions of the point table)
      mesh: coarse                  # mesh preset of the controller model and the plant
      rig: null                     # optional virtual-rig file (default experiments/rig-virtual.yaml)
      controller_model: null        # optional: hyper | plain (default: `softbot run`'s, hyper-reduced)
    parameters:                     # dotted key -> list of values (a grid axis)
      controller.gains.kp: [[0.25, 0.25, 0.25], [0.5, 0.5, 0.5]]
      controller.gains.ki[0]: [1.0, 2.0]
      plant.tilt_deg: {low: 0.0, high: 2.0}            # -> a random axis ...
      plant.tracker_noise_mm: {low: 0.05, high: 1.0, log: true}
    samples: 4                      # ... drawn `samples` times per grid point (required with ranges)
    repeats: 1                      # runs of every parameter point (each with its own seed)
    seed: 0                         # base seed
    out: sweeps/gains               # output folder (default sweeps/<name>/, relative to the cwd)

Runs. Grid axes (lists) combine in every way (itertools.product in file order, the last axis
fastest); each grid point takes `samples` draws of the random axes ({low, high, log}: uniform, or
log-uniform with `log: true`; an integer field gets the draw rounded); each point runs `repeats`
times. Run i is `run-{i:04d}`; its seed (tracker noise) is derived from the base seed and i alone
(`run_seed`), the random draws of point j from the base seed and j, so expanding the same file
always gives the same runs. Every run's controller model is `softbot run`'s, resolved where the
sweep starts (calibration/setup.py controller_setup: the kind `base.controller_model` names, else
the default; the calibration's E; on `base.mesh`).

Dotted keys. `protocol.…` and `controller.…` address the experiment file (its sections, as in
`experiments/exp2.yaml`); `plant.…` the virtual-rig configuration (`VirtualRigConfig`:
tilt_deg, pair_efficiency, regulator_tau_s, tracker_noise_mm, young_kpa, mesh, …); `base.…` the
run options plant, loop, trajectory, laps, mesh, controller_model. `name[i]` is one element of a list
(controller.gains.kp[0], protocol.trajectories[1].size). A key that addresses nothing is a
UserError naming it (exit 2); so is a bad `base.…` value. A value the experiment or rig validation
rejects fails only that run: it is recorded in the index with its message and the others go on.

Output folder: run-0000.mcap … (one MCAP log per run, written by `run_experiment`), index.yaml and
index.csv (run id, parameters, seed, status ok | failed | interrupted | pending, error message,
summary errors per trajectory, log, seconds, host, spec hash), rewritten after every run so a
crashed or cancelled sweep leaves a current index. Resume: a run is skipped when its index entry is
ok, has the same spec hash (`RunSpec.hash`: the whole resolved run — experiment, rig, options,
seed) and its log is complete (it ends with the MCAP closing magic, written only when the log is
closed); everything else runs again and its log is overwritten.

Backends, one worker function (`execute_run`: a pure function of the `RunSpec`, returning a plain
result dict; it never raises):

- local: worker processes this process owns (campaigns/pool.py: spawned, at most `workers` runs
  in flight, never outliving the sweep). A run whose worker process dies is recorded as failed,
  naming the worker and how it ended; the other runs go on.
- ray: `ray.remote` tasks on `ray.init(address=…)`, or on a local Ray instance with
  workers × threads CPUs when no address is given. Ray is imported only in `run_ray`. The task
  writes its log in a temporary folder of its node and returns the bytes; the driver writes them
  into the output folder (no shared file system needed). With an address the softbot package
  is shipped to the cluster (runtime_env py_modules) unless ship_code=False.

Threads: each run uses `threads` BLAS/OpenMP/numba threads (default cpu_count // workers locally,
1 on a Ray cluster), set through OMP_NUM_THREADS, OPENBLAS_NUM_THREADS, MKL_NUM_THREADS and
NUMBA_NUM_THREADS in the workers' environment (values already set in the environment win unless
--threads is given). Both backends set the same values, so the same spec gives the same numbers.

Interruption: Ctrl-C or SIGTERM stops the sweep; runs in flight are given a few seconds to end
(the runner vents and closes their logs) and are recorded as interrupted, the rest stay pending.

Modules: campaigns/sweep_file.py (the file, its keys and validation), sweep_runs.py (RunSpec and
the expansion), sweep_worker.py (`execute_run`), sweep_backends.py (local pool and Ray),
sweep_index.py (index.yaml / index.csv, complete logs); this one runs a sweep and keeps its index.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

from softbot_cli.campaigns.sweep_backends import default_threads, run_local, run_ray, thread_env
from softbot_cli.campaigns.sweep_file import Sweep, load_sweep, sweep_from_dict
from softbot_cli.campaigns.sweep_index import (
    STATUSES,
    atomic_write,
    entry_from,
    load_index,
    log_complete,
    pending_entry,
    plain_data,
    read_index,
    write_index,
)
from softbot_cli.campaigns.sweep_runs import RunSpec, expand, run_seed
from softbot_cli.campaigns.sweep_worker import execute_run
from softbot_cli.errors import UserError
from softbot_cli.signals import sigterm_as_interrupt

# the sweep's library, for the command and the sweep report: this module and its pieces
__all__ = [
    "RunSpec",
    "Sweep",
    "execute_run",
    "expand",
    "load_index",
    "load_sweep",
    "log_complete",
    "plan",
    "run_seed",
    "run_sweep",
    "sweep_from_dict",
]


class _Progress:
    """One line on stderr per finished run: runs done / total, failures, the run's result."""

    def __init__(self, sweep: Sweep, total: int, skipped: int, enabled: bool):
        self.name, self.total, self.done, self.failed, self.skipped = sweep.name, total, skipped, 0, skipped
        self.enabled = enabled and sys.stderr is not None

    def say(self, text: str) -> None:
        if self.enabled:
            sys.stderr.write(text + "\n")
            sys.stderr.flush()

    def run(self, entry: dict[str, Any]) -> None:
        self.done += 1
        self.failed += entry["status"] == "failed"
        what = entry["status"]
        if entry["status"] == "ok":
            meds = [f"{t} {s['median_mm']:.2f} mm" for t, s in (entry.get("errors") or {}).items() if "median_mm" in s]
            what += (": median " + ", ".join(meds)) if meds else ""
        elif entry.get("error"):
            what += f": {entry['error']}"
        secs = f" in {entry['seconds']:.1f} s" if isinstance(entry.get("seconds"), (int, float)) else ""
        self.say(f"sweep {self.name}: {self.done}/{self.total} done, {self.failed} failed | {entry['id']}{secs} {what}")


def run_sweep(
    sweep: Sweep,
    backend: Literal["local", "ray"] = "local",
    workers: int | None = None,
    address: str | None = None,
    threads: int | None = None,
    force: bool = False,
    progress: bool = True,
    ship_code: bool = True,
    command: Sequence[str] = (),
) -> dict[str, Any]:
    """Expand, skip what is complete (unless `force`), run the rest on `backend`, keep the index
    current. Returns the summary (counts per status, paths, failures, the index entries);
    `stopped_early` is True after Ctrl-C / SIGTERM (the runs not started stay pending)."""
    if backend not in ("local", "ray"):
        raise UserError(f"--backend must be local or ray, got {backend!r}")
    if address is not None and backend != "ray":
        raise UserError("--address needs --backend ray")
    for name, v in (("--workers", workers), ("--threads", threads)):
        if v is not None and v < 1:
            raise UserError(f"{name} must be >= 1, got {v}")
    on_cluster = backend == "ray" and address is not None
    n_workers = workers if workers is not None else (None if on_cluster else (os.cpu_count() or 1))
    n_threads = threads if threads is not None else (1 if on_cluster else default_threads(n_workers or 1))
    env = thread_env(n_threads, explicit=threads is not None)

    specs = expand(sweep, command)
    out = sweep.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"{out}: cannot create the sweep folder ({e.strerror})") from None
    _write_designs(specs)
    with _folder_lock(out):
        return _run_locked(sweep, specs, backend, n_workers, n_threads, env, address, force, progress, ship_code)


def _write_designs(specs: Sequence[RunSpec]) -> None:
    """A design sweep's point descriptions, in out/robots/ (the runs' /meta record them too)."""
    import yaml

    from softbot_cli.campaigns.sweep_index import atomic_write

    for spec in specs:
        if spec.robot is not None:
            path = Path(spec.robot_file)
            text = yaml.safe_dump(spec.robot, sort_keys=False)
            if not path.is_file() or path.read_text() != text:
                path.parent.mkdir(parents=True, exist_ok=True)
                atomic_write(path, text)


@contextmanager
def _folder_lock(out: Path) -> Iterator[None]:
    """One sweep at a time per folder (an flock on out/.lock, released when the process ends)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    with open(out / ".lock", "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise UserError(f"{out}: another sweep is running in this folder") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _run_locked(
    sweep: Sweep,
    specs: list[RunSpec],
    backend: str,
    n_workers: int | None,
    n_threads: int,
    env: dict[str, str],
    address: str | None,
    force: bool,
    progress: bool,
    ship_code: bool,
) -> dict[str, Any]:
    on_cluster = backend == "ray" and address is not None
    out = sweep.out
    old = read_index(out)
    entries: dict[str, dict[str, Any]] = {}
    todo: list[RunSpec] = []
    for spec in specs:
        prev = old.get(spec.id)
        if (
            not force
            and prev is not None
            and prev.get("status") == "ok"
            and prev.get("hash") == spec.hash
            and log_complete(out / str(prev.get("log", "")))
        ):
            entries[spec.id] = prev
        else:
            entries[spec.id] = pending_entry(spec)
            todo.append(spec)
    dropped = sorted(set(old) - set(entries))
    skipped = len(specs) - len(todo)
    write_index(out, sweep, list(entries.values()))
    prog = _Progress(sweep, len(specs), skipped, progress)
    where = (
        f"ray at {address}"
        if on_cluster
        else (f"local Ray ({n_workers} workers)" if backend == "ray" else f"{n_workers} local workers")
    )
    prog.say(
        f"sweep {sweep.name}: {len(specs)} runs, {skipped} complete, {len(todo)} to run on {where}"
        f" ({n_threads} thread{'s' if n_threads > 1 else ''} each); folder {out}"
    )
    if dropped:
        prog.say(
            f"sweep {sweep.name}: {len(dropped)} run(s) of an earlier index are not in this sweep any more "
            f"({dropped[0]} …); their logs are left in place"
        )

    def on_result(spec: RunSpec, result: dict[str, Any]) -> None:
        data = result.pop("log_bytes", None)
        if data is not None:
            atomic_write(out / Path(spec.log).name, data)
        entry = entry_from(spec, result)
        entries[spec.id] = entry
        write_index(out, sweep, list(entries.values()))
        prog.run(entry)

    t0 = time.perf_counter()
    interrupted = False
    try:
        with sigterm_as_interrupt():
            if todo and backend == "local":
                run_local(todo, n_workers or 1, env, on_result, lambda text: prog.say(f"sweep {sweep.name}: {text}"))
            elif todo:
                run_ray(todo, n_workers, n_threads, env, on_result, address=address, ship_code=ship_code)
    except KeyboardInterrupt:
        interrupted = True
        prog.say(f"sweep {sweep.name}: interrupted; rerun the same command to resume")
    seconds = time.perf_counter() - t0
    final = list(entries.values())
    yml, csv_path = write_index(out, sweep, final)
    counts = {s: sum(e["status"] == s for e in final) for s in STATUSES}
    return {
        "sweep": sweep.name,
        "file": str(sweep.source),
        "out": str(out),
        "index_yaml": str(yml),
        "index_csv": str(csv_path),
        "backend": backend,
        "address": address,
        "workers": n_workers,
        "threads": n_threads,
        "runs": len(specs),
        "ran": len(todo) - counts["pending"],
        "skipped": skipped,
        **counts,
        "seconds": seconds,
        "stopped_early": interrupted,
        "failures": [{"id": e["id"], "error": e["error"]} for e in final if e["status"] == "failed"],
        "parameters": [a.key for a in sweep.axes],
        "index": final,
    }


def plan(sweep: Sweep) -> dict[str, Any]:
    """What `run_sweep` would run (for --dry-run): the runs with their parameters and seeds."""
    specs = expand(sweep)
    return {
        "sweep": sweep.name,
        "file": str(sweep.source),
        "out": str(sweep.out),
        "runs": len(specs),
        "parameters": [a.key for a in sweep.axes],
        "index": [
            {
                "id": s.id,
                "params": plain_data(s.params),
                "seed": s.seed,
                "hash": s.hash,
                **({} if s.robot is None else {"robot": s.robot["name"]}),
            }
            for s in specs
        ],
    }
