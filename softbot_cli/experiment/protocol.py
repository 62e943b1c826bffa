"""Experiment protocols of the paper (§IV-B, docs/design.md §14): configuration and target generators.

An experiment file (`experiments/exp1.yaml` …) has three sections and an optional robot:

    experiment: exp1 | exp2 | exp3
    protocol:   Exp1Config | Exp2Config | Exp3Config fields (what the robot is asked to do)
    controller: ControllerConfig fields (loop, kind, PI gains, learning, QP settings)
    robot:      optional: a robot description file or shipped design (docs/robots.md); default
                the paper's robot; `softbot run --robot` overrides it

Every default below is the paper's protocol; the YAML files write them out.

Targets. `targets(cfg)` yields one `Target` per control step (dt = 0.1 s), with a global step
index and t = step·dt:

* Exp 1 (points): the point table in order, each point held `hold_steps` steps, the table
  repeated `repetitions` times, no lead-in. phase 'hold'; lap = repetition; index = point index;
  `hold_last` marks the last step of each hold — its error is the point's error (paper), and only
  those steps are `scored`.
* Exp 2 / 3 (trajectories): for each trajectory a lead-in of `lead_in_steps` steps, linear from
  `home` towards the trajectory's start, y_i = home + (start − home)·i/N for i = 0 … N−1 (so the
  first lead-in step is home itself and the first tracking step is the start point), phase
  'lead_in', lap −1, not scored; then `laps` laps of `steps_per_lap` points each, phase 'track',
  scored. The closing point of a lap is the first point of the next, so 10 laps of 100 steps are
  1000 scored steps.
  The paths (circle, square, figure8, lissajous, helix, spiral, waypoints) and their samples:
  softbot_cli.experiment.trajectory. A path that does not close (an open waypoint path, a
  spiral) runs once whatever `laps` says; a helix's laps rise one above the other.
  When several trajectories run in one go each starts with its own lead-in from home, so the
  first lead-in step jumps from the previous trajectory's end back to home (unscored; the QP rate
  limit spreads the jump).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, Union

import numpy as np
from numpy.typing import NDArray

from softbot_cli import resources
from softbot_cli.config import ConfigValueError, check, from_dict, load_yaml, to_dict
from softbot_cli.control.ilc import LearningController, LearningGains
from softbot_cli.control.pi import Controller, OpenLoop, PIController, PIGains
from softbot_cli.control.qp import QPSettings
from softbot_cli.errors import UserError
from softbot_cli.experiment.trajectory import MAX_COUNT, PathSamples, TrajectorySpec, check_count, resolve_files
from softbot_cli.robot.description import MAX_MODULES
from softbot_cli.robot.geometry import RobotGeometry

Array = NDArray[np.float64]
Vec3 = tuple[float, float, float]

#: The paper's point table (Experiment 1), mm. Right half at z = 55, left half at z = 60.
PAPER_POINTS: tuple[Vec3, ...] = (
    (0.0, 0.0, 50.0),
    (5.0, 5.0, 55.0),
    (10.0, 10.0, 55.0),
    (10.0, 5.0, 55.0),
    (10.0, 0.0, 55.0),
    (10.0, -5.0, 55.0),
    (10.0, -10.0, 55.0),
    (5.0, -10.0, 55.0),
    (5.0, -5.0, 55.0),
    (5.0, 0.0, 55.0),
    (0.0, 0.0, 55.0),
    (0.0, 0.0, 60.0),
    (-5.0, 5.0, 60.0),
    (-10.0, 10.0, 60.0),
    (-10.0, 5.0, 60.0),
    (-10.0, -10.0, 60.0),
    (-5.0, -10.0, 60.0),
    (-5.0, -5.0, 60.0),
    (-5.0, 0.0, 60.0),
    (0.0, 0.0, 60.0),
)

EXPERIMENTS = ("exp1", "exp2", "exp3")

#: Bounds of a protocol (far beyond the paper's; beyond them a run is a typo that would not end).
MAX_STEPS = 10_000_000  # control steps of one run (11.6 days at dt = 0.1 s)
MAX_LAPS = 10_000  # laps / repetitions
DT_RANGE = (1e-3, 10.0)  # control period, s
REACH_FACTOR = 2.0  # reach envelope / rest length: a fiber-reinforced module does not double its length


def _check_dt(dt: float) -> None:
    lo, hi = DT_RANGE
    check(math.isfinite(dt) and lo <= dt <= hi, "dt", f"must be between {lo:g} and {hi:g} s, got {dt}")


def _finite3(v: tuple[float, ...]) -> bool:
    return len(v) == 3 and all(math.isfinite(c) for c in v)


def reach_mm(modules: int) -> float:
    """The reach envelope of an `modules`-module robot: REACH_FACTOR × its rest length, as a
    distance from the origin (the clamp's top face). A target beyond it is a typo, not a test of
    the controller (a target just out of reach runs, flagged unreachable per step)."""
    return REACH_FACTOR * RobotGeometry(n_modules=modules).tip_z


def _reach_key(tr: TrajectorySpec, modules: int) -> str:
    """The key to name for a trajectory beyond the reach envelope: z where its height alone is,
    else the key of its extent."""
    if tr.z is not None and abs(tr.z) > reach_mm(modules):
        return "z"
    extent = {"lissajous": "a", "spiral": "r_end", "waypoints": "file" if tr.file is not None else "points"}
    return extent.get(tr.shape, "size")


def _check_reach(point: Any, modules: int, key: str) -> None:
    d, limit = float(np.linalg.norm(point)), reach_mm(modules)
    check(
        d <= limit,
        key,
        f"{d:.4g} mm from the base, beyond the {modules}-module robot's reach envelope of {limit:g} mm "
        f"({REACH_FACTOR:g} × its rest length)",
    )


# --------------------------------------------------------------------------------------------
# protocol configuration
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Exp1Config:
    """Point-to-point control (one module). points in mm; dt in s."""

    modules: int = 1
    points: tuple[Vec3, ...] = PAPER_POINTS
    hold_steps: int = 20
    repetitions: int = 10
    dt: float = 0.1

    def __post_init__(self) -> None:
        check(self.modules in (1, 2), "modules", f"must be 1 or 2, got {self.modules}")
        check(0 < len(self.points) <= MAX_COUNT, "points", f"needs 1 to {MAX_COUNT} points, got {len(self.points)}")
        for i, p in enumerate(self.points):
            check(_finite3(p), f"points[{i}]", f"must be 3 finite numbers (mm), got {p!r}")
            _check_reach(p, self.modules, f"points[{i}]")
        check_count(self.hold_steps, "hold_steps", 1, MAX_COUNT)
        check_count(self.repetitions, "repetitions", 1, MAX_LAPS)
        _check_dt(self.dt)
        steps = len(self.points) * self.hold_steps * self.repetitions
        check(steps <= MAX_STEPS, "repetitions", f"the protocol has {steps} steps, more than {MAX_STEPS}")

    @property
    def names(self) -> tuple[str, ...]:
        return ("points",)


EXP2_TRAJECTORIES: tuple[TrajectorySpec, ...] = (
    TrajectorySpec("C30", "circle", 30.0, 55.0, 100),
    TrajectorySpec("C40", "circle", 40.0, 55.0, 100),
    TrajectorySpec("R20", "square", 20.0, 55.0, 100),
    TrajectorySpec("R30", "square", 30.0, 55.0, 100),
)
EXP3_TRAJECTORIES: tuple[TrajectorySpec, ...] = (
    TrajectorySpec("C80", "circle", 80.0, 110.0, 200),
    TrajectorySpec("R60", "square", 60.0, 110.0, 200),
)


@dataclass(frozen=True)
class TrajectoryExperimentConfig:
    """Trajectory tracking: lead-in from home, then laps of each trajectory. home in mm, dt in s.

    Defaults are Experiment 2's (one module, home = rest tip [0, 0, 50]).
    """

    modules: int = 1
    home: Vec3 = (0.0, 0.0, 50.0)
    lead_in_steps: int = 20
    laps: int = 10
    trajectories: tuple[TrajectorySpec, ...] = EXP2_TRAJECTORIES
    dt: float = 0.1

    def __post_init__(self) -> None:
        check(
            type(self.modules) is int and 1 <= self.modules <= MAX_MODULES,
            "modules",
            f"must be 1 … {MAX_MODULES}, got {self.modules}",
        )
        check(_finite3(self.home), "home", f"must be 3 finite numbers (mm), got {self.home!r}")
        _check_reach(self.home, self.modules, "home")
        check_count(self.lead_in_steps, "lead_in_steps", 0, MAX_COUNT)
        check_count(self.laps, "laps", 1, MAX_LAPS)
        check(0 < len(self.trajectories) <= 100, "trajectories", "needs 1 to 100 trajectories")
        seen: set[str] = set()
        for i, tr in enumerate(self.trajectories):
            check(tr.name not in seen, f"trajectories[{i}].name", f"duplicate trajectory name {tr.name!r}")
            seen.add(tr.name)
        _check_dt(self.dt)
        steps = 0
        for i, tr in enumerate(self.trajectories):
            try:
                s = tr.samples(self.dt)
            except ConfigValueError as e:
                raise ConfigValueError(f"trajectories[{i}].{e.key}", e.message) from None
            laps = s.laps(self.laps)
            far = max((s.lap(k) for k in {0, laps - 1}), key=lambda p: float(np.max(np.linalg.norm(p, axis=1))))
            point = far[int(np.argmax(np.linalg.norm(far, axis=1)))]  # farthest from the base
            _check_reach(point, self.modules, f"trajectories[{i}].{_reach_key(tr, self.modules)}")
            steps += self.lead_in_steps + laps * len(s.points)
        check(steps <= MAX_STEPS, "laps", f"the protocol has {steps} steps, more than {MAX_STEPS}")

    def samples(self, name: str) -> PathSamples:
        """The samples of trajectory `name` at this protocol's control period."""
        return next(t for t in self.trajectories if t.name == name).samples(self.dt)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.trajectories)


