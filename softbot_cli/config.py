"""Typed configuration: dataclasses built from YAML/dicts with validation.

Every YAML file the package reads (experiment, rig, sweep, calibration, registration points)
takes one path: `read_yaml` (bytes -> UTF-8 check -> a safe loader that refuses duplicate keys,
more than a few aliases and deep nesting) and then `from_dict(Cls, data, where)`, which builds a
(possibly nested) dataclass and raises `UserError` naming the file, the dotted key and the rule
for unknown and missing keys, wrong types, numbers that are not finite or beyond any sensible
magnitude, and failed range checks. Range checks live in each dataclass's `__post_init__` and
raise `ConfigValueError(key, message)`; `from_dict` prefixes the path.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import types
import typing
from pathlib import Path
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

import yaml

from softbot_cli.errors import UserError

T = TypeVar("T")

#: No configuration number is anywhere near this large: a bigger one is a typo or an attack,
#: and would overflow later (an exponent in a loop count, a sleep of 1e300 s).
MAX_MAGNITUDE = 1e12


class ConfigValueError(ValueError):
    """Raised by a dataclass's __post_init__: `key` is relative to that dataclass."""

    def __init__(self, key: str, message: str):
        super().__init__(message)
        self.key = key
        self.message = message


def check(cond: bool, key: str, message: str) -> None:
    """Range-check helper for __post_init__."""
    if not cond:
        raise ConfigValueError(key, message)


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _kind(value: Any) -> str:
    """A short description of a YAML value for messages (never the whole of a large value)."""
    if isinstance(value, dict):
        return f"a mapping of {len(value)} key{'s' if len(value) != 1 else ''}"
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)} value{'s' if len(value) != 1 else ''}"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _number(value: Any, key: str, where: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise UserError(f"{where}: {key}: must be a finite number, got {value!r}")
    if abs(value) > MAX_MAGNITUDE:
        raise UserError(f"{where}: {key}: {value:.3g} is out of range (magnitude at most {MAX_MAGNITUDE:.0e})")


