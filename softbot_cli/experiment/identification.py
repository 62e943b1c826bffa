"""The identification run (docs/identification.md): the protocol of `identify.yaml` on a plant.

The run commands pressures directly — no QP, no target positions: static holds at pressure
combinations that span the workspace, ramped to at the protocol's rate, and per-channel pressure
steps (the actuator-dynamics excitation). It is logged like every run, through `StepLog`: the
usual topics (/pressure/command, /pressure/applied, /measured, /truth on simulated plants), the
holds marked in /desired (`trajectory` "identify", `point` = hold index, `phase` "hold" on a
hold's steps and "lead_in" on the ramp to it, `scored` on the steps its sample averages,
`hold_last`) and in /events (`hold_start` with the hold's pressures, `hold_end`); /meta says
`experiment: identify` and lists the holds. It stops through the runner's stop path (vent, vent
record, reason), like every run.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from softbot_cli import __version__, resources
from softbot_cli.calibration.identification_log import IDENTIFY
from softbot_cli.config import check, from_dict, load_yaml, to_dict
from softbot_cli.errors import UserError
from softbot_cli.experiment.progress import ProgressLine
from softbot_cli.experiment.protocol import Target
from softbot_cli.experiment.runner import _Position, drive_and_stop, raise_on_failure
from softbot_cli.experiment.steplog import StepLog, StepRecord
from softbot_cli.logs.mcap import LogWriter, new_log_path
from softbot_cli.plants.base import Plant

_NO_TARGET = np.full(3, np.nan)  # /desired carries no position: the run commands pressures


@dataclass(frozen=True)
class HoldSet:
    """The holds of one robot size: pressure combinations (kPa, one per pair), the channel steps
    (each channel low → high → low at once, one channel high at a time, the others at low), and how
    long every hold lasts: `hold_steps` periods, of which the last `sample_steps` make its sample."""

    holds_kpa: tuple[tuple[float, ...], ...]
    step_low_kpa: float = 0.0
    step_high_kpa: float = 100.0
    hold_steps: int = 7
    sample_steps: int = 4

    def __post_init__(self) -> None:
        check(len(self.holds_kpa) > 0, "holds_kpa", "needs at least one hold")
        check(self.hold_steps >= 1, "hold_steps", "must be ≥ 1")
        check(1 <= self.sample_steps <= self.hold_steps, "sample_steps", "must be in 1 … hold_steps")
        n = len(self.holds_kpa[0])
        for i, h in enumerate(self.holds_kpa):
            check(len(h) == n, f"holds_kpa[{i}]", f"has {len(h)} pressures, the first hold {n}")
            check(all(math.isfinite(p) and 0 <= p <= 400 for p in h), f"holds_kpa[{i}]", "pressures must be in 0 … 400")
        check(0 <= self.step_low_kpa < self.step_high_kpa <= 400, "step_high_kpa", "needs 0 ≤ low < high ≤ 400")


@dataclass(frozen=True)
class IdentifyProtocol:
    dt: float = 0.1
    ramp_kpa_per_step: float = 40.0
    one_module: HoldSet = field(default_factory=lambda: HoldSet(((0.0, 0.0, 0.0),)))
    two_modules: HoldSet = field(default_factory=lambda: HoldSet(((0.0,) * 6,)))

    def __post_init__(self) -> None:
        check(math.isfinite(self.dt) and self.dt > 0, "dt", f"must be > 0 s, got {self.dt}")
        check(self.ramp_kpa_per_step > 0, "ramp_kpa_per_step", "must be > 0")
        check(len(self.one_module.holds_kpa[0]) == 3, "one_module.holds_kpa", "needs 3 pressures per hold")
        check(len(self.two_modules.holds_kpa[0]) == 6, "two_modules.holds_kpa", "needs 6 pressures per hold")

    def holds(self, n_modules: int) -> HoldSet:
        return self.one_module if n_modules == 1 else self.two_modules


def load_identify_protocol(name_or_path: str | Path = IDENTIFY) -> tuple[IdentifyProtocol, str]:
    """The protocol file (a path or a shipped stem; default the shipped `identify`) and its path."""
    path = resources.find(resources.EXPERIMENTS, name_or_path, "identification protocol")
    data = load_yaml(path)
    if data.get("experiment") != IDENTIFY:
        raise UserError(f"{path}: experiment: expected 'identify', got {data.get('experiment')!r}")
    extra = sorted(set(data) - {"experiment", "protocol"})
    if extra:
        raise UserError(f"{path}: unknown key '{extra[0]}' (known: experiment, protocol)")
    return from_dict(IdentifyProtocol, data.get("protocol"), str(path), prefix="protocol"), str(path)


@dataclass(frozen=True)
class Hold:
    index: int
    kind: Literal["hold", "step"]
    kpa: tuple[float, ...]
    channel: int | None = None  # kind "step": the channel stepped up (the last step: stepped down)

    def describe(self) -> dict[str, Any]:
        return {"index": self.index, "kind": self.kind, "kpa": list(self.kpa), "channel": self.channel}


def hold_list(proto: IdentifyProtocol, n_modules: int) -> list[Hold]:
    """The holds in run order: the steps' base (at rest when the base is 0), the channel steps —
    channel k steps up as channel k − 1 steps down, the last one back down to the base — then the
    static holds."""
    hs = proto.holds(n_modules)
    n = 3 * n_modules
    base = (hs.step_low_kpa,) * n
    out = [Hold(0, "hold", base)]
    for k in range(n + 1):
        kpa = tuple(hs.step_high_kpa if j == k else hs.step_low_kpa for j in range(n))
        out.append(Hold(len(out), "step", kpa, min(k, n - 1)))
    out += [Hold(len(out) + i, "hold", tuple(float(p) for p in h)) for i, h in enumerate(hs.holds_kpa)]
    return out


@dataclass(frozen=True)
class IdStep:
    """One control period of the run: the command, and where it is in the protocol."""

    target: Target
    command: NDArray[np.float64]
    hold: Hold
    first: bool  # first step of its hold (after any ramp)


def schedule(proto: IdentifyProtocol, n_modules: int) -> Iterator[IdStep]:
    """Every control period of the run, in order (the ramps, then each hold's steps)."""
    step, last, hs = 0, np.zeros(3 * n_modules), proto.holds(n_modules)
    for hold in hold_list(proto, n_modules):
        goal = np.asarray(hold.kpa, float)
        n_ramp = (
            0 if hold.kind == "step" else max(0, math.ceil(np.max(np.abs(goal - last)) / proto.ramp_kpa_per_step) - 1)
        )
        for i in range(1, n_ramp + 1):
            cmd = last + (goal - last) * i / (n_ramp + 1)
            yield IdStep(_target(step, proto.dt, hold.index, "lead_in", False, False), cmd, hold, False)
            step += 1
        for k in range(hs.hold_steps):
            sample = k >= hs.hold_steps - hs.sample_steps
            tg = _target(step, proto.dt, hold.index, "hold", sample, k == hs.hold_steps - 1)
            yield IdStep(tg, goal.copy(), hold, k == 0)
            step += 1
        last = goal


def _target(step: int, dt: float, hold: int, phase: Literal["lead_in", "hold"], sample: bool, last: bool) -> Target:
    return Target(step, step * dt, _NO_TARGET, IDENTIFY, 0, hold, sample, phase, last)


def count_steps(proto: IdentifyProtocol, n_modules: int) -> int:
    return sum(1 for _ in schedule(proto, n_modules))


@dataclass
class IdentifyRunOptions:
    seed: int = 0
    out: Path | None = None  # the log (None: a fresh name under log_dir)
    force: bool = False
    progress: bool = True
    log_dir: Path = Path("logs")
    protocol_file: str = IDENTIFY
    command: list[str] = field(default_factory=lambda: list(sys.argv))
    rig_file: str | None = None  # the rig file the plant read, recorded in /meta (None: not known)


@dataclass
class IdentifyRunSummary:
    log: str
    plant: str
    steps: int
    seconds: float
    interrupted: bool


def identification_meta(
    proto: IdentifyProtocol, plant: Plant, opts: IdentifyRunOptions, protocol_file: str
) -> dict[str, Any]:
    n = plant.n_modules
    return {
        "softbot_version": __version__,
        "command": opts.command,
        "experiment": IDENTIFY,
        "experiment_file": resources.file_record(protocol_file),  # the protocol file: path and SHA-256
        "loop": "open",
        "plant": plant.describe(),
        "rig_file": None if opts.rig_file is None else resources.file_record(opts.rig_file),
        "n_modules": n,
        "seed": opts.seed,
        "dt": proto.dt,
        "protocol": {**to_dict(proto), "file": protocol_file},
        "identification": {
            "holds": [h.describe() for h in hold_list(proto, n)],
            "sample_steps": proto.holds(n).sample_steps,
        },
        "steps": count_steps(proto, n),
    }


def _log_path(opts: IdentifyRunOptions, kind: str) -> Path:
    if opts.out is None:
        return new_log_path(opts.log_dir, f"{IDENTIFY}-{kind}")
    if opts.out.exists() and not opts.force:
        raise UserError(f"{opts.out}: exists (use --force to overwrite)")
    opts.out.parent.mkdir(parents=True, exist_ok=True)
    return opts.out


def _drive(proto: IdentifyProtocol, plant: Plant, log: StepLog, progress: ProgressLine, pos: _Position) -> None:
    plant.start()
    log.event(0.0, 0, "experiment_start", experiment=IDENTIFY, loop="open")
    for s in schedule(proto, plant.n_modules):
        tg = s.target
        pos.step, pos.t_end = tg.step, tg.t + proto.dt
        if s.first:
            log.event(tg.t, tg.step, "hold_start", hold=s.hold.index, kind=s.hold.kind, kpa=list(s.hold.kpa))
        meas = plant.step(s.command, proto.dt)
        solver = {"plant_newton_iterations": meas.solver["newton_iterations"]} if meas.solver else {}
        rec = StepRecord(
            t=tg.t + proto.dt,
            target=tg,
            command_kpa=s.command,
            applied_kpa=np.asarray(meas.applied_kpa, float),
            measured=meas.tip,
            truth=meas.truth_tip,
            measured_trackers=dict(meas.trackers),
            truth_trackers=dict(meas.truth_trackers),
            solver=solver,
            events=list(meas.events),
        )
        log.write(rec)
        if tg.hold_last:
            log.event(rec.t, tg.step, "hold_end", hold=s.hold.index)
        progress.update(tg.step, f"hold {s.hold.index}", 0, None)


def run_identification(plant: Plant, opts: IdentifyRunOptions) -> IdentifyRunSummary:
    """Run the identification protocol on `plant` and log it. A plant fault raises RuntimeFault
    after the stop path; Ctrl-C / SIGTERM end the run with interrupted=True (log closed, vented)."""
    proto, protocol_file = load_identify_protocol(opts.protocol_file)
    path = _log_path(opts, str(plant.describe().get("kind", "plant")))
    log = StepLog(LogWriter(path, identification_meta(proto, plant, opts, protocol_file), force=opts.force))
    progress = ProgressLine(count_steps(proto, plant.n_modules), opts.progress)
    pos = _Position()
    t0 = time.perf_counter()
    reason, message, confirmed = drive_and_stop(
        lambda: _drive(proto, plant, log, progress, pos), plant, log, plant.n_pairs, pos, path
    )
    progress.close()
    raise_on_failure(reason, message, confirmed, path, "identification run: ")
    return IdentifyRunSummary(
        str(path), str(plant.describe().get("kind")), pos.step + 1, time.perf_counter() - t0, reason == "interrupted"
    )
