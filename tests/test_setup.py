"""The one resolver of the model configuration: which calibration, which E, which mesh."""

from __future__ import annotations

import dataclasses
import hashlib

import pytest
import yaml

from softbot_cli.calibration.setup import controller_setup, mesh_spec, model_setup, plant_young
from softbot_cli.calibration.store import find_calibration, read_calibration
from softbot_cli.errors import UserError
from softbot_cli.resources import data_dir
from softbot_cli.robot.description import load_design


def _write(path, young=42.0, modules=1, mesh="coarse"):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump({"young_kpa": young, "settings": {"modules": modules, "mesh": mesh}}))
    return path


def test_the_shipped_calibration_is_found_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for n in (1, 2):
        cal = find_calibration(n)
        assert cal.path == data_dir("calibration") / f"reduced-{n}module.yaml"
        assert cal.young_kpa == yaml.safe_load(cal.path.read_text())["young_kpa"] and cal.n_modules == n


def test_a_calibration_in_the_working_directory_comes_before_the_shipped_one(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _write(tmp_path / "calibration" / "reduced-1module.yaml", young=42.0)
    setup = controller_setup(1)
    assert setup.mechanics.young_kpa == 42.0 and setup.mechanics.material == "linear"
    assert setup.mesh == "coarse"  # the mesh the calibration was made on
    # recorded by its absolute path and hash, and how it was found
    written = tmp_path / "calibration" / "reduced-1module.yaml"
    assert setup.calibration.path == written and setup.calibration.path.is_absolute()
    assert setup.calibration.found == "./calibration/"
    meta = setup.describe()["calibration"]
    assert meta["file"] == str(written) and meta["found"] == "./calibration/"
    assert meta["sha256"] == hashlib.sha256(written.read_bytes()).hexdigest()
    assert str(written) in setup.calibration.line() and "ahead of the shipped one" in setup.calibration.line()
    shipped = find_calibration(2)  # the other module count: shipped
    assert shipped.path.parent == data_dir("calibration") and shipped.found == "shipped"
    monkeypatch.chdir(data_dir("calibration").parent)  # ./calibration/ is the shipped folder itself
    assert find_calibration(1).found == "shipped" and "shipped with softbot" in find_calibration(1).line()


def test_an_explicit_calibration_wins_and_a_mesh_override_is_recorded(tmp_path):
    f = _write(tmp_path / "mine.yaml", young=55.5, mesh="medium")
    setup = controller_setup(1, mesh="coarse", calibration=str(f))
    assert setup.mechanics.young_kpa == 55.5 and setup.mesh == "coarse"
    assert "made on medium, used on coarse" in setup.young_source
    d = setup.describe()
    assert d["calibration"]["file"] == str(f) and d["young_kpa"] == 55.5
    assert d["mesh_spec"] == mesh_spec("coarse") and d["mesh_spec"]["max_area"] > 0  # numbers, not a name


def test_a_missing_or_mismatched_calibration_is_an_error_naming_the_file_and_the_fix(tmp_path, monkeypatch):
    with pytest.raises(UserError, match="no such calibration file"):
        controller_setup(1, calibration=str(tmp_path / "nope.yaml"))
    two = _write(tmp_path / "two.yaml", modules=2)
    with pytest.raises(UserError, match=r"two\.yaml: calibrated for 2 module\(s\), not 1"):
        controller_setup(1, calibration=str(two))
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"young_kpa": -3}))
    with pytest.raises(UserError, match="young_kpa"):
        read_calibration(bad)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("softbot_cli.resources.data_dir", lambda folder: tmp_path / "empty")
    with pytest.raises(UserError, match=r"run `softbot calibrate --modules 1` or pass --calibration FILE"):
        find_calibration(1)


def test_model_setup_defaults_and_overrides():
    full = model_setup("full", 1)
    assert full.mechanics.young_kpa == 100.0 and full.mesh == "default" and full.calibration is None
    red = model_setup("reduced", 1)
    assert red.mechanics.young_kpa == find_calibration(1).young_kpa and red.mesh == find_calibration(1).mesh
    assert model_setup("reduced", 1, young_kpa=12.0, mesh="coarse").young_source == "command line"
    assert plant_young("virtual", 1, None) == (100.0, "paper (full FEM)")
    assert plant_young("reduced", 2, None)[0] == find_calibration(2).young_kpa
    assert plant_young("reduced", 1, 77.0) == (77.0, "rig file")


