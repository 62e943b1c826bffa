"""MCAP run logs: round trip, naming, refusal to overwrite, crash safety, damaged and foreign files."""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softbot_cli.errors import UserError
from softbot_cli.experiment.synthetic import write_synthetic_log
from softbot_cli.logs.mcap import (
    MCAP_MAGIC,
    TOPIC_SCHEMAS,
    LogWriter,
    new_log_path,
    position_arrays,
    read_log,
)

REPO = Path(__file__).resolve().parents[1]

META = {
    "command": ["softbot", "run", "exp2"],
    "experiment": "exp2",
    "loop": "closed",
    "plant": {"kind": "virtual", "tilt_deg": 1.0},
    "n_modules": 1,
    "seed": 7,
    "dt": 0.1,
    "protocol": {"laps": 10},
    "controller": {"kp": [0.5, 0.5, 0.5], "ki": [0.1, 0.1, 0.1]},
    "calibration": {"young_kpa": 83.0},
    "model": {"frames": 11},
}


def _write_steps(path: Path, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    truth = {
        "desired": rng.normal(0, 10, (n, 3)),
        "measured": rng.normal(0, 10, (n, 3)),
        "kpa": rng.uniform(0, 250, (n, 3)),
    }
    with LogWriter(path, META) as log:
        log.write("/events", 0.0, {"step": 0, "event": "experiment_start"})
        for k in range(n):
            t = 0.1 * k
            d, m = truth["desired"][k], truth["measured"][k]
            log.write(
                "/desired",
                t,
                {
                    "step": k,
                    "x": d[0],
                    "y": d[1],
                    "z": d[2],
                    "trajectory": "C40",
                    "lap": k // 5,
                    "point": k % 5,
                    "scored": k >= 2,
                    "phase": "track",
                    "hold_last": False,
                },
            )
            if k != 3:  # tracker missed step 3
                log.write("/measured", t, {"step": k, "x": m[0], "y": m[1], "z": m[2]})
            log.write("/pressure/command", t, {"step": k, "kpa": truth["kpa"][k]})
            log.write(
                "/solver",
                t,
                {
                    "step": k,
                    "newton_iterations": 3,
                    "residual": 1e-9,
                    "qp_status": "Solved",
                    "saturated": False,
                    "unreachable": False,
                    "step_ms": {"qp": 0.4},
                },
            )
            log.flush()
        log.write("/events", 0.1 * (n - 1), {"step": n - 1, "event": "experiment_end", "note": "extra field"})
    return truth


def test_round_trip_identical_samples(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    path = tmp_path / "run.mcap"
    truth = _write_steps(path, 12, rng)
    log = read_log(path)
    assert not log.truncated and log.problems == []
    assert log.meta["seed"] == 7 and log.meta["plant"] == {"kind": "virtual", "tilt_deg": 1.0}
    assert log.meta["softbot_version"] and dt.datetime.fromisoformat(log.meta["created"])
    assert (log.experiment, log.loop, log.plant) == ("exp2", "closed", "virtual")
    t, step, xyz = position_arrays(log, "/desired")
    np.testing.assert_array_equal(step, np.arange(12))
    np.testing.assert_array_equal(t, 0.1 * np.arange(12))
    np.testing.assert_array_equal(xyz, truth["desired"])  # JSON float repr round-trips exactly
    _, mstep, mxyz = position_arrays(log, "/measured")
    keep = np.arange(12) != 3
    np.testing.assert_array_equal(mstep, np.arange(12)[keep])
    np.testing.assert_array_equal(mxyz, truth["measured"][keep])
    np.testing.assert_array_equal([m["kpa"] for m in log.messages["/pressure/command"]], truth["kpa"])
    assert [m["scored"] for m in log.messages["/desired"]][:3] == [False, False, True]
    assert [e["event"] for e in log.events] == ["experiment_start", "experiment_end"]
    assert log.events[-1]["note"] == "extra field"
    assert log.last_time == pytest.approx(1.1)
    assert position_arrays(log, "/truth")[2].shape == (0, 3)


def test_nan_is_written_as_null_and_read_as_nan(tmp_path: Path) -> None:
    path = tmp_path / "nan.mcap"
    with LogWriter(path, META) as log:
        log.write("/measured", 0.1, {"step": 1, "x": float("nan"), "y": np.float32(2.5), "z": np.inf})
    log_back = read_log(path)
    assert log_back.messages["/measured"][0] == {"t": 0.1, "step": 1, "x": None, "y": 2.5, "z": None}
    xyz = position_arrays(log_back, "/measured")[2]
    assert math.isnan(xyz[0, 0]) and xyz[0, 1] == 2.5 and math.isnan(xyz[0, 2])


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(*[st.floats(allow_nan=False, allow_infinity=False, width=64)] * 3), min_size=1, max_size=20))
def test_round_trip_any_finite_positions(points: list[tuple[float, float, float]]) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "h.mcap"
        with LogWriter(path, META) as log:
            for k, (x, y, z) in enumerate(points):
                log.write("/truth", 0.1 * k, {"step": k, "x": x, "y": y, "z": z})
                log.flush()
        np.testing.assert_array_equal(position_arrays(read_log(path), "/truth")[2], np.array(points))


