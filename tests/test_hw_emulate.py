"""`softbot hw emulate` as a library (plants/hardware/emulate.py), called directly: the emulators
start on ptys, the rig file written for them names those ptys and drives the rig, and they stop
cleanly — threads joined, ptys closed, the written file removed unless the user replaced it; bad
options are refused before any emulator starts."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest
import yaml

from softbot_cli.errors import UserError
from softbot_cli.plants.hardware import emulate as emulate_mod
from softbot_cli.plants.hardware.emulate import EmulatedRig, EmulateOptions, start_emulated_rig
from softbot_cli.plants.hardware.plant import check_rig
from softbot_cli.plants.hardware.rig import load_rig
from softbot_cli.resources import data_dir

EMULATED = data_dir("experiments") / "rig-emulated.yaml"


def options(tmp_path: Path, **kw: object) -> EmulateOptions:
    base: dict[str, object] = {"rig": "rig-emulated", "modules": 1, "physics": "linear"}
    base.update(kw)
    return EmulateOptions(**base)  # type: ignore[arg-type]


def assert_stopped(running: EmulatedRig) -> None:
    emu = running.emulator
    assert emu.stopped
    for device in (emu.board, emu.tracker):
        assert not device.connected and not device._thread.is_alive()


def test_the_written_rig_file_drives_the_emulators_and_goes_with_them(tmp_path: Path) -> None:
    live = tmp_path / "live.yaml"
    running = start_emulated_rig(options(tmp_path, write_rig=live, faults=("tracker.slow:30",)))
    try:
        info = running.info
        assert info["board_port"] == running.board_port and running.board_port.startswith("/dev/")
        assert info["tracker_port"] == running.tracker_port != running.board_port
        assert info["n_modules"] == 1 and info["physics"].startswith("linear")
        assert info["faults"] == ["tracker.slow:30"] and info["written_rig"] == str(live)
        assert info["pid"] == os.getpid()
        text = live.read_text()
        assert text.startswith(f"# written by 'softbot hw emulate' (pid {os.getpid()})")
        written = yaml.safe_load(text)
        shipped = yaml.safe_load(EMULATED.read_text())
        assert written["board"]["port"] == running.board_port and written["tracker"]["port"] == running.tracker_port
        # everything but the two ports is the rig file it was made from
        for part in ("board", "tracker"):
            written[part].pop("port")
            shipped[part].pop("port")
        assert written == shipped
        r = check_rig(load_rig(str(live)), rig_path=str(live), n_modules=1, frames=2)
        assert r["board"]["port"] == running.board_port and r["tracker"]["port"] == running.tracker_port
        assert not r["emulated"] and r["vented"]
        assert r["frames"][0]["tip"]["experiment_mm"] == pytest.approx([0.0, 0.0, 50.0], abs=0.011)
    finally:
        running.stop()
    assert_stopped(running)
    assert not live.exists()
    assert running.emulator.board.vents  # the board lost power: recorded as a vent
    running.stop()  # a second stop does nothing


def test_a_rig_file_replaced_while_running_is_kept(tmp_path: Path) -> None:
    live = tmp_path / "live.yaml"
    with start_emulated_rig(options(tmp_path, write_rig=live)) as running:
        assert yaml.safe_load(live.read_text())["board"]["port"] == running.board_port
        live.write_text("# the user's own file\n")
    assert_stopped(running)
    assert live.read_text() == "# the user's own file\n"


def test_serve_returns_after_the_duration_and_stops() -> None:
    running = start_emulated_rig(EmulateOptions("rig-emulated", modules=1, physics="linear"))
    t0 = time.monotonic()
    running.serve(0.3)
    assert 0.3 <= time.monotonic() - t0 < 5.0
    assert_stopped(running)


def test_serve_stops_on_sigterm_and_restores_the_handler(tmp_path: Path) -> None:
    live = tmp_path / "live.yaml"
    before = signal.getsignal(signal.SIGTERM)
    running = start_emulated_rig(options(tmp_path, write_rig=live))

    def terminate() -> None:  # once serve() has installed its handler
        deadline = time.monotonic() + 10
        while signal.getsignal(signal.SIGTERM) is before and time.monotonic() < deadline:
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGTERM)

    t = threading.Thread(target=terminate)
    t.start()
    t0 = time.monotonic()
    running.serve(30.0)
    t.join()
    assert time.monotonic() - t0 < 10.0
    assert_stopped(running)
    assert not live.exists() and signal.getsignal(signal.SIGTERM) is before


def test_serve_off_the_main_thread_leaves_signals_alone() -> None:
    running = start_emulated_rig(EmulateOptions("rig-emulated", modules=1, physics="linear"))
    before = signal.getsignal(signal.SIGTERM)
    t = threading.Thread(target=running.serve, args=(0.2,))
    t.start()
    t.join(timeout=10)
    assert not t.is_alive() and signal.getsignal(signal.SIGTERM) is before
    assert_stopped(running)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"physics": "quantum"}, "--physics: expected auto or linear, got 'quantum'"),
        ({"faults": ("board.melt",)}, "--fault: unknown fault 'board.melt'"),
        ({"rig": "no-such-rig"}, "no-such-rig: no such file"),
        ({"write_rig": "RIG"}, "is the --rig file itself"),
        ({"write_rig": "EXISTING"}, "exists (use --force to overwrite)"),
    ],
)
def test_bad_options_are_refused_before_any_emulator_starts(tmp_path: Path, monkeypatch, kw, message) -> None:
    rig = tmp_path / "rig.yaml"
    rig.write_text(EMULATED.read_text())
    existing = tmp_path / "mine.yaml"
    existing.write_text("# mine\n")
    kw = {**kw}
    if kw.get("write_rig") == "RIG":
        kw.update(write_rig=rig, rig=rig)
    elif kw.get("write_rig") == "EXISTING":
        kw.update(write_rig=existing)

    def tripped(*a: object, **k: object) -> None:
        raise AssertionError("an emulator started before the options were checked")

    monkeypatch.setattr(emulate_mod, "RigEmulator", tripped)
    with pytest.raises(UserError) as e:
        start_emulated_rig(options(tmp_path, **kw))
    assert message in str(e.value)
    assert existing.read_text() == "# mine\n" and rig.read_text() == EMULATED.read_text()


def test_a_board_with_too_few_channels_for_the_modules_is_refused(tmp_path: Path) -> None:
    rig = yaml.safe_load(EMULATED.read_text())
    rig["board"]["n_channels"] = 3
    rig["tracker"].pop("middle", None)
    path = tmp_path / "three.yaml"
    path.write_text(yaml.safe_dump(rig))
    with pytest.raises(UserError, match="3 channels cannot drive 6 pairs"):
        start_emulated_rig(EmulateOptions(path, modules=2, physics="linear"))
