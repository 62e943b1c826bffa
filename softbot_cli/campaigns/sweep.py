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
always gives the same runs.

Dotted keys. `protocol.…` and `controller.…` address the experiment file (its sections, as in
`experiments/exp2.yaml`); `plant.…` the virtual-rig configuration (`VirtualRigConfig`:
tilt_deg, pair_efficiency, regulator_tau_s, tracker_noise_mm, young_kpa, mesh, …); `base.…` the
run options plant, loop, trajectory, laps, mesh. `name[i]` is one element of a list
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

- local: `concurrent.futures.ProcessPoolExecutor` with the spawn start method (no fork of a
  threaded parent), at most `workers` runs in flight. If a worker process dies (the pool breaks),
  its runs get one more try in a fresh pool, then are recorded as failed.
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
"""

from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import io
import itertools
import json
import math
import multiprocessing
import os
import re
import signal
import socket
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from softbot_cli.config import MAX_MAGNITUDE, check, from_dict, load_yaml, read_yaml, to_dict
from softbot_cli.errors import RuntimeFault, SoftbotError, UserError
from softbot_cli.logs.mcap import MCAP_MAGIC
from softbot_cli.mesh.presets import EXPERIMENT_MESH
from softbot_cli.signals import Terminated, sigterm_as_interrupt

STATUSES = ("ok", "failed", "interrupted", "pending")
NAMESPACES = ("protocol", "controller", "plant", "base")
BASE_SWEEPABLE = ("plant", "loop", "trajectory", "laps", "mesh")
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
INTERRUPT_GRACE_S = 10.0  # how long runs in flight get to end cleanly after Ctrl-C / SIGTERM
MAX_ATTEMPTS = 2  # tries of a run whose worker process died
ERROR_CHARS = 500  # error messages in the index are one line of at most this many characters
MAX_RUNS = 100_000  # runs of one sweep (grid points x samples x repeats)
INDEX_MAX_BYTES, INDEX_MAX_NODES = 512 * 1024 * 1024, 50_000_000  # the index of MAX_RUNS runs fits

Path_ = tuple[str | int, ...]


# --------------------------------------------------------------------------------------------
# sweep file
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepBase:
    """The `base` section: what every run does (see the module docstring)."""

    experiment: str = ""
    plant: Literal["virtual", "reduced"] = "virtual"
    loop: Literal["open", "closed"] | None = None
    trajectory: str | None = None
    laps: int | None = None
    mesh: str = EXPERIMENT_MESH
    rig: str | None = None

    def __post_init__(self) -> None:
        check(bool(self.experiment.strip()), "experiment", "missing (exp1, exp2, exp3 or an experiment YAML path)")
        check(self.laps is None or self.laps >= 1, "laps", f"must be >= 1, got {self.laps}")
        check(bool(self.mesh.strip()), "mesh", "must not be empty")


@dataclass(frozen=True)
class _SweepFileModel:
    """The top level of a sweep file, as written (parameters are parsed into `Axis` later)."""

    name: str | None = None
    base: SweepBase | None = None
    parameters: dict[str, Any] = field(default_factory=dict)
    samples: int | None = None
    repeats: int = 1
    seed: int = 0
    out: str | None = None

    def __post_init__(self) -> None:
        check(self.base is not None, "base", "missing (base: {experiment: …, plant: …})")
        check(
            self.samples is None or 1 <= self.samples <= MAX_RUNS,
            "samples",
            f"must be between 1 and {MAX_RUNS}, got {self.samples}",
        )
        check(1 <= self.repeats <= MAX_RUNS, "repeats", f"must be between 1 and {MAX_RUNS}, got {self.repeats}")
        check(self.seed >= 0, "seed", f"must be >= 0, got {self.seed}")
        check(
            self.name is None or re.fullmatch(r"[A-Za-z0-9_.-]+", self.name) is not None,
            "name",
            f"must be a file-name-safe word (letters, digits, _ . -), got {self.name!r}",
        )


@dataclass(frozen=True)
class Axis:
    """One swept parameter: a grid axis (`values`) or a random axis (low, high, log)."""

    key: str
    path: Path_
    kind: Literal["grid", "random"]
    values: tuple[Any, ...] = ()
    low: float = 0.0
    high: float = 0.0
    log: bool = False
    integer: bool = False  # random axis on an integer field: draws are rounded

    def describe(self) -> dict[str, Any]:
        if self.kind == "grid":
            return {"kind": "grid", "values": list(self.values)}
        return {"kind": "random", "low": self.low, "high": self.high, "log": self.log}


@dataclass(frozen=True)
class Sweep:
    name: str
    source: Path
    base: SweepBase
    axes: tuple[Axis, ...]
    samples: int | None
    repeats: int
    seed: int
    out: Path
    experiment: dict[str, Any]  # the base experiment file, as plain data (experiment_to_dict)
    rig: dict[str, Any]  # the base virtual-rig configuration, as plain data

    @property
    def n_points(self) -> int:
        grid = math.prod(len(a.values) for a in self.axes if a.kind == "grid")
        return grid * (self.samples or 1)

    @property
    def n_runs(self) -> int:
        return self.n_points * self.repeats

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "file": str(self.source.resolve()),
            "base": to_dict(self.base),
            "parameters": {a.key: a.describe() for a in self.axes},
            "samples": self.samples,
            "repeats": self.repeats,
            "seed": self.seed,
            "out": str(self.out),
        }


_KEY_RE = re.compile(r"[A-Za-z_]\w*(\[\d+\])*(\.[A-Za-z_]\w*(\[\d+\])*)*")


def parse_key(key: str) -> Path_:
    """'controller.gains.kp[0]' -> ('controller', 'gains', 'kp', 0). ValueError if malformed."""
    if not isinstance(key, str) or _KEY_RE.fullmatch(key) is None:
        raise ValueError(f"{key!r} is not a dotted key (e.g. controller.gains.kp or controller.gains.kp[0])")
    out: list[str | int] = []
    for part in key.split("."):
        name, *idx = part.split("[")
        out.append(name)
        out.extend(int(i.rstrip("]")) for i in idx)
    return tuple(out)


def format_key(path: Path_) -> str:
    s = ""
    for p in path:
        s += f"[{p}]" if isinstance(p, int) else (f".{p}" if s else p)
    return s


def _lookup(doc: Any, path: Path_, key: str, where: str) -> Any:
    """The value at `path[1:]` in `doc` (the section `path[0]`); UserError naming `key` when it
    addresses nothing."""
    cur = doc
    for depth, p in enumerate(path[1:], start=1):
        here = format_key(path[:depth])
        if isinstance(p, int):
            if not isinstance(cur, list):
                raise UserError(f"{where}: parameters: '{key}': {here} is not a list, [{p}] addresses nothing")
            if p >= len(cur):
                raise UserError(f"{where}: parameters: '{key}': index {p} out of range ({here} has {len(cur)} values)")
            cur = cur[p]
        else:
            if isinstance(cur, list):
                raise UserError(
                    f"{where}: parameters: '{key}': {here} is a list; address one element, e.g. {here}[0].{p}"
                )
            if not isinstance(cur, dict) or p not in cur:
                known = ", ".join(sorted(cur)) if isinstance(cur, dict) else "nothing"
                raise UserError(f"{where}: parameters: unknown key '{key}' ('{p}' is not in {here}; known: {known})")
            cur = cur[p]
    return cur


def _assign(doc: Any, path: Path_, value: Any) -> None:
    cur = doc
    for p in path[:-1]:
        cur = cur[p]
    cur[path[-1]] = value


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _resolve(folder: Path, p: str) -> Path:
    path = Path(p).expanduser()
    return path if path.is_absolute() else folder / path


def load_sweep(path: str | Path, out: str | Path | None = None) -> Sweep:
    """Read and validate a sweep file (UserError naming the key on any problem). `out` overrides
    the file's output folder."""
    p = Path(path)
    return sweep_from_dict(load_yaml(p), p, out)


