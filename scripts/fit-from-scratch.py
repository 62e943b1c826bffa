"""Train the deformable-section controller model's subspace fit from scratch, as a user's first
use does without a shipped fit, and compare it with the shipped one (docs/performance.md §13.1).

    /usr/bin/time -v python scripts/fit-from-scratch.py --modules 2 --mesh medium

The shipped fits are hidden and the cache is a new empty directory, so the whole fit runs (the
plain model's training equilibria, the POD, the three sparse NNLS problems). Prints the seconds of
the model's build and of the training, what the fit kept, and each array's largest relative
difference from the shipped fit of the same key (index arrays: equal or not)."""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--modules", type=int, default=2)
    ap.add_argument("--mesh", default="medium")
    a = ap.parse_args()

    os.environ["SOFTBOT_CACHE_DIR"] = tempfile.mkdtemp()  # an empty cache, read when the model is built
    from softbot_cli.calibration.setup import controller_setup
    from softbot_cli.models.reduced import hyper

    shipped = hyper.SHIPPED
    hyper.SHIPPED = Path(tempfile.mkdtemp())  # no shipped fit is found
    setup = controller_setup(a.modules, a.mesh, None, "hyper", kinematics="sections")
    mesh = setup.build_mesh()
    t0 = time.perf_counter()
    model = setup.build(mesh)
    red = model.reduction
    print(f"model built in {time.perf_counter() - t0:.1f} s, training {red.info['training_seconds']:.1f} s")
    print({k: v for k, v in red.describe().items() if k != "cache"})
    name = Path(red.info["cache"]).name
    if not (shipped / name).exists():
        print(f"no shipped fit {name} to compare with")
        return
    ref, new = np.load(shipped / name), np.load(red.info["cache"])
    for key in ref.files:
        x, y = ref[key], new[key]
        if x.dtype.kind in "iub":
            print(f"{key}: {'equal' if np.array_equal(x, y) else 'different'}")
        elif x.dtype.kind == "f" and x.shape == y.shape:
            print(f"{key}: largest relative difference {np.abs(x - y).max() / max(np.abs(x).max(), 1e-300):.1e}")


if __name__ == "__main__":
    main()
