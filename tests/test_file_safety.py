"""No command overwrites or deletes a file it did not create (unless --force), outputs are written
under a temporary name and renamed into place, and an output path that cannot be written fails
with exit 2 before any long work starts."""

from __future__ import annotations

import shutil
import threading
import time
from pathlib import Path

import pytest
import yaml
from cli_fixtures import json_error

from softbot_cli.errors import UserError
from softbot_cli.outputs import atomic_path, check_output_file, check_output_folder, write_text
from softbot_cli.resources import data_dir

EMULATED = data_dir("experiments") / "rig-emulated.yaml"


def linear_rig(tmp_path: Path) -> Path:
    """rig-emulated with the linear stand-in physics (the emulators start in a fraction of a second)."""
    rig = yaml.safe_load(EMULATED.read_text())
    rig["emulator"]["physics"] = "linear"
    path = tmp_path / "r.yaml"
    path.write_text(yaml.safe_dump(rig))
    return path


# ----------------------------------------------------------------------------- hw emulate --write-rig
def test_write_rig_onto_the_rig_file_itself_is_refused_and_the_file_kept(tmp_path: Path, run_main) -> None:
    rig = tmp_path / "r.yaml"
    shutil.copy(EMULATED, rig)
    before = rig.read_bytes()
    for extra in ([], ["--force"]):
        code, out, err = run_main(
            "hw", "emulate", "--rig", str(rig), "--write-rig", str(rig), "--duration", "1", *extra
        )
        assert code == 2 and "is the --rig file itself" in err
        assert rig.read_bytes() == before


def tripwire(monkeypatch: pytest.MonkeyPatch, module: str, attribute: str) -> None:
    """Replace `module.attribute` (some long work) by a function that fails the test if called."""
    import importlib

    def tripped(*a: object, **k: object) -> None:
        raise AssertionError(f"{module}.{attribute} ran before the output path was checked")

    monkeypatch.setattr(importlib.import_module(module), attribute, tripped)


def test_write_rig_keeps_an_existing_file_unless_force(tmp_path: Path, run_main, monkeypatch) -> None:
    rig = linear_rig(tmp_path)
    mine = tmp_path / "mine.yaml"
    mine.write_text("# my notes\n")
    with monkeypatch.context() as m:
        tripwire(m, "softbot_cli.plants.hardware.emulate", "RigEmulator")  # refused before any emulator starts
        code, out, err = run_main("hw", "emulate", "--rig", str(rig), "--write-rig", str(mine), "--json")
    assert code == 2 and "mine.yaml exists (use --force to overwrite)" in json_error(out, 2)["error"]
    assert mine.read_text() == "# my notes\n"
    # with --force the file is replaced for the emulators' lifetime, and removed with them
    code, out, err = run_main(
        "hw", "emulate", "--rig", str(rig), "--write-rig", str(mine), "--duration", "0.3", "--force", "--json"
    )
    assert code == 0, err
    assert not mine.exists()


def test_write_rig_is_written_while_running_and_only_its_own_file_is_removed(tmp_path: Path, run_main) -> None:
    rig = linear_rig(tmp_path)
    live = tmp_path / "live.yaml"
    seen: dict[str, object] = {}

    def replace_it() -> None:  # the user puts their own file there while the emulators run
        deadline = time.monotonic() + 5
        while not live.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        seen["written"] = yaml.safe_load(live.read_text())
        live.write_text("# the user's own file now\n")

    t = threading.Thread(target=replace_it)
    t.start()
    code, out, err = run_main("hw", "emulate", "--rig", str(rig), "--write-rig", str(live), "--duration", "3")
    t.join()
    assert code == 0, err
    written = seen["written"]
    assert isinstance(written, dict) and written["board"]["port"].startswith("/dev/")
    assert live.read_text() == "# the user's own file now\n"  # not ours any more: kept
    assert not list(tmp_path.glob(".live*"))  # no temporary file left behind


# ----------------------------------------------------------------------------- calibrate
def test_calibrate_out_existing_fails_before_the_fit(tmp_path: Path, run_main, monkeypatch) -> None:
    out = tmp_path / "cal.yaml"
    out.write_text("young_kpa: 42.0\n")
    tripwire(monkeypatch, "softbot_cli.calibration.fit", "calibrate_against_full")
    code, stdout, err = run_main("calibrate", "--out", str(out), "--mesh", "coarse", "--json")
    assert code == 2 and "--out" in err and "exists (use --force to overwrite)" in err
    assert out.read_text() == "young_kpa: 42.0\n"


