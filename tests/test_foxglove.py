"""The 3D scene in Foxglove's well-known types (experiment/scene.py, logs/foxglove.py): every message
validates against Foxglove's official JSON schemas, the frame tree is connected, the scene stays
small; the live view (logs/live.py) streams the same log to a WebSocket client without changing
it; `softbot export-vtk` writes one ParaView time step per control step."""

from __future__ import annotations

import copy
import json
import re
import signal
import struct
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
import yaml

from softbot_cli.experiment.protocol import Exp2Config, TrajectorySpec, default_experiment, targets
from softbot_cli.experiment.runner import RunOptions, controller_model, run_experiment
from softbot_cli.experiment.scene import TRAIL_POINTS, Scene, desired_paths, mounts, scene_steps
from softbot_cli.experiment.steplog import StepLog, StepRecord
from softbot_cli.logs import foxglove as fg
from softbot_cli.logs.mcap import LogWriter, read_log
from softbot_cli.models.reduced.rotations import exp_so3
from softbot_cli.plants.simulated import SimulatedPlant, VirtualRigConfig
from softbot_cli.resources import data_dir

ROOT = Path(__file__).resolve().parent.parent
SCENE_TOPICS = Scene.topics
STEPS_PER_LAP, LEAD_IN, LAPS = 20, 5, 2
# modules -> (scene JSON, log growth) bytes per step: measured 8.0 / 2.9 kB (one module; the virtual-rig C40
# run's log: 8.1 / 3.0 kB), 11.6 / 3.5 kB (two), + 20 %
BOUNDS = {1: (9_600, 3_500), 2: (14_000, 4_200)}


def tiny_exp2():
    """Exp 2's C40 with 20 steps per lap, a 5-step lead-in and two laps (45 steps)."""
    exp = default_experiment("exp2")
    spec = TrajectorySpec("C40", "circle", 40.0, 55.0, STEPS_PER_LAP)
    return replace(exp, protocol=Exp2Config(lead_in_steps=LEAD_IN, laps=LAPS, trajectories=(spec,)))


def run_tiny(out: Path, live_port: int | None = None, model=None):
    plant = SimulatedPlant("reduced", 1, 3, VirtualRigConfig(mesh="coarse"))
    opts = RunOptions(loop="closed", out=out, progress=False, seed=3, mesh="coarse", live_port=live_port)
    return run_experiment(
        tiny_exp2(), plant, opts, model=model if model is not None else controller_model(1, "coarse", kind="plain")[0]
    )


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene") / "run.mcap"
    summary = run_tiny(out)
    return read_log(out), summary


def strict(schema: dict[str, Any]) -> dict[str, Any]:
    """The schema with no field left out and none added: every object that lists its properties
    requires all of them and allows no other (Foxglove's schemas allow extra fields)."""
    s = copy.deepcopy(schema)

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            if node.get("type") == "object" and "properties" in node:
                node["required"] = list(node["properties"])
                node["additionalProperties"] = False
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(s)
    return s


def validators(name: str):
    official = fg.schema(name)
    return jsonschema.Draft202012Validator(official), jsonschema.Draft202012Validator(strict(official))


def assert_valid(topic: str, msgs: list[dict[str, Any]]) -> None:
    official, complete = validators(SCENE_TOPICS[topic])
    for m in msgs:
        official.validate(m)
        complete.validate(m)


# --- the logged scene -------------------------------------------------------------------------


def test_every_scene_message_validates_against_the_official_schema(run_log):
    log, summary = run_log
    for topic in SCENE_TOPICS:
        assert log.messages.get(topic), topic
        assert_valid(topic, log.messages[topic])
    # a deliberately broken message fails: the check can fail
    bad = copy.deepcopy(log.messages["/scene/robot"][0])
    bad["entities"][0]["lines"][0]["points"][0]["x"] = "1.0"
    with pytest.raises(jsonschema.ValidationError):
        validators("foxglove.SceneUpdate")[0].validate(bad)
    del bad["entities"][0]["lines"][0]["points"][0]["x"]
    with pytest.raises(jsonschema.ValidationError):
        validators("foxglove.SceneUpdate")[0].validate(bad)