def _convert(tp: Any, value: Any, key: str, where: str) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin is typing.Union or origin is types.UnionType:
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(a, value, key, where)
            except UserError as e:
                errors.append(str(e))
        raise UserError(errors[0] if errors else f"{where}: {key}: bad value {value!r}")
    if origin is typing.Literal:
        if isinstance(value, (dict, list)) or value not in get_args(tp):
            allowed = ", ".join(repr(a) for a in get_args(tp))
            raise UserError(f"{where}: {key}: {_kind(value)} is not one of {allowed}")
        return value
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise UserError(f"{where}: {key}: expected a mapping, got {_kind(value)}")
        return from_dict(tp, value, where, prefix=key)
    if origin in (tuple, list):
        args = get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise UserError(f"{where}: {key}: expected a list, got {_kind(value)}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise UserError(f"{where}: {key}: expected {len(args)} values, got {len(value)}")
            items = [_convert(a, v, f"{key}[{i}]", where) for i, (a, v) in enumerate(zip(args, value))]
        else:
            a = args[0] if args else Any
            items = [_convert(a, v, f"{key}[{i}]", where) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise UserError(f"{where}: {key}: expected a mapping, got {_kind(value)}")
        ka, va = get_args(tp) or (Any, Any)
        return {_convert(ka, k, key, where): _convert(va, v, _join(key, str(k)), where) for k, v in value.items()}
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UserError(f"{where}: {key}: expected a number, got {_kind(value)}")
        _number(value, key, where)
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise UserError(f"{where}: {key}: expected an integer, got {_kind(value)}")
        _number(value, key, where)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise UserError(f"{where}: {key}: expected true or false, got {_kind(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise UserError(f"{where}: {key}: expected a string, got {_kind(value)}")
        return value
    return value


def from_dict(cls: type[T], data: dict[str, Any] | None, where: str = "config", prefix: str = "") -> T:
    """Build dataclass `cls` from `data`, validating keys, types and ranges."""
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise UserError(f"{where}: {prefix or 'top level'}: expected a mapping, got {_kind(data)}")
    hints = _type_hints(cls)  # type: ignore[arg-type]  # a class is hashable
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = [k for k in data if k not in fields]
    if unknown:
        known = ", ".join(sorted(fields))
        raise UserError(f"{where}: unknown key '{_join(prefix, str(unknown[0])[:60])}' (known: {known})")
    missing = [n for n, f in fields.items() if n not in data and _required(f)]
    if missing:
        raise UserError(f"{where}: {_join(prefix, missing[0])}: missing (required)")
    kwargs = {k: _convert(hints[k], v, _join(prefix, k), where) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigValueError as e:
        bad = getattr(e, "key", "")
        raise UserError(f"{where}: {_join(prefix, bad)}: {e.message}") from None


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    """The resolved field types of a dataclass (resolving them compiles every annotation: once)."""
    return get_type_hints(cls)


def _required(f: dataclasses.Field[Any]) -> bool:
    return f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING


def to_dict(obj: Any) -> Any:
    """Plain-data view of a config dataclass (for logs and JSON)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): to_dict(v) for k, v in obj.items()}
    if hasattr(obj, "tolist"):
        return obj.tolist()
    return obj


# --------------------------------------------------------------------------------------------
# reading YAML: the one path every file of the package takes
# --------------------------------------------------------------------------------------------

MAX_FILE_BYTES = 4 * 1024 * 1024  # no configuration, calibration or points file is this large
MAX_ALIASES = 100  # aliases (*name) per file
MAX_NODES = 200_000  # nodes of the document with every alias expanded
MAX_DEPTH = 40  # nesting of mappings and lists, aliases expanded

_FLOAT_12 = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)?\.[0-9_]*(?:[eE][-+]?[0-9]+)?|[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+)$"""
)


class _LimitError(yaml.MarkedYAMLError):
    """A document beyond the loader's budget (aliases, size, nesting) or with a duplicate key."""


class _Loader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses duplicate keys, more than MAX_ALIASES aliases and nesting
    deeper than MAX_DEPTH, and that also reads YAML 1.2 floats without a dot (`1e3`, `2.5e-3`)."""

    def __init__(self, stream: str):
        super().__init__(stream)
        self._aliases = 0
        self._depth = 0

    def fetch_flow_collection_start(self, token_class: Any) -> None:
        super().fetch_flow_collection_start(token_class)  # type: ignore[misc]
        if self.flow_level > MAX_DEPTH:  # the scanner's look-ahead is quadratic in this depth
            raise _LimitError(problem=f"nested deeper than {MAX_DEPTH} levels", problem_mark=self.get_mark())

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                mark = self.peek_event().start_mark
                raise _LimitError(problem=f"more than {MAX_ALIASES} aliases", problem_mark=mark)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise _LimitError(problem=f"nested deeper than {MAX_DEPTH} levels", problem_mark=mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: set[Any] = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    duplicate = key in seen
                    seen.add(key)
                except TypeError:
                    continue  # an unhashable key: the base class reports it
                if duplicate:
                    raise _LimitError(problem=f"duplicate key {key!r}", problem_mark=key_node.start_mark)
        return super().construct_mapping(node, deep)


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789."))


def _expanded(node: Any, memo: dict[int, tuple[int, int] | None], max_nodes: int) -> tuple[int, int]:
    """(nodes, depth) of `node` with every alias expanded; _LimitError on a recursive alias."""
    key = id(node)
    if key in memo:
        got = memo[key]
        if got is None:
            raise _LimitError(problem="recursive alias (a node that contains itself)", problem_mark=node.start_mark)
        return got
    memo[key] = None
    children: list[Any] = []
    if isinstance(node, yaml.SequenceNode):
        children = node.value
    elif isinstance(node, yaml.MappingNode):
        children = [n for pair in node.value for n in pair]
    size, depth = 1, 0
    for child in children:
        s, d = _expanded(child, memo, max_nodes)
        size, depth = size + s, max(depth, d)
        if size > max_nodes:
            raise _LimitError(
                problem=f"more than {max_nodes} values with aliases expanded", problem_mark=node.start_mark
            )
    memo[key] = (size, depth + 1)
    if depth + 1 > MAX_DEPTH:
        raise _LimitError(
            problem=f"nested deeper than {MAX_DEPTH} levels (aliases expanded)", problem_mark=node.start_mark
        )
    return size, depth + 1


def _yaml_problem(e: yaml.YAMLError) -> str:
    mark = getattr(e, "problem_mark", None)
    problem = getattr(e, "problem", None) or getattr(e, "reason", None) or "syntax error"
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return f"{where}{' '.join(str(problem).split())}"


def parse_yaml(text: bytes | str, where: str, *, max_bytes: int = MAX_FILE_BYTES, max_nodes: int = MAX_NODES) -> Any:
    """YAML bytes or text -> plain data, through the one safe path: UTF-8 check, no duplicate
    keys, at most MAX_ALIASES aliases, `max_nodes` values and MAX_DEPTH levels. UserError naming
    `where` (and the line) otherwise. (The larger budgets are for the files softbot writes for
    itself, e.g. the index of a large sweep.)"""
    if isinstance(text, bytes):
        if len(text) > max_bytes:
            raise UserError(f"{where}: larger than {max_bytes // (1024 * 1024)} MiB: not a softbot YAML file")
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as e:
            raise UserError(f"{where}: not UTF-8 text (byte 0x{text[e.start]:02x} at offset {e.start})") from None
    try:
        loader = _Loader(text)
    except yaml.YAMLError as e:  # a character YAML does not allow
        raise UserError(f"{where}: not valid YAML ({_yaml_problem(e)})") from None
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded(node, {}, max_nodes)
        return loader.construct_document(node)
    except yaml.YAMLError as e:
        raise UserError(f"{where}: not valid YAML ({_yaml_problem(e)})") from None
    except (ValueError, OverflowError, RecursionError) as e:  # e.g. an integer of 5000 digits
        text = " ".join(str(e).split())
        reason = "an integer with too many digits" if "integer string conversion" in text else text[:160]
        raise UserError(f"{where}: not valid YAML ({reason})") from None
    finally:
        loader.dispose()


def read_yaml(path: str | Path, *, max_bytes: int = MAX_FILE_BYTES, max_nodes: int = MAX_NODES) -> Any:
    """The plain data of YAML file `path` (None when it is empty); UserError naming the file."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{p}: no such file" if not p.exists() else f"{p}: not a regular file")
    try:
        with open(p, "rb") as f:
            raw = f.read(max_bytes + 1)
    except OSError as e:
        raise UserError(f"{p}: cannot read ({e.strerror or e})") from None
    return parse_yaml(raw, str(p), max_bytes=max_bytes, max_nodes=max_nodes)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """A YAML file whose top level is a mapping ({} when the file is empty)."""
    data = read_yaml(path)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a YAML mapping at the top level, got {_kind(data)}")
    return data


def load(cls: type[T], path: str | Path) -> T:
    """Load dataclass `cls` from a YAML file: read_yaml, then from_dict (every error names the
    file, the key and the rule)."""
    return from_dict(cls, load_yaml(path), where=str(path))
