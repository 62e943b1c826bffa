"""Pressure board: SOFTBOT-PB framing and parsing, the Python firmware model against the shared
vectors, the client's retry / bad-reply logic, and the host-side set-point limiter."""

from __future__ import annotations

import codecs
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from link_fixtures import ScriptedLink

from softbot_cli.plants.hardware.board import (
    Applied,
    BoardClient,
    BoardFault,
    BoardProtocolError,
    BoardStatus,
    BoardVersion,
    ErrorReply,
    Ok,
    decode_line,
    frame,
    parse_reply,
    unframe,
)
from softbot_cli.plants.hardware.crc import crc16, crc16_hex
from softbot_cli.plants.hardware.firmware_model import FirmwareModel
from softbot_cli.plants.hardware.link import LinkLost, LinkTimeout
from softbot_cli.plants.hardware.plant import limit_setpoints

VECTORS = Path(__file__).resolve().parent.parent / "firmware" / "test_vectors.txt"


# ----------------------------------------------------------------------------- CRC and framing
def test_crc16_arc_vectors() -> None:
    assert crc16(b"INIT:") == 0xE3A5
    assert crc16(b"OKAY") == 0xA896
    assert crc16(b"123456789") == 0xBB3D  # CRC-16/ARC check value
    assert crc16_hex("V") == "3E80"


def test_frame_and_unframe() -> None:
    assert frame("V") == b"V*3E80\n"
    assert unframe(b"V*3E80\n") == "V"
    assert unframe(b"V*3e80\r\n") == "V"  # lower-case hex and CRLF accepted
    for bad in (b"V*3E81\n", b"V\n", b"V*3E8\n", b"V*3E8G\n", b"\n", b"V\x00*3E80\n"):
        with pytest.raises(BoardProtocolError):
            unframe(bad)


def test_parse_every_reply_kind() -> None:
    assert parse_reply("SOFTBOT-PB 1.0.0 6 400.0") == BoardVersion("1.0.0", 6, 400.0)
    a = parse_reply("A 12 3 100.0 0.0 50.5")
    assert a == Applied(12, 3, (100.0, 0.0, 50.5)) and a.clamped and a.watchdog_tripped
    assert parse_reply("OK X") == Ok("X", "")
    assert parse_reply("OK W 500") == Ok("W", "500")
    assert parse_reply("OK L 250.0") == Ok("L", "250.0")
    assert parse_reply("S WATCHDOG 250.0 100 0.0 0.0 0.0") == BoardStatus("WATCHDOG", 250.0, 100, (0.0, 0.0, 0.0))
    assert parse_reply("ERR 1 BADCRC") == ErrorReply(1, "BADCRC")
    for bad in (
        "",
        "A",
        "A 1 0",
        "A 70000 0 1.0",
        "A 1 4 1.0",
        "A 1 0 -1.0",
        "OK",
        "OK Y",
        "S HAPPY 1.0 1 0.0",
        "ERR 1 OOPS",
        "ERR 9 BADCRC",
        "SOFTBOT-PB 1.0 0 400.0",
        "HELLO",
        "A 1 0 1.0  2.0",
    ):
        with pytest.raises(BoardProtocolError):
            parse_reply(bad)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=120))
def test_random_bytes_never_crash_the_reply_decoder(data: bytes) -> None:
    try:
        decode_line(data)
    except BoardProtocolError:
        pass


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet="AOKSPVXWLER 0123456789.-ACTIVEDSOFTBOT", max_size=60))
def test_random_bodies_never_crash_the_reply_parser(body: str) -> None:
    """Past the CRC (which random bytes rarely pass) the parser still only raises its own error."""
    try:
        parse_reply(body)
    except BoardProtocolError:
        pass


@settings(max_examples=300, deadline=None)
@given(
    st.text(
        alphabet=st.characters(min_codepoint=0x20, max_codepoint=0x7E, blacklist_characters="*"),
        min_size=1,
        max_size=80,
    ),
    st.integers(min_value=1, max_value=0xFFFF),
)
def test_a_frame_with_a_wrong_crc_is_never_accepted(body: str, delta: int) -> None:
    good = frame(body)
    assert unframe(good) == body
    bad_crc = crc16(body.encode()) ^ delta
    with pytest.raises(BoardProtocolError, match="CRC"):
        unframe(f"{body}*{bad_crc:04X}\n".encode())