def test_the_live_view_announces_each_topic_as_the_log_registers_it(run_log):
    """The channels a live view creates before its first viewer (`run_channels`) carry the log's
    own schema name and bytes for every topic they share, and cover every topic of the log."""
    from mcap.reader import make_reader

    from softbot_cli.experiment.steplog import run_channels

    log, _ = run_log
    with open(log.path, "rb") as f:
        summary = make_reader(f).get_summary()
    logged = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    announced = {topic: (name, data) for topic, name, data in run_channels(Scene)}
    assert set(logged) <= set(announced), set(logged) - set(announced)
    for topic, sch in logged.items():
        assert announced[topic] == (sch.name, sch.data), topic
    assert Scene.topics == {"/tf": "foxglove.FrameTransforms", "/backbone/model": "foxglove.PosesInFrame"} | {
        t: "foxglove.SceneUpdate" for t in ("/scene/robot", "/scene/points", "/scene/path", "/scene/trail")
    }


def test_the_log_registers_the_official_schemas_by_name(run_log):
    from mcap.reader import make_reader

    log, _ = run_log
    with open(log.path, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {s.id: s for s in summary.schemas.values()}
    by_topic = {c.topic: schemas[c.schema_id] for c in summary.channels.values()}
    for topic, name in SCENE_TOPICS.items():
        sch = by_topic[topic]
        assert sch.name == name and sch.encoding == "jsonschema"
        shipped = json.loads((fg.SCHEMA_DIR / f"{name.split('.')[1]}.json").read_text())
        assert json.loads(sch.data) == shipped
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}


def test_the_softbot_channels_are_unchanged_beside_the_scene(run_log):
    log, summary = run_log
    steps = summary.steps
    assert steps == LEAD_IN + LAPS * STEPS_PER_LAP
    for topic in ("/desired", "/input", "/simulated", "/measured", "/truth", "/solver", "/error"):
        assert [m["step"] for m in log.messages[topic]] == list(range(steps)), topic
    for topic in ("/tf", "/backbone/model", "/scene/robot", "/scene/points", "/scene/trail"):
        assert len(log.messages[topic]) == steps, topic
    # the desired path once per lap (the lead-in, then each lap), not every step
    paths = log.messages["/scene/path"]
    laps = [{kv["key"]: kv["value"] for kv in m["entities"][0]["metadata"]}["lap"] for m in paths]
    assert laps == ["-1", "0", "1"]
    # /error is the distance of the logged positions
    des = {m["step"]: np.array([m["x"], m["y"], m["z"]]) for m in log.messages["/desired"]}
    meas = {m["step"]: np.array([m["x"], m["y"], m["z"]]) for m in log.messages["/measured"]}
    for m in log.messages["/error"]:
        assert m["tip_mm"] == pytest.approx(np.linalg.norm(meas[m["step"]] - des[m["step"]]), abs=1e-9)
        assert m["truth_mm"] >= 0


