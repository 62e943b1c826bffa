"""Every command checks its outputs and values before any work, and refuses bad input with one
line and exit 2: output paths of identify, export-vtk, report and calibrate; seeds; calibration
files cut short or naming an unknown mesh; targets beyond the robot's reach; a pressure rate
below the regulator's resolution; the same log given twice; a missing rig file; a sweep value
that every run would reject (at --dry-run)."""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import pytest
import yaml

from softbot_cli.calibration.store import read_calibration
from softbot_cli.errors import UserError
from softbot_cli.experiment.protocol import experiment_from_dict
from softbot_cli.experiment.synthetic import write_synthetic_log
from softbot_cli.logs.mcap import read_log
from softbot_cli.resources import data_dir

FAST = ("--plant", "reduced", "--mesh", "coarse", "--model-mesh", "coarse", "--no-progress")


def _one_line_error(code: int, err: str, *needles: str) -> str:
    """Exit 2 and exactly one line on stderr, holding every needle."""
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# --- outputs checked before any work ----------------------------------------------------------


@pytest.mark.parametrize("extra", [(), ("--from-log", "missing.mcap")])
def test_identify_checks_its_outputs_and_seed_before_running_or_fitting(run_main, tmp_path, monkeypatch, extra):
    monkeypatch.chdir(tmp_path)
    existing = tmp_path / "mine.yaml"
    existing.write_text("young_kpa: 1.0\n")
    (tmp_path / "folder.yaml").mkdir()
    cases = [
        (("--out", "/proc/x.yaml"), ("--out", "/proc")),
        (("--out", str(existing)), ("--out", "exists (use --force")),
        (("--out", str(existing / "x.yaml"), "--force"), ("--out", "is a file, not a folder")),
        (("--out", str(tmp_path / "folder.yaml"), "--force"), ("--out", "is a directory")),
        (("--out", str(tmp_path / "cal.txt")), ("--out", ".yaml")),
        (("--out", str(tmp_path / "a" / "b.yaml")), ("--out", "does not exist (create it first)")),
        (("--seed", "-1"), ("--seed", ">= 0")),
    ]
    before = _tree(tmp_path)
    for args, needles in cases:
        t0 = time.monotonic()
        code, _, err = run_main("identify", *FAST[:2], *extra, *args)
        _one_line_error(code, err, *needles)
        assert time.monotonic() - t0 < 10.0  # refused at once, not after a run and a fit
    assert _tree(tmp_path) == before and not (tmp_path / "a").exists() and not (tmp_path / "logs").exists()


def test_export_vtk_checks_its_output_folder_before_reading_the_log(run_main, tmp_path):
    log = write_synthetic_log(tmp_path / "run.mcap")
    existing = tmp_path / "file"
    existing.write_text("keep")
    code, _, err = run_main("export-vtk", str(log), "--out", str(existing))
    _one_line_error(code, err, "--out", "not a folder")
    code, _, err = run_main("export-vtk", str(log), "--out", "/proc/vtk")
    _one_line_error(code, err, "--out", "/proc")
    code, _, err = run_main("export-vtk", str(tmp_path / "nope.mcap"), "--out", "/proc/vtk")
    _one_line_error(code, err, "--out")  # the output first: no log is read for a path that cannot be written
    assert existing.read_text() == "keep"


def test_report_refuses_to_replace_a_report_without_force(run_main, tmp_path):
    log = write_synthetic_log(tmp_path / "run.mcap")
    out = tmp_path / "mine"
    out.mkdir()
    (out / "report.md").write_text("my notes\n")
    code, _, err = run_main("report", str(log), "--out", str(out), "--no-figures")
    _one_line_error(code, err, "--out", "report.md", "--force")
    assert (out / "report.md").read_text() == "my notes\n" and not (out / "report.html").exists()
    code, stdout, err = run_main("report", str(log), "--out", str(out), "--no-figures", "--force", "--json")
    assert code == 0, err
    assert json.loads(stdout)["report_md"] == str(out / "report.md")
    assert (out / "report.md").read_text() != "my notes\n"


def test_report_refuses_the_same_log_twice(run_main, tmp_path, monkeypatch):
    log = write_synthetic_log(tmp_path / "run.mcap")
    code, _, err = run_main("report", str(log), str(log), "--out", str(tmp_path / "r"), "--no-figures")
    _one_line_error(code, err, "run.mcap", "given twice")
    monkeypatch.chdir(tmp_path)  # the same file under another name
    code, _, err = run_main("report", str(log), "./run.mcap", "--out", str(tmp_path / "r"), "--no-figures")
    _one_line_error(code, err, "given twice", f"(as {log})", "--allow-duplicates")
    assert not (tmp_path / "r").exists()