def test_channels_have_json_schemas_readable_by_mcap(tmp_path: Path) -> None:
    """The official reader sees an indexed file (one chunk per flushed step) with JSON Schemas that
    name the plotted fields (Foxglove paths like /measured.x, /pressure/command.kpa[0])."""
    from mcap.reader import make_reader

    path = tmp_path / "run.mcap"
    _write_steps(path, 6, np.random.default_rng(0))
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and len(summary.chunk_indexes) >= 6
        topics = {}
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json" and schema is not None and schema.encoding == "jsonschema"
            topics[channel.topic] = json.loads(schema.data)
            json.loads(message.data)
    assert set(topics) == {"/meta", "/events", "/desired", "/measured", "/pressure/command", "/solver"}
    assert {"x", "y", "z", "t", "step"} <= set(topics["/measured"]["properties"])
    assert topics["/pressure/command"]["properties"]["kpa"]["type"] == "array"
    assert topics["/desired"] == TOPIC_SCHEMAS["/desired"]


def test_log_time_is_run_time_in_ns(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    path = tmp_path / "t.mcap"
    with LogWriter(path, META) as log:
        log.write("/measured", 2.5, {"step": 25, "x": 1, "y": 2, "z": 3})
    with open(path, "rb") as f:
        times = {c.topic: (m.log_time, m.publish_time) for _, c, m in make_reader(f).iter_messages()}
    assert times["/measured"] == (2_500_000_000, 2_500_000_000)
    assert times["/meta"] == (0, 0)


def test_unknown_topic_needs_a_schema_and_closed_log_refuses(tmp_path: Path) -> None:
    log = LogWriter(tmp_path / "u.mcap", META)
    with pytest.raises(ValueError, match="unknown log topic"):
        log.write("/mesured", 0.0, {"step": 0})
    log.write(
        "/camera/marker",
        0.0,
        {"step": 0, "id": 3},
        schema={"type": "object", "properties": {"id": {"type": "integer"}}},
    )
    log.close()
    log.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        log.write("/measured", 0.0, {"step": 0, "x": 0, "y": 0, "z": 0})
    assert read_log(tmp_path / "u.mcap").messages["/camera/marker"] == [{"t": 0.0, "step": 0, "id": 3}]


def test_new_log_path_never_collides(tmp_path: Path) -> None:
    when = dt.datetime(2026, 12, 13, 19, 30, 0)
    seen = []
    for _ in range(4):
        p = new_log_path(tmp_path / "logs", "exp2-closed-virtual", when)
        assert not p.exists()
        p.write_bytes(b"x")
        seen.append(p.name)
    assert seen == [
        "exp2-closed-virtual-20261213-193000.mcap",
        "exp2-closed-virtual-20261213-193000-1.mcap",
        "exp2-closed-virtual-20261213-193000-2.mcap",
        "exp2-closed-virtual-20261213-193000-3.mcap",
    ]
    a = LogWriter.create_new(tmp_path / "logs", "exp1-open-reduced", META)
    b = LogWriter.create_new(tmp_path / "logs", "exp1-open-reduced", META)
    a.close(), b.close()
    assert a.path != b.path and a.path.exists() and b.path.exists()


def test_existing_file_refused_without_force(tmp_path: Path) -> None:
    path = tmp_path / "taken.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(UserError, match="exists"):
        LogWriter(path, META)
    assert path.read_bytes() == b"precious"
    with LogWriter(path, META, force=True) as log:
        log.write("/measured", 0.1, {"step": 1, "x": 0, "y": 0, "z": 0})
    assert read_log(path).messages["/measured"][0]["step"] == 1
    with pytest.raises(UserError, match="no such directory"):
        LogWriter(tmp_path / "missing" / "x.mcap", META)


_CHILD = r"""
import sys, time
from softbot_cli.logs.mcap import LogWriter
log = LogWriter(sys.argv[1], {"experiment": "exp2", "loop": "open", "plant": {"kind": "virtual"}})
k = 0
while True:
    t = 0.1 * k
    log.write("/desired", t, {"step": k, "x": k, "y": 0.0, "z": 55.0, "trajectory": "C40", "lap": 0, "point": k,
                              "scored": True, "phase": "track", "hold_last": False})
    log.write("/measured", t, {"step": k, "x": k + 0.5, "y": 0.0, "z": 55.0})
    log.flush()
    print("flushed", k, flush=True)
    k += 1
    time.sleep(0.002)
"""


def test_sigkill_leaves_a_readable_log(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE, text=True, env=env, cwd=REPO
    )
    k = -1
    deadline = time.monotonic() + 30
    try:
        assert proc.stdout is not None
        while k < 25 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            k = int(line.split()[1])
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        if proc.stdout is not None:
            proc.stdout.close()
    assert k >= 25, "the child did not report flushed steps"
    log = read_log(path)
    assert log.truncated
    steps = position_arrays(log, "/desired")[1]
    assert len(steps) >= k + 1 and np.array_equal(steps, np.arange(len(steps)))
    _, msteps, mxyz = position_arrays(log, "/measured")
    assert len(msteps) >= k + 1
    np.testing.assert_array_equal(mxyz[:, 0], msteps + 0.5)
    assert log.last_time >= 0.1 * k - 1e-9


def test_cut_short_at_any_byte_reads_a_prefix(tmp_path: Path) -> None:
    full = write_synthetic_log(tmp_path / "full.mcap", "exp2", "open", ("C30",), laps=1, steps_per_lap=20, lead_in=2)
    data = full.read_bytes()
    ref = read_log(full)
    n_ref = len(ref.messages["/desired"])
    previous = -1
    for cut in np.linspace(len(data) * 0.1, len(data) - 1, 25).astype(int):
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(data[:cut])
        try:
            log = read_log(part)
        except UserError:  # cut before /meta and the first step
            assert previous == -1
            continue
        assert log.truncated and log.problems
        n = len(log.messages.get("/desired", []))
        assert previous <= n <= n_ref
        assert log.messages.get("/desired", []) == ref.messages["/desired"][:n]
        previous = n
    assert previous >= n_ref - 1


def _chunk_offsets(data: bytes) -> list[tuple[int, int]]:
    """(offset, length) of every Chunk record, by walking the record framing."""
    import struct

    out, pos = [], len(MCAP_MAGIC)
    while pos + 9 <= len(data):
        op, n = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            out.append((pos, n))
        if op == 0x02:
            break
        pos += 9 + n
    return out


def test_damaged_chunk_is_skipped_and_named(tmp_path: Path) -> None:
    path = write_synthetic_log(tmp_path / "ok.mcap", "exp2", "closed", ("C40",), laps=1, steps_per_lap=20, lead_in=2)
    data = bytearray(path.read_bytes())
    ref = read_log(path)
    off, n = _chunk_offsets(bytes(data))[10]
    data[off + n - 20 : off + n - 4] = bytes(range(16))  # inside the compressed payload
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    before = (bad.read_bytes(), bad.stat().st_mtime_ns)
    log = read_log(bad)
    assert (bad.read_bytes(), bad.stat().st_mtime_ns) == before
    assert any(f"damaged chunk record at byte {off}" in p for p in log.problems)
    assert not log.truncated  # the footer is there; one step is lost
    assert len(log.messages["/desired"]) == len(ref.messages["/desired"]) - 1


def test_random_damage_never_crashes(tmp_path: Path) -> None:
    path = write_synthetic_log(tmp_path / "ok.mcap", "exp2", "open", ("R20",), laps=1, steps_per_lap=16, lead_in=2)
    data = path.read_bytes()
    rng = np.random.default_rng(11)
    for i in range(30):
        buf = bytearray(data)
        at = int(rng.integers(len(data) // 4, len(data) - 64))
        buf[at : at + 32] = rng.integers(0, 256, 32, dtype=np.uint8).tobytes()
        p = tmp_path / f"r{i}.mcap"
        p.write_bytes(bytes(buf))
        try:
            log = read_log(p)
        except UserError as e:
            assert "\n" not in str(e)
            continue
        assert log.problems or log.truncated or log.n_messages == read_log(path).n_messages


@pytest.mark.parametrize(
    "content, message",
    [(b"", "empty file"), (b"time,x,y\n0,1,2\n", "not an MCAP file"), (MCAP_MAGIC, "without softbot topics")],
)
def test_not_a_log_is_a_user_error(tmp_path: Path, content: bytes, message: str) -> None:
    p = tmp_path / "f.mcap"
    p.write_bytes(content)
    with pytest.raises(UserError, match=message):
        read_log(p)
    assert p.read_bytes() == content


def test_foreign_mcap_is_a_user_error(tmp_path: Path) -> None:
    from mcap.writer import Writer

    p = tmp_path / "ros.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("Odom", "jsonschema", b"{}")
        cid = w.register_channel("/odom", "json", sid)
        w.add_message(cid, log_time=1, data=b"{}", publish_time=1)
        w.finish()
    with pytest.raises(UserError, match=r"without softbot topics \(/odom\)"):
        read_log(p)
    with pytest.raises(UserError, match="no such file"):
        read_log(tmp_path / "nope.mcap")
    with pytest.raises(UserError, match="directory"):
        read_log(tmp_path)


def test_fsync_option(tmp_path: Path) -> None:
    with LogWriter(tmp_path / "s.mcap", META, fsync=True) as log:
        for k in range(3):
            log.write("/measured", 0.1 * k, {"step": k, "x": 0, "y": 0, "z": 0})
            log.flush()
    assert len(read_log(tmp_path / "s.mcap").messages["/measured"]) == 3
