"""Output files: checked before any long work starts, written under a temporary name and renamed
into place, and never overwriting a file the command did not create unless it was given --force.

`check_output_file(path, "--out", force=...)` is called by a command before it starts its work
(a fit, a run, an emulator), so a path that cannot be an output fails at once with exit 2: a
directory, an existing file (without --force), a file name without the expected suffix, a path
under an existing file, under a pseudo file system (/proc, /sys, /dev), in a folder that does not
exist (a file the user names goes into an existing folder: a mistyped folder is an error, not a
new tree; a command's default file, such as ./calibration/…, creates its folder), or in a folder
that cannot be written. `check_output_folder` does the same for an output folder (created, with
its parents, when missing). `write_text` and
`atomic_path` then write the file under a temporary name next to it and rename it into place,
so a reader never sees half a file and an interrupted write leaves the old file intact.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from softbot_cli.errors import UserError

#: Pseudo file systems: nothing a command writes belongs there.
PSEUDO_ROOTS = ("/proc", "/sys", "/dev")


def _pseudo_root(path: Path) -> str | None:
    text = os.path.abspath(path)
    return next((r for r in PSEUDO_ROOTS if text == r or text.startswith(r + "/")), None)


def _first_existing(path: Path) -> Path:
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_output_folder(path: Path, option: str, *, create: bool = True) -> Path:
    """`path` can be (or become) a folder the command writes into; UserError naming `option`."""
    root = _pseudo_root(path)
    if root is not None:
        raise UserError(f"{option}: {path} is under {root}, not a place for output files")
    if path.exists() and not path.is_dir():
        raise UserError(f"{option}: {path} exists and is not a folder")
    base = _first_existing(path)
    if not base.is_dir():
        raise UserError(f"{option}: {path}: {base} is a file, not a folder")
    if base != Path(os.path.abspath(path)) and not create:
        raise UserError(f"{option}: {path}: folder {base} exists, but not {path}")
    if not os.access(base, os.W_OK | os.X_OK):
        raise UserError(f"{option}: {path}: cannot write in {base} (permission denied)")
    return path


def check_output_file(
    path: Path,
    option: str,
    *,
    force: bool = False,
    create_folders: bool = False,
    suffixes: tuple[str, ...] = (),
) -> Path:
    """`path` can be written as a new output file (or, with `force`, replace a regular file);
    UserError (exit 2) naming `option` otherwise. `create_folders`: missing parent folders will
    be created (else they must exist). `suffixes`: the file name must end in one of them."""
    root = _pseudo_root(path)
    if root is not None:
        raise UserError(f"{option}: {path} is under {root}, not a place for output files")
    if path.is_dir():
        raise UserError(f"{option}: {path} is a directory, not a file name")
    if suffixes and path.suffix.lower() not in suffixes:
        raise UserError(f"{option}: expected a {' or '.join(suffixes)} file name, got {path}")
    if path.exists() or path.is_symlink():
        if not force:
            raise UserError(f"{option}: {path} exists (use --force to overwrite)")
        if not path.is_file():
            raise UserError(f"{option}: {path} exists and is not a regular file")
    parent = path.parent
    if parent.exists() and not parent.is_dir():
        raise UserError(f"{option}: {path}: {parent} is a file, not a folder")
    if not parent.exists():
        base = _first_existing(parent)
        if not base.is_dir():
            raise UserError(f"{option}: {path}: {base} is a file, not a folder")
        if not create_folders:
            raise UserError(f"{option}: {path}: folder {parent} does not exist (create it first)")
        check_output_folder(parent, option)
    elif not os.access(parent, os.W_OK | os.X_OK):
        raise UserError(f"{option}: {path}: cannot write in {parent} (permission denied)")
    return path


def temporary_name(path: Path) -> Path:
    """The name `path` is written under before it is renamed into place (same folder, same suffix)."""
    return path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")


@contextmanager
def atomic_path(path: Path, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path next to `path` to write; on success it becomes `path` (refused, and
    the temporary file removed, when `path` appeared meanwhile and `force` is not set); on any
    error the temporary file is removed and `path` is untouched."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_name(path)
    try:
        yield tmp
        _publish(tmp, path, force)
    finally:
        with suppress(OSError):
            tmp.unlink()


def _publish(tmp: Path, path: Path, force: bool) -> None:
    if force:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)  # atomic, and fails if `path` exists: never replaces someone's file
    except FileExistsError:
        raise UserError(f"{path}: exists (use --force to overwrite)") from None
    except OSError:  # a file system without hard links
        if path.exists():
            raise UserError(f"{path}: exists (use --force to overwrite)") from None
        os.replace(tmp, path)


def write_text(path: Path, text: str, *, force: bool = False) -> Path:
    """Write `text` to `path` through a temporary file and a rename (see atomic_path)."""
    with atomic_path(path, force=force) as tmp:
        tmp.write_text(text)
    return path
