"""`softbot bench table2 | control | plant | scaling`: each subcommand hands its options to its
benchmark, `softbot bench [OPTIONS]` is `table2`, the flags of the previous release (`--control`,
`--plant`, `--scaling`, …) make the same calls as the subcommands with a deprecation note, misplaced options are one-line errors, and `bench control
--json` prints one valid JSON object."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from softbot_cli.campaigns.targets import TARGETS, as_dict

CAMPAIGNS = {
    "table2": ("softbot_cli.campaigns.bench", "bench"),
    "plant": ("softbot_cli.campaigns.bench", "plant_bench"),
    "scaling": ("softbot_cli.campaigns.bench", "scaling"),
    "control": ("softbot_cli.campaigns.controlbench", "control_bench"),
}


@pytest.fixture
def calls(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, tuple[Any, ...], dict[str, Any]]]:
    """Every benchmark replaced by a recorder: (benchmark, args, kwargs) per call."""
    import importlib

    seen: list[tuple[str, tuple[Any, ...], dict[str, Any]]] = []
    for name, (module, attribute) in CAMPAIGNS.items():

        def record(*args: Any, _name: str = name, **kwargs: Any) -> dict[str, Any]:
            seen.append((_name, args, kwargs))
            return {"benchmark": _name}

        monkeypatch.setattr(importlib.import_module(module), attribute, record)
    return seen


def call(run_main, calls, *args: str) -> tuple[str, tuple[Any, ...], dict[str, Any], str]:
    """Run `softbot bench ARGS --json --quiet`: the one benchmark call it made and its stderr."""
    before = len(calls)
    code, out, err = run_main("bench", *args, "--json", "--quiet")
    assert code == 0, err
    assert len(calls) == before + 1
    name, a, kw = calls[-1]
    assert json.loads(out) == {"benchmark": name}
    return name, a, kw, err


def without_command(kw: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in kw.items() if k != "command"}


# (the deprecated form, its subcommand form) with the same options
ALIASES = [
    ([], ["table2"]),
    (
        ["--steps", "5", "--mesh", "coarse", "--hyper", "--sections"],
        ["table2", "--steps", "5", "--mesh", "coarse", "--hyper", "--sections"],
    ),
    (["--control"], ["control"]),
    (
        ["--control", "--steps", "7", "--mesh", "coarse", "--rig-repetitions", "0"],
        ["control", "--steps", "7", "--mesh", "coarse", "--rig-repetitions", "0"],
    ),
    (["--plant"], ["plant"]),
    (
        ["--plant", "--modules", "2", "--laps", "3", "--no-reference"],
        ["plant", "--modules", "2", "--laps", "3", "--no-reference"],
    ),
    (["--scaling"], ["scaling"]),
    (
        [
            "--scaling",
            "--steps",
            "3",
            "--scaling-mesh",
            "coarse",
            "--scaling-mesh",
            "coarse:max_area=0.9",
            "--plot",
            "PLOT",
        ],
        ["scaling", "--steps", "3", "--mesh", "coarse", "--mesh", "coarse:max_area=0.9", "--plot", "PLOT"],
    ),
]


@pytest.mark.parametrize("old, new", ALIASES)
def test_the_deprecated_flags_make_the_subcommands_calls(run_main, calls, tmp_path: Path, old, new) -> None:
    plot = str(tmp_path / "s.png")
    old = [plot if a == "PLOT" else a for a in old]
    new = [plot if a == "PLOT" else a for a in new]
    name_new, args_new, kw_new, err_new = call(run_main, calls, *new)
    name_old, args_old, kw_old, err_old = call(run_main, calls, *old)
    assert name_old == name_new == new[0]
    assert args_old == args_new and without_command(kw_old) == without_command(kw_new)
    assert "deprecated" not in err_new
    if name_old == "table2":  # `softbot bench [OPTIONS]` is table2: nothing deprecated
        assert "deprecated" not in err_old
    else:
        assert f"`softbot bench --{name_old}` is deprecated" in err_old and f"use `softbot bench {name_old}`" in err_old
    if name_new == "table2":  # the command line is recorded in the result, as given
        assert kw_new["command"] == ["softbot", "bench", *new, "--json", "--quiet"]


def test_each_subcommand_passes_its_defaults(run_main, calls) -> None:
    from softbot_cli.campaigns.bench import SCALING_MESHES
    from softbot_cli.mesh.presets import EXPERIMENT_MESH

    _, a, kw, _ = call(run_main, calls, "table2")
    assert a == (1, 1000, EXPERIMENT_MESH, 1, "auto", None) and kw["hyper"] is kw["sections"] is False
    _, a, kw, _ = call(run_main, calls, "control")
    assert a == ((1, 2), 500, EXPERIMENT_MESH) and kw == {
        "progress": None,
        "rig_repetitions": 2,
        "robot": None,
        "kinematics": "rigid",
        "config": None,
    }
    _, _, kw, _ = call(run_main, calls, "control", "--reduced-kinematics", "sections")
    assert kw["kinematics"] == "sections"
    _, a, kw, _ = call(run_main, calls, "control", "--modules", "2", "--modules", "1", "--modules", "2")
    assert a[0] == (1, 2)
    _, a, kw, _ = call(run_main, calls, "control", "--modules", "1")
    assert a[0] == (1,)
    _, a, _, _ = call(run_main, calls, "plant")
    assert a == (1, 1, EXPERIMENT_MESH, True, None)
    _, a, _, _ = call(run_main, calls, "scaling")
    assert a[:4] == (1, 100, SCALING_MESHES, "auto") and a[4] == Path("bench-scaling.png")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--json", "control"], "--json: options go after the benchmark: softbot bench control --json"),
        (["--modules", "2", "plant"], "--modules: options go after the benchmark"),
        (["--control", "--plant"], "separate benchmarks: choose one"),
        (["--laps", "3"], "--laps: an option of `softbot bench plant`"),
        (["--scaling-mesh", "coarse"], "--scaling-mesh: an option of `softbot bench scaling`"),
        (["--rig-repetitions", "0"], "--rig-repetitions: an option of `softbot bench control`"),
        (["table2", "--modules", "3"], "--modules must be 1 or 2"),
        (["table2", "--steps", "0"], "--steps must be between 1 and"),
        (["table2", "--repeat", "0"], "--repeat must be between 1 and 1000"),
        (["table2", "--solver", "magic"], "--solver"),
        (["control", "--modules", "3"], "--modules must be 1 or 2"),
        (["control", "--rig-repetitions", "101"], "--rig-repetitions must be between 0 and 100"),
        (["plant", "--laps", "0"], "--laps must be >= 1"),
        (["scaling", "--plot", "x.pdf"], "--plot: expected a .png file name"),
        (["scaling", "--mesh", "coarse"], "--mesh: the scaling study needs at least two meshes"),
        (["--scaling", "--scaling-mesh", "coarse"], "--scaling-mesh: the scaling study needs at least two meshes"),
    ],
)
def test_bad_input_exits_2_with_one_line_before_any_benchmark(run_main, calls, args, message) -> None:
    code, out, err = run_main("bench", *args)
    assert code == 2, err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) <= 2
    assert calls == []


def test_bench_control_json_is_one_json_object(tmp_path: Path) -> None:
    """The real benchmark on its smallest settings, as a program: stdout is one JSON object."""
    env = {**os.environ, "SOFTBOT_CACHE_DIR": str(tmp_path / "cache"), "PYTHONWARNINGS": "error"}
    args = ["control", "--modules", "1", "--steps", "2", "--mesh", "coarse", "--rig-repetitions", "0", "--json"]
    proc = subprocess.run(
        [sys.executable, "-m", "softbot_cli", "bench", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["benchmark"] == "control_step" and r["steps"] == 2 and r["mesh"] == "coarse"
    assert list(r["results"]) == ["1"] and "rig" not in r
    row = r["results"]["1"]
    assert row["trajectory"] == "C40" and row["targets"] == as_dict(TARGETS.control_step[1])
    assert set(row["models"]) == {"plain", "hyper"}
    for desc in row["models"].values():
        for loop in ("closed", "open"):
            s = desc[loop]["step_ms"]
            assert desc[loop]["steps"] == 2 and 0 < s["median"] <= s["p99"] <= s["max"]
    assert r["machine"]["load_average"] is not None and r["wall_seconds"] > 0