def test_the_frame_tree_is_connected_and_holds_every_frame_in_use(run_log):
    log, _ = run_log
    for msg in log.messages["/tf"]:
        parent = {tf["child_frame_id"]: tf["parent_frame_id"] for tf in msg["transforms"]}
        frames = set(parent) | set(parent.values())
        for f in frames:  # every frame reaches the root, no cycle
            seen = [f]
            while f in parent:
                f = parent[f]
                assert f not in seen
                seen.append(f)
            assert f == "experiment"
    assert frames == {"experiment", "robot_base", "plant_base"}
    used = {
        e["frame_id"]
        for topic in SCENE_TOPICS
        if topic.startswith("/scene")
        for m in log.messages[topic]
        for e in m["entities"]
    }
    used |= {m["frame_id"] for m in log.messages["/backbone/model"]}
    assert used <= frames
    # the reduced rig's plant is tilted 1° about +x (docs/design.md §13); the model is not
    tfs = {tf["child_frame_id"]: tf for tf in log.messages["/tf"][0]["transforms"]}
    q = tfs["plant_base"]["rotation"]
    assert 2 * np.degrees(np.arctan2(q["x"], q["w"])) == pytest.approx(1.0, abs=1e-4)
    assert q["y"] == q["z"] == 0.0
    assert tfs["robot_base"]["rotation"] == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def test_the_hardware_tracker_frame_comes_from_the_registration():
    reg = np.eye(4)
    reg[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90° about z
    reg[:3, 3] = [10.0, -5.0, 120.0]
    ms = {m.child: m for m in mounts({"kind": "hardware", "rig": {"registration": reg.tolist()}})}
    assert set(ms) == {"robot_base", "tracker"}
    np.testing.assert_array_equal(ms["tracker"].R, reg[:3, :3])
    np.testing.assert_array_equal(ms["tracker"].t, reg[:3, 3])


def test_the_scene_shows_the_logged_backbones_and_points(run_log):
    log, _ = run_log
    steps = scene_steps(log)
    assert [s.step for s in steps] == [m["step"] for m in log.messages["/desired"]]
    sim = {m["step"]: [m["x"], m["y"], m["z"]] for m in log.messages["/simulated"]}
    meas = {m["step"]: [m["x"], m["y"], m["z"]] for m in log.messages["/measured"]}
    for s in steps:
        assert s.model.shape == (11, 3) and s.plant.shape == (11, 3)
        np.testing.assert_allclose(s.model[0], 0.0, atol=1e-12)  # frame 0 sits in the clamp
        # the model's last frame is its tip (the centre of the top face) to within the section's asymmetry
        np.testing.assert_allclose(s.points["simulated"][0], sim[s.step], atol=1e-3)
        assert np.linalg.norm(s.model[-1] - s.points["simulated"][0]) < 0.05
        np.testing.assert_allclose(s.points["measured"][0], meas[s.step], atol=1e-3)
        # the plant's axis ends near its noise-free tip
        assert np.linalg.norm(s.plant[-1] - s.points["truth"][0]) < 0.05
    last = steps[-1]
    assert last.path_closed and last.path.shape == (STEPS_PER_LAP, 3)
    np.testing.assert_allclose(np.linalg.norm(last.path[:, :2], axis=1), 20.0, atol=1e-3)  # 1 µm rounding
    assert len(last.trail) == min(len(meas), TRAIL_POINTS)
    np.testing.assert_allclose(last.trail[-1], meas[last.step], atol=1e-3)
    # the backbone shows the applied pressures: its colour (pairs 0, 1, 2 on red, green, blue) and label
    applied = np.array(log.messages["/pressure/applied"][last.step]["kpa"])
    assert log.messages["/pressure/applied"][last.step]["step"] == last.step
    assert last.labels[0][1] == "M1: " + " / ".join(f"{p:.0f}" for p in applied) + " kPa"
    expected = np.tile(0.3 + 0.7 * np.clip(applied / 250.0, 0, 1), (11, 1))
    np.testing.assert_allclose(last.model_colors[:, :3], expected, atol=1e-3)
    # the PosesInFrame has one pose per beam frame, at the line's vertices
    poses = log.messages["/backbone/model"][-1]["poses"]
    np.testing.assert_allclose([[p["position"][a] for a in "xyz"] for p in poses], last.model, atol=1e-9)


def _records(n_modules: int, n: int) -> list[StepRecord]:
    """Step records of an Exp 2/3 lap without physics, with numbers like a run's: a backbone bent
    towards the target with rotating frames, 0.25 mm tracker noise, a plant that differs."""
    exp = default_experiment("exp3" if n_modules == 2 else "exp2")
    F = 11 * n_modules
    s = np.linspace(0.0, 1.0, F)
    rng = np.random.default_rng(0)
    recs = []
    for tg in list(targets(exp, "C80" if n_modules == 2 else "C40", 1))[:n]:
        d = tg.desired[:2] * 0.97
        bb = np.c_[s[:, None] ** 2 * d, s * tg.desired[2]]
        axis = np.array([-d[1], d[0], 0.0]) / (np.linalg.norm(d) + 1e-9)
        kpa = rng.uniform(0, 250, 3 * n_modules)
        mid = bb[F // 2] if n_modules == 2 else None
        noisy = lambda p: p + rng.normal(0.0, 0.25, 3) if p is not None else None  # noqa: E731
        recs.append(
            StepRecord(
                t=tg.t + 0.1,
                target=tg,
                command_kpa=kpa,
                applied_kpa=kpa * 0.98,
                input=tg.desired + 0.5,
                simulated=bb[-1],
                simulated_trackers={} if mid is None else {"middle": mid},
                measured=noisy(bb[-1] * 1.02),
                measured_trackers={} if mid is None else {"middle": noisy(mid)},
                truth=bb[-1] * 1.02,
                truth_trackers={} if mid is None else {"middle": mid},
                solver={"newton_iterations": 2},
                model_backbone=bb,
                model_rotations=exp_so3(np.outer(s * 0.7, axis)),
                plant_backbone=bb * 1.02 + 0.01 * s[:, None],
            )
        )
    return recs


def _write(path: Path, recs: list[StepRecord], scene: Scene | None) -> tuple[int, list[int]]:
    """Write `recs` through StepLog: (file size, the scene's encoded message sizes)."""
    sizes: list[int] = []

    class Tap:  # the LogTap protocol: sizes of the per-step scene messages
        def message(self, topic, name, schema, ns, data):
            if topic in SCENE_TOPICS and topic != "/scene/path":
                sizes.append(len(data))

        def flush(self):
            pass

    w = LogWriter(path, {"experiment": "exp2", "loop": "closed", "plant": {"kind": "reduced"}}, tap=Tap())
    log = StepLog(w, scene)
    for rec in recs:
        log.write(rec)
    w.close()
    return path.stat().st_size, sizes


@pytest.mark.parametrize("n_modules", [1, 2])
def test_the_scene_of_a_step_stays_a_few_kilobytes(tmp_path, n_modules):
    """With a full trail (TRAIL_POINTS) and every entity, the scene's JSON per step and the log's
    growth per step stay within BOUNDS."""
    exp = default_experiment("exp3" if n_modules == 2 else "exp2")
    frame_module = np.r_[np.zeros(11, int), np.ones(11, int)][: 11 * n_modules]
    plant = {"kind": "reduced", "tilt_deg": 1.0, "tilt_axis": [1, 0, 0]}
    recs = _records(n_modules, TRAIL_POINTS + 20)
    base, _ = _write(tmp_path / "plain.mcap", recs, None)
    size, sizes = _write(tmp_path / "scene.mcap", recs, Scene(plant, desired_paths(exp), frame_module))
    json_per_step, disk_per_step = sum(sizes) / len(recs), (size - base) / len(recs)
    json_bound, disk_bound = BOUNDS[n_modules]
    assert json_per_step < json_bound and disk_per_step < disk_bound, (json_per_step, disk_per_step)
    read = read_log(tmp_path / "scene.mcap")
    for topic in SCENE_TOPICS:
        assert_valid(topic, read.messages[topic])
    # a full trail is bounded; two modules colour each module's segments by its own pairs
    assert len(read.messages["/scene/trail"][-1]["entities"][0]["lines"][0]["points"]) == TRAIL_POINTS
    line = read.messages["/scene/robot"][-1]["entities"][0]["lines"][0]
    kpa = np.clip(recs[-1].applied_kpa / 250.0, 0, 1)
    if n_modules == 1:
        assert line["colors"] == [] and line["color"]["r"] == pytest.approx(0.3 + 0.7 * kpa[0], abs=1e-3)
    else:
        assert len(line["colors"]) == 22
        assert line["colors"][10]["g"] == pytest.approx(0.3 + 0.7 * kpa[1], abs=1e-3)  # z = 50: module 1
        assert line["colors"][11]["g"] == pytest.approx(0.3 + 0.7 * kpa[4], abs=1e-3)  # above: module 2
        middles = read.messages["/scene/points"][-1]["entities"][1]["spheres"]
        assert len(middles) == 2 and middles[1]["size"]["x"] < middles[0]["size"]["x"]


# --- the live view --------------------------------------------------------------------------


def _without_timings(log) -> dict[str, list[dict[str, Any]]]:
    """The messages of a log with the wall times removed (/solver step_ms: measured, never equal)."""
    msgs = copy.deepcopy(log.messages)
    for m in msgs["/solver"]:
        del m["step_ms"]
    return msgs


def test_a_log_written_with_live_equals_one_written_without(tmp_path, monkeypatch):
    run_tiny(tmp_path / "plain.mcap")
    run_tiny(tmp_path / "live.mcap", live_port=0)
    plain, live = read_log(tmp_path / "plain.mcap"), read_log(tmp_path / "live.mcap")
    assert set(plain.messages) == set(live.messages) and set(SCENE_TOPICS) <= set(live.messages)
    a, b = _without_timings(plain), _without_timings(live)
    for topic in a:
        assert a[topic] == b[topic], topic
    assert {k: v for k, v in plain.meta.items() if k != "created"} == {
        k: v for k, v in live.meta.items() if k != "created"
    }


def _free_port_run(tmp_path: Path, out: Path) -> subprocess.Popen:
    cfg = yaml.safe_load((data_dir("experiments") / "exp1.yaml").read_text())
    # long enough to outlast a client that connects late on a loaded machine: the test stops it
    cfg["protocol"].update(points=[[0, 0, 50], [3, 3, 52]], hold_steps=4000, repetitions=1)
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(cfg))
    cmd = [sys.executable, "-m", "softbot_cli.cli.main", "run", "exp1", "--plant", "reduced", "--mesh", "coarse"]
    cmd += [
        "--model-mesh",
        "coarse",
        "--config",
        str(config),
        "--out",
        str(out),
        "--no-progress",
        "--live",
        "--port",
        "0",
    ]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _receive_scene(url: str, want: dict[str, int], timeout: float) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """Connect like the Foxglove app, subscribe to every advertised channel in `want` and collect
    messages until each has `want[topic]` of them: topic -> [(log time ns, message)]."""
    from websockets.sync.client import connect

    got: dict[str, list[tuple[int, dict[str, Any]]]] = {t: [] for t in want}
    schemas: dict[str, Any] = {}
    topic_of: dict[int, str] = {}
    deadline = time.monotonic() + timeout
    with connect(url, subprotocols=["foxglove.sdk.v1"], compression=None, open_timeout=10) as ws:
        info = json.loads(ws.recv(timeout=10))
        assert info["op"] == "serverInfo" and info["name"] == "softbot"
        while any(len(got[t]) < n for t, n in want.items()):
            assert time.monotonic() < deadline, {t: len(v) for t, v in got.items()}
            frame = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    subs = []
                    for ch in op["channels"]:
                        if ch["topic"] in want:
                            sid = len(topic_of) + 1
                            topic_of[sid] = ch["topic"]
                            schemas[ch["topic"]] = (ch["schemaName"], ch["encoding"], json.loads(ch["schema"]))
                            subs.append({"id": sid, "channelId": ch["id"]})
                    if subs:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            opcode, sid, ns = struct.unpack_from("<BIQ", frame)
            assert opcode == 1  # message data
            got[topic_of[sid]].append((ns, json.loads(frame[13:])))
    for topic in want:
        name, encoding, schema = schemas[topic]
        assert (name, encoding) == (SCENE_TOPICS.get(topic, name), "json") and schema == (
            fg.schema(name) if topic in SCENE_TOPICS else schema
        )
    return got


def test_a_foxglove_client_receives_the_scene_live(tmp_path):
    out = tmp_path / "live.mcap"
    proc = _free_port_run(tmp_path, out)
    try:
        line = ""
        t0 = time.monotonic()
        while "live view on" not in line:
            assert time.monotonic() - t0 < 240 and proc.poll() is None, proc.stderr.read()
            line = proc.stderr.readline()
        url = re.search(r"ws://127\.0\.0\.1:\d+", line).group(0)  # bound to localhost
        want = {"/scene/robot": 5, "/scene/points": 5, "/tf": 5, "/backbone/model": 5, "/desired": 5}
        got = _receive_scene(url, want, timeout=240)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=120)
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == 143  # 128 + SIGTERM
    for topic in SCENE_TOPICS.keys() & want.keys():
        assert_valid(topic, [m for _, m in got[topic]])
    # what was streamed is what the log holds, message for message and time for time
    log = read_log(out)
    robot = json.dumps(got["/scene/robot"][-1][1], sort_keys=True)
    assert robot in {json.dumps(m, sort_keys=True) for m in log.messages["/scene/robot"]}
    steps = [m["step"] for _, m in got["/desired"]]
    assert steps == list(range(steps[0], steps[0] + len(steps)))
    ns = [t for t, _ in got["/desired"]]
    assert ns == [round(m["t"] * 1e9) for _, m in got["/desired"]]


