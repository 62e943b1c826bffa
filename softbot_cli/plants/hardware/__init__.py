"""The real rig (paper §IV-A): pressure board + NDI Aurora over serial, their emulators, safety.

Entry point for the run loop: `make_hardware_plant(rig_path, n_modules)`. Modules: crc (CRC-16/ARC),
link (pyserial wrapper), replies (matching replies to requests, late replies, bad-reply counts),
board (our SOFTBOT-PB protocol + client), aurora (NDI API client and parsing), registration (rigid
fit), rig (rig-file dataclasses), firmware_model (the firmware's logic in Python), faults and
emulators (pty emulators + fault injection), plant (HardwarePlant).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from softbot_cli.plants.hardware.emulators import Physics
    from softbot_cli.plants.hardware.plant import HardwarePlant
    from softbot_cli.robot.description import Design


def make_hardware_plant(
    rig_path: str, n_modules: int, physics: Physics | None = None, robot: Design | None = None
) -> HardwarePlant:
    """Load and validate the rig file (UserError naming the key) and build the plant (not started).

    With `port: emulated` the plant starts in-process emulators in `start()` and stops them in
    `close()`; `physics` overrides the emulator physics (default: rig emulator.physics).
    """
    from softbot_cli.plants.hardware.plant import HardwarePlant
    from softbot_cli.plants.hardware.rig import load_rig

    return HardwarePlant(load_rig(rig_path), n_modules, rig_path=str(rig_path), physics=physics, robot=robot)


__all__ = ["make_hardware_plant"]
