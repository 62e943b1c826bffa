"""The local process pool of `softbot run --jobs` and `softbot sweep`: worker processes that this
process owns, and that never outlive it.

- Workers are spawned processes (no fork of a threaded parent), at most `workers` at a time,
  each running jobs one after the other (so a sweep's worker keeps the controller models it
  built), each with a pipe of its own: a job goes down, its result comes back.
- A worker never outlives its parent: on Linux the kernel sends it SIGTERM when the parent dies
  (prctl PR_SET_PDEATHSIG), and on every system a thread of the worker polls the parent's PID.
  An orphaned worker stops the job in hand as on SIGTERM (the runner vents and closes its log)
  and exits; an idle one exits at once.
- Signals in a worker: the first SIGINT or SIGTERM stops the job in hand (the runner's stop:
  vent, close the log; the result says interrupted, with the steps that ran); later ones are
  ignored, so that they cannot break that stop; an idle worker exits.
- SIGINT or SIGTERM to the parent (KeyboardInterrupt / `Terminated` there): the pool forwards
  the signal to every worker, waits up to `grace_s` for the jobs in flight to report, kills a
  worker that did not, reaps every worker and re-raises; the jobs not started stay unstarted.
- When the pool closes, every worker has been reaped, and so has multiprocessing's resource
  tracker (a helper process that spawning starts).
- A worker that dies (killed, out of memory, a crash in native code) fails its job with a
  message naming the job, the worker's PID and how it ended; a fresh worker takes its place and
  the other jobs go on.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any, Generic, TypeVar

from softbot_cli.signals import Terminated, deferred, interrupt_for, note, received, shielded

J = TypeVar("J")
Result = dict[str, Any]
#: (job, message, status) -> the result of a job that did not report one (status failed or interrupted)
Lost = Callable[[Any, str, str], Result]

GRACE_S = 10.0  # how long the jobs in flight get to stop cleanly after SIGINT / SIGTERM
PARENT_POLL_S = 0.5  # how often a worker checks that its parent is alive
ORPHAN_GRACE_S = 60.0  # an orphaned worker still busy this long after its parent died exits anyway
PR_SET_PDEATHSIG = 1  # linux/prctl.h


# --------------------------------------------------------------------------------------------
# the worker process
# --------------------------------------------------------------------------------------------


class _Stop(Exception):
    """A signal reached an idle worker: it exits."""


class _WorkerState:
    """What the worker is doing, read by its signal handler and its parent-polling thread."""

    def __init__(self) -> None:
        self.phase = "idle"  # idle (waiting for a job) | running | reporting (sending a result)
        self.stopping = False


def _die_with_parent() -> bool:
    """Ask the kernel for SIGTERM when the parent dies (Linux); whether that was set."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int, state: _WorkerState, pdeathsig: bool) -> None:
    """Thread: once the parent is gone, end this worker (see the module docstring)."""
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    if state.phase == "idle":
        os._exit(128 + signal.SIGTERM)
    if not pdeathsig and not state.stopping:
        os.kill(os.getpid(), signal.SIGTERM)  # the job in hand stops as on SIGTERM
    deadline = time.monotonic() + ORPHAN_GRACE_S
    while state.phase == "running" and time.monotonic() < deadline:
        time.sleep(PARENT_POLL_S)
    os._exit(128 + signal.SIGTERM)


def _on_signal(state: _WorkerState) -> Callable[[int, Any], None]:
    def handler(signum: int, frame: Any) -> None:
        again = state.stopping or received()  # received: the runner's own handler took the first
        note(signum)
        if again:
            return  # the stop in hand goes on
        state.stopping = True
        if state.phase == "running":
            raise interrupt_for(signum)
        if state.phase == "idle":
            raise _Stop()
        # reporting: the result is being sent; the worker ends after it

    return handler