@settings(max_examples=200, deadline=None)
@given(st.text(alphabet="0123456789. APSVXWLOKERDT", min_size=1, max_size=60), st.data())
def test_any_single_byte_corruption_is_rejected(body: str, data: st.DataObject) -> None:
    raw = bytearray(frame(body)[:-1])
    i = data.draw(st.integers(0, len(raw) - 1))
    new = data.draw(st.integers(0x20, 0x7E).filter(lambda b: b != raw[i]))
    raw[i] = new
    old = frame(body)[i]
    try:
        got = unframe(bytes(raw))
    except BoardProtocolError:
        return
    # the only accepted change: the case of a hex letter in the CRC field (same value, same body)
    assert i > len(body) and chr(new).upper() == chr(old).upper() and got == body


# ----------------------------------------------------------------------------- firmware model vs vectors
def _unescape(s: str) -> bytes:
    return codecs.escape_decode(s.encode())[0]  # type: ignore[no-any-return]


def test_python_firmware_model_replays_the_shared_vectors() -> None:
    fw = FirmwareModel(6, 400.0)
    pending: list[bytes] = []
    now = 0
    n_checked = 0
    for lineno, line in enumerate(VECTORS.read_text().splitlines(), 1):
        if not line or line.startswith("#"):
            continue
        op, _, arg = line.partition(" ")
        if op in ("t", ">", ">>"):
            assert not pending, f"line {lineno}: unexpected reply {pending}"
        if op == "t":
            now = int(arg)
            fw.tick(now)
        elif op == ">":
            pending += fw.feed(frame(arg), now)
        elif op == ">>":
            pending += fw.feed(_unescape(arg) + b"\n", now)
        elif op == "<":
            assert pending, f"line {lineno}: expected {arg!r}, got nothing"
            got = pending.pop(0)
            assert unframe(got) == arg, f"line {lineno}"
            n_checked += 1
        elif op == "=":
            assert fw.counts == [int(v) for v in arg.split()], f"line {lineno}"
        elif op == "-":
            assert not pending, f"line {lineno}"
        else:
            raise AssertionError(f"line {lineno}: unknown op {op}")
    assert not pending
    assert n_checked > 60


def test_firmware_model_events() -> None:
    fw = FirmwareModel(3, 400.0)
    fw.feed(frame("W 100") + frame("P 1 10.0 0.0 0.0"), 0)
    assert not fw.tick(99)
    assert fw.tick(100) and fw.state == "WATCHDOG"
    assert fw.events[-1].kind == "watchdog" and fw.events[-1].had_pressure
    fw.feed(frame("X"), 200)
    assert fw.events[-1].kind == "vent" and not fw.events[-1].had_pressure


# ----------------------------------------------------------------------------- client retry logic
def _applied_for(values: str, flags: int = 0):  # type: ignore[no-untyped-def]
    def reply(cmd: bytes) -> bytes:
        seq = cmd.split(b" ")[1].decode()
        return frame(f"A {seq} {flags} {values}")

    return reply


def test_client_retries_after_a_bad_reply_and_resets_the_counter() -> None:
    link = ScriptedLink([b"\x01\x02garbage\n", _applied_for("1.0 2.0 3.0")])
    c = BoardClient(link, retries=2, max_bad_replies=3)  # type: ignore[arg-type]
    c.n_channels = 3
    r = c.set_pressures([1.0, 2.0, 3.0])
    assert r.applied_kpa == (1.0, 2.0, 3.0)
    assert c.bad_replies == 1 and c.consecutive_bad == 0
    assert link.written[0] == link.written[1] == frame("P 1 1.0 2.0 3.0")  # same seq: a retry is idempotent


def test_client_skips_a_late_reply_to_an_earlier_command() -> None:
    link = ScriptedLink([frame("A 41 0 9.0 9.0 9.0"), _applied_for("1.0 0.0 0.0")])
    c = BoardClient(link)  # type: ignore[arg-type]
    c.n_channels, c.seq = 3, 41
    assert c.set_pressures([1.0, 0.0, 0.0]).seq == 42
    assert c.bad_replies == 0


def test_client_discards_the_late_reply_to_a_timed_out_command() -> None:
    # attempt 1 times out; its reply (same seq, old values) arrives while attempt 2 waits: not taken for it
    link = ScriptedLink([LinkTimeout("t"), _applied_for("9.0 9.0 9.0"), _applied_for("1.0 2.0 3.0")])
    c = BoardClient(link, retries=2)  # type: ignore[arg-type]
    c.n_channels = 3
    assert c.set_pressures([1.0, 2.0, 3.0]).applied_kpa == (1.0, 2.0, 3.0)
    assert c.pending.discarded == 1 and c.pending.timeouts == 1 and c.bad_replies == 1 and c.consecutive_bad == 0
    assert c.last_request is not None and c.last_request.command == "P" and c.last_reply_s >= 0.0