def sweep_from_dict(data: dict[str, Any], source: Path, out: str | Path | None = None) -> Sweep:
    """Build a Sweep from the mapping of a sweep file at `source` (paths resolve against its folder)."""
    from softbot_cli.experiment.protocol import experiment_to_dict, load_experiment
    from softbot_cli.plants import virtual_rig_config

    where = str(source)
    model = from_dict(_SweepFileModel, data, where)
    base = model.base
    assert base is not None
    folder = source.parent
    exp_ref = base.experiment
    if exp_ref not in ("exp1", "exp2", "exp3"):
        exp_ref = str(_resolve(folder, exp_ref))
    try:
        exp = load_experiment(exp_ref)
    except UserError as e:
        raise UserError(f"{where}: base.experiment: {e}") from None
    if base.rig is not None:
        rig_path = _resolve(folder, base.rig)
        if not rig_path.is_file():
            raise UserError(f"{where}: base.rig: {rig_path}: no such file")
        base = replace(base, rig=str(rig_path))
    try:
        rig = virtual_rig_config(base.rig)
    except UserError as e:
        raise UserError(f"{where}: base.rig: {e}") from None
    experiment = experiment_to_dict(exp)
    rig_doc = to_dict(rig)
    _check_base_run(base, experiment, where, "base.trajectory")

    docs = {
        "protocol": experiment["protocol"],
        "controller": experiment["controller"],
        "plant": rig_doc,
        "base": {k: getattr(base, k) for k in BASE_SWEEPABLE},
    }
    axes: list[Axis] = []
    for key, spec in model.parameters.items():
        try:
            path = parse_key(str(key))
        except ValueError as e:
            raise UserError(f"{where}: parameters: {e}") from None
        if path[0] not in NAMESPACES:
            raise UserError(
                f"{where}: parameters: unknown key '{key}' (a key starts with one of {', '.join(NAMESPACES)})"
            )
        if path[0] == "base" and (len(path) != 2 or path[1] not in BASE_SWEEPABLE):
            raise UserError(
                f"{where}: parameters: unknown key '{key}' (sweepable base keys: "
                + ", ".join(f"base.{k}" for k in BASE_SWEEPABLE)
                + ")"
            )
        current = _lookup(docs[str(path[0])], path, str(key), where) if path[0] != "base" else docs["base"][path[1]]
        for other in axes:
            n = min(len(other.path), len(path))
            if other.path[:n] == path[:n]:
                raise UserError(f"{where}: parameters: '{key}' overlaps '{other.key}' (sweep one or the other)")
        axes.append(_axis(str(key), path, spec, current, where))
    randoms = [a for a in axes if a.kind == "random"]
    if randoms and model.samples is None:
        raise UserError(
            f"{where}: samples: missing (parameter '{randoms[0].key}' is a random range; "
            "samples: N draws per grid point)"
        )
    if not randoms and model.samples is not None:
        raise UserError(f"{where}: samples: given, but no parameter is a random range {{low, high}}")
    # base.* values are checked now (a bad one is a bad sweep file, not a failing run)
    for a in axes:
        if a.path[0] == "base":
            if a.kind == "random":
                raise UserError(f"{where}: parameters: '{a.key}': base keys take a list of values, not a range")
            for v in a.values:
                try:
                    b = from_dict(SweepBase, {**to_dict(base), str(a.path[1]): v}, where, prefix="base")
                except UserError as e:
                    raise UserError(f"{e} (in parameters: '{a.key}')") from None
                _check_base_run(b, experiment, where, a.key)
    n_runs = math.prod(len(a.values) for a in axes if a.kind == "grid") * (model.samples or 1) * model.repeats
    if n_runs > MAX_RUNS:
        raise UserError(
            f"{where}: the sweep has {n_runs} runs, more than {MAX_RUNS} (fewer values, samples or repeats)"
        )
    name = model.name or re.sub(r"[^A-Za-z0-9_.-]+", "_", source.stem)
    out_dir = Path(out) if out is not None else (Path(model.out).expanduser() if model.out else Path("sweeps") / name)
    return Sweep(
        name, source, base, tuple(axes), model.samples, model.repeats, model.seed, out_dir, experiment, rig_doc
    )