def serve(conn: Connection, parent_pid: int, execute: Callable[[Any], Result]) -> None:
    """The worker's main: jobs from `conn`, one at a time, until None, EOF or a signal."""
    pdeathsig = _die_with_parent()
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        return
    state = _WorkerState()
    threading.Thread(target=_watch_parent, args=(parent_pid, state, pdeathsig), daemon=True).start()
    handler = _on_signal(state)
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    with suppress(_Stop, KeyboardInterrupt, EOFError, OSError):  # an idle worker's signal, a closed pipe
        while not (state.stopping or received()):
            job = conn.recv()
            if job is None:
                return
            try:
                message = _run(job, execute, state)
            except KeyboardInterrupt:  # a signal in _run's own handlers
                message = ("lost", "interrupted", "interrupted")
            try:
                conn.send(message)
            finally:
                state.phase = "idle"


def _run(job: Any, execute: Callable[[Any], Result], state: _WorkerState) -> tuple[str, Any, Any]:
    """('result', result, None), or ('lost', status, message) when `execute` raised."""
    state.phase = "running"
    try:
        result = execute(job)
    except KeyboardInterrupt:
        return ("lost", "interrupted", "interrupted")
    except BaseException as e:  # execute is not meant to raise; a bug must not kill the worker
        return ("lost", "failed", f"{type(e).__name__}: {' '.join(str(e).split())}")
    finally:
        state.phase = "reporting"
    return ("result", result, None)


# --------------------------------------------------------------------------------------------
# the parent
# --------------------------------------------------------------------------------------------


@dataclass
class _Worker(Generic[J]):
    process: Any  # multiprocessing.process.BaseProcess
    conn: Connection
    job: J | None = None

    @property
    def pid(self) -> int:
        return int(self.process.pid)


@contextmanager
def _environment(values: dict[str, str]) -> Iterator[None]:
    """`values` in os.environ while a worker starts (a spawned process inherits them)."""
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


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def how_it_ended(exitcode: int | None) -> str:
    """A worker's exit code in words: 'killed by SIGKILL', 'exit code 1'."""
    if exitcode is None:
        return "still running"
    if exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exit code {exitcode}"