def test_report_allow_duplicates_counts_the_same_log_once_per_mention(run_main, tmp_path):
    log = write_synthetic_log(tmp_path / "run.mcap")
    code, once, err = run_main("report", str(log), "--out", str(tmp_path / "a"), "--no-figures", "--json")
    assert code == 0, err
    args = ("report", str(log), str(log), "--out", str(tmp_path / "b"), "--no-figures", "--json")
    code, twice, err = run_main(*args, "--allow-duplicates")
    assert code == 0, err
    one, two = json.loads(once), json.loads(twice)
    assert len(two["logs"]) == 2
    tip = [next(r for r in d["tables"]["tracking"] if r["quantity"] == "tip") for d in (one, two)]
    assert tip[1]["n"] == 2 * tip[0]["n"] > 0
    assert tip[1]["median"] == tip[0]["median"]  # the same samples twice: the same quantiles


def test_calibrate_refuses_an_output_that_is_not_a_yaml_file(run_main, tmp_path):
    code, _, err = run_main("calibrate", "--mesh", "coarse", "--out", str(tmp_path / "cal.txt"))
    _one_line_error(code, err, "--out", ".yaml", "cal.txt")
    code, _, err = run_main("calibrate", "--mesh", "coarse", "--out", str(tmp_path / "a" / "cal.yaml"))
    _one_line_error(code, err, "--out", "does not exist (create it first)")
    assert list(tmp_path.iterdir()) == []


def test_run_refuses_an_output_in_a_missing_folder(run_main, tmp_path):
    code, _, err = run_main("run", "exp2", *FAST, "--out", str(tmp_path / "a" / "b" / "c.mcap"))
    _one_line_error(code, err, "--out", "does not exist (create it first)")
    code, _, err = run_main("run", "exp2", *FAST, "--port", "70000", "--live")
    _one_line_error(code, err, "--port")
    assert list(tmp_path.iterdir()) == []


# --- bad input refused ------------------------------------------------------------------------


def _shipped_calibration() -> str:
    return (data_dir("calibration") / "reduced-1module.yaml").read_text()


def test_a_calibration_file_cut_short_is_refused_naming_the_missing_keys(run_main, tmp_path):
    text = _shipped_calibration()
    half = tmp_path / "half.yaml"
    half.write_text(text[: text.index("\nsettings:")])  # cut before its settings, as a half-copied file
    with pytest.raises(UserError, match=r"half\.yaml: missing settings"):
        read_calibration(half)
    code, _, err = run_main("run", "exp2", *FAST, "--calibration", str(half))
    _one_line_error(code, err, str(half), "missing settings")


def test_a_calibration_naming_an_unknown_mesh_names_the_file_and_the_key(run_main, tmp_path):
    doc = yaml.safe_load(_shipped_calibration())
    doc["settings"]["mesh"] = "bogus"
    bad = tmp_path / "bogus.yaml"
    bad.write_text(yaml.safe_dump(doc))
    code, _, err = run_main("run", "exp2", *FAST, "--calibration", str(bad))
    _one_line_error(code, err, str(bad), "settings.mesh", "bogus")
    doc["settings"]["mesh"] = "medium:dz=1.5"  # a preset spec is a mesh name too
    bad.write_text(yaml.safe_dump(doc))
    assert read_calibration(bad).mesh == "medium:dz=1.5"


def _exp2(**changes) -> dict:
    cfg = yaml.safe_load((data_dir("experiments") / "exp2.yaml").read_text())
    for path, value in changes.items():
        node = cfg
        keys = path.split("__")
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        node[int(keys[-1]) if isinstance(node, list) else keys[-1]] = value
    return cfg


@pytest.mark.parametrize(
    ("changes", "key", "text"),
    [
        ({"protocol__trajectories__0__z": 1e6}, "protocol.trajectories[0].z", "reach envelope of 100 mm"),
        ({"protocol__trajectories__1__size": 900.0}, "protocol.trajectories[1].size", "reach envelope"),
        ({"protocol__home": [0.0, 0.0, -500.0]}, "protocol.home", "reach envelope"),
        ({"controller__qp__dp_max_kpa": 1e-300}, "controller.qp.dp_max_kpa", "resolution"),
    ],
)
def test_out_of_range_values_are_refused_with_the_limit(run_main, tmp_path, changes, key, text):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(_exp2(**changes)))
    code, _, err = run_main("run", "exp2", *FAST, "--config", str(bad))
    _one_line_error(code, err, str(bad), key, text)