@pytest.mark.slow
@pytest.mark.parametrize("mesh", ["coarse", "medium"])
def test_the_shipped_calibrations_come_with_their_hyper_reduced_fits(mesh, tmp_path, monkeypatch):
    """`softbot run`'s default controller model (hyper-reduced, shipped calibration) trains
    nothing on the named meshes: the fits it asks for are shipped. A change of the training, the
    fitting code, a calibration or a mesh preset that changes the key fails here until the fits
    are regenerated (their file names are the keys)."""
    from softbot_cli.models.reduced import hyper

    monkeypatch.setenv("SOFTBOT_CACHE_DIR", str(tmp_path))  # an empty cache
    monkeypatch.setattr(hyper, "training_states", lambda *a, **k: pytest.fail("trained"))
    setups = [controller_setup(n, mesh, controller_model="hyper") for n in (1, 2)]
    if mesh == "medium":  # the designs' shipped calibrations are made on medium
        for stem, n in (("three-chamber", 1), ("three-module", 3)):
            setups.append(controller_setup(n, None, controller_model="hyper", robot=load_design(stem)))
    for setup in setups:
        info = setup.build().describe()
        assert info["cache"] == str(hyper.SHIPPED / f"hyper-{info['key']}.npz")
        assert 0 < info["elements"] < info["elements_total"]
    assert not list(tmp_path.iterdir())  # nothing written to the cache


def test_the_reduced_kinematics_has_its_own_calibration(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rigid = _write(tmp_path / "rigid.yaml", young=30.0)
    sections = tmp_path / "calibration" / "reduced-sections-1module.yaml"
    sections.parent.mkdir(parents=True)
    basis = ["affine", "chambers"]
    sections.write_text(
        yaml.safe_dump(
            {"young_kpa": 99.0, "settings": {"modules": 1, "mesh": "coarse", "kinematics": "sections", "basis": basis}}
        )
    )
    setup = controller_setup(1, controller_model=None, kinematics="sections")  # found by its own name
    assert setup.calibration.path == sections and setup.mechanics.young_kpa == 99.0
    assert setup.controller_model == "plain" and setup.basis == tuple(basis)
    assert controller_setup(1, controller_model=None).controller_model == "hyper"  # rigid: the shipped one
    with pytest.raises(UserError, match="a calibration of the rigid reduced model, not the sections one"):
        controller_setup(1, calibration=str(rigid), kinematics="sections")
    with pytest.raises(UserError, match="a calibration of the sections reduced model, not the rigid one"):
        controller_setup(1, calibration=str(sections))
    assert controller_setup(1, controller_model="hyper", kinematics="sections").controller_model == "hyper"
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"young_kpa": 1.0, "settings": {"kinematics": "bendy"}}))
    with pytest.raises(UserError, match="settings.kinematics"):
        read_calibration(bad)


def test_every_default_cross_section_kinematics_is_the_one_setting():
    """Where no command option, run, rig or sweep file says, every entry point takes the
    cross-sections of DEFAULT_KINEMATICS, so that changing it changes them all."""
    import typer

    from softbot_cli.calibration.setup import ModelSetup
    from softbot_cli.calibration.store import DEFAULT_KINEMATICS
    from softbot_cli.campaigns.sweep_runs import RunSpec
    from softbot_cli.cli.main import app
    from softbot_cli.experiment.runner import RunOptions
    from softbot_cli.plants.simulated import VirtualRigConfig

    options = {}

    def walk(command, path=()):
        for p in getattr(command, "params", []):
            if "--reduced-kinematics" in getattr(p, "opts", []):
                options[" ".join(path)] = p.default.value
        for name, sub in getattr(command, "commands", {}).items():
            walk(sub, (*path, name))

    walk(typer.main.get_command(app))
    assert set(options) == {"run", "calibrate", "simulate", "bench control"}
    assert set(options.values()) == {DEFAULT_KINEMATICS}
    fields = {
        cls: next(f for f in dataclasses.fields(cls) if f.name == name).default
        for cls, name in (
            (RunOptions, "reduced_kinematics"),
            (VirtualRigConfig, "reduced_kinematics"),
            (RunSpec, "reduced_kinematics"),
            (ModelSetup, "kinematics"),
        )
    }
    assert set(fields.values()) == {DEFAULT_KINEMATICS}
    assert controller_setup(1).kinematics == DEFAULT_KINEMATICS


def test_the_wheel_lists_every_package_and_maps_the_shipped_data():
    """pyproject.toml lists the packages by hand (the data folders are mapped in from the top of
    the checkout); a new sub-package missing from the list would be left out of the wheel."""
    from pathlib import Path

    import tomllib

    import softbot_cli
    from softbot_cli.resources import data_root

    root = Path(softbot_cli.__file__).resolve().parent
    config = tomllib.loads((root.parent / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = {".".join(p.parent.relative_to(root.parent).parts) for p in root.rglob("__init__.py")}
    data = {p for p in config["packages"] if not (root.parent / p.replace(".", "/") / "__init__.py").exists()}
    assert set(config["packages"]) - data == found
    assert data - set(config["package-dir"]) == {"softbot_cli.logs.foxglove_schemas"}
    for package, folder in config["package-dir"].items():
        assert (data_root() / folder).is_dir() and package == "softbot_cli.data." + folder.replace("/", ".")
