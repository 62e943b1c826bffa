"""MCAP run logs (docs/design.md §16): one file per run, JSON messages with JSON Schemas, crash safe.

Layout (the contract with the run loop; fields may be added, none removed):

- ``/meta`` (once, first, t = 0): softbot_version, created (ISO time), command (argv), experiment
  (exp1|exp2|exp3), loop (open|closed), plant (dict with "kind": virtual|reduced|hardware),
  n_modules, seed, dt, protocol (dict; "laps"), controller (dict; "kp", "ki" as 3-lists),
  calibration (dict; "young_kpa"), model (dict) — free-form otherwise.
- ``/desired``: t, step, x, y, z, trajectory, lap, point, scored, phase, hold_last.
- position topics ``/input`` (y_u), ``/simulated`` (model tip), ``/measured`` (tracker tip),
  ``/truth`` (noise-free tip), and for each of the robot's other trackers ``/simulated/<name>``,
  ``/measured/<name>``, ``/truth/<name>`` (the paper's two modules: ``middle``; three modules:
  ``junction-1``, ``junction-2``): t, step, x, y, z. A step where the tracker missed has no
  ``/measured`` message.
- ``/pressure/command``, ``/pressure/applied``: t, step, kpa (one value per pair, kPa).
- ``/events``: t, step, event (experiment_start, trajectory_start, lap_start, point_start, hold_end,
  tracker_missing, unreachable, fault, interrupted, experiment_end) and free fields.
- ``/solver``: t, step, newton_iterations, residual, qp_status, saturated, unreachable, step_ms, and
  for simulated plants plant_newton_iterations.
- ``/error``: t, step, tip_mm (|measured − desired|, null when the tracker missed), truth_mm
  (simulated plants: |truth − desired|).
- the 3D scene (experiment/scene.py) in Foxglove's well-known types with their official schemas,
  written by `LogWriter.write_foxglove` (no ``t`` added, compact JSON): ``/tf``
  (foxglove.FrameTransforms), ``/backbone/model`` (foxglove.PosesInFrame), ``/scene/robot``,
  ``/scene/points``, ``/scene/path``, ``/scene/trail`` (foxglove.SceneUpdate).

Units: mm, kPa, s. ``log_time`` = ``publish_time`` = run time in ns (round(t·1e9)). Non-finite
floats are written as JSON ``null`` (JSON has no NaN) and read back as NaN in position arrays.

Crash safety. mcap's default writer keeps a 1 MiB chunk in memory, so a process killed mid-run
would leave only the header. `LogWriter.flush()` (call it once per control step) closes the chunk
in progress — one small zstd chunk per step, still indexed for Foxglove — and flushes the file
object, so a SIGKILL loses at most the step being written. ``fsync=True`` additionally forces the
bytes to the disk at each flush (protects against a power cut / OS crash, not needed against a
killed process; measured 2.7 ms per step on an ext4 VM disk against 0.16 ms without; a hardware run
may want it, simulated runs do not need it).

Reading (`read_log`) parses the MCAP record framing itself (the record bodies with mcap's record
classes), so it knows the byte offset of every record: a file cut short (no footer, or a partial
last record) is read up to its last complete record and flagged ``truncated``; a record whose
framing is intact but whose content is damaged (e.g. a chunk failing its CRC) is skipped and
named in ``problems``; damaged framing (an impossible record length) ends reading there, also
flagged ``truncated``. The input file is only ever opened for reading.
"""

from __future__ import annotations

import datetime as _dt
import io
import json
import math
import os
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from softbot_cli.errors import UserError
from softbot_cli.logs import foxglove

MCAP_MAGIC = b"\x89MCAP0\r\n"

# ---------------------------------------------------------------------------------------------
# Schemas: one table, the single place where the message layout is written down.
# ---------------------------------------------------------------------------------------------

_NUM = {"type": ["number", "null"]}
_INT = {"type": "integer"}
_BASE = {"t": {"type": "number", "description": "run time (s)"}, "step": {**_INT, "description": "control step"}}
_XYZ = {
    "x": {**_NUM, "description": "mm, experiment frame"},
    "y": {**_NUM, "description": "mm, experiment frame"},
    "z": {**_NUM, "description": "mm, experiment frame"},
}