def test_the_reach_envelope_keeps_every_shipped_target_and_scales_with_the_modules():
    for name in ("exp1", "exp2", "exp3"):
        experiment_from_dict(yaml.safe_load((data_dir("experiments") / f"{name}.yaml").read_text()), name)
    exp3 = yaml.safe_load((data_dir("experiments") / "exp3.yaml").read_text())
    exp3["protocol"]["trajectories"][0]["z"] = 150.0  # beyond one module's 100 mm, within two modules' 210 mm
    experiment_from_dict(exp3, "exp3")
    exp3["protocol"]["trajectories"][0]["z"] = 206.0  # C80: its circle, 40 mm off the axis, reaches 209.8 mm
    experiment_from_dict(exp3, "exp3")
    exp3["protocol"]["trajectories"][0]["z"] = 207.0
    with pytest.raises(UserError, match=r"trajectories\[0\]\.size: 210.8 mm from the base, beyond .* 210 mm"):
        experiment_from_dict(exp3, "exp3")
    exp1 = {"experiment": "exp1", "protocol": {"points": [[0, 0, 50], [0, 0, 101]]}}
    with pytest.raises(UserError, match=r"protocol\.points\[1\]: 101 mm"):
        experiment_from_dict(exp1, "exp1")


def test_a_missing_rig_file_is_named_without_listing_other_files(run_main):
    for plant in ("reduced", "hardware"):
        code, _, err = run_main("run", "exp2", "--plant", plant, "--mesh", "coarse", "--rig", "/nope.yaml")
        line = _one_line_error(code, err, "/nope.yaml: no such file")
        assert "exp1" not in line
    code, _, err = run_main("run", "exp2", "--plant", "reduced", "--mesh", "coarse", "--rig", "nope")
    line = _one_line_error(code, err, "nope", "rig-virtual")  # a bare name: the shipped rig files listed
    assert "exp1" not in line and "sweep-gains" not in line


def test_sweep_dry_run_validates_every_expanded_run(run_main, tmp_path):
    (tmp_path / "tiny.yaml").write_text(
        yaml.safe_dump({"experiment": "exp1", "protocol": {"points": [[0, 0, 50]], "hold_steps": 2, "repetitions": 1}})
    )
    doc = {
        "name": "bad",
        "base": {"experiment": "tiny.yaml", "plant": "reduced", "mesh": "coarse"},
        "parameters": {"controller.gains.kp": [[0.5, 0.5, 0.5], ["abc"]]},
    }
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(yaml.safe_dump(doc))
    code, _, err = run_main("sweep", str(sweep), "--dry-run", "--out", str(tmp_path / "out"))
    _one_line_error(code, err, "run-0001", "controller.gains.kp", "abc")
    doc["parameters"] = {"controller.gains.kp[0]": [0.2, 0.5]}
    sweep.write_text(yaml.safe_dump(doc))
    code, stdout, err = run_main("sweep", str(sweep), "--dry-run", "--out", str(tmp_path / "out"), "--json")
    assert code == 0, err
    assert json.loads(stdout)["runs"] == 2


# --- provenance -------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_run_names_the_calibration_it_uses_by_absolute_path_and_hash(run_main, tmp_path, monkeypatch):
    """A calibration in ./calibration/ changes the physics: the run says so on stderr, in its
    summary and in its log's /meta."""
    monkeypatch.chdir(tmp_path)
    doc = yaml.safe_load(_shipped_calibration())
    doc["young_kpa"] = 40.0
    local = tmp_path / "calibration" / "reduced-1module.yaml"
    local.parent.mkdir()
    local.write_text(yaml.safe_dump(doc))
    digest = hashlib.sha256(local.read_bytes()).hexdigest()
    (tmp_path / "tiny.yaml").write_text(
        yaml.safe_dump({"experiment": "exp1", "protocol": {"points": [[0, 0, 50]], "hold_steps": 3, "repetitions": 1}})
    )
    code, stdout, err = run_main(
        "run", "exp1", "--config", "tiny.yaml", "--out", "run.mcap", "--controller-model", "plain", "--json", *FAST
    )
    assert code == 0, err
    lines = [line for line in err.splitlines() if "calibration:" in line]
    assert lines == [f"softbot: calibration: {local} (E = 40 kPa; found in ./calibration/, ahead of the shipped one)"]
    summary = json.loads(stdout)["calibration"]
    assert summary == {"file": str(local), "sha256": digest, "found": "./calibration/", "young_kpa": 40.0}
    meta = read_log(tmp_path / "run.mcap").meta["calibration"]
    assert (meta["file"], meta["sha256"], meta["found"], meta["young_kpa"]) == (
        str(local),
        digest,
        "./calibration/",
        40.0,
    )