def _check_base_run(base: SweepBase, experiment: dict[str, Any], where: str, key: str) -> None:
    """The trajectory and laps of `base` fit the base experiment (UserError naming `key`)."""
    from softbot_cli.experiment.protocol import count_steps, experiment_from_dict

    exp = experiment_from_dict(experiment, where)
    try:
        count_steps(exp, base.trajectory, base.laps)
    except UserError as e:
        raise UserError(f"{where}: {key}: {e}") from None


def _axis(key: str, path: Path_, spec: Any, current: Any, where: str) -> Axis:
    if isinstance(spec, list):
        if not spec:
            raise UserError(f"{where}: parameters: '{key}': empty list of values")
        return Axis(key, path, "grid", values=tuple(spec))
    if isinstance(spec, dict):
        unknown = [k for k in spec if k not in ("low", "high", "log")]
        if unknown:
            raise UserError(
                f"{where}: parameters: '{key}': unknown key '{unknown[0]}' in a range (known: high, log, low)"
            )
        for k in ("low", "high"):
            if k not in spec:
                raise UserError(f"{where}: parameters: '{key}': a range needs low and high ({k} missing)")
            if not _is_number(spec[k]) or not math.isfinite(spec[k]) or abs(spec[k]) > MAX_MAGNITUDE:
                raise UserError(
                    f"{where}: parameters: '{key}.{k}': expected a finite number of magnitude at most "
                    f"{MAX_MAGNITUDE:.0e}, got {spec[k]!r}"
                )
        low, high, log = float(spec["low"]), float(spec["high"]), spec.get("log", False)
        if not isinstance(log, bool):
            raise UserError(f"{where}: parameters: '{key}.log': expected true or false, got {log!r}")
        if not low < high:
            raise UserError(f"{where}: parameters: '{key}': low must be below high, got {low:g} >= {high:g}")
        if log and low <= 0:
            raise UserError(f"{where}: parameters: '{key}': a log range needs low > 0, got {low:g}")
        if current is not None and not _is_number(current):  # None: an optional number (plant.young_kpa)
            what = f"a list of {len(current)} values" if isinstance(current, list) else repr(current)
            raise UserError(
                f"{where}: parameters: '{key}': a range needs a number field, but it is {what}"
                + (f"; sample one element, e.g. {key}[0]" if isinstance(current, list) else "")
            )
        return Axis(key, path, "random", low=low, high=high, log=log, integer=isinstance(current, int))
    raise UserError(
        f"{where}: parameters: '{key}': expected a list of values (grid) or {{low, high, log}} (random), got {spec!r}"
    )


