"""`softbot run --jobs N`: independent trajectories as parallel jobs on the sweeps' process pool,
one log per trajectory, one summary; a failed job is named and the others' logs stay intact."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from softbot_cli.logs.mcap import read_log
from softbot_cli.resources import data_dir

pytestmark = pytest.mark.slow

# the laps of 6 steps are far faster than the rate limit allows: the reachability check would refuse them
COMMON = ("--plant", "reduced", "--mesh", "coarse", "--model-mesh", "coarse", "--no-progress", "--allow-unreachable")


@pytest.fixture
def tiny_exp2(tmp_path: Path) -> Path:
    """Exp 2 with three short trajectories (3 lead-in steps + one lap of 6)."""
    cfg = yaml.safe_load((data_dir("experiments") / "exp2.yaml").read_text())
    cfg["protocol"]["lead_in_steps"] = 3
    cfg["protocol"]["laps"] = 1
    cfg["protocol"]["trajectories"] = cfg["protocol"]["trajectories"][:3]
    for t in cfg["protocol"]["trajectories"]:
        t["steps_per_lap"] = 6
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_trajectories_run_as_jobs_with_one_log_each_on_the_pool_and_on_ray(run_main, tmp_path, tiny_exp2):
    """The local pool's jobs, a job run on its own, and the same jobs sent to Ray (a local cluster)."""
    out = tmp_path / "run.mcap"
    code, stdout, _ = run_main(
        "run", "exp2", "--config", str(tiny_exp2), "--out", str(out), "--jobs", "2", "--json", *COMMON
    )
    assert code == 0
    s = json.loads(stdout)
    names = ["C30", "C40", "R20"]
    assert sorted(s["trajectories"]) == names and s["steps"] == 3 * 9
    assert [j["status"] for j in s["jobs"]] == ["ok"] * 3
    for name in names:
        path = tmp_path / f"run-{name}.mcap"
        assert s["logs"][name] == str(path)
        log = read_log(path)
        assert not log.truncated and log.meta["trajectory"] == name
        assert log.messages["/events"][-1]["event"] == "experiment_end"
    assert not out.exists()
    # a job is `softbot run … --trajectory T` (same seed, same plant and controller), run the way a
    # job runs, in a process of its own. Equal to the solvers' tolerance, not to the bit: a job
    # runs with one thread (cores // jobs) and the element kernels' work units follow the thread
    # count, so their sums are taken in another order
    one_log = tmp_path / "one.mcap"
    args = ["run", "exp2", "--config", str(tiny_exp2), "--trajectory", "C40", "--out", str(one_log), "--json", *COMMON]
    done = subprocess.run([sys.executable, "-m", "softbot_cli", *args], capture_output=True, text=True, check=True)
    one = json.loads(done.stdout)["trajectories"]["C40"]
    assert one["median_mm"] == pytest.approx(s["trajectories"]["C40"]["median_mm"], abs=1e-4)
    # Ray: the same jobs, the same numbers (same specs, same threads), the logs shipped back
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'softbot[ray]')")
    ray_out = tmp_path / "ray.mcap"
    code, stdout, stderr = run_main(
        "run", "exp2", "--config", str(tiny_exp2), "--out", str(ray_out), "--jobs", "2", "--json", "--backend", "ray",
        *COMMON,
    )  # fmt: skip
    assert code == 0, stderr
    ray = json.loads(stdout)
    assert [j["status"] for j in ray["jobs"]] == ["ok"] * 3
    for name, t in s["trajectories"].items():
        assert ray["trajectories"][name] == t
        log = read_log(tmp_path / f"ray-{name}.mcap")  # shipped back to its path by the driver
        assert not log.truncated and log.messages["/events"][-1]["event"] == "experiment_end"


def test_a_failed_job_is_named_and_the_other_logs_are_intact(run_main, tmp_path, tiny_exp2):
    (tmp_path / "run-C40.mcap").mkdir()  # the C40 job cannot write its log
    code, stdout, stderr = run_main(
        "run", "exp2", "--config", str(tiny_exp2), "--out", str(tmp_path / "run.mcap"), "--force", *COMMON
    )
    assert code == 1
    assert "C40" in stderr.strip().splitlines()[-1] and "Traceback" not in stderr
    assert "C40: failed" in stdout and "C30: ok" in stdout and "R20: ok" in stdout
    for name in ("C30", "R20"):
        log = read_log(tmp_path / f"run-{name}.mcap")
        assert not log.truncated and log.messages["/events"][-1]["event"] == "experiment_end"


def test_existing_job_logs_are_refused_without_force(run_main, tmp_path, tiny_exp2):
    taken = tmp_path / "run-R20.mcap"
    taken.write_bytes(b"keep")
    code, _, stderr = run_main("run", "exp2", "--config", str(tiny_exp2), "--out", str(tmp_path / "run.mcap"), *COMMON)
    assert code == 2 and "run-R20.mcap" in stderr and len(stderr.strip().splitlines()) == 1
    assert taken.read_bytes() == b"keep"
    code, _, stderr = run_main("run", "exp2", "--config", str(tiny_exp2), "--jobs", "0", *COMMON)
    assert code == 2 and "--jobs" in stderr


def test_ray_backend_options_are_checked_before_the_run(run_main, tiny_exp2):
    base = ("run", "exp2", "--config", str(tiny_exp2), *COMMON)
    code, _, stderr = run_main(*base, "--address", "auto")
    assert code == 2 and "--address needs --backend ray" in stderr
    code, _, stderr = run_main(*base, "--backend", "ray", "--trajectory", "C40")
    assert code == 2 and "nothing to send to Ray" in stderr and "Traceback" not in stderr
    code, _, stderr = run_main(*base, "--backend", "ray", "--jobs", "1")
    assert code == 2 and "nothing to send to Ray" in stderr