def test_calibrate_keeps_the_default_calibration_file(tmp_path: Path, run_main, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    tripwire(monkeypatch, "softbot_cli.calibration.fit", "calibrate_against_full")
    default = tmp_path / "calibration" / "reduced-1module.yaml"
    default.parent.mkdir()
    default.write_text("young_kpa: 42.0\n")
    code, out, err = run_main("calibrate", "--mesh", "coarse")
    assert code == 2 and "calibration/reduced-1module.yaml exists (use --force to overwrite)" in err
    assert default.read_text() == "young_kpa: 42.0\n"


# ----------------------------------------------------------------------------- bad output paths, every command
def _bad_paths(tmp_path: Path, name: str) -> dict[str, Path]:
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    (tmp_path / "a-dir").mkdir(exist_ok=True)
    return {
        "under a file": a_file / name,
        "a directory": tmp_path / "a-dir",
        "under /proc": Path("/proc") / name,
    }


#: command -> (its arguments up to the output option, a file name, the option, the long work it
#: must not start: module and attribute, replaced by a tripwire)
COMMANDS = {
    "run --out": (
        ["run", "exp1", "--plant", "reduced", "--out"],
        "x.mcap",
        "--out",
        ("softbot_cli.plants", "make_plant"),
    ),
    "calibrate --out": (
        ["calibrate", "--mesh", "coarse", "--out"],
        "x.yaml",
        "--out",
        ("softbot_cli.calibration.fit", "calibrate_against_full"),
    ),
    "hw emulate --write-rig": (
        ["hw", "emulate", "--rig", "rig-emulated", "--write-rig"],
        "x.yaml",
        "--write-rig",
        ("softbot_cli.plants.hardware.emulators", "RigEmulator"),
    ),
    "simulate --export": (
        ["simulate", "--pressure", "10,0,0", "--mesh", "coarse", "--export"],
        "x.vtu",
        "--export",
        ("softbot_cli.experiment.static", "solve_static"),
    ),
    "build --export": (
        ["build", "--mesh", "coarse", "--export"],
        "x.vtu",
        "--export",
        ("softbot_cli.mesh.summary", "resolve_mesh"),
    ),
    "bench --plot": (["bench", "scaling", "--plot"], "x.png", "--plot", ("softbot_cli.campaigns.bench", "scaling")),
}


@pytest.mark.parametrize("where", ["under a file", "a directory", "under /proc"])
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_an_output_path_that_cannot_be_written_is_exit_2_up_front(
    tmp_path: Path, run_main, monkeypatch, command, where
) -> None:
    args, name, option, (module, attribute) = COMMANDS[command]
    tripwire(monkeypatch, module, attribute)
    path = _bad_paths(tmp_path, name)[where]
    if where == "a directory" and command == "run --out":
        path = tmp_path / "a-dir.mcap"  # run checks the .mcap suffix first
        path.mkdir()
    code, out, err = run_main(*args, str(path), "--json")
    assert code == 2, err
    assert json_error(out, 2)["error"] in err and option in err and "Traceback" not in err
    assert (tmp_path / "a-file").read_text() == "x"


@pytest.mark.parametrize("command", [["report", "LOG", "--out"], ["sweep", "SWEEP", "--dry-run", "--out"]])
def test_an_output_folder_that_cannot_be_written_is_exit_2(tmp_path: Path, run_main, command) -> None:
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    args = [str(data_dir("experiments") / "sweep-gains.yaml") if a == "SWEEP" else a for a in command]
    args = [str(tmp_path / "none.mcap") if a == "LOG" else a for a in args]
    for folder in (a_file, a_file / "sub", Path("/proc/softbot")):
        code, out, err = run_main(*args, str(folder), "--json")
        assert code == 2 and "--out" in err and json_error(out, 2), err
    assert a_file.read_text() == "x"


# ----------------------------------------------------------------------------- the helpers
def test_check_output_file_and_folder(tmp_path: Path) -> None:
    f = tmp_path / "f.txt"
    assert check_output_file(f, "--out") == f
    assert check_output_file(tmp_path / "new" / "deeper" / "f.txt", "--out", create_folders=True) is not None
    with pytest.raises(UserError, match=r"folder .*new does not exist \(create it first\)"):
        check_output_file(tmp_path / "new" / "f.txt", "--export")  # a named file's folder must exist
    assert not (tmp_path / "new").exists()
    with pytest.raises(UserError, match=r"--out: expected a \.yaml or \.yml file name, got .*cal\.txt"):
        check_output_file(tmp_path / "cal.txt", "--out", suffixes=(".yaml", ".yml"))
    f.write_text("x")
    with pytest.raises(UserError, match="exists"):
        check_output_file(f, "--out")
    assert check_output_file(f, "--out", force=True) == f
    with pytest.raises(UserError, match="is a file, not a folder"):
        check_output_file(f / "g" / "h.txt", "--out")
    with pytest.raises(UserError, match="under /dev"):
        check_output_file(Path("/dev/null"), "--out", force=True)
    with pytest.raises(UserError, match="exists and is not a folder"):
        check_output_folder(f, "--out")
    assert check_output_folder(tmp_path / "a" / "b", "--out") == tmp_path / "a" / "b"


def test_writes_go_through_a_temporary_file_and_never_replace_without_force(tmp_path: Path) -> None:
    f = tmp_path / "out.yaml"
    write_text(f, "one\n")
    with pytest.raises(UserError, match="exists"):
        write_text(f, "two\n")
    assert f.read_text() == "one\n"
    write_text(f, "three\n", force=True)
    assert f.read_text() == "three\n"
    with pytest.raises(RuntimeError):  # a failing writer leaves the old file and no temporary one
        with atomic_path(f, force=True) as tmp:
            tmp.write_text("half")
            raise RuntimeError("writer died")
    assert f.read_text() == "three\n" and sorted(p.name for p in tmp_path.iterdir()) == ["out.yaml"]
