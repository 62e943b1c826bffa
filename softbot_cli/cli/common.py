"""Helpers shared by the command modules: JSON output, pressure parsing, numeric option checks.

Errors are not reported here: a command raises UserError / RuntimeFault and the one error
wrapper of softbot_cli.cli.main prints it (one line on stderr; with --json also the JSON object).
A command whose result is already on stdout but that still ends in failure (a sweep with failed
runs) ends with `exit_after_result` instead, so stdout keeps exactly one JSON object.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from enum import Enum
from typing import TYPE_CHECKING, Any

import numpy as np
import typer

from softbot_cli.calibration.store import DEFAULT_KINEMATICS
from softbot_cli.errors import UserError

if TYPE_CHECKING:
    from softbot_cli.robot.description import Design


class Backend(str, Enum):
    """Where runs execute: the local process pool or Ray (campaigns/sweep_backends.py)."""

    local = "local"
    ray = "ray"


ADDRESS_HELP = "Ray cluster address (auto, HOST:6379, ray://HOST:10001); default: start a local Ray instance."


class ReducedKinematics(str, Enum):
    """The reduced model's cross-sections: rigid (the paper's beam) or deformable (section modes)."""

    rigid = "rigid"
    sections = "sections"


DEFAULT_REDUCED_KINEMATICS = ReducedKinematics(DEFAULT_KINEMATICS)
KINEMATICS_HELP = (
    "The reduced model's cross-sections: rigid (the paper's beam) or sections (deformable "
    "cross-sections, no Poisson locking; its own calibration, reduced-sections-<n>module.yaml); "
    f"default {DEFAULT_KINEMATICS}."
)

JsonOpt = typer.Option(False, "--json", help="Print one JSON object on stdout and nothing else.")

ROBOT_HELP = (
    "Robot description file or shipped design (paper-1module, paper-2module, three-chamber, "
    "three-module; docs/robots.md). Default: the paper's robot of --modules modules."
)


def robot_and_modules(robot: str | None, modules: int | None) -> tuple[Design | None, int]:
    """(design, modules) of `--robot` and `--modules`: no --robot is the paper's robot of --modules
    (default 1) and no design; a design's modules unless --modules says (then they must agree)."""
    if robot is None:
        return None, 1 if modules is None else modules
    from softbot_cli.robot.description import resolve_design

    design = resolve_design(robot, modules, "--robot")
    return design, design.geometry.n_modules


def actuator_count(design: Design | None, modules: int) -> int:
    """Pressure lines of the robot: the design's actuators, else the paper's three pairs per module."""
    return 3 * modules if design is None else design.geometry.n_actuators


def _default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    return str(o)


def emit(result: dict[str, Any], as_json: bool, human: Callable[[dict[str, Any]], str] | None = None) -> None:
    """Print `result` as one JSON object (--json) or as human text."""
    if as_json:
        sys.stdout.write(json.dumps(result, default=_default) + "\n")
    else:
        text = human(result) if human else json.dumps(result, indent=2, default=_default)
        sys.stdout.write(text.rstrip("\n") + "\n")


def parse_pressures(text: str, n_pairs: int, p_max_kpa: float) -> np.ndarray:
    """'200,0,0' -> array of kPa; exactly one value per pair, each within 0 … p_max."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = np.array([float(p) for p in parts])
    except ValueError:
        bad = next(p for p in parts if not _is_number(p))
        raise UserError(
            f"--pressure: '{bad}' is not a number (expected {n_pairs} comma-separated kPa values)"
        ) from None
    if len(values) != n_pairs:
        raise UserError(f"--pressure: expected {n_pairs} values (one per pair), got {len(values)}")
    if not np.all(np.isfinite(values)):
        raise UserError("--pressure: values must be finite")
    if np.any(values < 0):
        raise UserError(f"--pressure: negative pressure {values[values < 0][0]:g} kPa (pneumatic chambers only push)")
    if np.any(values > p_max_kpa):
        raise UserError(f"--pressure: {values[values > p_max_kpa][0]:g} kPa is above the limit of {p_max_kpa:g} kPa")
    return values


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


#: Seeds are non-negative integers that numpy and the logs (JSON) hold exactly.
MAX_SEED = 2**53


def check_number(value: float | None, option: str, low: float | None = None, high: float | None = None) -> None:
    """A numeric option is finite and within [low, high] (UserError naming it); None passes."""
    if value is None:
        return
    if isinstance(value, float) and not math.isfinite(value):
        raise UserError(f"{option}: must be a finite number, got {value}")
    if low is not None and value < low:
        raise UserError(f"{option}: must be >= {low:g}, got {value:g}")
    if high is not None and value > high:
        raise UserError(f"{option}: must be <= {high:g}, got {value:g}")


def check_seed(seed: int, option: str = "--seed") -> None:
    check_number(seed, option, 0, MAX_SEED)


def exit_after_result(message: str, exit_code: int) -> None:
    """End a command whose result was printed (it is the one JSON object on stdout) with the
    one-line error on stderr and `exit_code`."""
    typer.echo(f"softbot: error: {' '.join(message.split())}", err=True)
    raise typer.Exit(exit_code)
