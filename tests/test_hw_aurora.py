"""NDI Aurora: CRC and framing, TX / PHSR / PHINF parsing against hand-written vectors, random
bytes and corrupted CRCs, the client against the emulator, and the registration fit."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from link_fixtures import ScriptedLink
from typer.testing import CliRunner

from softbot_cli.cli.main import app
from softbot_cli.config import from_dict
from softbot_cli.plants.hardware.aurora import (
    AuroraClient,
    AuroraProtocolError,
    HandleData,
    TrackerFault,
    command_bytes,
    error_code,
    format_tx,
    matrix_to_quaternion,
    parse_phsr,
    parse_port_location,
    parse_tx,
    quaternion_to_matrix,
    reply_bytes,
    unframe_reply,
)
from softbot_cli.plants.hardware.crc import crc16_hex
from softbot_cli.plants.hardware.emulators import RigEmulator, linear_physics
from softbot_cli.plants.hardware.link import LinkTimeout
from softbot_cli.plants.hardware.registration import apply_transform, fit_registration, invert_transform
from softbot_cli.plants.hardware.rig import RigConfig

runner = CliRunner()

# A TX 0001 reply as the Aurora sends it: two handles, 0A tracked, 0B missing, then system status.
TX_BODY = "020A+07071+00000+00000+07071+001234-012345+105500+00123000000310000002A\n0BMISSING000000F10000002A\n0000"


def test_crc_vectors_and_command_framing() -> None:
    assert crc16_hex("INIT:") == "E3A5"
    assert crc16_hex("OKAY") == "A896"
    assert command_bytes("INIT") == b"INIT:E3A5\r"
    assert command_bytes("TX", "0001") == b"TX:0001" + crc16_hex("TX:0001").encode() + b"\r"
    assert unframe_reply(b"OKAYA896\r") == "OKAY"
    assert unframe_reply(reply_bytes("ERROR0C")) == "ERROR0C" and error_code("ERROR0C") == 0x0C
    assert error_code("OKAY") is None
    for bad in (b"OKAYA897\r", b"OKAY\r", b"OK\r", b"OKAYA8G6\r", b"OK\x00YA896\r"):
        with pytest.raises(AuroraProtocolError):
            unframe_reply(bad)
    with pytest.raises(AuroraProtocolError):
        error_code("ERRORX")


def test_parse_tx_known_vector() -> None:
    f = parse_tx(unframe_reply(reply_bytes(TX_BODY)))
    assert f.system_status == 0 and sorted(f.handles) == [0x0A, 0x0B]
    a = f.handles[0x0A]
    assert a.state == "ok" and a.frame == 42 and a.port_status == 0x31
    assert a.quaternion == pytest.approx((0.7071, 0.0, 0.0, 0.7071))
    assert a.position_mm == pytest.approx((12.34, -123.45, 1055.00))
    assert a.error == pytest.approx(0.0123)
    assert not a.out_of_volume
    b = f.handles[0x0B]
    assert b.state == "missing" and b.position_mm is None and b.frame == 42
    assert b.out_of_volume and b.partially_out_of_volume  # 0xF1: bits 0x40 and 0x80


def test_parse_tx_disabled_unoccupied_and_empty() -> None:
    f = parse_tx("030ADISABLED\n0BUNOCCUPIED\n0CDISABLED0000001100000007\n0010")
    assert [f.handles[h].state for h in (0x0A, 0x0B, 0x0C)] == ["disabled", "unoccupied", "disabled"]
    assert f.handles[0x0C].frame == 7 and f.system_status == 0x10
    assert parse_tx("000000").handles == {}
    for bad in (
        "",
        "0",
        "010A+07071\n0000",
        "02" + TX_BODY[2:].split("\n", 1)[0] + "\n0000",
        TX_BODY.replace("+001234", "+0012x4"),
        TX_BODY.replace("0000002A\n0B", "0000002G\n0B"),
        TX_BODY.replace("0BMISSING", "0AMISSING"),
        TX_BODY + "0",
        "ERROR0C",
        "010AMISSING\n0000",
    ):
        with pytest.raises(AuroraProtocolError):
            parse_tx(bad)


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["ok", "missing", "disabled"]),
            st.lists(st.floats(-9999.99, 9999.99), min_size=3, max_size=3),
            st.integers(0, 0xFFFFFFFF),
            st.integers(0, 0xFFFF),
        ),
        max_size=6,
    )
)
def test_format_and_parse_tx_round_trip(records: list) -> None:  # type: ignore[type-arg]
    handles = []
    for i, (state, pos, frame, bits) in enumerate(records):
        if state == "ok":
            handles.append(HandleData(i + 1, "ok", bits, frame, (1.0, 0.0, 0.0, 0.0), tuple(pos), 0.5))  # type: ignore[arg-type]
        elif state == "missing":
            handles.append(HandleData(i + 1, "missing", bits, frame))
        else:
            handles.append(HandleData(i + 1, "disabled"))
    f = parse_tx(format_tx(handles, 0x0001))
    assert f.system_status == 1 and len(f.handles) == len(handles)
    for h in handles:
        g = f.handles[h.handle]
        assert g.state == h.state and g.frame == h.frame and g.port_status == h.port_status
        if h.position_mm is not None:
            assert g.position_mm == pytest.approx(h.position_mm, abs=0.0051)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_never_crash_the_tracker_parsers(data: bytes) -> None:
    for parse in (parse_tx, parse_phsr, parse_port_location, error_code):
        try:
            parse(unframe_reply(data))
        except AuroraProtocolError:
            pass


@settings(max_examples=300, deadline=None)
@given(
    st.one_of(
        st.text(alphabet="0123456789ABCDEF+-\nMISNGDABLEUOCPRY", max_size=160),
        st.builds(
            lambda s, i, c: s[:i] + c + s[i + 1 :],
            st.just(TX_BODY),
            st.integers(0, len(TX_BODY)),
            st.sampled_from(list("0A+-\nMZ")),
        ),
    )
)
def test_random_text_never_crashes_the_tx_parser(text: str) -> None:
    """Past the CRC (which random bytes rarely pass) the parsers still only raise their own error."""
    for parse in (parse_tx, parse_phsr, parse_port_location):
        try:
            parse(text)
        except AuroraProtocolError:
            pass


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 0xFFFF), st.booleans())
def test_a_tx_reply_with_a_wrong_crc_is_never_accepted(delta: int, lower: bool) -> None:
    crc = int(crc16_hex(TX_BODY), 16) ^ delta
    text = f"{crc:04x}" if lower else f"{crc:04X}"
    with pytest.raises(AuroraProtocolError, match="CRC"):
        unframe_reply((TX_BODY + text + "\r").encode())


def test_phsr_and_port_location() -> None:
    assert parse_phsr("020A0310B001") == [(0x0A, 0x031), (0x0B, 0x001)]
    assert parse_phsr("00") == []
    with pytest.raises(AuroraProtocolError):
        parse_phsr("020A031")
    loc = parse_port_location("00000000100301")
    assert (loc.system, loc.wireless, loc.port, loc.channel) == ("1", False, 3, 1)
    with pytest.raises(AuroraProtocolError):
        parse_port_location("0000000010AB01")


def test_quaternion_matrix_round_trip() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q *= np.sign(q[0])
        r = quaternion_to_matrix(q)
        assert np.allclose(r.T @ r, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)
        assert np.allclose(matrix_to_quaternion(r), q, atol=1e-9)


# ----------------------------------------------------------------------------- client vs emulator
def _rig(**over: object) -> RigConfig:
    data: dict = {
        "board": {"port": "emulated"},
        "tracker": {"port": "emulated", "tip": {"port": 1}, "middle": {"port": 2}},
        "emulator": {"physics": "linear", "tau_s": 0.0, "sample_hz": 200},
    }
    data.update(over)
    return from_dict(RigConfig, data)


def test_client_session_against_the_emulator() -> None:
    with RigEmulator(_rig(), 2, linear_physics(2)) as emu:
        c = AuroraClient.open(emu.tracker_port, 0.5)
        try:
            c.initialise(115200)
            assert c.info.baud == 115200 and "emulator" in c.info.version
            assert emu.tracker.baud == 115200
            c.setup_tools()
            assert [h for h, _ in c.info.handles] == [0x0A, 0x0B]
            tip = c.find_handle("tip", None, 1, 0)
            mid = c.find_handle("middle", "0B", None, 0)
            assert (tip.handle, mid.port) == (0x0A, 2)
            with pytest.raises(TrackerFault, match="no tip tool on port 3"):
                c.find_handle("tip", None, 3, 0)
            with pytest.raises(TrackerFault, match="ERROR0C"):
                c.read_frame()  # not tracking yet: the system's error is reported, not retried
            c.start_tracking()
            f1 = c.read_frame()
            f2 = c.read_frame()
            assert f1.handles[0x0A].state == "ok" and f1.handles[0x0A].position_mm == pytest.approx((0, 0, 105))
            assert f1.handles[0x0B].position_mm == pytest.approx((0, 0, 50))
            assert f2.handles[0x0A].frame >= f1.handles[0x0A].frame
            c.stop()
            assert emu.tracker.baud == 9600 and not emu.tracker.tracking
        finally:
            c.close()
    sent = emu.tracker.commands
    assert sent[0] == "INIT:E3A5" and any(s.startswith("COMM:50000") for s in sent)
    assert any(s.startswith("PENA:0AD") for s in sent) and any(s.startswith("PHINF:0A0020") for s in sent)


def test_client_faults_on_a_tracker_that_only_sends_bad_crcs() -> None:
    with RigEmulator(_rig(), 1, linear_physics(1)) as emu:
        emu.inject("tracker.bad_crc")
        c = AuroraClient.open(emu.tracker_port, 0.2, retries=5, max_bad_replies=2)
        try:
            with pytest.raises(TrackerFault, match=r"3 bad replies in a row \(limit 2\); last: bad CRC"):
                c.command("INIT")
        finally:
            c.close()


def _tx(frame: int, z: float) -> bytes:
    """A TX reply: the tip tool (handle 0A) at (0, 0, z), tracker frame `frame`."""
    return reply_bytes(format_tx([HandleData(0x0A, "ok", 0x31, frame, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, z), 0.01)]))


def _tracking_client(script: list[object], **kw: int) -> AuroraClient:
    c = AuroraClient(ScriptedLink(script), **kw)  # type: ignore[arg-type]
    c.tracking = True
    return c


def test_a_late_tx_reply_is_discarded_and_every_frame_carries_its_request_time() -> None:
    # TX 1 times out; its reply (frame 5, the old position) arrives while TX 2 waits: TX 2 gets frame 6
    c = _tracking_client([LinkTimeout("t"), _tx(5, 50.0), _tx(6, 57.0)])
    t0 = time.monotonic()
    f = c.read_frame()
    assert f.frame_number == 6 and f.handles[0x0A].position_mm == pytest.approx((0.0, 0.0, 57.0))
    assert f.requested_at is not None and t0 <= f.requested_at <= time.monotonic()
    assert c.pending.discarded == 1 and c.pending.timeouts == 1 and c.bad_replies == 1 and c.consecutive_bad == 0


def test_a_tx_frame_older_than_the_last_one_is_refused() -> None:
    c = _tracking_client([_tx(7, 50.0), _tx(3, 40.0), _tx(8, 51.0)])
    assert c.read_frame().frame_number == 7
    assert c.read_frame().frame_number == 8
    assert c.bad_replies == 1 and "stale frame 3 (after frame 7)" in c.last_bad_reason


def test_a_tracker_late_too_often_is_a_fault() -> None:
    script: list[object] = []
    for i in range(10):
        script += [LinkTimeout("t"), _tx(2 * i, 50.0), _tx(2 * i + 1, 50.0)]
    c = _tracking_client(script, retries=2, max_bad_replies=3, max_late_replies=5)
    with pytest.raises(TrackerFault, match=r"tracker: 6 of its last \d+ replies came late .*max_late_replies = 5"):
        for _ in range(10):
            c.read_frame()


def test_a_slow_tracker_never_hands_out_an_old_frame_as_current() -> None:
    # every reply 1 s late (beyond the 0.4 s timeout): TX 1's reply arrives while TX 3 waits, TX 2's
    # while TX 4 waits; before, such a reply was taken for the current frame and reset the bad count
    with RigEmulator(_rig(), 1, linear_physics(1)) as emu:
        c = AuroraClient.open(emu.tracker_port, 0.4, retries=3, max_bad_replies=10)
        try:
            c.initialise(115200)
            c.setup_tools()
            c.start_tracking()
            c.read_frame()
            emu.inject("tracker.slow")
            with pytest.raises(TrackerFault, match=r"no valid reply to TX after 4 attempts \(last: timeout.*discarded"):
                c.read_frame()
            assert c.pending.discarded >= 1  # the late replies were seen, and not taken
        finally:
            c.close()


# ----------------------------------------------------------------------------- registration
def _random_transform(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    m = np.eye(4)
    m[:3, :3] = quaternion_to_matrix(q / np.linalg.norm(q))
    m[:3, 3] = rng.uniform(-300, 300, 3)
    return m


def test_fit_registration_recovers_a_rigid_transform() -> None:
    rng = np.random.default_rng(7)
    for _ in range(10):
        m = _random_transform(rng)
        tracker = rng.uniform(-100, 100, (8, 3))
        exp = apply_transform(m, tracker)
        reg = fit_registration(tracker, exp)
        assert np.allclose(reg.matrix, m, atol=1e-9) and reg.rms_mm < 1e-9
        assert np.allclose(invert_transform(m) @ m, np.eye(4))


def test_fit_registration_with_noise_is_least_squares() -> None:
    rng = np.random.default_rng(8)
    m = _random_transform(rng)
    tracker = rng.uniform(-50, 50, (200, 3))
    exp = apply_transform(m, tracker) + rng.normal(0, 0.3, (200, 3))
    reg = fit_registration(tracker, exp)
    assert 0.3 * np.sqrt(3) * 0.9 < reg.rms_mm < 0.3 * np.sqrt(3) * 1.1
    assert np.allclose(reg.matrix[:3, :3], m[:3, :3], atol=5e-3)
    for perturb in (np.eye(4),):  # the fit beats a perturbed transform
        worse = reg.matrix.copy()
        worse[:3, 3] += 0.2
        assert np.sqrt(np.mean(np.sum((apply_transform(worse, tracker) - exp) ** 2, 1))) > reg.rms_mm
        del perturb


def test_fit_registration_never_returns_a_reflection_and_rejects_degenerate_input() -> None:
    tracker = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10.0]])
    mirrored = tracker * np.array([1, 1, -1])
    reg = fit_registration(tracker, mirrored)
    assert np.isclose(np.linalg.det(reg.matrix[:3, :3]), 1.0) and reg.rms_mm > 1.0
    with pytest.raises(ValueError, match="at least 3"):
        fit_registration(tracker[:2], tracker[:2])
    with pytest.raises(ValueError, match="collinear"):
        line = np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2.0]])
        fit_registration(line, line)


def test_hw_register_command_fits_and_writes(tmp_path: Path) -> None:
    rig = tmp_path / "rig.yaml"
    rig.write_text(
        "# my lab rig\nboard:\n  port: /dev/ttyACM0\ntracker:\n  port: /dev/ttyUSB0\n  tip: {port: 1}\n"
        "registration:\n  - [1, 0, 0, 0]\n  - [0, 1, 0, 0]\n  - [0, 0, 1, 0]\n  - [0, 0, 0, 1]\n"
        "# safety comes next\nsafety:\n  ramp_s: 1.5\n"
    )
    m = _random_transform(np.random.default_rng(11))
    tracker = np.random.default_rng(12).uniform(-80, 80, (6, 3))
    exp = apply_transform(m, tracker)
    pts = tmp_path / "points.yaml"
    pts.write_text(
        yaml.safe_dump({"points": [{"tracker": t.tolist(), "experiment": e.tolist()} for t, e in zip(tracker, exp)]})
    )
    r = runner.invoke(app, ["hw", "register", "--rig", str(rig), "--points", str(pts), "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["n_points"] == 6 and out["rms_mm"] < 1e-6 and not out["written"]
    assert np.allclose(out["matrix"], m, atol=1e-9)
    r = runner.invoke(app, ["hw", "register", "--rig", str(rig), "--points", str(pts), "--write"])
    assert r.exit_code == 0 and "written to" in r.stdout
    text = rig.read_text()
    assert "# my lab rig" in text and "# safety comes next" in text and "ramp_s: 1.5" in text
    loaded = from_dict(RigConfig, yaml.safe_load(text))
    assert np.allclose(loaded.registration_matrix, m, atol=1e-5) and loaded.safety.ramp_s == 1.5


def test_hw_register_bad_points_exit_2(tmp_path: Path) -> None:
    rig = tmp_path / "rig.yaml"
    rig.write_text("board: {port: /dev/ttyACM0}\ntracker: {port: /dev/ttyUSB0, tip: {port: 1}}\n")
    pts = tmp_path / "points.yaml"
    pts.write_text("points:\n  - {tracker: [0, 0, 0], experiment: [0, 0]}\n")
    r = runner.invoke(app, ["hw", "register", "--rig", str(rig), "--points", str(pts), "--json"])
    assert r.exit_code == 2
    assert "points[0].experiment" in json.loads(r.stdout)["error"]
    pts.write_text(
        "points:\n  - {tracker: [0, 0, 0], experiment: [0, 0, 0]}\n  - {tracker: [1, 1, 1], experiment: [1, 1, 1]}\n"
    )
    r = runner.invoke(app, ["hw", "register", "--rig", str(rig), "--points", str(pts)])
    assert r.exit_code == 2 and "at least 3 point pairs" in r.stderr