@dataclass(frozen=True)
class Exp2Config(TrajectoryExperimentConfig):
    """Experiment 2 (one module): C30, C40, R20, R30 at z = 55 from home [0, 0, 50]."""


@dataclass(frozen=True)
class Exp3Config(TrajectoryExperimentConfig):
    """Experiment 3 (two modules): C80 and R60 at z = 110, 200 steps per lap, home [0, 0, 105].
    A robot design of more modules runs the same experiment with its own `modules`, `home` and
    heights (experiments/exp3-three-module.yaml)."""

    modules: int = 2
    home: Vec3 = (0.0, 0.0, 105.0)
    trajectories: tuple[TrajectorySpec, ...] = EXP3_TRAJECTORIES


ProtocolConfig = Union[Exp1Config, TrajectoryExperimentConfig]
PROTOCOLS: dict[str, type[Exp1Config] | type[TrajectoryExperimentConfig]] = {
    "exp1": Exp1Config,
    "exp2": Exp2Config,
    "exp3": Exp3Config,
}


CONTROLLERS = ("pi", "ilc")


@dataclass(frozen=True)
class ControllerConfig:
    """loop: 'closed' or 'open' (y_u = y_d); a CLI --open-loop/--closed-loop flag overrides it.
    kind: the closed loop — 'ilc' (the default: a correction learned per path phase lap over lap,
    a PI on the residual: softbot_cli.control.ilc) or 'pi' (the paper's PI, eq. 11); `softbot run
    --controller` overrides it. gains: PI gains per axis (ilc: its residual PI); learning: the ilc's learning
    rate and filter; qp: inverse-QP bounds and weights in kPa."""

    loop: Literal["closed", "open"] = "closed"
    kind: Literal["pi", "ilc"] = "ilc"
    gains: PIGains = field(default_factory=PIGains)
    learning: LearningGains = field(default_factory=LearningGains)
    qp: QPSettings = field(default_factory=QPSettings)


