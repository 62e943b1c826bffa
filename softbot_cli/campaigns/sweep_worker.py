"""The sweep's worker: one run, a pure function of its RunSpec (`execute_run`), returning a plain
result dict and never raising; the same function runs in the local pool's processes and as a Ray
task (campaigns/sweep_backends.py)."""

from __future__ import annotations

import socket
import tempfile
import time
from pathlib import Path
from typing import Any

from softbot_cli.campaigns.sweep_runs import RunSpec
from softbot_cli.config import from_dict
from softbot_cli.errors import SoftbotError

ERROR_CHARS = 500  # error messages in the index are one line of at most this many characters

# controller models of this worker process and their setups (the models are reset every run)
_MODELS: dict[tuple[int, str, float, str | None], tuple[Any, Any]] = {}


def _controller_model(spec: RunSpec, n_modules: int) -> tuple[Any, Any]:
    """(model, setup): `softbot run`'s controller model (calibration/setup.py controller_setup) of
    the spec's kind and mesh, with the spec's E when this process reads another calibration; built
    once per process and kept."""
    key = (n_modules, spec.mesh, spec.young_kpa, spec.controller_model)
    if key not in _MODELS:
        from softbot_cli.calibration.setup import controller_setup

        setup = controller_setup(n_modules, spec.mesh, None, spec.controller_model, young_kpa=spec.young_kpa)
        _MODELS[key] = (setup.build(), setup)
    return _MODELS[key]


def one_line(text: str) -> str:
    """`text` on one line of at most ERROR_CHARS characters."""
    s = " ".join(str(text).split())
    return s if len(s) <= ERROR_CHARS else s[: ERROR_CHARS - 1] + "…"


def failed_result(spec: RunSpec, error: str, status: str = "failed") -> dict[str, Any]:
    """The result of a run that produced nothing (worker lost, cancelled)."""
    return {
        "id": spec.id,
        "status": status,
        "error": one_line(error),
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
        model, setup = _controller_model(spec, n_modules) if shared else (None, None)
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
            inputs=dict(spec.inputs),
        )
        summary = run_experiment(exp, plant, opts, model=model, setup=setup)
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
        result["error"] = one_line(str(e) or type(e).__name__)
    except Exception as e:  # a bug or a numerical failure in one run must not stop the sweep
        result["error"] = one_line(f"{type(e).__name__}: {e}")
    finally:
        result["seconds"] = time.perf_counter() - t0
        if tmp is not None:
            if log.is_file():
                result["log_bytes"] = log.read_bytes()
            tmp.cleanup()
    return result
