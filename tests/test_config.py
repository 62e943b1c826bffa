"""The one YAML loading path (softbot_cli.config): UTF-8, duplicate keys, alias and nesting budgets,
YAML 1.2 numbers, and from_dict's messages for missing, non-finite and oversized values."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from softbot_cli.config import MAX_ALIASES, MAX_DEPTH, from_dict, load, parse_yaml, read_yaml
from softbot_cli.errors import UserError


@dataclass
class Inner:
    name: str
    value: float = 1.0


@dataclass
class Outer:
    inner: Inner
    count: int = 3
    items: list[float] = field(default_factory=list)


def test_plain_yaml_and_yaml_12_numbers() -> None:
    assert parse_yaml(b"a: 1\nb: 2.5\nc: 1e3\nd: -2.5E-2\ne: .5\nf: x\ng: 1_000\n", "t") == {
        "a": 1,
        "b": 2.5,
        "c": 1000.0,
        "d": -0.025,
        "e": 0.5,
        "f": "x",
        "g": 1000,
    }
    assert parse_yaml(b"", "t") is None
    assert parse_yaml("\ufeffa: 1\n".encode(), "t") == {"a": 1}  # a UTF-8 byte-order mark is fine


@pytest.mark.parametrize(
    "text, message",
    [
        (b"a: 1\na: 2\n", "line 2, column 1: duplicate key 'a'"),
        (b"m: {x: 1, y: 2, x: 3}\n", "duplicate key 'x'"),
        (b"a: \xff\n", "not UTF-8 text (byte 0xff at offset 3)"),
        (b"a: [1, 2\n", "not valid YAML (line"),
        (b"a: \x07\n", "not valid YAML"),
        (b"a: !!python/object/apply:os.system [echo]\n", "could not determine a constructor"),
        (b"a: " + b"9" * 5000 + b"\n", "an integer with too many digits"),
        (b"a: &x [*x]\n", "recursive alias"),
        (b"a: " + b"[" * 10_000 + b"]" * 10_000 + b"\n", f"nested deeper than {MAX_DEPTH} levels"),
    ],
)
def test_malformed_yaml_is_a_user_error_naming_the_file(text: bytes, message: str) -> None:
    with pytest.raises(UserError, match="^f.yaml: ") as e:
        parse_yaml(text, "f.yaml")
    assert message in str(e.value) and "\n" not in str(e.value)


def test_alias_bombs_and_deep_block_nesting_are_refused_at_once() -> None:
    levels = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, 9):
        levels.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    bomb = ("\n".join(levels) + "\n").encode()  # 9**9 strings when expanded
    t0 = time.perf_counter()
    with pytest.raises(UserError, match="values with aliases expanded"):
        parse_yaml(bomb, "bomb.yaml")
    many = "a: &a 1\nb: [" + ", ".join(["*a"] * (MAX_ALIASES + 1)) + "]\n"
    with pytest.raises(UserError, match=f"more than {MAX_ALIASES} aliases"):
        parse_yaml(many.encode(), "many.yaml")
    deep = "".join("  " * i + f"k{i}:\n" for i in range(200)) + "  " * 200 + "v: 1\n"
    with pytest.raises(UserError, match="nested deeper"):
        parse_yaml(deep.encode(), "deep.yaml")
    assert time.perf_counter() - t0 < 2.0
    # a few aliases, the YAML way of not repeating oneself, still work
    assert parse_yaml(b"p: &p [1, 2, 3]\nq: *p\n", "ok.yaml") == {"p": [1, 2, 3], "q": [1, 2, 3]}


def test_read_yaml_files(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="no such file"):
        read_yaml(tmp_path / "none.yaml")
    with pytest.raises(UserError, match="not a regular file"):
        read_yaml(tmp_path)
    f = tmp_path / "list.yaml"
    f.write_text("- 1\n- 2\n")
    assert read_yaml(f) == [1, 2]
    with pytest.raises(UserError, match="expected a YAML mapping at the top level, got a list of 2 values"):
        load(Outer, f)


@pytest.mark.parametrize(
    "data, message",
    [
        ({}, "f.yaml: inner: missing (required)"),
        ({"inner": {}}, "f.yaml: inner.name: missing (required)"),
        ({"inner": {"name": ["a", "b"]}}, "f.yaml: inner.name: expected a string, got a list of 2 values"),
        ({"inner": {"name": {"a": 1}}}, "f.yaml: inner.name: expected a string, got a mapping of 1 key"),
        ({"inner": {"name": "x", "value": float("nan")}}, "inner.value: must be a finite number, got nan"),
        ({"inner": {"name": "x", "value": float("inf")}}, "inner.value: must be a finite number, got inf"),
        ({"inner": {"name": "x", "value": 1e300}}, "inner.value: 1e+300 is out of range"),
        ({"inner": {"name": "x"}, "count": 10**15}, "count: 1e+15 is out of range"),
        ({"inner": {"name": "x"}, "count": 2.0}, "count: expected an integer, got 2.0"),
        ({"inner": {"name": "x"}, "items": [1.0, float("-inf")]}, r"items[1]: must be a finite number"),
        ({"inner": {"name": "x"}, "cuont": 1}, "f.yaml: unknown key 'cuont' (known: count, inner, items)"),
    ],
)
def test_from_dict_names_the_file_the_key_and_the_rule(data: dict, message: str) -> None:
    with pytest.raises(UserError) as e:
        from_dict(Outer, data, "f.yaml")
    assert message in str(e.value)


def test_from_dict_builds_nested_dataclasses() -> None:
    got = from_dict(Outer, {"inner": {"name": "x", "value": 2}, "items": [1, 2.5]}, "f.yaml")
    assert got == Outer(Inner("x", 2.0), 3, [1.0, 2.5])