def test_live_reports_a_taken_port_as_a_user_error(tmp_path):
    from softbot_cli.errors import UserError
    from softbot_cli.logs.live import LiveServer

    with LiveServer(port=0) as first:
        with pytest.raises(UserError, match=f"cannot serve on 127.0.0.1:{first.port}"):
            LiveServer(port=first.port)
    with pytest.raises(UserError, match="--port"):
        LiveServer(port=70000)


def test_a_stuck_viewer_never_blocks_the_run():
    """A viewer that subscribes and stops reading: every step is still handed over in well under a
    millisecond, the server drops the viewer's oldest messages, and the newest still arrive."""
    from websockets.sync.client import connect

    from softbot_cli.logs.live import LiveServer

    schema = b'{"type": "object"}'
    payload = json.dumps({"pad": "x" * 16_000}).encode()
    with LiveServer(port=0, backlog=64) as live:
        live.message("/x", "softbot_cli.X", schema, 0, b"{}")
        live.flush()
        with connect(live.url, subprotocols=["foxglove.sdk.v1"], compression=None, open_timeout=10) as ws:
            ops = [json.loads(ws.recv(timeout=10)) for _ in range(2)]
            channel = next(op for op in ops if op["op"] == "advertise")["channels"][0]["id"]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel}]}))
            time.sleep(0.5)
            flushes = []
            for k in range(1, 3001):  # 3000 steps of 2 × 16 kB: ~100 MB the viewer does not read
                live.message("/x", "softbot_cli.X", schema, 2 * k, payload)
                live.message("/x", "softbot_cli.X", schema, 2 * k + 1, payload)
                t0 = time.perf_counter()
                live.flush()
                flushes.append(time.perf_counter() - t0)
            assert np.median(flushes) < 1e-3 and max(flushes) < 0.1, (np.median(flushes), max(flushes))
            received, last = 0, 0
            deadline = time.monotonic() + 60
            while last < 6001 and time.monotonic() < deadline:  # the viewer reads again
                frame = ws.recv(timeout=10)
                if isinstance(frame, bytes):
                    received += 1
                    last = struct.unpack_from("<BIQ", frame)[2]
    assert last == 6001  # the newest message arrived
    assert received < 6000  # older ones were dropped for the slow viewer, not queued without bound
    assert live.published == 6001


