"""Fuzzing every YAML file kind and every command's options with hypothesis.

Each loader case mutates a shipped file — experiment, emulated and lab rig, virtual rig, sweep,
calibration, identification protocol, registration points — (a value replaced by a huge,
non-finite, negative or wrongly typed one, a key deleted or duplicated, non-UTF-8 bytes, an alias
bomb, deep nesting, a truncation) and feeds it to a command that reads it and stops before any
long work (`sweep --dry-run`, `hw check` on the emulated rig, `hw register`, `run` with `--laps 0`,
`identify --plant hardware` without a rig). Every case must end without a traceback, with exit 2
and a one-line message naming the file (or exit 0 when the mutation left the file valid; `hw check`
may also fault, exit 1, on a valid rig), change no file, and take under 5 s.

Every option of every command (found from the app itself, so a new option is fuzzed or fails
`test_every_option_of_every_command_is_fuzzed`) gets random numbers and text beside a "stopper", an
argument that stops the command with exit 2 before any work whatever the others hold: exit 2, one
line (click's usage block for a command without --json), no traceback, no file changed.

The commands run in-process, through the real entry point (`softbot_cli.cli.main.main`), so that
the cases take about 25 s of CPU; derandomize=True makes them the same on every run.
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import os
import re
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from cli_fixtures import json_error
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from softbot_cli.cli.main import main
from softbot_cli.resources import data_dir

CASE_SECONDS = 5.0
FUZZ = settings(
    max_examples=35,
    deadline=CASE_SECONDS * 1000,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# ----------------------------------------------------------------------------- mutations
NASTY: list[Any] = [
    1e300,
    -1e300,
    10**30,
    -(10**30),
    10**15,
    float("nan"),
    float("inf"),
    float("-inf"),
    -1,
    -0.5,
    0,
    "x",
    "",
    "é" * 3,
    [1, 2],
    [[1, [2, [3]]]],
    {"a": 1},
    None,
    True,
]
BAD_BYTES = [b"\xff", b"\xc3", b"\x80\x80", b"\xfe\xff", b"\xed\xa0\x80", b"\xf8\x88\x80\x80\x80"]


def paths(doc: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    """Every key / index path in `doc` (mappings and lists), parents before children."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield (*prefix, k)
            yield from paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield (*prefix, i)
            yield from paths(v, (*prefix, i))


def _parent(doc: Any, path: tuple[Any, ...]) -> Any:
    for p in path[:-1]:
        doc = doc[p]
    return doc


def alias_bomb(levels: int) -> Any:
    """A billion-laughs structure: every level the same list 9 times (dumped as 9 aliases)."""
    v: Any = ["lol"] * 9
    for _ in range(levels):
        v = [v] * 9
    return v


def nested(depth: int) -> Any:
    v: Any = 1
    for _ in range(depth):
        v = [v]
    return v


def dump(doc: Any) -> bytes:
    return yaml.safe_dump(doc, sort_keys=False, allow_unicode=True).encode("utf-8")


@st.composite
def mutated(draw: st.DrawFn, doc: dict[str, Any]) -> bytes:
    """The YAML bytes of `doc` with one mutation."""
    kind = draw(st.sampled_from(["replace", "replace", "delete", "duplicate", "bytes", "alias", "deep", "truncate"]))
    all_paths = list(paths(doc))
    d = copy.deepcopy(doc)
    if kind in ("replace", "delete", "alias", "deep"):
        path = draw(st.sampled_from(all_paths))
        parent = _parent(d, path)
        if kind == "delete":
            del parent[path[-1]]
        elif kind == "replace":
            old = parent[path[-1]]
            value = draw(st.sampled_from(NASTY + ([-old] if isinstance(old, (int, float)) else [])))
            parent[path[-1]] = value
        elif kind == "alias":
            parent[path[-1]] = alias_bomb(draw(st.integers(2, 8)))
        else:
            parent[path[-1]] = nested(draw(st.integers(30, 400)))
        return dump(d)
    text = dump(d)
    if kind == "duplicate":  # a `key:` line repeated just after itself: the same key twice in one mapping
        lines = text.decode("utf-8").splitlines(keepends=True)
        keyed = [i for i, line in enumerate(lines) if re.match(r"\s*[A-Za-z_][\w.\[\]]*:", line)]
        i = draw(st.sampled_from(keyed))
        return "".join(lines[: i + 1] + [lines[i]] + lines[i + 1 :]).encode("utf-8")
    pos = draw(st.integers(0, len(text)))
    if kind == "bytes":
        return text[:pos] + draw(st.sampled_from(BAD_BYTES)) + text[pos:]
    return text[:pos]  # truncated


