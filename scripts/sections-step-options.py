"""The hyper-reduced deformable-section controller step under changes of its design (one module,
`medium`; docs/performance.md §13): the closed-loop control step of `softbot bench control`
(the controller's model as its own plant), CPU time on one compiled thread, with the tip error it
tracks that plant with, and the model's tips against the shipped model's in the three calibration
tests.

    python scripts/sections-step-options.py shipped                 # the shipped model
    python scripts/sections-step-options.py tolerance 1e-2          # its fit stopped at another residual
    python scripts/sections-step-options.py basis affine,anticlastic,chambers,pod3
    python scripts/sections-step-options.py lagged                  # linearised with the previous step's tangent
    python scripts/sections-step-options.py subspace                # the controller's model (subspace.py)
    python scripts/sections-step-options.py subspace-tolerance 1e-4 # its ECSW fits stopped at another residual

`lagged` linearises each step with the exact tangent of the previous equilibrium (what a tangent
made on another core while the next step runs would give) and leaves that tangent's own cost out
of the step's time. A new fit is trained on first use and cached like any other. BLAS runs on one
thread too (OPENBLAS_NUM_THREADS=1 unless set: its threads spin on the small dense products)."""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

from softbot_cli.calibration.setup import controller_setup  # noqa: E402
from softbot_cli.campaigns.bench import scenario  # noqa: E402
from softbot_cli.campaigns.controlbench import _ModelEcho  # noqa: E402
from softbot_cli.experiment.loop import ControlLoop  # noqa: E402
from softbot_cli.experiment.protocol import Target, make_controller  # noqa: E402
from softbot_cli.models.reduced import deformable_step as ds  # noqa: E402
from softbot_cli.models.reduced import subspace  # noqa: E402
from softbot_cli.models.reduced.deformable_hyper import TRAINING, HyperSectionModel  # noqa: E402
from softbot_cli.models.reduced.hyper import cache_dir  # noqa: E402

CALIBRATION_TESTS_KPA = ([100.0, 100.0, 100.0], [200.0, 0.0, 0.0], [150.0, 150.0, 0.0])
STEPS = 200


class _Lagged:
    """ReducedStep.linearization with the previous equilibrium's exact tangent; `seconds` is the CPU
    spent making each equilibrium's tangent for the next step (left out of the step's time)."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.original = ds.ReducedStep.linearization

    def __call__(self, model):
        lag = getattr(model, "_lagged", None)
        if lag is not None:  # taken as the solve's last exact tangent, near enough
            model._exact, lag.made_in, lag.residual = lag, model._solves, 0.0
        out = self.original(model)
        c0 = time.process_time()
        T = model.fast_tangent_matrix(model.state)
        model._lagged = ds.BandTangent(model.state, T, 2 * model.mapping.width - 1, 0.0, model._solves)
        model._lagged.solve(np.zeros(len(T)))  # its factors too
        model._tangent = model._lagged
        self.seconds += time.process_time() - c0
        return out


def build(option: str, value: str | None):
    setup = controller_setup(1, "medium", None, "hyper", kinematics="sections")
    mesh = setup.build_mesh()
    basis, training = setup.basis or None, TRAINING[1]
    if option == "tolerance":
        training = replace(training, tolerance=float(value or 0))
    elif option == "basis":
        basis = tuple((value or "").split(","))
    if option == "subspace-tolerance":  # against the shipped subspace model; trained on first use, cached
        shipped = setup.build(mesh)
        subspace.TOLERANCE = dict.fromkeys(subspace.TOLERANCE, float(value or 0))
        model = subspace.SubspaceSectionModel(mesh, setup.mechanics, basis=setup.basis or None, cache=cache_dir())
        return model, shipped
    shipped = HyperSectionModel(mesh, setup.mechanics, basis=setup.basis or None, cache=cache_dir())
    if option == "subspace":
        return setup.build(mesh), shipped
    model = HyperSectionModel(mesh, setup.mechanics, basis=basis, training=training, cache=cache_dir())
    return model, shipped


def closed_loop(model, lagged: _Lagged | None) -> tuple[np.ndarray, np.ndarray]:
    """(CPU ms per step, tip error per step in mm) along the bench's closed-loop C40."""
    exp, _, ys = scenario(1, STEPS, None)
    dt = exp.protocol.dt
    loop = ControlLoop(make_controller(exp.controller, dt, "closed"), model, exp.controller.qp, 3)
    plant = _ModelEcho(model, 3)
    meas = plant.start()
    loop.start()
    model.reset()
    cpu, err = np.zeros(STEPS), np.zeros(STEPS)
    for k in range(STEPS):
        target = Target(k, k * dt, ys[k], "bench", 0, k, True, "track", False)
        c0, l0 = time.process_time(), lagged.seconds if lagged else 0.0
        rec, _ = loop.step(target, meas, plant, dt)
        cpu[k] = 1e3 * (time.process_time() - c0 - ((lagged.seconds if lagged else 0.0) - l0))
        plant._tip = rec.simulated
        meas = plant.step(rec.command_kpa, dt)
        err[k] = float(np.linalg.norm(rec.simulated - ys[k]))
    return cpu, err


def main() -> int:
    numba.set_num_threads(1)
    option, value = sys.argv[1], (sys.argv[2] if len(sys.argv) > 2 else None)
    if option not in ("shipped", "tolerance", "basis", "lagged", "subspace", "subspace-tolerance"):
        raise SystemExit(__doc__)
    model, shipped = build(option, value)
    tips = [
        float(np.linalg.norm(model.solve(np.array(p), False).tip - shipped.solve(np.array(p), False).tip))
        for p in CALIBRATION_TESTS_KPA
    ]
    lagged = _Lagged() if option == "lagged" else None
    if lagged:
        ds.ReducedStep.linearization = lambda self: lagged(self)  # type: ignore[method-assign]
    counts0 = dict(model.step_counts)
    cpu, err = closed_loop(model, lagged)
    out = {
        "option": option,
        "value": value,
        "coordinates": int(model.n_dofs),
        "elements": int(len(model.reduction.elements)),
        **{k: int(len(getattr(model.reduction, k))) for k in ("fibers", "triangles") if hasattr(model.reduction, k)},
        "step_cpu_ms": {"median": float(np.median(cpu)), "p99": float(np.percentile(cpu, 99))},
        "per_step": {k: (model.step_counts[k] - counts0[k]) / STEPS for k in counts0},
        "tip_error_mm_median": float(np.median(err)),
        "tips_vs_shipped_mm": tips,
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
