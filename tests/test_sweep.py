"""`softbot sweep` and `softbot report SWEEP_DIR`: a tiny exp1 sweep (3 runs of 4 steps, reduced
plant, coarse mesh) on the local process pool and on a local Ray instance; resume; a failing run;
bad sweep files; expansion and seeds; the worker's contract; a sweep run's controller model is
`softbot run`'s; the sweep report."""

from __future__ import annotations

import hashlib
import json
import math
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from cli_fixtures import json_error
from typer.testing import CliRunner

from softbot_cli.campaigns.sweep import RunSpec, execute_run, expand, load_sweep, log_complete, run_seed
from softbot_cli.cli.main import app
from softbot_cli.logs.mcap import read_log

pytestmark = pytest.mark.slow  # physics and end-to-end checks: `make test`, not `make test-fast`

runner = CliRunner()
KP = [0.2, 0.5, 0.8]
TINY_EXPERIMENT = {
    "experiment": "exp1",
    "protocol": {"points": [[0, 0, 50], [3, 0, 52]], "hold_steps": 2, "repetitions": 1},
}


def write_sweep(folder: Path, kp: list[Any], **extra: Any) -> Path:
    """A sweep over controller.gains.kp[0] of a 2-point exp1 with 2-step holds (4 steps a run)."""
    (folder / "tiny.yaml").write_text(yaml.safe_dump(TINY_EXPERIMENT))
    doc = {
        "name": "tiny",
        "base": {"experiment": "tiny.yaml", "plant": "reduced", "loop": "closed", "mesh": "coarse"},
        "parameters": {"controller.gains.kp[0]": kp},
        "seed": 3,
        **extra,
    }
    path = folder / "sweep.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def sweep_cli(*args: str) -> Any:
    return runner.invoke(app, ["sweep", *args, "--json", "--no-progress"])


def index(folder: Path) -> list[dict[str, Any]]:
    return yaml.safe_load((folder / "index.yaml").read_text())["runs"]


def exp1_errors(log_path: Path) -> list[float]:
    """Tip errors at the last step of each hold, recomputed from the log."""
    log = read_log(log_path)
    meas = {m["step"]: np.array([m["x"], m["y"], m["z"]]) for m in log.messages["/measured"]}
    return [
        float(np.linalg.norm(meas[d["step"]] - [d["x"], d["y"], d["z"]]))
        for d in log.messages["/desired"]
        if d["hold_last"]
    ]


def assert_same_errors(a: dict[str, dict[str, float]], b: dict[str, dict[str, float]]) -> None:
    """Summary errors per trajectory equal to the solvers' tolerance (a sweep's run has its own
    thread count, and the element kernels' work units follow it, so their sums are taken in
    another order than in a run with all cores)."""
    assert a.keys() == b.keys() and all(a[t] == pytest.approx(b[t], abs=1e-4) for t in a), (a, b)


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sweep")
    path = write_sweep(folder, KP)
    r = sweep_cli(str(path), "--workers", "2", "--out", str(folder / "out"))
    assert r.exit_code == 0, r.output
    return folder / "out", path, json.loads(r.stdout)


def test_local_backend_runs_every_run_and_indexes_it(local_sweep):
    out, sweep_file, result = local_sweep
    assert (result["runs"], result["ok"], result["ran"], result["failed"]) == (3, 3, 3, 0)
    runs = index(out)
    assert [e["id"] for e in runs] == ["run-0000", "run-0001", "run-0002"]
    for i, e in enumerate(runs):
        assert e["status"] == "ok" and e["error"] is None and e["steps"] == 4
        assert e["params"] == {"controller.gains.kp[0]": KP[i]}
        assert e["seed"] == run_seed(3, i)
        log = read_log(out / e["log"])
        assert not log.truncated
        # each run ran its own parameters and seed ...
        assert log.meta["seed"] == e["seed"]
        assert log.meta["controller"]["kp"] == [KP[i], 0.5, 0.5]
        # ... and names the sweep file it came from by absolute path and hash
        digest = hashlib.sha256(sweep_file.read_bytes()).hexdigest()
        assert log.meta["sweep_file"] == {"file": str(sweep_file.absolute()), "sha256": digest}
        assert len(log.meta["rig_file"]["sha256"]) == len(log.meta["experiment_file"]["sha256"]) == 64
        # ... and the index holds its summary errors, as recomputed from its log
        errs = exp1_errors(out / e["log"])
        assert len(errs) == 2
        assert e["errors"]["points"]["median_mm"] == pytest.approx(float(np.median(errs)), rel=1e-9)
        assert e["errors"]["points"]["max_mm"] == pytest.approx(max(errs), rel=1e-9)
    assert len({e["seed"] for e in runs}) == 3
    csv_lines = (out / "index.csv").read_text().splitlines()
    header = csv_lines[0].split(",")
    assert header[:4] == ["id", "status", "seed", "controller.gains.kp[0]"]
    rows = [dict(zip(header, line.split(","))) for line in csv_lines[1:]]
    assert [r["status"] for r in rows] == ["ok"] * 3
    assert [float(r["points.median_mm"]) for r in rows] == pytest.approx(
        [e["errors"]["points"]["median_mm"] for e in runs]
    )


