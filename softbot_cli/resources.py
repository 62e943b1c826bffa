"""Where the shipped data lives and how a name or a path becomes a file.

The shipped experiment protocols, rig and sweep files live in `experiments/` and the shipped
calibrations (with the hyper-reduction fits of their models, `calibration/hyper/`) in
`calibration/`, at the top of the checkout. A wheel carries them as `softbot_cli/data/<folder>`
(pyproject.toml maps the folders), so an installed package finds the same files wherever it runs:
`data_root` is that folder when it exists, else the checkout's top. A command argument that
names an existing file is that file; otherwise it may name a shipped file by its stem (`exp2`, `rig-emulated`, `reduced-1module`;
the robot designs of `experiments/robots/`: `paper-1module`, `three-chamber`).

Calibrations are searched in this order (docs/design.md §9): the file given with
`--calibration`; `calibration/reduced-<n>module.yaml` under the current directory (where
`softbot calibrate` writes by default); the shipped calibration. A robot design other than the
paper's has its own: `calibration/<design>-<kinematics>.yaml` (`three-chamber-rigid.yaml`).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from softbot_cli.errors import UserError

EXPERIMENTS = "experiments"
CALIBRATION = "calibration"
HYPER = "hyper"  # fitted hyper-reductions of the shipped calibrations (models/reduced/hyper.py)
ROBOTS = "robots"  # robot description files (robot/description.py), experiments/robots/


_FOLDERS = {
    EXPERIMENTS: Path(EXPERIMENTS),
    CALIBRATION: Path(CALIBRATION),
    HYPER: Path(CALIBRATION) / HYPER,
    ROBOTS: Path(EXPERIMENTS) / ROBOTS,
}


def data_root() -> Path:
    """The folder holding the shipped data: the wheel's softbot_cli/data, else the checkout's top."""
    package = Path(__file__).resolve().parent
    installed = package / "data"
    return installed if installed.is_dir() else package.parent


def data_dir(folder: str) -> Path:
    """The shipped data folder `folder` (`experiments`, `calibration`, `hyper` or `robots`) as a file-system path."""
    return data_root() / _FOLDERS[folder]


def shipped(folder: str) -> dict[str, Path]:
    """Stem -> path of every shipped YAML file in `folder`."""
    return {p.stem: p for p in sorted(data_dir(folder).glob("*.yaml"))}


def find(folder: str, name_or_path: str | Path, what: str = "file", prefix: str = "") -> Path:
    """An existing file `name_or_path`, else the shipped file of that stem in `folder` (only the
    stems starting with `prefix`: the shipped files of that kind, such as the rig files)."""
    path = Path(name_or_path)
    try:
        if path.is_file():
            return path
        if path.exists():
            raise UserError(f"{path}: not a regular file")
    except OSError as e:  # a name the file system refuses (too long, …): no such file
        raise UserError(f"{str(path)[:60]}: not a {what} ({e.strerror})") from None
    if str(path.parent) != ".":  # a path, not a shipped name
        raise UserError(f"{path}: no such file")
    files = {k: v for k, v in shipped(folder).items() if k.startswith(prefix)}
    stem = path.name[:-5] if path.name.endswith(".yaml") else path.name
    if stem in files:
        return files[stem]
    raise UserError(f"{path}: no such file, and no shipped {what} of that name (shipped: {', '.join(files)})")


def file_record(path: str | Path) -> dict[str, Any]:
    """What a run's /meta records of an input file: its absolute path and the SHA-256 of its bytes."""
    p = Path(path).absolute()
    return {"file": str(p), "sha256": hashlib.sha256(p.read_bytes()).hexdigest()}


def calibration_name(n_modules: int, kinematics: str, robot: str | None = None) -> str:
    """reduced-<n>module.yaml (rigid sections) or reduced-<kinematics>-<n>module.yaml for the
    paper's robot; <robot>-<kinematics>.yaml for the design named `robot`."""
    if robot is not None:
        return f"{robot}-{kinematics}.yaml"
    return (
        f"reduced-{n_modules}module.yaml" if kinematics == "rigid" else f"reduced-{kinematics}-{n_modules}module.yaml"
    )


def user_calibration_path(n_modules: int, kinematics: str, robot: str | None = None) -> Path:
    """Where `softbot calibrate` writes by default: ./calibration/<calibration_name>."""
    return Path("calibration") / calibration_name(n_modules, kinematics, robot)


def calibration_search(n_modules: int, kinematics: str, robot: str | None = None) -> list[Path]:
    """The default calibration files, in the order they are tried (`robot`: a design other than
    the paper's, by name)."""
    return [
        user_calibration_path(n_modules, kinematics, robot),
        data_dir(CALIBRATION) / calibration_name(n_modules, kinematics, robot),
    ]
