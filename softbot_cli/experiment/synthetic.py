"""A plausible run log without physics, for the tests and examples of the report: written through
the same `StepLog` as every run, so its topics and fields are those of a real log."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softbot_cli.experiment.protocol import Target
from softbot_cli.experiment.steplog import StepLog, StepRecord
from softbot_cli.logs.mcap import LogWriter


def synthetic_targets(experiment: str, trajectory: str, steps_per_lap: int) -> NDArray[np.float64]:
    """Desired tip positions of one lap: circles Cd / squares Rs (docs/design.md §14 shapes, z 55 or 110),
    or the exp1 point table (``trajectory="points"``; one row per point)."""
    z = 110.0 if experiment == "exp3" else 55.0
    if trajectory == "points":
        from softbot_cli.paper_results import PAPER

        return np.array(PAPER["experiment_1"]["points"], dtype=float)
    size = float(trajectory[1:])
    u = np.arange(steps_per_lap) / steps_per_lap
    if trajectory[0] == "C":
        a = 2 * np.pi * u
        xy = np.c_[size / 2 * np.cos(a), size / 2 * np.sin(a)]
    else:  # square, counter-clockwise from the corner (+s/2, -s/2)
        h = size / 2
        corners = np.array([[h, -h], [h, h], [-h, h], [-h, -h], [h, -h]])
        s = u * 4
        k = np.minimum(s.astype(int), 3)
        f = (s - k)[:, None]
        xy = corners[k] * (1 - f) + corners[k + 1] * f
    return np.c_[xy, np.full(len(u), z)]


def write_synthetic_log(
    path: str | Path,
    experiment: str = "exp2",
    loop: str = "open",
    trajectories: Iterable[str] = ("C40",),
    laps: int = 2,
    steps_per_lap: int = 40,
    lead_in: int = 5,
    hold_steps: int = 4,
    plant: str = "virtual",
    seed: int = 0,
    bias_mm: float | None = None,
    noise_mm: float = 0.25,
    dt: float = 0.1,
    missing_every: int = 0,
    stop_after: int | None = None,
    close: bool = True,
) -> Path:
    """Write a plausible run log without physics: the measured tip lags and overshoots the desired
    one by ``bias_mm`` (default 4 mm open loop, 0.8 mm closed) plus tracker noise; the model tip
    (``/simulated``) sits on the input; ``/truth`` is the noise-free tip (virtual plants);
    exp3 adds the middle tracker. ``missing_every`` k drops every k-th ``/measured``;
    ``stop_after`` n steps with ``close=False`` leaves a file without footer (a killed run)."""
    rng = np.random.default_rng(seed)
    bias = bias_mm if bias_mm is not None else (4.0 if loop == "open" else 0.8)
    n_pairs = 6 if experiment == "exp3" else 3
    trajectories = ["points"] if experiment == "exp1" else list(trajectories)
    meta = {
        "command": ["softbot", "run", experiment, f"--{loop}-loop"],
        "experiment": experiment,
        "loop": loop,
        "plant": {"kind": plant},
        "n_modules": 2 if experiment == "exp3" else 1,
        "seed": seed,
        "dt": dt,
        "protocol": {"laps": laps, "steps_per_lap": steps_per_lap, "trajectories": trajectories, "synthetic": True},
        "controller": {"loop": loop, "kp": [0.5, 0.5, 0.5], "ki": [0.2, 0.2, 0.2]},
        "calibration": {"young_kpa": 83.0},
        "model": {"kind": "synthetic"},
    }
    writer = LogWriter(path, meta, force=True)
    log = StepLog(writer)
    step = 0
    home = np.array([0.0, 0.0, 105.0 if experiment == "exp3" else 50.0])

    def emit(k: int, desired: NDArray[np.float64], info: dict[str, Any]) -> None:
        tg = Target(step=k, t=k * dt, desired=desired, **info)
        radial = desired[:2] / max(float(np.linalg.norm(desired[:2])), 1e-9)
        truth = desired + bias * np.r_[radial * 0.8, 0.6] * (1 + 0.3 * np.sin(0.7 * k))
        model = desired if loop == "open" else desired + (desired - truth)
        measured = truth + rng.normal(0.0, noise_mm, 3)
        missing = bool(missing_every and k % missing_every == missing_every - 1)
        angle = np.arctan2(model[1], model[0])
        bend = np.linalg.norm(model[:2])
        base = np.array([max(0.0, 60 + 4 * bend * np.cos(angle - (np.pi + 2 * np.pi * i / 3))) for i in range(n_pairs)])
        command = base if loop == "open" else base * (1.0 + 0.1 * np.sin(k * 0.05))
        rec = StepRecord(
            t=k * dt,
            target=tg,
            command_kpa=command,
            applied_kpa=command * 0.97,
            input=model,
            simulated=model,
            measured=None if missing else measured,
            truth=truth if plant == "virtual" else None,
            solver={
                "newton_iterations": 3,
                "residual": 1e-9,
                "qp_status": "Solved",
                "saturated": False,
                "unreachable": False,
                "step_ms": {"model": 2.0, "qp": 0.5},
            },
            events=[{"event": "tracker_missing"}] if missing else [],
        )
        if experiment == "exp3":
            mid = np.r_[desired[:2] * 0.35, 50.0]
            mid_true = mid + bias * 0.3
            rec.simulated_trackers, rec.truth_trackers = {"middle": mid}, {"middle": mid_true}
            rec.measured_trackers = {"middle": mid_true + rng.normal(0, noise_mm, 3)}
        log.write(rec)

    log.event(0.0, 0, "experiment_start")
    for name in trajectories:
        lap_targets = synthetic_targets(experiment, name, steps_per_lap)
        log.event(step * dt, step, "trajectory_start", trajectory=name)
        first = lap_targets[0]
        for i in range(lead_in):
            d = home + (first - home) * (i + 1) / lead_in
            emit(
                step,
                d,
                {"trajectory": name, "lap": -1, "index": i, "scored": False, "phase": "lead_in", "hold_last": False},
            )
            step += 1
        for lap in range(laps):
            log.event(step * dt, step, "lap_start", trajectory=name, lap=lap)
            if experiment == "exp1":
                for p, target in enumerate(lap_targets):
                    for h in range(hold_steps):
                        emit(
                            step,
                            target,
                            {
                                "trajectory": name,
                                "lap": lap,
                                "index": p,
                                "scored": True,
                                "phase": "hold",
                                "hold_last": h == hold_steps - 1,
                            },
                        )
                        step += 1
                        if stop_after is not None and step >= stop_after:
                            return _stop(writer, close, path)
            else:
                for p, target in enumerate(lap_targets):
                    emit(
                        step,
                        target,
                        {
                            "trajectory": name,
                            "lap": lap,
                            "index": p,
                            "scored": True,
                            "phase": "track",
                            "hold_last": False,
                        },
                    )
                    step += 1
                    if stop_after is not None and step >= stop_after:
                        return _stop(writer, close, path)
    log.event(step * dt, step, "experiment_end")
    return _stop(writer, close, path)


def _stop(writer: LogWriter, close: bool, path: str | Path) -> Path:
    if close:
        writer.close()
    else:  # leave the file as a killed process would: flushed steps, no summary, no footer
        writer.flush()
        writer._file.close()
        writer._closed = True
    return Path(path)
