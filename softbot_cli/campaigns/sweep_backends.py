"""Where a sweep's runs execute (campaigns/sweep.py): the local pool of owned worker processes
(campaigns/pool.py) or Ray tasks, both running `execute_run` with the same thread counts."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from softbot_cli.campaigns.sweep_runs import RunSpec
from softbot_cli.campaigns.sweep_worker import execute_run, failed_result, one_line
from softbot_cli.errors import RuntimeFault, UserError

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")

OnResult = Callable[[RunSpec, dict[str, Any]], None]


def default_threads(workers: int) -> int:
    return max(1, (os.cpu_count() or 1) // max(workers, 1))


def thread_env(threads: int, explicit: bool) -> dict[str, str]:
    """Thread-count variables for the workers: `threads`, or the caller's environment values
    unless `explicit`."""
    return {k: str(threads) if explicit else os.environ.get(k, str(threads)) for k in THREAD_VARS}


def run_local(
    specs: Sequence[RunSpec],
    workers: int,
    env: dict[str, str],
    on_result: OnResult,
    say: Callable[[str], None] = lambda text: None,
) -> None:
    """Run `specs` on the local pool of owned worker processes (campaigns/pool.py), at most
    `workers` at a time; `on_result` is called in this process for each run as it ends."""
    from softbot_cli.campaigns.pool import run_pool

    run_pool(specs, execute_run, workers, env, on_result, failed_result, lambda s: s.id, say)


def package_dir() -> Path:
    """The softbot_cli package folder (shipped to a Ray cluster): the parent of campaigns/."""
    return Path(__file__).resolve().parents[1]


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
            raise RuntimeFault(f"ray: cannot start or reach {where}: {one_line(str(e)) or type(e).__name__}") from None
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