# --------------------------------------------------------------------------------------------
# expansion
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs, as plain data (picklable, JSON-able): the worker's only input."""

    index: int
    id: str
    params: dict[str, Any]  # swept dotted key -> value
    seed: int
    experiment: dict[str, Any]  # experiment file (experiment_from_dict input), overrides applied
    plant_kind: str
    plant: dict[str, Any]  # VirtualRigConfig fields, overrides applied
    loop: str | None  # None: the experiment's controller.loop
    trajectory: str | None
    laps: int | None
    mesh: str  # controller model mesh
    young_kpa: float  # the controller model's E (the calibration, resolved where the sweep starts)
    log: str  # where the log goes (absolute), or its file name when ship_log
    ship_log: bool = False  # write the log in a temporary folder and return its bytes
    command: tuple[str, ...] = ()  # recorded in the log's /meta
    # a job of `softbot run` (campaigns/parallel.py) rather than a sweep run: the controller model
    # is resolved by run_experiment from `mesh` and `calibration` as `softbot run` does (its /meta
    # names the calibration), and an existing log is overwritten only with `force`
    standalone: bool = False
    calibration: str | None = None
    force: bool = True
    controller_model: str | None = "plain"  # standalone: the controller's reduced model, plain or hyper
    reduced_kinematics: str = "rigid"  # standalone: its cross-sections, rigid or sections

    @property
    def hash(self) -> str:
        """Digest of what the run computes (not where its log goes): equal hashes, equal runs."""
        data = {
            "experiment": self.experiment,
            "plant_kind": self.plant_kind,
            "plant": self.plant,
            "loop": self.loop,
            "trajectory": self.trajectory,
            "laps": self.laps,
            "mesh": self.mesh,
            "young_kpa": self.young_kpa,
            "seed": self.seed,
        }
        return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def run_seed(base_seed: int, index: int) -> int:
    """The seed of run `index`: a 32-bit integer from numpy's SeedSequence of (base seed, index)."""
    return int(np.random.SeedSequence([base_seed, 1, index]).generate_state(1)[0])


def _draw(axis: Axis, rng: np.random.Generator) -> float | int:
    if axis.log:
        v = float(math.exp(rng.uniform(math.log(axis.low), math.log(axis.high))))
    else:
        v = float(rng.uniform(axis.low, axis.high))
    return int(round(v)) if axis.integer else v


def run_id(index: int, total: int) -> str:
    return f"run-{index:0{max(4, len(str(max(total - 1, 0))))}d}"


def expand(sweep: Sweep, command: Sequence[str] = ()) -> list[RunSpec]:
    """The sweep's runs in order (see the module docstring). Logs go to sweep.out/<id>.mcap."""
    import copy

    grid = [a for a in sweep.axes if a.kind == "grid"]
    randoms = [a for a in sweep.axes if a.kind == "random"]
    total = sweep.n_runs
    out = sweep.out.resolve()
    specs: list[RunSpec] = []
    young: dict[int, float] = {}  # the calibration, read once per module count (not once per run)
    point = 0
    for combo in itertools.product(*(a.values for a in grid)):
        for _ in range(sweep.samples or 1):
            rng = np.random.default_rng([sweep.seed, 2, point])
            params: dict[str, Any] = {a.key: copy.deepcopy(v) for a, v in zip(grid, combo)}
            params.update({a.key: _draw(a, rng) for a in randoms})
            params = {a.key: params[a.key] for a in sweep.axes}  # file order
            for _ in range(sweep.repeats):
                i = len(specs)
                specs.append(_spec(sweep, i, run_id(i, total), params, out, command, young))
            point += 1
    return specs


