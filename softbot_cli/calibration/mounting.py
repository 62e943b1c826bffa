"""The robot's mounting in the experiment frame, and the controller's model seen through it.

An identified calibration says how the robot's base sits in the experiment frame: a rotation (two
angles, the components about +x and +y of a rotation vector; a rotation about the robot's own
axis is not part of it) and an offset, p_exp = R p_robot + o. Gravity points along +z in the
experiment frame, so in the robot frame it points along Rᵀ e_z. `MountedModel` maps the model's
effector positions and their sensitivities into the experiment frame, where the controller's
targets and the tracker are (as the simulated rigs map theirs, plants/simulated.py R_tilt).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softbot_cli.models.base import Linearization, StaticResult, mapped
from softbot_cli.models.reduced.rotations import exp_so3

EXPERIMENT_GRAVITY = np.array([0.0, 0.0, 1.0])  # the robot hangs (docs/design.md §3)


@dataclass(frozen=True)
class Mounting:
    rotation_deg: tuple[float, float] = (0.0, 0.0)  # rotation-vector components about +x, +y
    offset_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def matrix(self) -> NDArray[np.float64]:
        return rotation_matrix(np.deg2rad(self.rotation_deg))

    def gravity_direction(self) -> tuple[float, float, float]:
        """Gravity in the robot frame: Rᵀ e_z."""
        g = self.matrix().T @ EXPERIMENT_GRAVITY
        return (float(g[0]), float(g[1]), float(g[2]))

    def apply(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """Robot-frame points (…, 3) in the experiment frame."""
        return np.asarray(p) @ self.matrix().T + np.asarray(self.offset_mm)

    def describe(self) -> dict[str, Any]:
        return {"rotation_deg": list(self.rotation_deg), "offset_mm": list(self.offset_mm)}


def rotation_matrix(angles_rad: NDArray[np.float64] | tuple[float, float]) -> NDArray[np.float64]:
    """R = exp([a_x, a_y, 0]^)."""
    a = np.asarray(angles_rad, float)
    return exp_so3(np.array([a[0], a[1], 0.0]))


class MountedModel:
    """A static model whose effector outputs are in the experiment frame: tip and the other trackers (and the
    nodal positions) mapped by the mounting, their pressure sensitivities rotated. Everything else
    (mesh, config, system, frames, set_young, …) is the wrapped model's."""

    def __init__(self, model: Any, mounting: Mounting):
        self.model = model
        self.mounting = mounting
        self._R = mounting.matrix()

    def __getattr__(self, name: str) -> Any:
        if name == "model" or name.startswith("__"):  # not yet set (copy, unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.model, name)

    def solve(self, pressures_kpa: NDArray[np.float64], *args: Any, **kwargs: Any) -> StaticResult:
        return mapped(self.model.solve(pressures_kpa, *args, **kwargs), self.mounting.apply)

    def reset(self) -> None:
        self.model.reset()

    def linearization(self) -> Linearization:
        lin = self.model.linearization()
        m, R = self.mounting, self._R
        points = {key: m.apply(p) for key, p in lin.trackers.items()}
        W = {key: R @ w for key, w in lin.W_trackers.items()}
        return Linearization(
            tip=m.apply(lin.tip),
            middle=points.get("middle"),
            W_ea=R @ lin.W_ea,
            W_ea_middle=W.get("middle"),
            W_aa=lin.W_aa,
            trackers=points,
            W_trackers=W,
        )