def _object(title: str, props: Mapping[str, Any], required: Iterable[str]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": dict(props), "required": list(required)}


POSITION_TOPICS: tuple[str, ...] = (
    "/desired",
    "/input",
    "/simulated",
    "/measured",
    "/measured/middle",
    "/simulated/middle",
    "/truth",
    "/truth/middle",
)

#: the position topics of the trackers other than the tip: /<kind>/<tracker name>
TRACKER_KINDS: tuple[str, ...] = ("measured", "simulated", "truth")


def tracker_topic(topic: str) -> tuple[str, str] | None:
    """(kind, tracker name) of a tracker's position topic (/measured/junction-1), else None."""
    parts = topic.split("/")
    if len(parts) == 3 and not parts[0] and parts[1] in TRACKER_KINDS and parts[2]:
        return parts[1], parts[2]
    return None


_POSITION_SCHEMA = _object("softbot_cli.Position", {**_BASE, **_XYZ}, ["t", "step", "x", "y", "z"])
_PRESSURE_SCHEMA = _object(
    "softbot_cli.Pressure",
    {**_BASE, "kpa": {"type": "array", "items": _NUM, "description": "kPa, one value per chamber pair"}},
    ["t", "step", "kpa"],
)

TOPIC_SCHEMAS: dict[str, dict[str, Any]] = {
    "/meta": _object(
        "softbot_cli.Meta",
        {
            "softbot_version": {"type": "string"},
            "created": {"type": "string", "description": "ISO 8601 time the run started"},
            "command": {"type": "array", "items": {"type": "string"}},
            "experiment": {"type": "string", "enum": ["exp1", "exp2", "exp3", "identify"]},
            "loop": {"type": "string", "enum": ["open", "closed"]},
            "plant": {"type": "object", "properties": {"kind": {"type": "string"}}},
            "n_modules": _INT,
            "seed": {"type": ["integer", "null"]},
            "dt": {"type": "number", "description": "control period (s)"},
            "protocol": {"type": "object"},
            "controller": {"type": "object"},
            "calibration": {"type": "object"},
            "model": {"type": "object"},
        },
        ["experiment", "loop", "plant"],
    ),
    "/desired": _object(
        "softbot_cli.Desired",
        {
            **_BASE,
            **_XYZ,
            "trajectory": {"type": "string", "description": "C30, C40, R20, R30, C80, R60, points"},
            "lap": {**_INT, "description": "lap (exp2/3) or repetition of the point table (exp1)"},
            "point": {"type": ["integer", "null"], "description": "index in the point table (exp1) or step in the lap"},
            "scored": {"type": "boolean", "description": "false during the lead-in"},
            "phase": {"type": "string"},
            "hold_last": {"type": "boolean", "description": "last step of a point's hold (exp1)"},
        },
        ["t", "step", "x", "y", "z"],
    ),
    **{topic: _POSITION_SCHEMA for topic in POSITION_TOPICS if topic != "/desired"},
    "/pressure/command": _PRESSURE_SCHEMA,
    "/pressure/applied": _PRESSURE_SCHEMA,
    "/events": _object("softbot_cli.Event", {**_BASE, "event": {"type": "string"}}, ["t", "step", "event"]),
    "/error": _object(
        "softbot_cli.Error",
        {
            **_BASE,
            "tip_mm": {**_NUM, "description": "|measured − desired| tip (null: the tracker missed)"},
            "truth_mm": {**_NUM, "description": "simulated plants: |noise-free − desired| tip"},
        },
        ["t", "step", "tip_mm"],
    ),
    "/solver": _object(
        "softbot_cli.Solver",
        {
            **_BASE,
            "newton_iterations": _INT,
            "residual": _NUM,
            "qp_status": {"type": "string"},
            "saturated": {"type": "boolean"},
            "unreachable": {"type": "boolean"},
            "plant_newton_iterations": {**_INT, "description": "simulated plants: Newton iterations of their solve"},
            "step_ms": {"type": "object", "additionalProperties": _NUM, "description": "wall time per stage (ms)"},
        },
        ["t", "step"],
    ),
}

EVENTS = (
    "experiment_start",
    "trajectory_start",
    "lap_start",
    "point_start",
    "hold_start",
    "hold_end",
    "tracker_missing",
    "unreachable",
    "fault",
    "interrupted",
    "error",
    "vented",
    "experiment_end",
)


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------


def new_log_path(directory: str | Path, stem: str, when: _dt.datetime | None = None) -> Path:
    """A fresh ``directory/stem-YYYYmmdd-HHMMSS.mcap`` (``-1``, ``-2`` … appended if taken).

    The directory is created. The name is free when returned; `LogWriter` opens it with exclusive
    creation, so a concurrent run that takes the same name in between makes it fail, never
    overwrite (`LogWriter.create_new` retries with the next suffix instead).
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    stamp = (when or _dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = f"{stem}-{stamp}"
    candidate = d / f"{base}.mcap"
    k = 0
    while candidate.exists():
        k += 1
        candidate = d / f"{base}-{k}.mcap"
    return candidate


def _plain(value: Any) -> Any:
    """JSON-ready copy: numpy arrays/scalars to Python, non-finite floats to None, paths to str."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else None
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, Path):
        return str(value)
    return str(value)


