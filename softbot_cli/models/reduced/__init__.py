"""Beam-reduced model (paper §III-A, docs/design.md §7): rotations and the beam mapping x = A(q), J = ∂A/∂q."""

from softbot_cli.models.reduced.beam import BeamMapping, BeamState
from softbot_cli.models.reduced.rotations import (
    exp_so3,
    hat,
    left_jacobian,
    log_so3,
    right_jacobian,
    right_jacobian_inv,
    slerp,
    vee,
)

__all__ = [
    "BeamMapping",
    "BeamState",
    "exp_so3",
    "hat",
    "left_jacobian",
    "log_so3",
    "right_jacobian",
    "right_jacobian_inv",
    "slerp",
    "vee",
]
