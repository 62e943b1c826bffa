"""The sweep file (`softbot sweep SWEEP.yaml`; its format in campaigns/sweep.py and docs/sweeps.md):
its schema (SweepBase, Axis, Sweep), the dotted keys that address the experiment, the rig and the
run options, and the reading and validation of a file (a UserError naming the key on any problem)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from softbot_cli.config import MAX_MAGNITUDE, check, from_dict, load_yaml, to_dict
from softbot_cli.errors import UserError
from softbot_cli.mesh.presets import EXPERIMENT_MESH
from softbot_cli.resources import file_record

NAMESPACES = ("protocol", "controller", "plant", "base", "robot")
BASE_SWEEPABLE = ("plant", "loop", "trajectory", "laps", "mesh", "controller_model")
MAX_RUNS = 100_000  # runs of one sweep (grid points x samples x repeats)

Path_ = tuple[str | int, ...]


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
    # the controller's reduced model, hyper or plain (None: `softbot run`'s, calibration/setup.py)
    controller_model: str | None = None
    # the robot design whose keys `robot.*` parameters vary (a file or shipped stem; None: the
    # experiment's robot, else the paper's robot of its module count)
    robot: str | None = None
    # also map each run's reach (the controller model's, as `softbot workspace`) at the height of
    # the run's trajectory
    reach: bool = False

    def __post_init__(self) -> None:
        from softbot_cli.calibration.setup import CONTROLLER_MODELS

        check(bool(self.experiment.strip()), "experiment", "missing (exp1, exp2, exp3 or an experiment YAML path)")
        check(self.laps is None or self.laps >= 1, "laps", f"must be >= 1, got {self.laps}")
        check(bool(self.mesh.strip()), "mesh", "must not be empty")
        check(
            self.controller_model is None or self.controller_model in CONTROLLER_MODELS,
            "controller_model",
            f"must be one of {', '.join(CONTROLLER_MODELS)}, got {self.controller_model!r}",
        )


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
    # the base robot description, as plain data with its defaults (what robot.* keys address);
    # None: the sweep varies no robot key
    robot: dict[str, Any] | None = None
    # the files its runs' values come from, as their /meta records them (resources.file_record)
    inputs: dict[str, Any] = field(default_factory=dict)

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


def assign_key(doc: Any, path: Path_, value: Any) -> None:
    """Set the value at `path` in `doc` (a path `_lookup` has checked)."""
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
    robot_doc = _base_robot(base, exp, folder, where)
    if base.robot is not None:
        base = replace(base, robot=robot_doc["file"])

    docs = {
        "protocol": experiment["protocol"],
        "controller": experiment["controller"],
        "plant": rig_doc,
        "base": {k: getattr(base, k) for k in BASE_SWEEPABLE},
        "robot": robot_doc["spec"],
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
    from softbot_cli.plants import rig_file

    varied = any(a.path[0] == "robot" for a in axes)
    inputs = {"sweep": file_record(source)}
    if Path(exp.source).is_file():
        inputs["experiment"] = file_record(exp.source)
    rig_used = rig_file(base.plant, base.rig)
    if rig_used is not None:
        inputs["rig"] = file_record(rig_used)
    if varied:
        inputs["robot"] = file_record(robot_doc["file"])
    elif base.robot is not None:  # every run on the one design
        experiment = {**experiment, "robot": base.robot}
    return Sweep(
        name,
        source,
        base,
        tuple(axes),
        model.samples,
        model.repeats,
        model.seed,
        out_dir,
        experiment,
        rig_doc,
        robot={"name": robot_doc["name"], "spec": robot_doc["spec"]} if varied else None,
        inputs=inputs,
    )


def _base_robot(base: SweepBase, exp: Any, folder: Path, where: str) -> dict[str, Any]:
    """The base design: its file, name and description as plain data with every default (the
    document `robot.*` keys address; robot/description.py)."""
    from softbot_cli.robot.description import resolve_design

    ref = base.robot if base.robot is not None else exp.robot
    if base.robot is not None and Path(base.robot).suffix and not Path(base.robot).is_absolute():
        ref = str(_resolve(folder, ref))
    modules = exp.protocol.modules
    try:
        design = resolve_design(ref) if ref is not None else resolve_design(None, modules)
    except UserError as e:
        raise UserError(f"{where}: base.robot: {e}") from None
    n = design.geometry.n_modules
    if n != modules:
        raise UserError(
            f"{where}: base.robot: {design.name} has {n} module{'s' if n != 1 else ''}, the experiment {modules}"
        )
    spec = to_dict(design.spec)
    spec.pop("notes", None)
    return {"file": str(design.path), "name": design.name, "spec": spec}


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
