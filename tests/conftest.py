"""Shared fixtures: the coarse robot meshes and the `softbot` entry point run in-process.

Tests marked `slow` (longer physics and end-to-end runs) are part of `make test`; `make test-fast`
leaves them out for the inner loop."""

from __future__ import annotations

import sys
from collections.abc import Callable

import pytest

from softbot_cli.cli.main import main
from softbot_cli.mesh.resolve import build_mesh
from softbot_cli.mesh.tetmesh import TetMesh
from softbot_cli.robot.geometry import RobotGeometry

# The longest test files, longest first (minutes on two workers: `make test` prints the slowest
# tests). The suite runs one file per worker in collection order, so these go first and the two
# workers finish together on the short ones.
LONGEST_FIRST = (
    "test_identify.py",
    "test_parallel_runs.py",
    "test_robot_pipeline.py",
    "test_fast_rig.py",
    "test_hyper_controller.py",
    "test_signals_parallel.py",
    "test_sections_hyper.py",
    "test_robot_flags.py",
    "test_trajectories.py",
    "test_perf_equivalence.py",
    "test_sections.py",
    "test_sweep.py",
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Reorder the files: LONGEST_FIRST in its order, then the others as collected."""
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file's own order kept


@pytest.fixture(scope="session")
def mesh1() -> TetMesh:
    """The one-module robot on the `coarse` preset (read-only, cached)."""
    return build_mesh(RobotGeometry(n_modules=1), "coarse")


@pytest.fixture(scope="session")
def mesh2() -> TetMesh:
    """The two-module robot on the `coarse` preset."""
    return build_mesh(RobotGeometry(n_modules=2), "coarse")


@pytest.fixture
def run_main(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> Callable[..., tuple[int, str, str]]:
    """`softbot ARGS…` through the real main() (error mapping included): (exit code, stdout, stderr)."""

    def run(*args: str) -> tuple[int, str, str]:
        monkeypatch.setattr(sys, "argv", ["softbot", *args])
        with pytest.raises(SystemExit) as e:
            main()
        out = capsys.readouterr()
        code = e.value.code
        return (0 if code is None else int(code)), out.out, out.err

    return run