# --- ParaView export --------------------------------------------------------------------------


def _part(mesh, k: int, kind: str) -> np.ndarray:
    """The points of a .vtu's part `k` (model 0, plant 1, desired 2, measured 3, simulated 4,
    truth 5), whose cells must all be of type `kind`."""
    parts = np.concatenate(mesh.cell_data["part"])
    cells = [(block.type, row) for block in mesh.cells for row in block.data]
    assert {typ for (typ, _), p in zip(cells, parts) if p == k} == {kind}
    return mesh.points[np.unique(np.concatenate([row for (_, row), p in zip(cells, parts) if p == k]))]


def test_export_vtk_writes_one_time_step_per_control_step(run_log, tmp_path, run_main):
    import meshio

    log, summary = run_log
    code, out, err = run_main("export-vtk", str(log.path), "--out", str(tmp_path / "vtk"), "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["steps"] == summary.steps
    pvd = Path(res["pvd"])
    datasets = ET.parse(pvd).getroot().find("Collection").findall("DataSet")
    assert len(datasets) == summary.steps
    times = [float(d.get("timestep")) for d in datasets]
    assert times == sorted(times) and times[0] == pytest.approx(0.1)
    scenes = {s.step: s for s in scene_steps(log)}
    for k, d in enumerate(datasets):
        mesh = meshio.read(pvd.parent / d.get("file"))
        assert sorted(set(np.concatenate(mesh.cell_data["part"]).tolist())) == [0, 1, 2, 3, 4, 5]
        np.testing.assert_allclose(_part(mesh, 0, "line"), scenes[k].model, atol=1e-9)
        np.testing.assert_allclose(_part(mesh, 1, "line"), scenes[k].plant, atol=1e-9)
        np.testing.assert_allclose(_part(mesh, 3, "vertex"), scenes[k].points["measured"], atol=1e-9)
    # an earlier export is not overwritten without --force; a log without a scene is a user error
    assert run_main("export-vtk", str(log.path), "--out", str(tmp_path / "vtk"))[0] == 2
    assert run_main("export-vtk", str(log.path), "--out", str(tmp_path / "vtk"), "--force")[0] == 0
    from softbot_cli.experiment.synthetic import write_synthetic_log

    old = write_synthetic_log(tmp_path / "old.mcap")
    code, _, err = run_main("export-vtk", str(old), "--out", str(tmp_path / "vtk2"))
    assert code == 2 and "no 3D scene" in err


def test_export_vtk_of_a_log_cut_short_warns_and_exports_up_to_there(run_log, tmp_path, run_main):
    log, summary = run_log
    data = log.path.read_bytes()
    cut = tmp_path / "killed.mcap"
    cut.write_bytes(data[: int(len(data) * 0.3)])  # as a killed run leaves it: no footer
    steps = len(scene_steps(read_log(cut)))
    assert 0 < steps < summary.steps
    code, out, err = run_main("export-vtk", str(cut), "--out", str(tmp_path / "vtk"), "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["steps"] == steps and len(res["warnings"]) == 1
    assert res["warnings"][0].startswith("killed.mcap: cut short at t = ") and "exported up to there" in err
    assert len(list((tmp_path / "vtk").glob("killed_*.vtu"))) == steps
    code, out, err = run_main("export-vtk", str(log.path), "--out", str(tmp_path / "whole"), "--json")
    assert code == 0 and json.loads(out)["warnings"] == [] and "cut short" not in err


# --- the shipped layout and the picture -------------------------------------------------------


def _message_paths(node: Any) -> list[str]:
    found = []
    if isinstance(node, dict):
        for k, v in node.items():
            if k in ("value", "topicPath") and isinstance(v, str) and v.startswith("/"):
                found.append(v)
            found += _message_paths(v)
    elif isinstance(node, list):
        for v in node:
            found += _message_paths(v)
    return found


def test_the_shipped_layout_names_topics_and_fields_a_run_log_has(run_log, tmp_path):
    log, _ = run_log
    shipped = ROOT / "docs" / "foxglove" / "softbot-layout.json"
    made = tmp_path / "layout.json"
    subprocess.run(
        [sys.executable, "scripts/foxglove_layout.py", "--out", str(made)], cwd=ROOT, check=True, capture_output=True
    )
    assert made.read_text() == shipped.read_text()  # the shipped file is the script's
    layout = json.loads(shipped.read_text())
    ids = set(layout["configById"])
    assert any(i.startswith("3D!") for i in ids) and any(i.startswith("RawMessages!") for i in ids)
    three_d = next(v for k, v in layout["configById"].items() if k.startswith("3D!"))
    assert set(three_d["topics"]) >= set(SCENE_TOPICS) - {"/tf"}
    for topic in three_d["topics"]:
        assert topic in log.messages, topic
    paths = _message_paths(layout["configById"])
    assert "/events" in paths and any(p.startswith("/error.") for p in paths)
    for p in paths:
        topic, _, field = p.partition(".")
        assert topic in log.messages, p
        msg: Any = log.messages[topic][-1]
        for part in filter(None, re.split(r"\.|\[(\d+)\]", field)):
            msg = msg[int(part)] if part.isdigit() else msg[part]
        assert isinstance(msg, (int, float)) or not field, p


def test_render_scene_draws_a_png(run_log, tmp_path):
    from softbot_cli.reporting.scene_plot import render_scene

    log, _ = run_log
    png = render_scene(log.path, tmp_path / "scene.png", step=30)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    with pytest.raises(Exception, match="no scene at step 999"):
        render_scene(log.path, tmp_path / "x.png", step=999)