@dataclass(frozen=True)
class ExperimentFile:
    """One experiment file: which experiment, its protocol, its controller, where it came from."""

    experiment: Literal["exp1", "exp2", "exp3"]
    protocol: ProtocolConfig
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    source: str = "built-in defaults"
    robot: str | None = None  # a robot description file or shipped design (None: the paper's robot)


def make_controller(cfg: ControllerConfig, dt: float, loop: str | None = None) -> Controller:
    """The controller `cfg` describes (`loop` overrides cfg.loop)."""
    mode = loop or cfg.loop
    if mode == "open":
        return OpenLoop()
    if mode != "closed":
        raise UserError(f"loop must be 'open' or 'closed', got {mode!r}")
    if cfg.kind == "pi":
        return PIController(cfg.gains, dt=dt)
    if cfg.kind == "ilc":
        return LearningController(cfg.gains, cfg.learning, dt=dt)
    raise UserError(f"controller kind must be one of {', '.join(CONTROLLERS)}, got {cfg.kind!r}")


def with_robot(exp: ExperimentFile, robot: str | None, option: str = "--robot") -> ExperimentFile:
    """`exp` run on the robot design `robot` (None: the file's robot, else the paper's); UserError
    when the design is not one or has another module count than the protocol."""
    if robot is None:
        return exp
    check_robot(robot, exp.protocol.modules, option)
    return replace(exp, robot=robot)