class Pool(Generic[J]):
    """Worker processes running `execute` on jobs (see the module docstring)."""

    def __init__(
        self,
        execute: Callable[[J], Result],
        lost: Lost,
        env: dict[str, str],
        name: Callable[[J], str] = str,
        say: Callable[[str], None] = lambda text: None,
        grace_s: float = GRACE_S,
    ):
        self.execute, self.lost, self.env, self.name, self.say = execute, lost, env, name, say
        self.grace_s = grace_s
        self.ctx = multiprocessing.get_context("spawn")
        self.workers: list[_Worker[J]] = []

    @property
    def pids(self) -> list[int]:
        return [w.pid for w in self.workers]

    def _start(self) -> _Worker[J]:
        parent_end, child_end = self.ctx.Pipe(duplex=True)
        process = self.ctx.Process(
            target=serve, args=(child_end, os.getpid(), self.execute), name="softbot-worker", daemon=True
        )
        with deferred(), _environment(self.env):  # a signal now would leave a worker unlisted
            with _sigint_ignored():  # inherited: the worker starts deaf to Ctrl-C until serve() listens
                process.start()
            child_end.close()
            worker: _Worker[J] = _Worker(process, parent_end)
            self.workers.append(worker)
        return worker

    def _assign(self, worker: _Worker[J], job: J) -> bool:
        """Send `job` to `worker` (never half a message); False when its pipe is closed."""
        with deferred():
            try:
                worker.conn.send(job)
            except OSError:
                return False
            worker.job = job
        return True

    def run(self, jobs: Sequence[J], n_workers: int, on_result: Callable[[J, Result], None]) -> None:
        """Run every job, at most `n_workers` at a time; `on_result` for each as it ends."""
        queue = deque(jobs)
        while queue or self._busy():
            for worker in self._idle():
                if not queue:
                    break
                job = queue.popleft()
                if not self._assign(worker, job):
                    queue.appendleft(job)
                    self._retire(worker)
            while queue and len(self.workers) < n_workers:
                worker = self._start()
                job = queue.popleft()
                if not self._assign(worker, job):
                    queue.appendleft(job)
                    self._retire(worker)
            self._collect(on_result, timeout=1.0)

    def _busy(self) -> list[_Worker[J]]:
        return [w for w in self.workers if w.job is not None]

    def _idle(self) -> list[_Worker[J]]:
        return [w for w in self.workers if w.job is None]

    def _collect(self, on_result: Callable[[J, Result], None], timeout: float, lost_status: str = "failed") -> None:
        """Wait up to `timeout` for results or deaths of the busy workers and hand them on."""
        busy = self._busy()
        if not busy:
            return
        ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout=timeout))
        with deferred():  # a result received is handed on, never dropped half-way
            for worker in busy:
                if worker.conn in ready or worker.process.sentinel in ready:
                    self._receive(worker, on_result, lost_status)

    def _receive(self, worker: _Worker[J], on_result: Callable[[J, Result], None], lost_status: str) -> None:
        job = worker.job
        assert job is not None
        message = None
        with suppress(EOFError, OSError):
            if worker.conn.poll():
                message = worker.conn.recv()
        if message is None:  # the worker died without a result
            worker.process.join(timeout=5.0)
            text = f"worker process {worker.pid} died while running {self.name(job)} ({how_it_ended(worker.process.exitcode)})"
            self.say(text)
            self._retire(worker)
            on_result(job, self.lost(job, text, lost_status))
            return
        worker.job = None
        kind, value, text = message
        on_result(job, value if kind == "result" else self.lost(job, text, value))

    def _retire(self, worker: _Worker[J]) -> None:
        """Forget a worker (dead, or refusing jobs): reap it, kill it first if need be."""
        _end(worker.process, 0.0)
        worker.conn.close()
        self.workers.remove(worker)

    def stop(self, signum: int, on_result: Callable[[J, Result], None]) -> None:
        """After SIGINT / SIGTERM: forward it to every worker, collect the jobs in flight for up
        to grace_s, then fail (interrupted) those that did not report and kill their workers."""
        for worker in self.workers:
            with suppress(ProcessLookupError):
                os.kill(worker.pid, signum)
        deadline = time.monotonic() + self.grace_s
        while self._busy() and time.monotonic() < deadline:
            self._collect(on_result, timeout=max(0.0, deadline - time.monotonic()), lost_status="interrupted")
        for worker in self._busy():
            job = worker.job
            self._retire(worker)
            text = f"interrupted; worker process {worker.pid} did not stop within {self.grace_s:g} s and was killed"
            on_result(job, self.lost(job, text, "interrupted"))  # type: ignore[arg-type]

    def close(self) -> None:
        """End every worker: ask, then terminate, then kill; reap them all."""
        for worker in self.workers:
            with suppress(OSError):
                worker.conn.send(None)
        for worker in self.workers:
            _end(worker.process, 5.0)
            worker.conn.close()
        self.workers.clear()
        _stop_resource_tracker()


def _stop_resource_tracker() -> None:
    """End (and reap) multiprocessing's resource tracker, the helper process that starting a
    spawned worker starts: it would otherwise outlive this process by a moment. It starts again
    with the next worker."""
    from multiprocessing import resource_tracker

    stop = getattr(resource_tracker._resource_tracker, "_stop", None)  # private; absent: it ends on its own
    if stop is not None:
        with suppress(Exception):
            stop()


def _end(process: Any, wait_s: float) -> None:
    process.join(timeout=wait_s)
    if process.is_alive():
        process.terminate()
        process.join(timeout=2.0)
    if process.is_alive():
        process.kill()
        process.join()


def run_pool(
    jobs: Sequence[J],
    execute: Callable[[J], Result],
    n_workers: int,
    env: dict[str, str],
    on_result: Callable[[J, Result], None],
    lost: Lost,
    name: Callable[[J], str] = str,
    say: Callable[[str], None] = lambda text: None,
    grace_s: float = GRACE_S,
) -> None:
    """Run `jobs` on a pool of `n_workers` owned processes (see the module docstring); SIGINT or
    SIGTERM (when the caller turned it into `Terminated`) re-raises after the stop."""
    pool: Pool[J] = Pool(execute, lost, env, name, say, grace_s)
    try:
        pool.run(jobs, max(1, n_workers), on_result)
    except KeyboardInterrupt as e:
        with shielded():
            pool.stop(signal.SIGTERM if isinstance(e, Terminated) else signal.SIGINT, on_result)
        raise
    finally:
        with shielded():
            pool.close()