def _ns(t: float) -> int:
    ns = round(float(t) * 1e9)
    if ns < 0:
        raise ValueError(f"log time must be >= 0 s, got {t}")
    return ns


def topic_schema(topic: str, schema: Mapping[str, Any] | None = None) -> tuple[str, bytes]:
    """The schema name and JSON a log registers for `topic`: `schema` (a JSON Schema dict) if
    given, else the topic's own (`TOPIC_SCHEMAS`, or a tracker's position); unknown topics fail."""
    sch = schema if schema is not None else TOPIC_SCHEMAS.get(topic)
    if sch is None and tracker_topic(topic) is not None:
        sch = _POSITION_SCHEMA
    if sch is None:
        raise ValueError(f"unknown log topic {topic!r} (known: {', '.join(TOPIC_SCHEMAS)}); pass schema= for a new one")
    return str(sch.get("title", "softbot" + topic.replace("/", "."))), json.dumps(sch).encode()


class LogTap(Protocol):
    """Receives every message as it is written and every flush, on the writing thread (both must
    return at once)."""

    def message(self, topic: str, schema_name: str, schema: bytes, log_time_ns: int, data: bytes) -> None:
        """One message: topic, schema name, schema (JSON bytes), log time (ns), the encoded message."""

    def flush(self) -> None:
        """The messages since the last flush are complete (a control step)."""