def check_robot(robot: str, modules: int, where: str) -> None:
    """UserError (naming `where`) unless `robot` is a design with `modules` modules."""
    from softbot_cli.robot.description import resolve_design

    resolve_design(robot, modules, where)


def with_controller(exp: ExperimentFile, kind: str | None) -> ExperimentFile:
    """`exp` with its closed-loop controller replaced by `kind` ('pi' | 'ilc'; None: unchanged)."""
    if kind is None:
        return exp
    if kind not in CONTROLLERS:
        raise UserError(f"--controller must be one of {', '.join(CONTROLLERS)}, got {kind!r}")
    return replace(exp, controller=replace(exp.controller, kind=kind))  # type: ignore[arg-type]


def with_trajectory_file(exp: ExperimentFile, path: str | Path, speed_mm_s: float | None = None) -> ExperimentFile:
    """`exp` running the waypoint file `path` (CSV: x, y, z in mm, t in s optional) as its one
    trajectory, named after the file, at `speed_mm_s` (None: the file's times, else one row per
    control period); the lead-in from home as for any trajectory."""
    proto = exp.protocol
    if not isinstance(proto, TrajectoryExperimentConfig):
        raise UserError(f"--trajectory-file: {exp.experiment} runs a point table, not a path (use exp2 or exp3)")
    file = Path(path)
    if not file.is_file():
        raise UserError(f"--trajectory-file: {file}: no such file")
    data: dict[str, Any] = {"name": file.stem or "path", "shape": "waypoints", "file": str(file.resolve())}
    if speed_mm_s is not None:
        data["speed_mm_s"] = speed_mm_s
    spec = from_dict(TrajectorySpec, data, "--trajectory-file")
    try:
        return replace(exp, protocol=replace(proto, trajectories=(spec,)))
    except ConfigValueError as e:
        option = "--speed" if e.key.endswith("speed_mm_s") else "--trajectory-file"
        raise UserError(f"{option}: {e.message}") from None


# --------------------------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------------------------


def default_experiment(name: str) -> ExperimentFile:
    """The paper's protocol `name` with the default controller (no file read)."""
    if name not in PROTOCOLS:
        raise UserError(f"unknown experiment {name!r} (valid: {', '.join(EXPERIMENTS)})")
    return ExperimentFile(name, PROTOCOLS[name](), default_controller(name))  # type: ignore[arg-type]


#: QP step damping of the two-module experiments (inverse.QPSettings.damping): six pairs and a 3D
#: tip target leave a null space in which the undamped QP cycles; one module needs none.
TWO_MODULE_DAMPING = 1e-3


#: Exp 1's residual PI of the `ilc` controller: on a hold whose correction the table holds, K_p
#: only passes tracker noise on (docs/control.md §3.3, sweep-learning-exp1). Its first-visit
#: regression has no step terms: a held point does not move, and the jump to the next is no
#: steady motion for a lead to follow (it would kick the command at each new point).
EXP1_LEARNING = LearningGains(residual_kp=(0.0, 0.0, 0.0), residual_ki=(1.0, 1.0, 1.0), regression_lead=False)


def default_controller(name: str) -> ControllerConfig:
    """The default controller of experiment `name`: the same for all, but that two-module
    experiments damp the QP step (TWO_MODULE_DAMPING) and Exp 1's `ilc` has its own residual
    gains (EXP1_LEARNING)."""
    if PROTOCOLS[name]().modules == 2:
        return ControllerConfig(qp=QPSettings(damping=TWO_MODULE_DAMPING))
    if name == "exp1":
        return ControllerConfig(learning=EXP1_LEARNING)
    return ControllerConfig()