def _spec(
    sweep: Sweep,
    index: int,
    rid: str,
    params: dict[str, Any],
    out: Path,
    command: Sequence[str],
    young_cache: dict[int, float],
) -> RunSpec:
    import copy

    base = sweep.base
    for a in sweep.axes:
        if a.path[0] == "base":
            base = replace(base, **{str(a.path[1]): params[a.key]})
    experiment = copy.deepcopy(sweep.experiment)
    plant = {**copy.deepcopy(sweep.rig), "mesh": base.mesh}
    docs = {"protocol": experiment["protocol"], "controller": experiment["controller"], "plant": plant}
    for a in sweep.axes:
        if a.path[0] != "base":
            _assign(docs[str(a.path[0])], a.path[1:], copy.deepcopy(params[a.key]))
    # The calibration (calibration/*.yaml of the checkout) is read here, not on a cluster node that
    # may not have it: the controller's E and, for the reduced plant, the plant's default E.
    modules = experiment["protocol"].get("modules", 1)
    modules = modules if modules in (1, 2) else 1
    if modules not in young_cache:
        young_cache[modules] = _calibrated_young(modules)
    young = young_cache[modules]
    if base.plant == "reduced" and plant.get("young_kpa") is None:
        plant["young_kpa"] = young
    return RunSpec(
        index=index,
        id=rid,
        params=params,
        seed=run_seed(sweep.seed, index),
        experiment=experiment,
        plant_kind=base.plant,
        plant=plant,
        loop=base.loop,
        trajectory=base.trajectory,
        laps=base.laps,
        mesh=base.mesh,
        young_kpa=young,
        log=str(out / f"{rid}.mcap"),
        command=tuple(command) or ("softbot", "sweep", str(sweep.source), "--run", rid),
    )


def _calibrated_young(n_modules: int) -> float:
    from softbot_cli.calibration.store import find_calibration

    return find_calibration(n_modules).young_kpa


# --------------------------------------------------------------------------------------------
# the worker: one run, a pure function of its spec
# --------------------------------------------------------------------------------------------

_MODELS: dict[tuple[int, str, float], Any] = {}  # controller models of this worker process (reset every run)


def _controller_model(n_modules: int, mesh: str, young_kpa: float) -> Any:
    """`softbot run`'s controller model (runner.controller_model), with the spec's E when this
    process reads another calibration (or none); built once per process and kept."""
    key = (n_modules, mesh, young_kpa)
    if key not in _MODELS:
        from softbot_cli.experiment.runner import controller_model

        model = controller_model(n_modules, mesh)[0]
        if model.system.young_kpa != young_kpa:
            model = type(model)(model.mesh, replace(model.config, young_kpa=young_kpa))
        _MODELS[key] = model
    return _MODELS[key]


def _one_line(text: str) -> str:
    s = " ".join(str(text).split())
    return s if len(s) <= ERROR_CHARS else s[: ERROR_CHARS - 1] + "…"


def failed_result(spec: RunSpec, error: str, status: str = "failed") -> dict[str, Any]:
    """The result of a run that produced nothing (worker lost, cancelled)."""
    return {
        "id": spec.id,
        "status": status,
        "error": _one_line(error),
        "errors": {},
        "steps": 0,
        "unreachable_steps": 0,
        "seconds": None,
        "host": None,
    }