def test_the_run_summary_table_keeps_its_columns_apart_and_marks_partial_trajectories():
    from softbot_cli.cli.run import _human

    big = {"median_mm": 123456.78, "p25_mm": 99999.5, "p75_mm": 234567.0, "max_mm": 1e6, "n": 1234567}
    small = {"median_mm": 0.63, "p25_mm": 0.44, "p75_mm": 1.27, "max_mm": 6.66, "n": 69}
    summary = {
        "experiment": "exp2",
        "loop": "closed",
        "controller": "ilc",
        "plant": "reduced",
        "steps": 99,
        "seconds": 1.0,
        "interrupted": True,
        "trajectories": {"C30": small, "C40": big},
        "unreachable_steps": 0,
        "partial": ["C40"],
        "not_run": ["R20"],
        "log": None,
    }
    lines = _human(summary).splitlines()
    c30 = next(line for line in lines if line.startswith("C30 "))
    assert c30.split() == ["C30", "0.63", "0.44", "1.27", "6.66", "69", "0.70"]
    c40 = next(line for line in lines if line.startswith("C40*"))
    assert c40.split() == ["C40*", "123456.78", "99999.50", "234567.00", "1000000.00", "1234567", "0.80"]
    assert any(line.startswith("* partial: cut short") for line in lines)
    assert "not run (interrupted before they started): R20" in lines


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.slow
def test_a_run_records_its_experiment_and_rig_files_by_absolute_path_and_hash(run_main, tmp_path, monkeypatch):
    """The experiment file and the rig file change the run: /meta names both by absolute path and
    the SHA-256 of their bytes."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.yaml").write_text(
        yaml.safe_dump({"experiment": "exp1", "protocol": {"points": [[0, 0, 50]], "hold_steps": 3, "repetitions": 1}})
    )
    rig = tmp_path / "my-rig.yaml"
    rig.write_text((data_dir("experiments") / "rig-virtual.yaml").read_text() + "\n# a user's copy\n")
    code, _, err = run_main(
        "run",
        "exp1",
        "--config",
        "tiny.yaml",
        "--rig",
        "my-rig.yaml",
        "--out",
        "run.mcap",
        "--controller-model",
        "plain",
        *FAST,
    )
    assert code == 0, err
    meta = read_log(tmp_path / "run.mcap").meta
    assert meta["experiment_file"] == {"file": str(tmp_path / "tiny.yaml"), "sha256": _digest(tmp_path / "tiny.yaml")}
    assert meta["rig_file"] == {"file": str(rig), "sha256": _digest(rig)}
    assert _digest(rig) != _digest(data_dir("experiments") / "rig-virtual.yaml")


def test_parallel_jobs_and_sweep_runs_carry_their_input_files(tmp_path):
    """Every job of `run --jobs` and every run of a sweep records the same files as a run in one
    process: the shipped experiment and rig when none is given, the sweep file as well."""
    from softbot_cli.campaigns.parallel import input_files, job_specs
    from softbot_cli.campaigns.sweep_file import sweep_from_dict
    from softbot_cli.campaigns.sweep_runs import expand
    from softbot_cli.experiment.protocol import load_experiment
    from softbot_cli.experiment.runner import RunOptions
    from softbot_cli.plants import virtual_rig_config

    shipped_exp = data_dir("experiments") / "exp2.yaml"
    shipped_rig = data_dir("experiments") / "rig-virtual.yaml"
    exp = load_experiment("exp2", "exp2")
    files = input_files(exp, "reduced", None)
    assert files == {
        "experiment": {"file": str(shipped_exp), "sha256": _digest(shipped_exp)},
        "rig": {"file": str(shipped_rig), "sha256": _digest(shipped_rig)},
    }
    assert input_files(exp, "hardware", "rig-emulated")["rig"]["file"] == str(
        data_dir("experiments") / "rig-emulated.yaml"
    )
    opts = RunOptions(out=tmp_path / "run.mcap", inputs=files)
    specs = job_specs(exp, "reduced", virtual_rig_config(), opts, ("C30", "C40"), "coarse", 100.0)
    assert [s.inputs for s in specs] == [files, files]

    sweep_file = tmp_path / "sweep.yaml"
    doc = {
        "name": "s",
        "base": {"experiment": "exp2", "plant": "reduced"},
        "parameters": {"controller.gains.kp[0]": [0.2, 0.5]},
    }
    sweep_file.write_text(yaml.safe_dump(doc))
    sweep = sweep_from_dict(doc, sweep_file, tmp_path / "out")
    runs = expand(sweep)
    assert len(runs) == 2
    for spec in runs:
        assert spec.inputs == {"sweep": {"file": str(sweep_file), "sha256": _digest(sweep_file)}, **files}
