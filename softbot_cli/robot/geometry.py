"""Robot design (paper Fig. 3, docs/design.md §2): cross-section, modules, chambers, pairs, frames.

All lengths in mm, angles in degrees. Experiment frame: origin on the axis at the top face of the
base clamp, +z from base to tip (the robot hangs; gravity is +z).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softbot_cli.config import check


@dataclass(frozen=True)
class RobotGeometry:
    n_modules: int = 1
    outer_diameter: float = 11.5  # D_ro
    lumen_diameter: float = 4.5  # D_ri
    chamber_inner_diameter: float = 1.5  # D_ci (the cavity)
    chamber_outer_diameter: float = 2.5  # D_co (fiber-reinforced wall)
    chamber_circle_diameter: float = 8.0  # D_cp
    slot_diameter: float = 1.5  # D_s
    slot_radius: float = 2.6  # slot centres (merged into the lumen wall)
    chamber_angles_deg: tuple[float, ...] = (30.0, 90.0, 150.0, 210.0, 270.0, 330.0)
    slot_angles_deg: tuple[float, ...] = (60.0, 180.0, 300.0)
    module_length: float = 55.0  # L
    cap_length: float = 2.0  # closed chamber ends
    clamp_length: float = 5.0  # lowest part of module 1, fixed in the clamp
    frame_spacing: float = 5.0  # beam frames of the reduced model (approximate spacing)

    def __post_init__(self) -> None:
        check(self.n_modules in (1, 2), "n_modules", f"must be 1 or 2, got {self.n_modules}")
        check(
            self.outer_diameter > self.chamber_circle_diameter + self.chamber_outer_diameter * 0.5,
            "outer_diameter",
            "chambers must lie inside the outer wall",
        )
        check(
            0 < self.chamber_inner_diameter < self.chamber_outer_diameter,
            "chamber_inner_diameter",
            "must be positive and smaller than chamber_outer_diameter",
        )
        check(self.module_length > 2 * self.cap_length, "module_length", "must exceed the two caps")
        check(len(self.chamber_angles_deg) == 6, "chamber_angles_deg", "six chambers are expected")
        check(0.5 <= self.frame_spacing <= 55.0, "frame_spacing", f"must be in 0.5 … 55 mm, got {self.frame_spacing}")

    # --- chambers and pairs -------------------------------------------------------------
    @property
    def chambers_per_module(self) -> int:
        return len(self.chamber_angles_deg)

    @property
    def pairs_per_module(self) -> int:
        return self.chambers_per_module // 2

    @property
    def n_pairs(self) -> int:
        return self.pairs_per_module * self.n_modules

    @property
    def n_chambers(self) -> int:
        return self.chambers_per_module * self.n_modules

    def chamber_angle(self, chamber: int) -> float:
        """Angle (deg, from +x about +z) of global chamber index `chamber`."""
        return self.chamber_angles_deg[chamber % self.chambers_per_module]

    def pair_of_chamber(self, chamber: int) -> int:
        """Global pair index: pair k holds the chambers at 120°·k ± 30° of its module."""
        module, local = divmod(chamber, self.chambers_per_module)
        k = int(round(self.chamber_angles_deg[local] / 120.0)) % self.pairs_per_module
        return module * self.pairs_per_module + k

    def pair_bend_direction_deg(self, pair: int) -> float:
        """Direction the tip moves in x-y when pair `pair` is pressurised (away from the pair)."""
        return (120.0 * (pair % self.pairs_per_module) + 180.0) % 360.0

    # --- axial layout (z along the robot) ------------------------------------------------
    def module_z_range(self, module: int) -> tuple[float, float]:
        z0 = -self.clamp_length + module * self.module_length
        return z0, z0 + self.module_length

    def chamber_z_range(self, module: int) -> tuple[float, float]:
        z0, z1 = self.module_z_range(module)
        return z0 + self.cap_length, z1 - self.cap_length

    @property
    def z_bottom(self) -> float:
        return -self.clamp_length

    @property
    def tip_z(self) -> float:
        """Rest height of the tip (centre of the top face)."""
        return self.module_z_range(self.n_modules - 1)[1]

    @property
    def middle_z(self) -> float | None:
        """Rest height of the middle tracker (module junction) of a two-module robot."""
        return self.module_z_range(0)[1] if self.n_modules == 2 else None

    def frame_z(self) -> np.ndarray:
        """Rest heights of the beam frames: frame 0 at the clamp (z = 0) to the tip, evenly spaced,
        with a frame at every module junction."""
        zs = [0.0]
        for m in range(self.n_modules):
            a = max(self.module_z_range(m)[0], 0.0)
            b = self.module_z_range(m)[1]
            n = max(1, int(round((b - a) / self.frame_spacing)))
            zs.extend(np.linspace(a, b, n + 1)[1:].tolist())
        return np.asarray(zs)

    def breakpoints_z(self) -> list[float]:
        """z values the mesh layers must contain: bottom, clamp face, chamber ends, junctions, tip and
        every beam frame (so each frame carries a rigid layer of nodes and the reduced model's
        Jacobian has full column rank)."""
        zs = {self.z_bottom, 0.0, self.tip_z, *self.frame_z().tolist()}
        for m in range(self.n_modules):
            zs.update(self.module_z_range(m))
            zs.update(self.chamber_z_range(m))
        return sorted(zs)


def chamber_centres(geom: RobotGeometry) -> np.ndarray:
    """(6, 2) x-y centres of one module's chambers."""
    r = geom.chamber_circle_diameter / 2
    a = np.deg2rad(np.asarray(geom.chamber_angles_deg))
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def slot_centres(geom: RobotGeometry) -> np.ndarray:
    """(3, 2) x-y centres of the actuation-pipe slots."""
    a = np.deg2rad(np.asarray(geom.slot_angles_deg))
    return np.stack([geom.slot_radius * np.cos(a), geom.slot_radius * np.sin(a)], axis=1)
