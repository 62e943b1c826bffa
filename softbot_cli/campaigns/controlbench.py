"""`softbot bench control`: the controller's step on the plain and the hyper-reduced model.

What is timed is `ControlLoop.step` without the plant (docs/design.md §10): the controller's update, the
linearisation (tip, W_ea, W_aa), the QP and the model's solve at the new pressures — everything
the controller does in its 0.1 s period. The targets are the Table II scenario's
(bench.scenario: C40, two modules C80, after the lead-in); the controller's model is built as a run
builds it (calibration.setup.controller_setup: calibrated E, linear material) on the given mesh,
once with every element (`plain`) and once hyper-reduced (`hyper`, its fit read from the cache
or trained first; the fit is not timed). Two loops per model:

- `closed`: the closed loop of the experiment file (its default `ilc`), measuring the model's own tip (a plant that
  is the controller's model: the loop's arithmetic without a plant's cost);
- `open`: the Table II scenario itself (open loop), whose steps/s is Table II's figure.

Each step's wall time (time.perf_counter) and CPU time of the process (time.process_time: what
load on a shared machine does not inflate as much) are kept; the summary gives median, p99 and
max. The tips of the hyper-reduced model along the open-loop path are compared with the plain
model's on the same commands (`tip_difference_mm`).

The loop's jitter (`rig`): Experiment 1 closed loop against the emulated rig (the shipped
`rig-emulated` file: pressure board and Aurora emulators on pseudo-terminals, real serial I/O,
in this process) for `rig_repetitions` passes through the point table, with `softbot run`'s
(hyper-reduced) controller model, on the fixed-rate schedule; its run summary's `timing` (periods,
jitter, missed deadlines, control step) against the targets (campaigns/targets.py: missed
deadlines, the period's p99 against dt). The run's log goes to a temporary folder.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from softbot_cli.calibration.store import DEFAULT_KINEMATICS
from softbot_cli.campaigns.targets import TARGETS, as_dict
from softbot_cli.experiment.timing import percentiles
from softbot_cli.mesh.presets import EXPERIMENT_MESH

if TYPE_CHECKING:
    from softbot_cli.robot.description import Design

Progress = Callable[[str], None]
MODELS: tuple[str, ...] = ("plain", "hyper")


@dataclass
class _ModelEcho:
    """A plant that is the controller's model: it reports the tip the model's last solve found."""

    model: Any
    n_pairs: int
    n_modules: int = 1

    def vent(self) -> None:
        pass

    def close(self) -> None:
        pass

    def describe(self) -> dict[str, Any]:
        return {"kind": "controller model"}

    def step(self, command_kpa, dt):
        from softbot_cli.plants.base import Measurement

        return Measurement(0.0, self._tip, np.asarray(command_kpa, float).copy())

    def start(self):
        from softbot_cli.plants.base import Measurement

        self._tip = None
        return Measurement(0.0, None, np.zeros(self.n_pairs))


def _stats(a: np.ndarray) -> dict[str, float]:
    return {**percentiles(list(a)), "mean": float(a.mean())}


def run_loop(model, exp, ys: np.ndarray, loop: str) -> dict[str, Any]:
    """`len(ys)` control steps of `ControlLoop.step` on `model` (reset to rest first, untimed)."""
    from softbot_cli.experiment.loop import ControlLoop
    from softbot_cli.experiment.protocol import Target, make_controller

    dt = exp.protocol.dt
    n_pairs = model.mesh.n_pairs
    cl = ControlLoop(make_controller(exp.controller, dt, loop), model, exp.controller.qp, n_pairs)
    plant = _ModelEcho(model, n_pairs)
    meas = plant.start()
    cl.start()
    n = len(ys)
    wall, cpu = np.zeros(n), np.zeros(n)
    parts = np.zeros((n, 3))
    its = np.zeros(n, dtype=np.int64)
    tips, commands = np.zeros((n, 3)), np.zeros((n, n_pairs))
    for k in range(n):
        tg = Target(k, k * dt, ys[k], "bench", 0, k, True, "track", False)
        c0, t0 = time.process_time(), time.perf_counter()
        rec, _ = cl.step(tg, meas, plant, dt)
        wall[k], cpu[k] = time.perf_counter() - t0, time.process_time() - c0
        ms = rec.solver["step_ms"]
        parts[k] = ms["controller"], ms["qp"], ms["model"]
        plant._tip = rec.simulated
        meas = plant.step(rec.command_kpa, dt)
        its[k] = rec.solver["newton_iterations"]
        tips[k], commands[k] = rec.simulated, rec.command_kpa
    step_ms = parts.sum(axis=1)  # controller + (linearisation + QP) + solve, without the echo plant
    return {
        "loop": loop,
        "steps": n,
        "step_ms": _stats(step_ms),
        "cpu_ms": _stats(1e3 * cpu),
        "wall_ms_with_bookkeeping": _stats(1e3 * wall),
        "steps_per_s": float(n / (1e-3 * step_ms.sum())),
        "parts_ms_median": {
            "pi": float(np.median(parts[:, 0])),
            "linearization_qp": float(np.median(parts[:, 1])),
            "solve": float(np.median(parts[:, 2])),
        },
        "newton_iterations_mean": float(its.mean()),
        "tip_error_mm_median": float(np.median(np.linalg.norm(tips - ys, axis=1))),
        "_tips": tips,
        "_commands": commands,
    }


def replay(model, commands: np.ndarray) -> np.ndarray:
    """Tips of `model` along a command sequence (warm-started solves from rest)."""
    model.reset()
    model.solve(np.zeros(commands.shape[1]))
    return np.array([model.solve(c).tip for c in commands])


def rig_jitter(
    repetitions: int,
    controller_model: str | None = None,
    progress: Progress | None = None,
    rig: str = "rig-emulated",
    mesh: str | None = None,
) -> dict[str, Any]:
    """Experiment 1 closed loop on the emulated rig (see the module docstring): the run's timing.
    `rig` another rig file, `mesh` the controller model's mesh (default: its calibration's),
    `controller_model` hyper or plain (default: `softbot run`'s)."""
    import tempfile
    from pathlib import Path

    from softbot_cli.calibration.setup import controller_kind
    from softbot_cli.experiment.protocol import count_steps, load_experiment
    from softbot_cli.experiment.runner import RunOptions, run_experiment
    from softbot_cli.plants import make_plant

    kind = controller_kind(controller_model)
    exp = load_experiment("exp1", "exp1")
    if progress:
        n = count_steps(exp, None, repetitions)
        progress(
            f"emulated rig: Experiment 1 closed loop, {repetitions} repetition(s), {n} steps of {exp.protocol.dt} s"
        )
    with tempfile.TemporaryDirectory(prefix="softbot-bench-") as tmp:
        opts = RunOptions(
            loop="closed",
            laps=repetitions,
            out=Path(tmp) / "rig.mcap",
            progress=False,
            controller_model=kind,
            mesh=mesh,
            command=[],
        )
        summary = run_experiment(exp, make_plant("hardware", 1, 0, rig), opts)
    timing = summary.timing or {}
    dt_ms = timing.get("period_target_ms", 1e3 * exp.protocol.dt)  # dt in wall time (emulator speed)
    period = timing.get("period_ms", {})
    targets = TARGETS.rig
    return {
        "experiment": "exp1",
        "repetitions": repetitions,
        "controller_model": kind,
        "steps": summary.steps,
        "seconds": summary.seconds,
        "timing": timing,
        "error_mm": summary.trajectories.get("points"),
        "targets": as_dict(targets),
        "met": bool(
            timing.get("deadline_missed", 1) <= targets.deadline_missed
            and abs(period.get("p99", 1e9) - dt_ms) <= targets.period_p99_within_ms
        ),
    }


def control_bench(
    modules: tuple[int, ...] = (1, 2),
    steps: int = 500,
    mesh: str = EXPERIMENT_MESH,
    models: tuple[str, ...] = MODELS,
    progress: Progress | None = None,
    rig_repetitions: int = 2,
    robot: Design | None = None,
    kinematics: str = DEFAULT_KINEMATICS,
    config: str | None = None,
) -> dict[str, Any]:
    """Both loops on every model for every module count; every field of the JSON output.
    `robot`: a robot design (None: the paper's robot); its module count is then the one timed.
    `kinematics`: the controller model's cross-sections, rigid or deformable (`sections`: its own
    calibration and hyper-reduction fit). `config`: the experiment file whose first trajectory is
    timed (None: C40, two modules C80); there are targets for one and two modules only."""
    from softbot_cli.calibration.setup import controller_setup
    from softbot_cli.campaigns.bench import machine_info, scenario

    t_start = time.perf_counter()
    before = machine_info()["load_average"]
    out: dict[str, Any] = {
        "benchmark": "control_step",
        "steps": steps,
        "mesh": mesh,
        "reduced_kinematics": kinematics,
        "results": {},
    }
    if robot is not None:
        out["robot"] = {"name": robot.name, "file": str(robot.path), "sha256": robot.sha256}
    for n in modules:
        exp, traj, ys = scenario(n, steps, config)
        goal = TARGETS.control_step.get(n)
        row: dict[str, Any] = {"trajectory": traj, "targets": as_dict(goal) if goal else None, "models": {}}
        built = {}
        for kind in models:
            if progress:
                sections = "deformable" if kinematics == "sections" else "rigid"
                progress(f"{n} module(s): building the {kind} controller model ({sections} sections) on {mesh}")
            setup = controller_setup(n, mesh, None, kind, kinematics=kinematics, robot=robot)
            t0 = time.perf_counter()
            model = setup.build()
            built[kind] = model
            desc: dict[str, Any] = {"build_seconds": time.perf_counter() - t0, "dofs": int(model.n_dofs)}
            if hasattr(model, "reduction"):
                desc["reduction"] = model.describe()
            for loop in ("closed", "open"):
                if progress:
                    progress(f"  {kind}, {loop} loop, {steps} steps")
                desc[loop] = run_loop(model, exp, ys, loop)
            row["models"][kind] = desc
        if "plain" in built and "hyper" in built:
            cmds = row["models"]["plain"]["open"]["_commands"]
            d = np.linalg.norm(replay(built["hyper"], cmds) - row["models"]["plain"]["open"]["_tips"], axis=1)
            row["tip_difference_mm"] = {"median": float(np.median(d)), "max": float(d.max())}
        for desc in row["models"].values():
            for loop in ("closed", "open"):
                desc[loop].pop("_tips")
                desc[loop].pop("_commands")
        out["results"][str(n)] = row
    if rig_repetitions > 0:
        out["rig"] = rig_jitter(rig_repetitions, progress=progress)
    out["machine"] = {**machine_info(), "load_average_before": before}
    out["wall_seconds"] = time.perf_counter() - t_start
    return out


def human(r: dict[str, Any]) -> str:
    """The table `softbot bench control` prints."""
    m = r["machine"]
    lines = [
        f"softbot bench control: {r['steps']} steps per loop, mesh '{r['mesh']}', "
        f"{r.get('reduced_kinematics', 'rigid')} sections; "
        f"load average {m['load_average_before']} -> {m['load_average']}",
        "",
        f"{'modules':<8}{'model':<7}{'loop':<8}{'median ms':>10}{'p99 ms':>9}{'max ms':>9}"
        f"{'CPU med ms':>11}{'steps/s':>9}{'Newton it.':>11}",
    ]
    for n, row in r["results"].items():
        for kind, desc in row["models"].items():
            for loop in ("closed", "open"):
                s = desc[loop]
                lines.append(
                    f"{n:<8}{kind:<7}{loop:<8}{s['step_ms']['median']:>10.2f}{s['step_ms']['p99']:>9.2f}"
                    f"{s['step_ms']['max']:>9.2f}{s['cpu_ms']['median']:>11.2f}{s['steps_per_s']:>9.1f}"
                    f"{s['newton_iterations_mean']:>11.2f}"
                )
        t = row["targets"]
        tip = row.get("tip_difference_mm")
        lines.append(
            f"  targets ({n} module(s)): closed-loop step median <= {t['control_step_median_ms']:g} ms, "
            f"p99 <= {t['control_step_p99_ms']:g} ms; hyper open loop >= {t['hyper_table_ii_fps']:g} steps/s"
            + (f"; hyper vs plain tip on the same commands: max {tip['max']:.4f} mm" if tip else "")
        )
    lines.append(
        "(step = controller + linearisation + QP + solve; 'closed': the closed loop on the model's own tip; 'open': Table II)"
    )
    rig = r.get("rig")
    if rig:
        from softbot_cli.experiment.timing import describe

        lines.append("")
        lines.append(
            f"emulated rig, Experiment 1 closed loop, {rig['repetitions']} repetition(s), {rig['controller_model']} model: "
            f"{rig['steps']} steps in {rig['seconds']:.1f} s"
        )
        lines += ["  " + line for line in describe(rig["timing"])]
        t = rig["targets"]
        lines.append(
            f"  targets: {t['deadline_missed']} missed deadlines, period p99 within {t['period_p99_within_ms']:g} ms of dt: "
            + ("met" if rig["met"] else "not met")
        )
    return "\n".join(lines)
