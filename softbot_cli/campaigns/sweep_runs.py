"""A sweep's runs: `expand` turns a Sweep into its RunSpecs (grid points × random draws × repeats,
each with the seed derived from the base seed and its index; campaigns/sweep.py), with the
controller model and E resolved where the sweep starts (calibration/setup.py controller_setup)."""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from softbot_cli.calibration.store import DEFAULT_KINEMATICS
from softbot_cli.campaigns.sweep_file import Axis, Sweep, assign_key
from softbot_cli.errors import UserError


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
    # the controller's reduced model, hyper or plain: a sweep run's is resolved where the sweep
    # starts (calibration/setup.py controller_setup, as for `softbot run`); None: the resolver's default
    controller_model: str | None = None
    reduced_kinematics: str = DEFAULT_KINEMATICS  # the controller model's cross-sections, rigid or sections
    # a design sweep's point: its robot description (plain data), the file it is written to
    # (absolute; the experiment's `robot`) and its calibration (`calibration`, made by the run
    # against the design's full FEM on `mesh` when it does not exist). young_kpa is then 0: the
    # run reads E from that calibration.
    robot: dict[str, Any] | None = None
    robot_file: str = ""
    reach: bool = False  # also map the controller model's reach at the trajectory's height
    # the input files the run's values come from (experiment, rig, sweep: absolute path and
    # SHA-256), recorded in its /meta; not part of `hash` (where the values came from, not what)
    inputs: dict[str, Any] = field(default_factory=dict)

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
            "controller_model": self.controller_model,
            "seed": self.seed,
            **({} if self.robot is None else {"robot": self.robot}),
            # rigid, the only kinematics before the field: the hashes of those runs stay as they were
            **({} if self.reduced_kinematics == "rigid" else {"reduced_kinematics": self.reduced_kinematics}),
            **({"reach": True} if self.reach else {}),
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
    # read once per module count and controller model (not once per run)
    calibrated: dict[tuple[int, str | None], tuple[str, float, float]] = {}
    point = 0
    for combo in itertools.product(*(a.values for a in grid)):
        for _ in range(sweep.samples or 1):
            rng = np.random.default_rng([sweep.seed, 2, point])
            params: dict[str, Any] = {a.key: copy.deepcopy(v) for a, v in zip(grid, combo)}
            params.update({a.key: _draw(a, rng) for a in randoms})
            params = {a.key: params[a.key] for a in sweep.axes}  # file order
            for _ in range(sweep.repeats):
                i = len(specs)
                specs.append(_spec(sweep, i, run_id(i, total), params, out, command, calibrated))
            point += 1
    return specs


def _spec(
    sweep: Sweep,
    index: int,
    rid: str,
    params: dict[str, Any],
    out: Path,
    command: Sequence[str],
    calibrated: dict[tuple[int, str | None], tuple[str, float, float]],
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
        if a.path[0] not in ("base", "robot"):  # robot.*: the point's design (_design_point)
            assign_key(docs[str(a.path[0])], a.path[1:], copy.deepcopy(params[a.key]))
    # The calibration (calibration/*.yaml of the checkout) is read here, not on a cluster node that
    # may not have it: the controller's model and E and, for the reduced plant, the plant's default E.
    modules = experiment["protocol"].get("modules", 1)
    modules = modules if modules in (1, 2) else 1
    robot, robot_file, calibration = None, "", None
    if sweep.robot is not None:  # a design sweep: the point's design, checked where the sweep is planned
        robot, robot_file, calibration = _design_point(sweep, rid, params, modules, out)
        experiment["robot"] = robot_file
        controller_model, young = _controller_kind(base.controller_model), 0.0
    else:
        key = (modules, base.controller_model)
        if key not in calibrated:
            calibrated[key] = _calibrated(*key)
        controller_model, young, plant_young = calibrated[key]
        if base.plant == "reduced" and plant.get("young_kpa") is None and not experiment.get("robot"):
            plant["young_kpa"] = plant_young  # (a design's reduced plant takes its own calibration's)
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
        controller_model=controller_model,
        log=str(out / f"{rid}.mcap"),
        command=tuple(command) or ("softbot", "sweep", str(sweep.source), "--run", rid),
        inputs=sweep.inputs,
        calibration=calibration,
        robot=robot,
        robot_file=robot_file,
        reach=base.reach,
    )


def _design_point(
    sweep: Sweep, rid: str, params: dict[str, Any], modules: int, out: Path
) -> tuple[dict[str, Any], str, str]:
    """(description, its file, its calibration file) of a design sweep's point: the base design
    with the point's robot.* values, named <base>-<hash of its content>, checked as every design
    is (UserError naming the sweep file, the run, its values and the design's key)."""
    import copy

    from softbot_cli.robot.description import design_from_dict

    assert sweep.robot is not None
    doc = copy.deepcopy(sweep.robot["spec"])
    values = []
    for a in sweep.axes:
        if a.path[0] == "robot":
            assign_key(doc, a.path[1:], copy.deepcopy(params[a.key]))
            values.append(f"{a.key} = {params[a.key]!r}")
    digest = hashlib.sha256(json.dumps({**doc, "name": ""}, sort_keys=True).encode()).hexdigest()[:10]
    doc["name"] = name = f"{sweep.robot['name']}-{digest}"
    path = out / "robots" / f"{name}.yaml"
    design = design_from_dict(doc, path, f"{sweep.source}: {rid} ({', '.join(values)}): robot")
    if design.geometry.n_modules != modules:
        raise UserError(
            f"{sweep.source}: {rid} ({', '.join(values)}): robot: modules: the design has "
            f"{design.geometry.n_modules} module(s), the experiment {modules}"
        )
    return doc, str(path), str(out / "calibration" / f"{name}-rigid.yaml")


def _controller_kind(controller_model: str | None) -> str:
    from softbot_cli.calibration.setup import controller_kind

    return controller_kind(controller_model)


def _calibrated(n_modules: int, controller_model: str | None) -> tuple[str, float, float]:
    """(the controller's model, its E, the reduced plant's default E) as `softbot run` resolves
    them (calibration/setup.py; `controller_model` None: its default)."""
    from softbot_cli.calibration.setup import controller_setup, plant_young

    setup = controller_setup(n_modules, controller_model=controller_model)
    return setup.controller_model, setup.mechanics.young_kpa, plant_young("reduced", n_modules, None)[0]
