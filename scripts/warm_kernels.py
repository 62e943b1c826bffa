"""Compile softbot's numba kernels into their on-disk cache before the test suite runs.

The kernels compile on first use and are cached beside their sources (`cache=True`). On a fresh
clone every pytest worker, and every process a test starts (sweep workers, the emulated rig, the
signal tests), would compile the same kernels again. Two processes here compile them once, each
about half of the work (the rigid reduced models and the controller; the full FEM and the deformable
sections), so the suite only loads them.
Run: python scripts/warm_kernels.py (`make test` does)."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TINY_EXP1 = "experiment: exp1\nprotocol: {points: [[0, 0, 50], [3, 0, 52]], hold_steps: 2, repetitions: 1}\n"
TINY_EXP2 = (  # a short circle: the reach check's QP and the deformable-section step
    "experiment: exp2\nprotocol:\n  lead_in_steps: 3\n  laps: 1\n"
    "  trajectories: [{name: C30, shape: circle, size: 30, z: 55, steps_per_lap: 6}]\n"
)


def groups(folder: Path) -> list[list[list[str]]]:
    """Two lists of softbot command lines; together they reach every compiled kernel, and no
    kernel is compiled by both (they would compile it at the same time, twice the work)."""
    config, circle, rig = folder / "tiny.yaml", folder / "circle.yaml", folder / "sections-rig.yaml"
    config.write_text(TINY_EXP1)
    circle.write_text(TINY_EXP2)
    rig.write_text("mesh: coarse\nreduced_kinematics: sections\n")  # no rigid model in the second group
    run = ["run", "exp1", "--config", str(config), "--plant", "reduced", "--mesh", "coarse"]
    coarse = ["--plant", "reduced", "--mesh", "coarse", "--model-mesh", "coarse", "--allow-unreachable"]
    rigid = [  # the rigid reduced model and the controller's QP
        [*run, "--closed-loop", "--out", str(folder / "closed.mcap")],
        ["run", "exp2", "--config", str(circle), *coarse, "--out", str(folder / "circle.mcap")],
    ]
    full = [  # the deformable sections after the full FEM: they share its material kernels
        ["simulate", "-p", "20,0,0", "--model", "full", "--mesh", "coarse"],
        ["simulate", "-p", "20,0,0", "--model", "full", "--mesh", "coarse", "--material", "neohookean"],
        ["simulate", "-p", "20,0,0", "--model", "reduced", "--reduced-kinematics", "sections", "--mesh", "coarse"],
        ["run", "exp2", "--config", str(circle), "--rig", str(rig), "--plant", "reduced", "--model-mesh", "coarse",
         "--allow-unreachable", "--reduced-kinematics", "sections", "--controller-model", "hyper",
         "--out", str(folder / "sections.mcap")],
    ]  # fmt: skip
    return [rigid, full]


def run_group(commands: list[list[str]], log: Path) -> subprocess.Popen[bytes]:
    """One process that runs the commands one after the other and stops at the first failure."""
    code = (
        "import json, sys\n"
        "from softbot_cli.cli.main import app\n"
        "for argv in json.loads(sys.argv[1]):\n"
        "    try:\n"
        "        app(argv)\n"
        "    except SystemExit as e:\n"
        "        if e.code:\n"
        "            raise\n"
    )
    return subprocess.Popen(
        [sys.executable, "-c", code, json.dumps(commands)], stdout=subprocess.DEVNULL, stderr=log.open("wb")
    )


def main() -> int:
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        logs = [Path(tmp) / f"group-{i}.log" for i in range(2)]
        procs = [run_group(g, log) for g, log in zip(groups(Path(tmp)), logs, strict=True)]
        ends: dict[int, float] = {}  # each group's time, to keep the two balanced
        while len(ends) < len(procs):
            ends.update(
                {i: time.perf_counter() - t0 for i, p in enumerate(procs) if i not in ends and p.poll() is not None}
            )
            time.sleep(0.2)
        codes = [p.returncode for p in procs]
        for code, log in zip(codes, logs, strict=True):
            if code:
                sys.stderr.write(log.read_text(errors="replace")[-2000:])
    times = ", ".join(f"{ends[i]:.0f} s" for i in range(len(procs)))
    print(
        f"warm_kernels: compiled in {time.perf_counter() - t0:.0f} s (groups {times}; exit codes {codes})",
        file=sys.stderr,
    )
    return max(codes)


if __name__ == "__main__":
    sys.exit(main())