def test_rerun_skips_complete_runs(local_sweep):
    out, path, _ = local_sweep
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.glob("run-*.mcap")}
    r = sweep_cli(str(path), "--workers", "2", "--out", str(out))
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    assert (res["skipped"], res["ran"], res["ok"]) == (3, 0, 3)
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("run-*.mcap")} == mtimes


def test_resume_reruns_incomplete_and_new_runs_and_records_a_failing_one(local_sweep, tmp_path):
    out0, _, _ = local_sweep
    out = tmp_path / "out"
    shutil.copytree(out0, out)
    # the sweep grows by a value the experiment validation rejects (kp < 0) and a good one
    path = write_sweep(tmp_path, KP + [-1.0, 0.3])
    # run-0001's log is cut short, as by a crash
    data = (out / "run-0001.mcap").read_bytes()
    (out / "run-0001.mcap").write_bytes(data[: len(data) // 2])
    assert not log_complete(out / "run-0001.mcap")
    mtimes = {n: (out / n).stat().st_mtime_ns for n in ("run-0000.mcap", "run-0002.mcap")}
    r = sweep_cli(str(path), "--workers", "2", "--out", str(out))
    assert r.exit_code == 1  # some run failed: a runtime failure, after the others finished
    assert "1 of 5 runs failed" in r.stderr and "run-0003" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    res = json.loads(r.stdout)
    assert (res["runs"], res["skipped"], res["ran"], res["ok"], res["failed"]) == (5, 2, 3, 4, 1)
    runs = {e["id"]: e for e in index(out)}
    assert runs["run-0003"]["status"] == "failed"
    assert "controller.gains.kp[0]" in runs["run-0003"]["error"] and "between 0 and" in runs["run-0003"]["error"]
    assert runs["run-0003"]["errors"] == {}
    assert runs["run-0001"]["status"] == "ok" and log_complete(out / "run-0001.mcap")
    assert runs["run-0004"]["status"] == "ok" and runs["run-0004"]["params"] == {"controller.gains.kp[0]": 0.3}
    assert {n: (out / n).stat().st_mtime_ns for n in mtimes} == mtimes  # complete runs were not touched
    # the rerun of run-0001 reproduces its first result (same spec, same seed)
    first = {e["id"]: e for e in index(out0)}
    assert_same_errors(runs["run-0001"]["errors"], first["run-0001"]["errors"])
    assert res["failures"] == [{"id": "run-0003", "error": runs["run-0003"]["error"]}]


def test_ray_backend_gives_the_same_index_as_local(local_sweep, tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'softbot[ray]')")
    out0, path, _ = local_sweep
    r = sweep_cli(str(path), "--backend", "ray", "--workers", "2", "--out", str(tmp_path / "ray"))
    if r.exit_code == 1 and "cannot start or reach a local Ray instance" in r.stderr:
        pytest.skip(f"Ray cannot start here: {r.stderr.strip()}")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["backend"] == "ray"
    local, ray = index(out0), index(tmp_path / "ray")
    assert [(e["id"], e["params"], e["seed"], e["hash"], e["status"], e["steps"]) for e in ray] == [
        (e["id"], e["params"], e["seed"], e["hash"], e["status"], e["steps"]) for e in local
    ]
    for a, b in zip(ray, local):
        assert_same_errors(a["errors"], b["errors"])
        assert log_complete(tmp_path / "ray" / a["log"])  # shipped back by the driver


BAD = [
    ({"parameter": {}}, "unknown key 'parameter'"),
    ({"parameters": {"controller.gains.kq": [[1, 1, 1]]}}, "'controller.gains.kq'"),
    ({"parameters": {"plant.tilt": [1.0]}}, "'plant.tilt'"),
    ({"parameters": {"gains.kp": [[1, 1, 1]]}}, "'gains.kp'"),
    ({"parameters": {"controller.gains.kp[3]": [1.0]}}, "'controller.gains.kp[3]'"),
    ({"parameters": {"controller.gains.kp[0]": 0.5}}, "'controller.gains.kp[0]'"),
    ({"parameters": {"controller.gains.kp[0]": []}}, "'controller.gains.kp[0]'"),
    ({"parameters": {"plant.tilt_deg": {"low": 0.0, "high": 2.0}}}, "samples"),
    ({"parameters": {"plant.tilt_deg": {"low": 2.0, "high": 1.0}}, "samples": 2}, "'plant.tilt_deg'"),
    ({"parameters": {"plant.tilt_deg": {"low": 0.0, "hi": 1.0}}, "samples": 2}, "'plant.tilt_deg'"),
    ({"parameters": {"controller.gains.kp": {"low": 0.1, "high": 1.0}}, "samples": 2}, "controller.gains.kp[0]"),
    ({"parameters": {"controller.gains.kp[0]": [0.5], "controller.gains.kp": [[1, 1, 1]]}}, "overlaps"),
    ({"parameters": {"base.plant": ["reduced", "hardware"]}}, "base.plant"),
    ({"parameters": {"base.seed": [1, 2]}}, "'base.seed'"),
    ({"base": {"experiment": "exp2", "plant": "reduced", "trajectory": "C99"}}, "base.trajectory"),
    ({"base": {"experiment": "missing.yaml", "plant": "reduced"}}, "base.experiment"),
    ({"base": {"plant": "reduced"}}, "base.experiment"),
    ({"base": {"experiment": "exp1", "plant": "hardware"}}, "base.plant"),
    ({"base": {"experiment": "exp1", "plantt": "reduced"}}, "base.plantt"),
    ({"base": {"experiment": "exp1", "plant": "reduced", "controller_model": "fast"}}, "base.controller_model"),
    ({"parameters": {"base.controller_model": ["hyper", "full"]}}, "base.controller_model"),
    ({"samples": 2}, "samples"),
    ({"repeats": 0}, "repeats"),
]


@pytest.mark.parametrize("change, key", BAD, ids=[k for _, k in BAD])
def test_bad_sweep_files_exit_2_naming_the_key(tmp_path, change, key):
    path = write_sweep(tmp_path, KP)
    doc = yaml.safe_load(path.read_text())
    doc.update(change)
    path.write_text(yaml.safe_dump(doc))
    r = sweep_cli(str(path), "--out", str(tmp_path / "out"))
    assert r.exit_code == 2, r.output
    assert key in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.output
    assert key in json_error(r.stdout, 2)["error"] and not (tmp_path / "out").exists()


def test_bad_command_lines_exit_2(tmp_path):
    path = write_sweep(tmp_path, KP)
    for args, msg in (
        (["--workers", "0"], "--workers"),
        (["--address", "auto"], "--backend ray"),
        (["--threads", "0"], "--threads"),
    ):
        r = sweep_cli(str(path), "--out", str(tmp_path / "out"), *args)
        assert r.exit_code == 2 and msg in r.stderr, (args, r.output)
    r = sweep_cli(str(tmp_path / "nope.yaml"))
    assert r.exit_code == 2 and "nope.yaml" in r.stderr


def test_expansion_grid_random_repeats_and_seeds(tmp_path):
    path = write_sweep(tmp_path, KP)
    doc = yaml.safe_load(path.read_text())
    doc.update(
        {
            "parameters": {
                "controller.gains.kp[0]": [0.1, 0.2],
                "plant.tracker_noise_mm": {"low": 0.01, "high": 1.0, "log": True},
                "protocol.hold_steps": {"low": 1, "high": 5},
                "base.mesh": ["coarse"],
            },
            "samples": 3,
            "repeats": 2,
        }
    )
    path.write_text(yaml.safe_dump(doc))
    specs = expand(load_sweep(path, tmp_path / "out"))
    assert len(specs) == 2 * 3 * 2
    assert [s.id for s in specs] == [f"run-{i:04d}" for i in range(12)]
    assert [s.params["controller.gains.kp[0]"] for s in specs] == [0.1] * 6 + [0.2] * 6
    for s in specs:
        noise, hold = s.params["plant.tracker_noise_mm"], s.params["protocol.hold_steps"]
        assert 0.01 <= noise <= 1.0 and s.plant["tracker_noise_mm"] == noise
        assert isinstance(hold, int) and 1 <= hold <= 5 and s.experiment["protocol"]["hold_steps"] == hold
        assert s.experiment["controller"]["gains"]["kp"] == [s.params["controller.gains.kp[0]"], 0.5, 0.5]
        assert s.mesh == "coarse" and s.plant["mesh"] == "coarse" and s.plant_kind == "reduced"
    # repeats share the parameters, not the seed; draws differ between points
    for a, b in zip(specs[::2], specs[1::2]):
        assert a.params == b.params and a.seed != b.seed and a.hash != b.hash
    assert len({s.params["plant.tracker_noise_mm"] for s in specs}) == 6
    assert len({s.seed for s in specs}) == 12
    # deterministic: the same file expands to the same runs; another base seed to others
    again = expand(load_sweep(path, tmp_path / "out"))
    assert [(s.params, s.seed, s.hash) for s in again] == [(s.params, s.seed, s.hash) for s in specs]
    doc["seed"] = 4
    path.write_text(yaml.safe_dump(doc))
    other = expand(load_sweep(path, tmp_path / "out"))
    assert other[0].params["plant.tracker_noise_mm"] != specs[0].params["plant.tracker_noise_mm"]
    assert other[0].seed != specs[0].seed


def _spec(tmp_path: Path) -> RunSpec:
    return expand(load_sweep(write_sweep(tmp_path, [0.5]), tmp_path / "out"))[0]


def test_worker_never_raises(tmp_path, monkeypatch):
    import softbot_cli.experiment.runner as runner_mod

    spec = _spec(tmp_path)
    bad = spec.experiment | {"protocol": {**spec.experiment["protocol"], "hold_steps": 0}}
    r = execute_run(replace(spec, experiment=bad))
    assert r["status"] == "failed" and "protocol.hold_steps" in r["error"] and r["errors"] == {}

    def boom(*a: Any, **k: Any) -> Any:
        raise np.linalg.LinAlgError("singular\nmatrix")

    monkeypatch.setattr(runner_mod, "run_experiment", boom)
    r = execute_run(spec)
    assert r["status"] == "failed" and r["error"] == "LinAlgError: singular matrix"

    def stop(*a: Any, **k: Any) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(runner_mod, "run_experiment", stop)
    r = execute_run(spec)
    assert r["status"] == "interrupted" and math.isfinite(r["seconds"])


@pytest.mark.parametrize("kind", [None, "plain"])
def test_a_sweep_run_and_softbot_run_log_the_same_controller_model(tmp_path, kind):
    """One resolver of the controller's model (calibration/setup.py): a sweep run and `softbot run`
    with the same settings (reduced plant, coarse mesh, the tiny exp1) record the same model kind,
    kinematics, E and mesh in /meta — `softbot run`'s default, the hyper-reduced model, unless the
    sweep file's base.controller_model names another, as --controller-model does for the run."""
    path = write_sweep(tmp_path, [0.5])
    if kind is not None:
        doc = yaml.safe_load(path.read_text())
        doc["base"]["controller_model"] = kind
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
    spec = expand(load_sweep(path, tmp_path / "out"))[0]
    assert execute_run(spec)["status"] == "ok"
    swept = read_log(spec.log).meta["model"]
    out = tmp_path / "run.mcap"
    args = ["run", "exp1", "--config", str(tmp_path / "tiny.yaml"), "--plant", "reduced", "--closed-loop"]
    args += ["--mesh", "coarse", "--model-mesh", "coarse", "--seed", str(spec.seed), "--out", str(out)]
    args += [] if kind is None else ["--controller-model", kind]
    r = runner.invoke(app, [*args, "--jobs", "1", "--no-progress", "--json"])
    assert r.exit_code == 0, r.output
    ran = read_log(out).meta["model"]
    assert swept["controller_model"] == ran["controller_model"] == (kind or "hyper")
    for key in ("kind", "kinematics", "young_kpa", "young_source", "mesh", "material"):
        assert swept[key] == ran[key], key
    assert ("reduction" in swept) == ("reduction" in ran) == (kind is None)  # a hyper-reduced model's fit


def _fake_index(folder: Path) -> Path:
    """A finished 2 × 2 gain sweep with one failed run (no runs needed to test the report)."""
    folder.mkdir(parents=True, exist_ok=True)
    kp, ki = [[0.25] * 3, [0.5] * 3], [[1.0] * 3, [2.0] * 3]
    med = {(0, 0): 2.0, (0, 1): 1.5, (1, 0): 1.2, (1, 1): None}
    runs = []
    for i, ((a, b), m) in enumerate(med.items()):
        ok = m is not None
        runs.append(
            {
                "id": f"run-{i:04d}",
                "status": "ok" if ok else "failed",
                "seed": i,
                "params": {"controller.gains.kp": kp[a], "controller.gains.ki": ki[b]},
                "hash": "x",
                "error": None if ok else "QP failed",
                "errors": {"C40": {"median_mm": m, "max_mm": 3.0, "n": 100}} if ok else {},
                "steps": 120,
                "seconds": 1.0,
                "log": f"run-{i:04d}.mcap",
            }
        )
    doc = {
        "sweep": {
            "name": "fake",
            "file": "fake.yaml",
            "base": {"experiment": "exp2", "plant": "reduced"},
            "parameters": {
                "controller.gains.kp": {"kind": "grid", "values": kp},
                "controller.gains.ki": {"kind": "grid", "values": ki},
            },
        },
        "runs": runs,
    }
    (folder / "index.yaml").write_text(yaml.safe_dump(doc))
    return folder


def test_report_of_a_sweep_writes_table_and_plots(local_sweep, tmp_path):
    out, _, _ = local_sweep
    r = runner.invoke(app, ["report", str(out), "--out", str(tmp_path / "rep"), "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    rows = res["tables"]["sweep"]
    assert [row["params"]["controller.gains.kp[0]"] for row in rows] == KP
    runs = index(out)
    assert [row["median_mm"]["points"] for row in rows] == [e["errors"]["points"]["median_mm"] for e in runs]
    md = (tmp_path / "rep" / "report.md").read_text()
    for e in runs:
        assert f"| {e['id']} | ok | {e['params']['controller.gains.kp[0]']:.4g} |" in md
        assert f"{e['errors']['points']['median_mm']:.2f}" in md
    pngs = [Path(p) for p in res["figures"] if p.endswith(".png")]
    assert [p.name for p in pngs] == ["error-vs-controller.gains.kp_0_.png"]
    assert pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert res["warnings"] == []
    # default folder: SWEEP_DIR/report/
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    r = runner.invoke(app, ["report", str(copy), "--no-figures"])
    assert r.exit_code == 0 and (copy / "report" / "report.md").is_file()


def test_report_of_a_two_parameter_grid(tmp_path):
    folder = _fake_index(tmp_path / "fake")
    r = runner.invoke(app, ["report", str(folder), "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)
    names = sorted(Path(p).name for p in res["figures"] if p.endswith(".png"))
    assert names == ["error-grid.png", "error-vs-controller.gains.ki.png", "error-vs-controller.gains.kp.png"]
    assert res["tables"]["best"] == [
        {
            "trajectory": "C40",
            "id": "run-0002",
            "median_mm": 1.2,
            "params": {"controller.gains.kp": [0.5] * 3, "controller.gains.ki": [1.0] * 3},
        }
    ]
    assert res["failed"] == 1 and any("run-0003 failed: QP failed" in w for w in res["warnings"])
    assert any("without a complete log" in w for w in res["warnings"])  # the fake index has no logs
    assert "| run-0003 | failed |" in (folder / "report" / "report.md").read_text()


def test_report_of_a_folder_that_is_not_a_sweep(tmp_path):
    r = runner.invoke(app, ["report", str(tmp_path)])
    assert r.exit_code == 2 and "index.yaml" in r.stderr
    (tmp_path / "index.yaml").write_text("runs: 3\n")
    r = runner.invoke(app, ["report", str(tmp_path), "--json"])
    assert r.exit_code == 2 and "not a sweep index" in r.stderr


def test_ray_is_imported_only_by_the_ray_backend():
    import subprocess
    import sys

    code = "import sys, softbot_cli.campaigns.sweep, softbot_cli.reporting.sweeps, softbot_cli.cli.main; print('ray' in sys.modules)"
    assert (
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
        == "False"
    )


def test_the_ray_backend_ships_the_whole_package():
    """With --address the cluster gets the softbot_cli package folder (runtime_env py_modules), the
    parent of campaigns/, not one of its subpackages."""
    import softbot_cli
    from softbot_cli.campaigns.sweep_backends import package_dir

    folder = package_dir()
    assert folder == Path(softbot_cli.__file__).resolve().parent
    assert (folder / "__init__.py").is_file() and (folder / "campaigns" / "sweep_worker.py").is_file()


def test_one_sweep_at_a_time_per_folder(tmp_path):
    import fcntl

    path = write_sweep(tmp_path, KP)
    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".lock", "a+") as f:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running sweep holds it
        r = sweep_cli(str(path), "--out", str(out))
    assert r.exit_code == 2 and "another sweep is running" in r.stderr
    assert not (out / "index.yaml").exists()
