"""The faults the rig emulators can inject (`emulator.faults` in a rig file, `hw emulate --fault`)."""

from __future__ import annotations

FAULTS = {
    "board.disconnect": "close the board's pty (the emulated firmware keeps running: its watchdog vents)",
    "board.garbled": "board replies are replaced by random bytes",
    "board.bad_crc": "board replies carry a wrong CRC",
    "board.slow": "board replies are sent 1 s late (beyond the client's timeout)",
    "tracker.disconnect": "close the tracker's pty",
    "tracker.garbled": "tracker replies are replaced by random bytes",
    "tracker.bad_crc": "tracker replies carry a wrong CRC",
    "tracker.slow": "tracker replies are sent 1 s late",
    "tracker.missing": "the tip tool is reported MISSING",
    "tracker.missing_middle": "the middle tool is reported MISSING",
    "tracker.out_of_volume": "the tip tool is reported MISSING with the out-of-volume bit set",
}
SLOW_DELAY_S = 1.0


def parse_fault(spec: str) -> tuple[str, float]:
    """'board.bad_crc:2.5' -> ('board.bad_crc', 2.5); ValueError naming the known faults."""
    name, _, after = spec.partition(":")
    if name not in FAULTS:
        raise ValueError(f"unknown fault {name!r} (known: {', '.join(FAULTS)})")
    try:
        after_s = float(after) if after else 0.0
    except ValueError:
        raise ValueError(f"fault {spec!r}: '{after}' is not a number of seconds") from None
    if not after_s >= 0.0:
        raise ValueError(f"fault {spec!r}: after_s must be >= 0")
    return name, after_s
