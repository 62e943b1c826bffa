"""`softbot run --jobs N` owns its worker processes: SIGINT / SIGTERM to the parent alone stops
every job (each vents and closes its log), the parent prints the summary of what ran and exits
130 / 143, and no process outlives it; a worker that dies is named and the other jobs finish."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from softbot_cli.logs.mcap import read_log
from softbot_cli.resources import data_dir

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parent.parent
# the coarse controller model reaches less far than the experiments' one: C40 is run as logged
# (--allow-unreachable), the reach check is not what these tests are about
COMMON = (
    "--plant", "reduced", "--mesh", "coarse", "--model-mesh", "coarse", "--no-progress", "--jobs", "2",
    "--allow-unreachable",
)  # fmt: skip


def _exp2(tmp_path: Path, steps_per_lap: int) -> Path:
    """Exp 2 with three trajectories of 3 lead-in steps and one lap of `steps_per_lap`."""
    cfg = yaml.safe_load((data_dir("experiments") / "exp2.yaml").read_text())
    cfg["protocol"]["lead_in_steps"] = 3
    cfg["protocol"]["laps"] = 1
    cfg["protocol"]["trajectories"] = cfg["protocol"]["trajectories"][:3]
    for t in cfg["protocol"]["trajectories"]:
        t["steps_per_lap"] = steps_per_lap
    path = tmp_path / "exp2.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _spawn(config: Path, out: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "softbot_cli", "run", "exp2", "--config", str(config), "--out", str(out), "--json"]
    # SIGINT as from a terminal: a test runner's worker may ignore it, and an ignored signal is
    # inherited (Python then installs no KeyboardInterrupt handler)
    return subprocess.Popen(
        [*cmd, *COMMON],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _descendants(pid: int) -> set[int]:
    """Every process below `pid` (Linux /proc)."""
    found: set[int] = set()
    for children in Path(f"/proc/{pid}/task").glob("*/children"):
        try:
            kids = [int(c) for c in children.read_text().split()]
        except OSError:
            continue
        for kid in kids:
            found |= {kid} | _descendants(kid)
    return found


def _alive(pid: int) -> bool:
    """Running (a zombie, dead and not yet reaped, is not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def _workers(pid: int) -> list[int]:
    """The pool's worker processes below `pid` (not multiprocessing's resource tracker)."""
    out = []
    for kid in _descendants(pid):
        try:
            cmdline = Path(f"/proc/{kid}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if "spawn_main" in cmdline and "resource_tracker" not in cmdline:
            out.append(kid)
    return sorted(out)


def _steps(log: Path) -> int:
    try:
        return len(read_log(log).messages.get("/desired", []))
    except Exception:  # not written yet, or mid-write
        return 0


def _wait(proc: subprocess.Popen, logs: list[Path], n: int, seen: set[int], timeout: float = 400.0) -> None:
    """Until every log in `logs` holds `n` steps; collects the parent's descendants in `seen`."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        assert proc.poll() is None, proc.communicate()[1]
        seen |= _descendants(proc.pid)
        if all(_steps(log) >= n for log in logs):
            seen |= _descendants(proc.pid)
            return
        time.sleep(0.5)
    raise AssertionError(f"no {n} steps in {logs} within {timeout} s")


def _finish(proc: subprocess.Popen, timeout: float) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            for pid in _descendants(proc.pid):
                os.kill(pid, signal.SIGKILL)
            proc.kill()
            proc.communicate()


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_to_the_parent_stops_every_job_and_leaves_no_process(tmp_path, signum, code):
    out = tmp_path / "run.mcap"
    proc = _spawn(_exp2(tmp_path, 400), out)
    first = [tmp_path / "run-C30.mcap", tmp_path / "run-C40.mcap"]
    seen: set[int] = set()
    try:
        _wait(proc, first, 5, seen)
    finally:
        proc.send_signal(signum)  # the parent alone, not its process group
    stdout, stderr = _finish(proc, timeout=120)
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr
    # no process outlives the parent: its workers and multiprocessing's helper were reaped
    assert len(seen) >= 2
    survivors = [pid for pid in seen if _alive(pid)]
    assert survivors == []
    # the summary of what ran: both jobs cut short (partial), the third never started
    s = json.loads(stdout)
    assert s["interrupted"] is True
    assert Path(s["calibration"]["file"]).is_absolute() and len(s["calibration"]["sha256"]) == 64
    assert s["partial"] == ["C30", "C40"] and s["not_run"] == ["R20"]
    assert {j["trajectory"]: j["status"] for j in s["jobs"]} == {
        "C30": "interrupted",
        "C40": "interrupted",
        "R20": "not started",
    }
    steps = 0
    for log_path in first:  # each job vented and closed its log
        log = read_log(log_path)
        assert not log.truncated
        events = [e["event"] for e in log.messages["/events"]]
        assert events[-2:] == ["vented", "interrupted"]
        assert log.messages["/pressure/command"][-1]["kpa"] == [0.0, 0.0, 0.0]
        steps += len(log.messages["/desired"])
    assert s["steps"] == steps and steps >= 10
    assert sorted(s["trajectories"]) == ["C30", "C40"]
    assert not (tmp_path / "run-R20.mcap").exists()


def test_a_worker_that_dies_is_named_and_the_other_jobs_finish(tmp_path):
    out = tmp_path / "run.mcap"
    proc = _spawn(_exp2(tmp_path, 30), out)
    seen: set[int] = set()
    try:
        _wait(proc, [tmp_path / "run-C30.mcap"], 3, seen)
        workers = _workers(proc.pid)
        assert len(workers) == 2
        victim = workers[0]
        os.kill(victim, signal.SIGKILL)
    except BaseException:
        proc.kill()
        raise
    stdout, stderr = _finish(proc, timeout=400)
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr
    s = json.loads(stdout)
    failed = [j for j in s["jobs"] if j["status"] == "failed"]
    assert len(failed) == 1
    assert f"worker process {victim} died" in failed[0]["error"] and "SIGKILL" in failed[0]["error"]
    assert failed[0]["trajectory"] in stderr.strip().splitlines()[-1]
    for job in s["jobs"]:
        if job["status"] == "failed":
            continue
        assert job["status"] == "ok"
        log = read_log(Path(job["log"]))
        assert not log.truncated and log.messages["/events"][-1]["event"] == "experiment_end"
    assert [pid for pid in seen | set(workers) if _alive(pid)] == []


def test_workers_of_a_killed_parent_stop_their_jobs_and_exit(tmp_path):
    """SIGKILL leaves the parent no say: its workers notice, vent, close their logs and exit."""
    out = tmp_path / "run.mcap"
    proc = _spawn(_exp2(tmp_path, 400), out)
    first = [tmp_path / "run-C30.mcap", tmp_path / "run-C40.mcap"]
    seen: set[int] = set()
    try:
        _wait(proc, first, 5, seen)
    finally:
        proc.kill()
    proc.communicate(timeout=60)
    assert len(seen) >= 2
    deadline = time.monotonic() + 120.0
    while any(_alive(pid) for pid in seen) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert [pid for pid in seen if _alive(pid)] == []
    for log_path in first:
        log = read_log(log_path)
        assert not log.truncated
        assert [e["event"] for e in log.messages["/events"]][-2:] == ["vented", "interrupted"]