class LogWriter:
    """Incremental MCAP writer for one run.

    >>> with LogWriter(path, meta) as log:            # writes /meta at t = 0 and flushes
    ...     log.write("/desired", t, {"step": k, "x": ..., ...})
    ...     log.flush()                               # once per control step

    ``meta`` gets ``softbot_version`` and ``created`` filled in when missing. An existing file is
    refused (`UserError`) unless ``force``. ``write`` registers a topic's schema and channel on
    first use; topics outside `TOPIC_SCHEMAS` need ``schema=`` (a JSON Schema dict), so a typo
    in a topic name fails loudly instead of creating a stray channel. ``close()`` (idempotent;
    also on leaving the ``with`` block, exception or not) writes the summary and footer.
    ``tap`` (optional) gets every message as written (`LogTap`), /meta included.
    """

    def __init__(
        self,
        path: str | Path,
        meta: Mapping[str, Any],
        force: bool = False,
        fsync: bool = False,
        tap: LogTap | None = None,
    ):
        from mcap.well_known import MessageEncoding, SchemaEncoding
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self._fsync = fsync
        self._closed = True
        if not force and self.path.exists():
            raise UserError(f"{self.path}: log file exists (use --force to overwrite)")
        if not self.path.parent.is_dir():
            raise UserError(f"{self.path.parent}: no such directory")
        try:
            self._file = open(self.path, "wb" if force else "xb")
        except FileExistsError:
            raise UserError(f"{self.path}: log file exists (use --force to overwrite)") from None
        except OSError as e:
            raise UserError(f"{self.path}: cannot create log file ({e.strerror})") from None
        try:
            import zstandard  # noqa: F401  (mcap's zstd needs it)

            compression = CompressionType.ZSTD
        except ImportError:  # pragma: no cover - zstandard ships with mcap
            compression = CompressionType.NONE
        # mcap >= 1.2 has Writer.flush() (closes the chunk in progress). Older versions: no chunks,
        # every record goes straight to the file and we flush the file object ourselves.
        self._chunked = hasattr(Writer, "flush")
        self._writer = Writer(
            self._file,
            compression=compression if self._chunked else CompressionType.NONE,
            use_chunking=self._chunked,
        )
        self._encoding = MessageEncoding.JSON
        self._schema_encoding = SchemaEncoding.JSONSchema
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, tuple[str, bytes]] = {}  # topic -> (schema name, schema JSON)
        self._tap = tap
        self._writer.start(profile="", library=f"softbot {_version()}")
        self._closed = False
        full_meta = {
            "softbot_version": _version(),
            "created": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
        }
        full_meta.update(meta)
        self.meta = _plain(full_meta)
        self.write("/meta", 0.0, self.meta)
        self.flush()

    @classmethod
    def create_new(cls, directory: str | Path, stem: str, meta: Mapping[str, Any], fsync: bool = False) -> LogWriter:
        """Open a log under a fresh name from `new_log_path`, retrying if a concurrent run took it."""
        for _ in range(1000):
            try:
                return cls(new_log_path(directory, stem), meta, fsync=fsync)
            except UserError:
                if not Path(directory).is_dir():
                    raise
        raise UserError(f"{directory}: could not find a free log name for {stem}")

    def _channel(self, topic: str, schema: Mapping[str, Any] | None) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            name, data = topic_schema(topic, schema)
            sid = self._writer.register_schema(name, self._schema_encoding, data)
            cid = self._writer.register_channel(topic, self._encoding, sid)
            self._channels[topic] = cid
            self._schemas[topic] = (name, data)
        return cid

    def write(self, topic: str, t: float, msg: Mapping[str, Any], schema: Mapping[str, Any] | None = None) -> None:
        """Add one message at run time ``t`` (s); ``msg["t"]`` is set to ``t`` if absent."""
        body = _plain(msg)
        if topic != "/meta":
            body = {"t": float(t), **body}
        self._add(topic, t, body, schema, None)

    def write_foxglove(self, topic: str, t: float, msg: Mapping[str, Any], schema_name: str) -> None:
        """Add a message of one of Foxglove's well-known types (`softbot_cli.logs.foxglove`, e.g.
        "foxglove.SceneUpdate") at run time ``t``: as built by its JSON-ready builders (no ``t``
        field added), compact JSON."""
        self._add(topic, t, msg, foxglove.schema(schema_name), (",", ":"))

    def _add(
        self, topic: str, t: float, body: Any, schema: Mapping[str, Any] | None, separators: tuple[str, str] | None
    ) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: log is closed")
        cid = self._channel(topic, schema)
        ns = _ns(t)
        data = json.dumps(body, allow_nan=False, separators=separators).encode()
        self._writer.add_message(cid, log_time=ns, data=data, publish_time=ns)
        if self._tap is not None:
            name, sch = self._schemas[topic]
            self._tap.message(topic, name, sch, ns, data)

    def flush(self) -> None:
        """Make everything written so far readable after a crash (call once per step)."""
        if self._closed:
            return
        if self._chunked:
            self._writer.flush()
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        if self._tap is not None:
            self._tap.flush()

    def close(self) -> None:
        """Write the summary and footer and close the file; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
            self._file.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _version() -> str:
    from softbot_cli import __version__

    return __version__


# ---------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------


@dataclass
class PositionSeries:
    """Samples of one position topic, in log order: t (n,) s, step (n,), xyz (n, 3) mm (NaN = null)."""

    t: NDArray[np.float64]
    step: NDArray[np.int64]
    xyz: NDArray[np.float64]

    @staticmethod
    def empty() -> PositionSeries:
        return PositionSeries(np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros((0, 3)))

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class RunLog:
    """A run log read back.

    ``messages``: every softbot topic's decoded messages in log order (``/meta`` excluded);
    ``positions``: the position topics (including ``/desired``) as arrays; ``truncated``: reading
    stopped before the footer (file cut short, or its framing is damaged); ``problems``: what was
    skipped or where reading stopped, one line each; ``last_time``: the latest message time (s).
    """

    path: Path
    meta: dict[str, Any]
    messages: dict[str, list[dict[str, Any]]]
    positions: dict[str, PositionSeries]
    events: list[dict[str, Any]]
    truncated: bool
    last_time: float
    problems: list[str] = field(default_factory=list)
    n_messages: int = 0

    @property
    def experiment(self) -> str:
        return str(self.meta.get("experiment", "?"))

    @property
    def loop(self) -> str:
        return str(self.meta.get("loop", "?"))

    @property
    def plant(self) -> str:
        plant = self.meta.get("plant")
        if isinstance(plant, dict):
            return str(plant.get("kind", "?"))
        return str(plant) if plant is not None else "?"

    @property
    def last_step(self) -> int | None:
        steps = [int(s[-1]) for s in (p.step for p in self.positions.values()) if len(s)]
        return max(steps) if steps else None


def position_arrays(runlog: RunLog, topic: str) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """(t, step, xyz) of a position topic; empty arrays if the log has none."""
    series = runlog.positions.get(topic) or PositionSeries.empty()
    return series.t, series.step, series.xyz


class _Scan:
    """Result of walking the MCAP records of a file."""

    def __init__(self) -> None:
        self.channels: dict[int, str] = {}
        self.encodings: dict[int, str] = {}
        self.messages: list[tuple[int, int, bytes]] = []  # (channel id, log_time, data)
        self.footer = False
        self.truncated = False
        self.problems: list[str] = []


def _scan_records(data: bytes, name: str) -> _Scan:
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap.records import Channel, Chunk, Message
    from mcap.stream_reader import breakup_chunk

    scan = _Scan()
    size = len(data)
    pos = len(MCAP_MAGIC)
    known = {int(op) for op in Opcode}

    def take(records: Iterable[Any]) -> None:
        for rec in records:
            if isinstance(rec, Channel):
                scan.channels[rec.id] = rec.topic
                scan.encodings[rec.id] = rec.message_encoding
            elif isinstance(rec, Message):
                scan.messages.append((rec.channel_id, rec.log_time, rec.data))

    while True:
        if pos == size:
            scan.truncated = True
            scan.problems.append(f"file ends after {size} bytes without the MCAP footer")
            break
        if pos + 9 > size:
            scan.truncated = True
            scan.problems.append(f"file ends inside a record header at byte {pos}")
            break
        opcode, length = struct.unpack_from("<BQ", data, pos)
        body_start = pos + 9
        private = opcode >= 0x80  # user-defined records: skipped, as the MCAP spec asks
        if not private and (opcode not in known or opcode == Opcode.HEADER and pos != len(MCAP_MAGIC)):
            scan.truncated = True
            scan.problems.append(f"damaged record framing at byte {pos} (opcode 0x{opcode:02x}); read up to there")
            break
        if body_start + length > size:
            scan.truncated = True
            if data[-8:] == MCAP_MAGIC and opcode != Opcode.FOOTER:
                scan.problems.append(f"damaged record length at byte {pos}; read up to there")
            else:
                scan.problems.append(f"file ends inside a record at byte {pos} (cut short)")
            break
        body = data[body_start : body_start + length]
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.CHANNEL:
                take([Channel.read(stream)])
            elif opcode == Opcode.MESSAGE:
                take([Message.read(stream, length)])
            elif opcode == Opcode.CHUNK:
                chunk = Chunk.read(stream)
                take(breakup_chunk(chunk, validate_crc=True))
            elif opcode == Opcode.FOOTER:
                scan.footer = True
                if data[body_start + length : body_start + length + len(MCAP_MAGIC)] != MCAP_MAGIC:
                    scan.truncated = True
                    scan.problems.append("file ends inside the closing MCAP magic (cut short after the footer)")
                break
        except Exception as e:  # any decoding failure: the record's content is damaged
            scan.problems.append(
                f"skipped a damaged {Opcode(opcode).name.lower()} record at byte {pos} ({type(e).__name__})"
            )
        pos = body_start + length
    return scan


def read_log(path: str | Path) -> RunLog:
    """Read a softbot run log, complete or cut short. Raises `UserError` for a file that is not a
    softbot log (missing, empty, not MCAP, no softbot topics, no /meta)."""
    p = Path(path)
    if not p.exists():
        raise UserError(f"{p}: no such file")
    if p.is_dir():
        raise UserError(f"{p}: is a directory, expected an .mcap run log")
    try:
        with open(p, "rb") as f:
            data = f.read()
    except OSError as e:
        raise UserError(f"{p}: cannot read ({e.strerror})") from None
    if not data:
        raise UserError(f"{p}: empty file, not an MCAP run log")
    if not data.startswith(MCAP_MAGIC):
        raise UserError(f"{p}: not an MCAP file (bad magic bytes)")
    scan = _scan_records(data, str(p))

    topics = set(scan.channels.values())
    ours = topics & set(TOPIC_SCHEMAS)
    if not ours:
        found = ", ".join(sorted(topics)[:5]) or "no channels"
        raise UserError(f"{p}: MCAP file without softbot topics ({found}); not a softbot run log")

    meta: dict[str, Any] | None = None
    messages: dict[str, list[dict[str, Any]]] = {}
    problems = list(scan.problems)
    bad_json = 0
    last_ns = 0
    for cid, log_time, raw in scan.messages:
        topic = scan.channels.get(cid)
        if topic is None or scan.encodings.get(cid) != "json":
            continue
        try:
            msg = json.loads(raw)
        except ValueError:
            bad_json = bad_json + 1
            continue
        if not isinstance(msg, dict):
            bad_json = bad_json + 1
            continue
        if topic == "/meta":
            if meta is None:
                meta = msg
            continue
        last_ns = max(last_ns, log_time)
        messages.setdefault(topic, []).append(msg)
    if bad_json:
        problems.append(f"skipped {bad_json} message(s) that are not JSON objects")
    if meta is None:
        raise UserError(f"{p}: no /meta message (not a softbot run log, or damaged at its start)")

    named = [topic for topic in messages if topic not in POSITION_TOPICS and tracker_topic(topic)]
    positions = {topic: _positions(messages[topic]) for topic in (*POSITION_TOPICS, *named) if topic in messages}
    n = sum(len(v) for v in messages.values())
    return RunLog(
        path=p,
        meta=meta,
        messages=messages,
        positions=positions,
        events=messages.get("/events", []),
        truncated=scan.truncated or not scan.footer,
        last_time=last_ns / 1e9,
        problems=problems,
        n_messages=n,
    )


def _float(v: Any) -> float:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def _positions(msgs: list[dict[str, Any]]) -> PositionSeries:
    t = np.array([_float(m.get("t")) for m in msgs], dtype=float)
    step = np.array([int(m.get("step", -1)) if isinstance(m.get("step"), int) else -1 for m in msgs], dtype=np.int64)
    xyz = np.array([[_float(m.get("x")), _float(m.get("y")), _float(m.get("z"))] for m in msgs], dtype=float).reshape(
        -1, 3
    )
    return PositionSeries(t, step, xyz)


# ---------------------------------------------------------------------------------------------
# Synthetic logs (tests, demos of `softbot report` without the physics)
# ---------------------------------------------------------------------------------------------