def execute_run(spec: RunSpec) -> dict[str, Any]:
    """Run `spec`; return {id, status, error, errors (per trajectory), steps, unreachable_steps,
    seconds, host[, log_bytes]}. Never raises: a bad value, a solver failure or a plant fault is
    status 'failed' with its message, Ctrl-C / SIGTERM 'interrupted'."""
    t0 = time.perf_counter()
    result: dict[str, Any] = {
        "id": spec.id,
        "status": "failed",
        "error": None,
        "errors": {},
        "steps": 0,
        "unreachable_steps": 0,
        "seconds": None,
        "host": socket.gethostname(),
    }
    tmp: tempfile.TemporaryDirectory[str] | None = None
    log = Path(spec.log)
    try:
        from softbot_cli.experiment.protocol import experiment_from_dict
        from softbot_cli.experiment.runner import RunOptions, run_experiment
        from softbot_cli.plants.simulated import SimulatedPlant, VirtualRigConfig

        exp = experiment_from_dict(spec.experiment, spec.id)
        rig = from_dict(VirtualRigConfig, spec.plant, spec.id, prefix="plant")
        if spec.ship_log:
            tmp = tempfile.TemporaryDirectory(prefix="softbot-sweep-")
            log = Path(tmp.name) / log.name
        n_modules = exp.protocol.modules
        plant = SimulatedPlant(spec.plant_kind, n_modules, spec.seed, rig, robot=exp.robot)  # type: ignore[arg-type]
        # a robot design's run builds its own controller model (runner.controller_model, the design's calibration)
        shared = not spec.standalone and exp.robot is None
        model = _controller_model(n_modules, spec.mesh, spec.young_kpa) if shared else None
        opts = RunOptions(
            loop=spec.loop or exp.controller.loop,
            trajectory=spec.trajectory,
            laps=spec.laps,
            seed=spec.seed,
            out=log,
            force=spec.force,
            mesh=spec.mesh,
            calibration=spec.calibration,
            controller_model=spec.controller_model,
            reduced_kinematics=spec.reduced_kinematics,
            progress=False,
            command=list(spec.command),
        )
        summary = run_experiment(exp, plant, opts, model=model)
        result.update(
            status="interrupted" if summary.interrupted else "ok",
            errors=summary.trajectories,
            steps=summary.steps,
            unreachable_steps=summary.unreachable_steps,
            error="interrupted" if summary.interrupted else None,
        )
    except KeyboardInterrupt:
        result.update(status="interrupted", error="interrupted")
    except SoftbotError as e:
        result["error"] = _one_line(str(e) or type(e).__name__)
    except Exception as e:  # a bug or a numerical failure in one run must not stop the sweep
        result["error"] = _one_line(f"{type(e).__name__}: {e}")
    finally:
        result["seconds"] = time.perf_counter() - t0
        if tmp is not None:
            if log.is_file():
                result["log_bytes"] = log.read_bytes()
            tmp.cleanup()
    return result


# --------------------------------------------------------------------------------------------
# backends
# --------------------------------------------------------------------------------------------

OnResult = Callable[[RunSpec, dict[str, Any]], None]