def shipped(name: str) -> dict[str, Any]:
    folder = "calibration" if name.startswith("reduced-") else "experiments"
    return yaml.safe_load((data_dir(folder) / f"{name}.yaml").read_text())


# ----------------------------------------------------------------------------- the property
def snapshot(*folders: Path) -> dict[str, tuple[int, int, int]]:
    """Every file below `folders`: inode, size and modification time (a write changes them)."""
    out = {}
    for folder in folders:
        for p in folder.rglob("*"):
            st = p.stat()
            out[str(p)] = (st.st_ino, st.st_size, st.st_mtime_ns)
    return out


@contextlib.contextmanager
def case_dir() -> Iterator[Path]:
    """A fresh working directory for one case (hypothesis runs many cases per test function)."""
    old = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="softbot-fuzz-") as d:
        os.chdir(d)
        try:
            yield Path(d)
        finally:
            os.chdir(old)


class Result:
    def __init__(self, exit_code: int, stdout: str, stderr: str):
        self.exit_code, self.stdout, self.stderr = exit_code, stdout, stderr


def cli(args: list[str]) -> Result:
    """`softbot ARGS` through the real entry point (softbot_cli.cli.main.main), in-process; a
    traceback fails the test with the exception."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(args)
            code = 0
        except SystemExit as e:
            code = 0 if e.code is None else int(e.code)
    return Result(code, out.getvalue(), err.getvalue())


def invoke(args: list[str], folder: Path, allowed: set[int], names: str | None) -> Result:
    """Run `softbot ARGS` in-process; assert the fuzzing property; return the result."""
    before = snapshot(folder, data_dir("experiments"), data_dir("calibration"))
    t0 = time.perf_counter()
    r = cli(args)
    seconds = time.perf_counter() - t0
    assert "Traceback" not in r.stdout + r.stderr, r.stderr
    assert r.exit_code in allowed, (args, r.exit_code, r.stdout, r.stderr)
    if r.exit_code == 2:
        err = r.stderr.strip()
        assert len(err.splitlines()) == 1 and err.startswith("softbot: error: "), err
        if names is not None:
            assert names in err, (names, err)
        if "--json" in args:
            json_error(r.stdout, 2)
    assert seconds < CASE_SECONDS, (args, seconds)
    assert snapshot(folder, data_dir("experiments"), data_dir("calibration")) == before, "a file changed"
    event(f"exit {r.exit_code}")
    return r


def write(folder: Path, name: str, data: bytes) -> Path:
    p = folder / name
    p.write_bytes(data)
    return p


def sweep_file(folder: Path, **base: Any) -> Path:
    doc = {"name": "fuzz", "base": {"plant": "reduced", "mesh": "coarse", "laps": 1, **base}, "parameters": {}}
    return write(folder, "sweep.yaml", dump(doc))


GOOD_POINTS = {
    "points": [
        {"tracker": [float(x) for x in p], "experiment": [float(x + 1.0) for x in p]}
        for p in np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10], [10, 10, 5], [-5, 3, 8]])
    ]
}


@pytest.fixture(scope="module", autouse=True)
def warm_imports() -> None:
    """Import what the commands import once, so that no case pays for it (the 5 s budget)."""
    with case_dir() as d:
        cli(["run", "exp1", "--laps", "0"])
        cli(["sweep", str(sweep_file(d, experiment="exp2")), "--dry-run", "--out", str(d / "o")])
        cli(["hw", "register", "--rig", "rig-example", "--points", str(write(d, "p.yaml", dump(GOOD_POINTS)))])
        cli(["calibrate", "--out", "/proc/x.yaml"])
        cli(["bench", "scaling", "--plot", "x.pdf"])
        cli(["simulate", "--pressure", "10,0,0", "--mesh", "coarse", "--solver", "magic"])
        cli(["hw", "emulate", "--rig", "rig-emulated", "--write-rig", "/proc/x.yaml"])
        cli(["identify", "--plant", "hardware"])
        rig = shipped("rig-emulated")
        rig["emulator"].update(physics="linear", speed=10.0)
        cli(["hw", "check", "--rig", str(write(d, "rig.yaml", dump(rig))), "--modules", "1", "--frames", "1"])


# ----------------------------------------------------------------------------- the loaders
@pytest.mark.parametrize("experiment", ["exp1", "exp2", "exp3"])
@FUZZ
@given(data=st.data())
def test_experiment_files(experiment: str, data: st.DataObject) -> None:
    text = data.draw(mutated(shipped(experiment)))
    with case_dir() as d:
        f = write(d, "fuzzed.yaml", text)
        sweep = sweep_file(d, experiment="fuzzed.yaml")
        invoke(["sweep", str(sweep), "--dry-run", "--out", "o"], d, {0, 2}, None)
        # `run` loads the same file and stops at --laps 0, before any model or plant is built:
        # either the file's error (naming it) or, for a valid file, the --laps one
        r = invoke(["run", experiment, "--config", str(f), "--laps", "0", "--plant", "reduced"], d, {2}, None)
        assert str(f) in r.stderr or "--laps must be >= 1" in r.stderr, r.stderr


@FUZZ
@given(data=st.data())
def test_emulated_rig_files_with_hw_check(data: st.DataObject) -> None:
    rig = shipped("rig-emulated")
    rig["emulator"].update(physics="linear", speed=10.0)  # a valid case checks in a fraction of a second
    text = data.draw(mutated(rig))
    with case_dir() as d:
        f = write(d, "rig.yaml", text)
        invoke(["hw", "check", "--rig", str(f), "--modules", "1", "--frames", "1", "--json"], d, {0, 1, 2}, str(f))


@FUZZ
@given(data=st.data())
def test_lab_rig_files_with_hw_register(data: st.DataObject) -> None:
    text = data.draw(mutated(shipped("rig-example")))
    with case_dir() as d:
        f = write(d, "rig.yaml", text)
        points = write(d, "points.yaml", dump(GOOD_POINTS))
        invoke(["hw", "register", "--rig", str(f), "--points", str(points)], d, {0, 2}, str(f))


@FUZZ
@given(data=st.data())
def test_virtual_rig_files(data: st.DataObject) -> None:
    text = data.draw(mutated(shipped("rig-virtual")))
    with case_dir() as d:
        write(d, "virtual.yaml", text)
        sweep = sweep_file(d, experiment="exp2", rig="virtual.yaml")
        invoke(["sweep", str(sweep), "--dry-run", "--out", "o"], d, {0, 2}, "virtual.yaml")


@FUZZ
@given(data=st.data())
def test_sweep_files(data: st.DataObject) -> None:
    text = data.draw(mutated(shipped("sweep-gains")))
    with case_dir() as d:
        f = write(d, "sweep.yaml", text)
        invoke(["sweep", str(f), "--dry-run", "--out", "o", "--json"], d, {0, 2}, str(f))


@FUZZ
@given(data=st.data())
def test_calibration_files(data: st.DataObject) -> None:
    text = data.draw(mutated(shipped("reduced-1module")))
    with case_dir() as d:
        (d / "calibration").mkdir()
        write(d / "calibration", "reduced-1module.yaml", text)  # first on the search path
        sweep = sweep_file(d, experiment="exp2")
        invoke(["sweep", str(sweep), "--dry-run", "--out", "o"], d, {0, 2}, "calibration/reduced-1module.yaml")


@FUZZ
@given(data=st.data())
def test_identify_protocol_files(data: st.DataObject) -> None:
    text = data.draw(mutated(shipped("identify")))
    with case_dir() as d:
        f = write(d, "identify.yaml", text)
        # the protocol is read before the plant is made: a valid one stops at the missing --rig
        r = invoke(["identify", "--plant", "hardware", "--config", str(f), "--json"], d, {2}, None)
        assert str(f) in r.stderr or "needs --rig" in r.stderr, r.stderr


@FUZZ
@given(data=st.data())
def test_registration_point_files(data: st.DataObject) -> None:
    text = data.draw(mutated(GOOD_POINTS))
    with case_dir() as d:
        f = write(d, "points.yaml", text)
        invoke(["hw", "register", "--rig", "rig-example", "--points", str(f)], d, {0, 2}, str(f))


# ----------------------------------------------------------------------------- numeric options
#: (command that stops with exit 2 right after its option checks, the numeric options it checks)
OPTION_CASES: list[tuple[list[str], list[str]]] = [
    (["simulate", "--pressure", "10,0,0", "--mesh", "coarse", "--solver", "magic"], ["--max-pressure", "--young"]),
    (["simulate", "--model", "reduced", "--pressure", "10,0,0", "--solver", "magic"], ["--frames"]),
    (["calibrate", "--out", "/proc/fuzz.yaml"], ["--young0", "--tol", "--frames", "--modules"]),
    (["run", "exp1", "--plant", "reduced", "--out", "/proc/fuzz.mcap"], ["--seed", "--laps"]),
    (["hw", "check", "--rig", "/nonexistent/rig.yaml"], ["--frames", "--modules"]),
    (["hw", "emulate", "--rig", "rig-emulated", "--write-rig", "/proc/fuzz.yaml"], ["--duration", "--modules"]),
    (["bench", "scaling", "--plot", "fuzz.pdf"], ["--steps", "--modules"]),
    (["bench", "table2", "--solver", "magic"], ["--steps", "--repeat", "--modules"]),
    (["sweep", "/nonexistent/sweep.yaml", "--dry-run"], ["--workers", "--threads"]),
]
NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**30), 10**30).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e309", "-0", "1e-320", "0x10", "abc", "", "1,5", "2**64"]),
)


@settings(FUZZ, max_examples=50)
@given(case=st.sampled_from([(c, o) for c, opts in OPTION_CASES for o in opts]), value=NUMBERS)
def test_numeric_options(case: tuple[list[str], str], value: str) -> None:
    command, option = case
    with case_dir() as d:
        message = invoke([*command, option, value, "--json"], d, {2}, None).stderr.strip()
        try:
            number = float(value)
        except ValueError:
            number = None
        if number is not None and not math.isfinite(number):  # named as the bad option, not as a later check
            assert option in message or "Invalid value" in message, message


# ----------------------------------------------------------------------------- every option
#: Per command, argument lists that stop it with exit 2 before any work whatever the other options
#: hold (an output under /proc, a missing input file, a value out of range); every other option of
#: the command is fuzzed beside them. Two stoppers per command, so that each one's options are
#: fuzzed beside the other; `test_every_option_of_every_command_is_fuzzed` checks the coverage.
STOPPERS: dict[tuple[str, ...], list[list[str]]] = {
    ("build",): [["--export", "/proc/fuzz.vtu"], ["--mesh", "nosuch"]],
    ("simulate",): [["--pressure", "10,0,0", "--solver", "magic"], ["--export", "/proc/fuzz.vtu"]],
    ("calibrate",): [["--out", "/proc/fuzz.yaml"], ["--modules", "3"]],
    ("identify",): [["--plant", "reduced", "--out", "/proc/fuzz.yaml"], ["--seed", "-1"], ["--robot", "three-module"]],
    ("run",): [["exp1", "--plant", "reduced", "--out", "/proc/fuzz.mcap"], ["exp1", "--laps", "0"]],
    ("report",): [["/nonexistent/fuzz.mcap"], ["--out", "/proc/fuzz"]],
    ("export-vtk",): [["/nonexistent/fuzz.mcap"], ["--out", "/proc/fuzz"]],
    ("sweep",): [["/nonexistent/sweep.yaml", "--dry-run"], ["--dry-run", "--workers", "0"]],
    ("bench",): [["--solver", "magic"], ["--steps", "0"]],
    ("bench", "table2"): [["--solver", "magic"], ["--steps", "0"], ["--robot", "three-module"]],
    ("bench", "control"): [
        ["--threads", "0"],
        ["--rig-repetitions", "-1"],
        ["--robot", "three-chamber", "--rig-repetitions", "1"],
    ],
    ("bench", "plant"): [["--laps", "0"], ["--threads", "0"], ["--robot", "three-module"]],
    ("bench", "scaling"): [["--plot", "fuzz.pdf"], ["--solver", "magic"]],
    ("hw", "check"): [["--rig", "/nonexistent/rig.yaml"], ["--frames", "0"]],
    ("hw", "emulate"): [["--rig", "rig-emulated", "--write-rig", "/proc/fuzz.yaml"], ["--duration", "-1"]],
    ("workspace",): [["--plot", "/proc/fuzz.png"], ["--rays", "0"], ["--robot", "three-module"]],
    ("hw", "register"): [["--points", "/nonexistent/p.yaml"], ["--rig", "/nonexistent/r.yaml"]],
    ("robot", "check"): [["/nonexistent/robot.yaml"], ["three-chamber", "--mesh", "nosuch"]],
}
TEXT = st.one_of(
    st.sampled_from(["", " ", "x", "-", "--", "-1", ".", "..", "/", "/proc/x", "/nonexistent/x", "é" * 3, "a" * 300]),
    st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=12),
)


def _commands() -> dict[tuple[str, ...], Any]:
    """Every command and subcommand of the app: path -> its click command."""
    import typer.main

    from softbot_cli.cli.main import app

    out: dict[tuple[str, ...], Any] = {}

    def walk(cmd: Any, path: tuple[str, ...]) -> None:
        if path:
            out[path] = cmd
        for name, sub in getattr(cmd, "commands", {}).items():
            walk(sub, (*path, name))

    walk(typer.main.get_command(app), ())
    return out


COMMANDS = _commands()


def _values(command: tuple[str, ...]) -> tuple[list[str], list[str]]:
    """(the options of `command` that take a value, the names of its arguments)."""
    params = COMMANDS[command].params
    options = [p.opts[0] for p in params if p.param_type_name == "option" and not p.is_flag and p.opts[0] != "--help"]
    return options, [p.name for p in params if p.param_type_name == "argument"]


def _fuzz_cases() -> list[tuple[tuple[str, ...], list[str], str | None]]:
    """(command, stopper, the option fuzzed beside it; None: the command's first argument)."""
    cases = []
    for command, stoppers in STOPPERS.items():
        options, arguments = _values(command)
        for stop in stoppers:
            cases += [(command, stop, o) for o in options if o not in stop]
        if arguments:  # the argument beside a stopper's options
            free = [s for s in stoppers if s[0].startswith("-")]
            cases.append((command, free[0] if free else stoppers[0][1:], None))
    return cases


FUZZ_CASES = _fuzz_cases()


def test_every_option_of_every_command_is_fuzzed() -> None:
    assert set(STOPPERS) == {c for c in COMMANDS if COMMANDS[c].params}
    for command in STOPPERS:
        options, arguments = _values(command)
        fuzzed = {o for c, _, o in FUZZ_CASES if c == command}
        assert fuzzed == set(options) | ({None} if arguments else set()), command


def _usage_or_one_line(r: Result) -> None:
    """Exit 2 with one `softbot: error:` line (after any deprecation warnings), or click's usage
    block ending in its `Error:` line when the command has no --json."""
    lines = r.stderr.strip().splitlines()
    assert lines, r.stdout
    if lines[0].startswith("Usage: "):
        assert any(line.startswith("Error: ") for line in lines), lines
        return
    *before, last = lines
    assert last.startswith("softbot: error: ") and all(x.startswith("softbot: warning: ") for x in before), lines


@settings(FUZZ, max_examples=200)
@given(case=st.sampled_from(FUZZ_CASES), value=st.one_of(NUMBERS, TEXT))
def test_every_option_of_every_command(case: tuple[tuple[str, ...], list[str], str | None], value: str) -> None:
    command, stop, option = case
    options, _ = _values(command)
    tail = ["--json"] if "--json" in {o for p in COMMANDS[command].params for o in p.opts} else []
    fuzzed = [value] if option is None else [option, value]
    args = [*command, *(fuzzed + stop if option is None else stop + fuzzed), *tail]
    with case_dir() as d:
        before = snapshot(d, data_dir("experiments"), data_dir("calibration"))
        t0 = time.perf_counter()
        r = cli(args)
        assert time.perf_counter() - t0 < CASE_SECONDS, args
        assert "Traceback" not in r.stdout + r.stderr, r.stderr
        assert r.exit_code == 2, (args, r.exit_code, r.stdout, r.stderr)
        if tail:
            json_error(r.stdout, 2)
            assert len(r.stderr.strip().splitlines()) >= 1
        _usage_or_one_line(r)
        assert snapshot(d, data_dir("experiments"), data_dir("calibration")) == before, "a file changed"
    event(f"{' '.join(command)} {option}")