def test_client_faults_when_replies_come_late_too_often() -> None:
    # every command: a timeout, the late reply, then the reply to the retry. Never two bad replies in a
    # row, but more than max_late_replies late ones among the last commands is a fault.
    script: list[object] = []
    for _ in range(10):
        script += [LinkTimeout("t"), _applied_for("1.0 0.0 0.0"), _applied_for("1.0 0.0 0.0")]
    c = BoardClient(ScriptedLink(script), retries=2, max_bad_replies=3, max_late_replies=5)  # type: ignore[arg-type]
    c.n_channels = 3
    with pytest.raises(
        BoardFault, match=r"6 of its last \d+ replies came late or not at all \(limit safety.max_late_replies = 5\)"
    ):
        for _ in range(10):
            c.set_pressures([1.0, 0.0, 0.0])
    assert c.consecutive_bad <= 1


def test_client_faults_after_too_many_bad_replies() -> None:
    bad_crc = b"OK X*0000\n"
    link = ScriptedLink([bad_crc, LinkTimeout("t"), bad_crc, bad_crc, bad_crc])
    c = BoardClient(link, retries=10, max_bad_replies=3)  # type: ignore[arg-type]
    with pytest.raises(BoardFault, match=r"4 bad replies in a row \(limit 3\); last: bad CRC"):
        c.vent()


def test_client_faults_when_attempts_run_out_and_names_the_cause() -> None:
    link = ScriptedLink([LinkTimeout("t"), LinkTimeout("t")])
    c = BoardClient(link, retries=1, max_bad_replies=10)  # type: ignore[arg-type]
    with pytest.raises(BoardFault, match=r"no valid reply to 'V' after 2 attempts \(last: timeout"):
        c.version()


def test_client_port_lost_and_board_refusals() -> None:
    c = BoardClient(ScriptedLink([LinkLost("scripted: port lost (EIO)")]))  # type: ignore[arg-type]
    with pytest.raises(BoardFault, match="port lost"):
        c.status()
    c = BoardClient(ScriptedLink([frame("ERR 6 RANGE")]))  # type: ignore[arg-type]
    with pytest.raises(BoardFault, match="refused 'W 5': ERR 6 RANGE"):
        c.set_watchdog(5)
    link = ScriptedLink([frame("ERR 1 BADCRC"), frame("OK X")])  # damaged in transit: retried
    c = BoardClient(link)  # type: ignore[arg-type]
    c.vent()
    assert c.bad_replies == 1 and len(link.written) == 2


def test_client_refuses_values_above_its_limit_or_negative() -> None:
    link = ScriptedLink([])
    c = BoardClient(link)  # type: ignore[arg-type]
    c.n_channels, c.max_kpa = 3, 250.0
    with pytest.raises(BoardFault, match="refusing 250.1 kPa"):
        c.set_pressures([0.0, 250.1, 0.0])
    with pytest.raises(BoardFault, match="negative"):
        c.set_pressures([0.0, -1.0, 0.0])
    with pytest.raises(BoardFault, match="2 values for 3 channels"):
        c.set_pressures([0.0, 1.0])
    assert link.written == []


# ----------------------------------------------------------------------------- host-side limiter
@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1000, 2000, allow_nan=False), min_size=3, max_size=3),
    st.lists(st.integers(0, 2500), min_size=3, max_size=3),
    st.floats(0.001, 0.5),
    st.floats(1.0, 400.0),
    st.floats(1.0, 5000.0),
)
def test_limit_setpoints_never_exceeds_the_ceiling_or_the_rate(cmd, last_t, dt, ceiling, rate) -> None:  # type: ignore[no-untyped-def]
    last = np.minimum(np.array(last_t) / 10.0, np.floor(ceiling * 10 + 1e-9) / 10)
    out = limit_setpoints(np.array(cmd), last, dt, ceiling, rate)
    assert np.all(out >= 0.0) and np.all(out <= ceiling + 1e-9)
    assert np.all(np.abs(out - last) <= rate * dt + 1e-9)
    assert np.allclose(out * 10, np.rint(out * 10))  # on the 0.1 kPa wire grid
    # and it moves as far towards the command as allowed (within one grid step)
    want = np.clip(np.array(cmd), 0.0, ceiling)
    reach = np.clip(want, last - rate * dt, last + rate * dt)
    assert np.all(np.abs(out - reach) <= 0.1 + 1e-9)