def experiment_from_dict(
    data: dict[str, Any] | None, where: str = "config", experiment: str | None = None, base_dir: Path | None = None
) -> ExperimentFile:
    """Build an ExperimentFile from a mapping. `experiment` is the expected experiment: used when
    the mapping has no `experiment` key, and an error when it names a different one. The
    `protocol` section is required (a file without it is not an experiment file); keys missing
    within it, and a missing `controller` section, take the experiment's defaults. The protocol's
    `modules` must be the experiment's (Exp 1 and 2: one module, Exp 3: two, or more with a `robot`
    of that many modules). A waypoint
    trajectory's `file` is looked up beside the experiment file (`base_dir`), then in the current
    directory, then among the shipped experiments, and kept as an absolute path."""
    if not data:
        raise UserError(f"{where}: empty (an experiment file needs experiment: and protocol:)")
    if not isinstance(data, dict):
        raise UserError(f"{where}: expected a mapping at the top level")
    known = ("controller", "experiment", "protocol", "robot")
    for k in data:
        if k not in known:
            raise UserError(f"{where}: unknown key '{str(k)[:60]}' (known: {', '.join(known)})")
    name = data.get("experiment", experiment)
    if name is None:
        raise UserError(f"{where}: experiment: missing (one of {', '.join(EXPERIMENTS)})")
    if not isinstance(name, str) or name not in PROTOCOLS:
        raise UserError(f"{where}: experiment: {str(name)[:60]!r} is not one of {', '.join(EXPERIMENTS)}")
    if experiment is not None and name != experiment:
        raise UserError(f"{where}: experiment: the file describes {name!r}, not {experiment!r}")
    if data.get("protocol") is None:
        raise UserError(f"{where}: protocol: missing (required: the {name} protocol's settings)")
    for section in ("protocol", "controller"):
        if data.get(section) is not None and not isinstance(data[section], dict):
            raise UserError(f"{where}: {section}: expected a mapping, got {type(data[section]).__name__}")
    modules = PROTOCOLS[name]().modules
    given = data["protocol"].get("modules", modules)  # checked first: the reach checks depend on it
    more = modules > 1 and type(given) is int and given > modules  # exp3 on a design of more modules
    if type(given) is int and given != modules and not more:
        more_text = " (or one of more modules with a robot: of as many)" if modules > 1 else ""
        raise UserError(
            f"{where}: protocol.modules: {name} is a {modules}-module experiment{more_text}, got modules: {given}"
        )
    if more and data.get("robot") is None:
        raise UserError(
            f"{where}: protocol.modules: {given} modules need a robot: key naming a {given}-module design "
            f"(the paper's robot has {modules})"
        )
    protocol = from_dict(PROTOCOLS[name], resolve_files(data["protocol"], base_dir), where, prefix="protocol")
    controller = from_dict(ControllerConfig, data.get("controller"), where, prefix="controller")
    qp = (data.get("controller") or {}).get("qp")
    if not (isinstance(qp, dict) and "damping" in qp):  # a missing key takes this experiment's default
        controller = replace(controller, qp=replace(controller.qp, damping=default_controller(name).qp.damping))
    robot = data.get("robot")
    if robot is not None:
        if not isinstance(robot, str) or not robot.strip():
            raise UserError(f"{where}: robot: expected a robot design's file or stem, got {str(robot)[:60]!r}")
        check_robot(robot, protocol.modules, f"{where}: robot")
    return ExperimentFile(name, protocol, controller, where, robot)  # type: ignore[arg-type]


def experiment_to_dict(ef: ExperimentFile) -> dict[str, Any]:
    """Plain data in the file format (for /meta logs and sweeps); experiment_from_dict inverts it."""
    robot = {} if ef.robot is None else {"robot": ef.robot}
    return {
        "experiment": ef.experiment,
        **robot,
        "protocol": to_dict(ef.protocol),
        "controller": to_dict(ef.controller),
    }


def load_experiment(name_or_path: str | Path, experiment: str | None = None) -> ExperimentFile:
    """'exp1' | 'exp2' | 'exp3' -> the shipped protocol file of that name; anything else is a YAML
    file path.
    `experiment` (optional) is the experiment the caller expects (see experiment_from_dict)."""
    key = str(name_or_path)
    if key in PROTOCOLS and not Path(key).suffix:
        if experiment is not None and experiment != key:
            raise UserError(f"experiment {key!r} requested where {experiment!r} was expected")
        path = resources.data_dir(resources.EXPERIMENTS) / f"{key}.yaml"
        return experiment_from_dict(load_yaml(path), str(path), key, path.parent)
    path = resources.find(resources.EXPERIMENTS, key, "experiment file")
    return experiment_from_dict(load_yaml(path), str(path), experiment, path.parent)