def default_threads(workers: int) -> int:
    return max(1, (os.cpu_count() or 1) // max(workers, 1))


def thread_env(threads: int, explicit: bool) -> dict[str, str]:
    """Thread-count variables for the workers: `threads`, or the caller's environment values
    unless `explicit`."""
    return {k: str(threads) if explicit else os.environ.get(k, str(threads)) for k in THREAD_VARS}


@contextmanager
def _environment(values: dict[str, str]) -> Iterator[None]:
    """Set environment variables while the pool starts its processes (spawned children inherit
    them); restore the previous values afterwards."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run_local(
    specs: Sequence[RunSpec],
    workers: int,
    env: dict[str, str],
    on_result: OnResult,
    say: Callable[[str], None] = lambda text: None,
) -> None:
    """Run `specs` on a spawn-context process pool, at most `workers` at a time; `on_result` is
    called in this process for each run as it ends. KeyboardInterrupt propagates after the runs in
    flight were given INTERRUPT_GRACE_S to end (and recorded)."""
    queue = list(reversed(specs))
    attempts: dict[int, int] = {}
    ctx = multiprocessing.get_context("spawn")
    with _environment(env):
        while queue:
            pool = ProcessPoolExecutor(max_workers=min(workers, len(queue)), mp_context=ctx)
            inflight: dict[Future[dict[str, Any]], RunSpec] = {}
            broken = False
            try:
                while queue or inflight:
                    while queue and len(inflight) < workers and not broken:
                        spec = queue.pop()
                        inflight[pool.submit(execute_run, spec)] = spec
                    if not inflight:
                        break
                    done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                    for fut in done:
                        spec = inflight.pop(fut)
                        try:
                            result = fut.result()
                        except BrokenProcessPool:
                            broken = True
                            attempts[spec.index] = attempts.get(spec.index, 0) + 1
                            if attempts[spec.index] < MAX_ATTEMPTS:
                                queue.append(spec)  # retried in a fresh pool
                                continue
                            result = failed_result(
                                spec, f"a worker process died while running it ({MAX_ATTEMPTS} tries)"
                            )
                        except Exception as e:  # e.g. a result that cannot be pickled
                            result = failed_result(spec, f"{type(e).__name__}: {e}")
                        on_result(spec, result)
                    if broken and not inflight:
                        say(
                            f"a worker process died; {len(queue)} run(s) left for a fresh pool "
                            f"(runs in flight when it died get {MAX_ATTEMPTS} tries)"
                        )
                        break  # a fresh pool for the rest
            except KeyboardInterrupt as e:
                _stop_local(pool, inflight, on_result, isinstance(e, Terminated))
                raise
            finally:
                pool.shutdown(wait=True, cancel_futures=True)


def _stop_local(
    pool: ProcessPoolExecutor, inflight: dict[Future[dict[str, Any]], RunSpec], on_result: OnResult, forward: bool
) -> None:
    """After Ctrl-C (which the workers received too) or SIGTERM (forwarded to them as SIGINT):
    give the runs in flight time to vent and close their logs, record them, end the pool."""
    procs = list(getattr(pool, "_processes", {}).values())  # private, but the only handle on the workers
    if forward:
        for p in procs:
            if p.pid is not None and p.is_alive():
                os.kill(p.pid, signal.SIGINT)
    done, not_done = wait(inflight, timeout=INTERRUPT_GRACE_S) if inflight else (set(), set())
    for fut in done:
        try:
            on_result(inflight[fut], fut.result())
        except Exception:
            on_result(inflight[fut], failed_result(inflight[fut], "interrupted", "interrupted"))
    for fut in not_done:
        fut.cancel()
        on_result(inflight[fut], failed_result(inflight[fut], "interrupted (did not stop in time)", "interrupted"))
    if not_done:
        for p in procs:
            if p.is_alive():
                p.terminate()
    inflight.clear()


def package_dir() -> Path:
    """The softbot package folder (shipped to a Ray cluster)."""
    return Path(__file__).resolve().parent


def run_ray(
    specs: Sequence[RunSpec],
    workers: int | None,
    threads: int,
    env: dict[str, str],
    on_result: OnResult,
    address: str | None = None,
    ship_code: bool = True,
) -> None:
    """Run `specs` as Ray tasks (see the module docstring). `workers`: the local instance's
    concurrent runs, or a cap on the runs in flight on a cluster (None: no cap)."""
    try:
        import ray
    except ImportError:
        raise UserError("--backend ray needs Ray: pip install 'softbot[ray]' (or 'ray[default]>=2.30')") from None
    import logging

    runtime_env: dict[str, Any] = {"env_vars": env}
    if address is not None and ship_code:
        runtime_env["py_modules"] = [str(package_dir())]
        runtime_env["excludes"] = ["__pycache__", "*.pyc", "*.nbi", "*.nbc"]
    started = False
    if not ray.is_initialized():
        kw: dict[str, Any] = {"runtime_env": runtime_env, "log_to_driver": False, "logging_level": logging.WARNING}
        try:
            if address is not None:
                ray.init(address=address, **kw)
            else:
                # address="local": always a new instance, never a cluster found in RAY_ADDRESS or
                # /tmp/ray/ray_current_cluster (possibly stale)
                ray.init(
                    address="local", num_cpus=(workers or os.cpu_count() or 1) * threads, include_dashboard=False, **kw
                )
        except Exception as e:  # Ray raises ConnectionError, RuntimeError, ValueError, … here
            where = f"the Ray cluster at {address}" if address else "a local Ray instance"
            raise RuntimeFault(f"ray: cannot start or reach {where}: {_one_line(str(e)) or type(e).__name__}") from None
        started = True
        task = ray.remote(num_cpus=threads)(execute_run)
    else:  # the caller's Ray session: its runtime env, ours per task
        task = ray.remote(num_cpus=threads)(execute_run).options(runtime_env=runtime_env)
    cap = workers if (workers and address is not None) else len(specs)
    queue = [replace(s, ship_log=True) for s in reversed(specs)]
    refs: dict[Any, RunSpec] = {}
    try:
        while queue or refs:
            while queue and len(refs) < cap:
                spec = queue.pop()
                refs[task.remote(spec)] = spec
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                spec = refs.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as e:
                    result = failed_result(
                        spec, f"ray: {type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''}"
                    )
                on_result(spec, result)
    except KeyboardInterrupt:
        for ref in refs:
            ray.cancel(ref)
        for spec in refs.values():
            on_result(spec, failed_result(spec, "interrupted (task cancelled)", "interrupted"))
        raise
    finally:
        if started:
            ray.shutdown()


# --------------------------------------------------------------------------------------------
# index
# --------------------------------------------------------------------------------------------


def log_complete(path: Path) -> bool:
    """A closed MCAP log: it ends with the closing magic (written only by LogWriter.close)."""
    try:
        size = path.stat().st_size
        if size < 2 * len(MCAP_MAGIC):
            return False
        with open(path, "rb") as f:
            f.seek(size - len(MCAP_MAGIC))
            return f.read() == MCAP_MAGIC
    except OSError:
        return False


def read_index(out: Path) -> dict[str, dict[str, Any]]:
    """Run id -> entry of out/index.yaml ({} when there is none or it is unreadable)."""
    path = out / "index.yaml"
    if not path.is_file():
        return {}
    try:
        data = read_yaml(path, max_bytes=INDEX_MAX_BYTES, max_nodes=INDEX_MAX_NODES)
    except UserError:
        return {}
    runs = data.get("runs") if isinstance(data, dict) else None
    if not isinstance(runs, list):
        return {}
    return {str(r["id"]): r for r in runs if isinstance(r, dict) and "id" in r}


def load_index(folder: Path) -> dict[str, Any]:
    """out/index.yaml as written by `softbot sweep` (UserError if it is missing or damaged)."""
    path = Path(folder) / "index.yaml"
    if not path.is_file():
        raise UserError(f"{folder}: no index.yaml (not a sweep folder; run `softbot sweep SWEEP.yaml` first)")
    data = read_yaml(path, max_bytes=INDEX_MAX_BYTES, max_nodes=INDEX_MAX_NODES)
    if not isinstance(data, dict) or not isinstance(data.get("runs"), list):
        raise UserError(f"{path}: not a sweep index (no list of runs)")
    return data


def _plain(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def pending_entry(spec: RunSpec) -> dict[str, Any]:
    return {
        "id": spec.id,
        "status": "pending",
        "params": _plain(spec.params),
        "seed": spec.seed,
        "hash": spec.hash,
        "error": None,
        "errors": {},
        "steps": 0,
        "seconds": None,
        "log": Path(spec.log).name,
        "host": None,
        "finished": None,
    }


def entry_from(spec: RunSpec, result: dict[str, Any]) -> dict[str, Any]:
    e = pending_entry(spec)
    e.update({k: _plain(result.get(k)) for k in ("status", "error", "errors", "steps", "seconds", "host")})
    e["seconds"] = round(e["seconds"], 3) if isinstance(e["seconds"], float) else e["seconds"]
    e["finished"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    return e


def _atomic_write(path: Path, data: bytes | str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    if isinstance(data, str):
        tmp.write_text(data)
    else:
        tmp.write_bytes(data)
    os.replace(tmp, path)


def stat_columns(entries: Sequence[dict[str, Any]]) -> list[tuple[str, str]]:
    """(trajectory, statistic) columns present in the entries' summary errors, in a stable order."""
    order = ("median_mm", "p25_mm", "p75_mm", "mean_mm", "max_mm", "n")
    trajs: list[str] = []
    stats: dict[str, set[str]] = {}
    for e in entries:
        for t, s in (e.get("errors") or {}).items():
            if t not in trajs:
                trajs.append(t)
            stats.setdefault(t, set()).update(s)
    return [(t, s) for t in trajs for s in order if s in stats[t]]


def _csv_value(v: Any) -> Any:
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return "" if v is None else v


def write_index(out: Path, sweep: Sweep, entries: Sequence[dict[str, Any]]) -> tuple[Path, Path]:
    """out/index.yaml (the sweep and every entry) and out/index.csv (one row per run)."""
    doc = {
        "sweep": sweep.describe(),
        "updated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "counts": {s: sum(e["status"] == s for e in entries) for s in STATUSES},
        "runs": list(entries),
    }
    yml, csv_path = out / "index.yaml", out / "index.csv"
    _atomic_write(yml, yaml.safe_dump(_plain(doc), sort_keys=False, default_flow_style=None, width=120))
    keys = [a.key for a in sweep.axes]
    stats = stat_columns(entries)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        [
            "id",
            "status",
            "seed",
            *keys,
            *(f"{t}.{s}" for t, s in stats),
            "steps",
            "seconds",
            "error",
            "log",
            "host",
            "hash",
        ]
    )
    for e in entries:
        errs = e.get("errors") or {}
        w.writerow(
            [
                e["id"],
                e["status"],
                e["seed"],
                *(_csv_value(e["params"].get(k)) for k in keys),
                *(_csv_value(errs.get(t, {}).get(s)) for t, s in stats),
                e.get("steps", 0),
                _csv_value(e.get("seconds")),
                _csv_value(e.get("error")),
                e["log"],
                _csv_value(e.get("host")),
                e["hash"],
            ]
        )
    _atomic_write(csv_path, buf.getvalue())
    return yml, csv_path


# --------------------------------------------------------------------------------------------
# the sweep
# --------------------------------------------------------------------------------------------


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
    with _folder_lock(out):
        return _run_locked(sweep, specs, backend, n_workers, n_threads, env, address, force, progress, ship_code)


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
            _atomic_write(out / Path(spec.log).name, data)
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
        "index": [{"id": s.id, "params": _plain(s.params), "seed": s.seed, "hash": s.hash} for s in specs],
    }