# --------------------------------------------------------------------------------------------
# target generators
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Target:
    """One control step of a protocol.

    step: global index from 0; t = step·dt (s); desired (3,) mm; trajectory: name ('points' for
    Exp 1); lap: lap or repetition from 0 (−1 during a lead-in); index: point index (Exp 1) or
    index within the lap / lead-in; scored: counts for the metrics; phase: 'lead_in' | 'track' |
    'hold'; hold_last: last step of an Exp 1 hold (the step whose error is the point's error).
    """

    step: int
    t: float
    desired: Array
    trajectory: str
    lap: int
    index: int
    scored: bool
    phase: Literal["lead_in", "track", "hold"]
    hold_last: bool = False


def lap_points(spec: TrajectorySpec, dt: float = 0.1) -> Array:
    """(n, 3) points of one lap (a path run once: all of it), mm (softbot_cli.experiment.trajectory)."""
    return spec.samples(dt).points.copy()


def _protocol(cfg: ExperimentFile | ProtocolConfig) -> ProtocolConfig:
    return cfg.protocol if isinstance(cfg, ExperimentFile) else cfg


def select_trajectories(cfg: ExperimentFile | ProtocolConfig, trajectory: str | None) -> tuple[str, ...]:
    """Names to run: all when `trajectory` is None; matching is exact, then case-insensitive."""
    names = _protocol(cfg).names
    if trajectory is None:
        return names
    if trajectory in names:
        return (trajectory,)
    folded = [n for n in names if n.lower() == trajectory.lower()]
    if len(folded) == 1:
        return (folded[0],)
    raise UserError(f"unknown trajectory {trajectory!r} (valid: {', '.join(names)})")


def _check_laps(laps: int | None) -> None:
    if laps is not None and (isinstance(laps, bool) or not isinstance(laps, int) or not 1 <= laps <= MAX_LAPS):
        raise UserError(f"--laps must be a whole number between 1 and {MAX_LAPS}, got {laps!r}")


def count_steps(cfg: ExperimentFile | ProtocolConfig, trajectory: str | None = None, laps: int | None = None) -> int:
    """Number of targets `targets(cfg, trajectory, laps)` yields, without generating them."""
    p = _protocol(cfg)
    _check_laps(laps)
    select_trajectories(p, trajectory)
    if isinstance(p, Exp1Config):
        n = len(p.points) * p.hold_steps * (laps or p.repetitions)
    else:
        n = 0
        for k in select_trajectories(p, trajectory):
            s = p.samples(k)
            n += p.lead_in_steps + s.laps(laps or p.laps) * len(s.points)
    if n > MAX_STEPS:
        raise UserError(f"--laps: the run would have {n} steps, more than {MAX_STEPS}")
    return n


def targets(
    cfg: ExperimentFile | ProtocolConfig, trajectory: str | None = None, laps: int | None = None
) -> Iterator[Target]:
    """Yield the protocol's targets step by step. `trajectory` picks one trajectory (Exp 1:
    'points'), `laps` overrides the number of laps (Exp 1: repetitions of the table)."""
    p = _protocol(cfg)
    _check_laps(laps)
    names = select_trajectories(p, trajectory)
    if isinstance(p, Exp1Config):
        yield from _point_targets(p, laps or p.repetitions)
        return
    step = 0
    home = np.asarray(p.home, dtype=float)
    for name in names:
        samples = p.samples(name)
        pts = samples.points
        n_lead = p.lead_in_steps
        for i in range(n_lead):
            y = home + (pts[0] - home) * (i / n_lead)
            yield Target(step, step * p.dt, y, name, -1, i, False, "lead_in")
            step += 1
        for lap in range(samples.laps(laps or p.laps)):
            pts = samples.lap(lap)
            for j in range(len(pts)):
                yield Target(step, step * p.dt, pts[j].copy(), name, lap, j, True, "track")
                step += 1


def _point_targets(p: Exp1Config, reps: int) -> Iterator[Target]:
    step = 0
    last = p.hold_steps - 1
    for rep in range(reps):
        for j, pt in enumerate(p.points):
            y = np.asarray(pt, dtype=float)
            for k in range(p.hold_steps):
                yield Target(step, step * p.dt, y.copy(), "points", rep, j, k == last, "hold", k == last)
                step += 1
