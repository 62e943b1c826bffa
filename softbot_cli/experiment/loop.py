"""One control step of the paper's loop (Fig. 5): measurement → controller (open loop, PI, ilc) →
QP on the controller model's linearisation → the model advanced to the new pressures → command
to the plant. `ControlLoop.step` returns the step as a `StepRecord`; it neither logs nor scores.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from softbot_cli.control.pi import Controller
from softbot_cli.control.qp import QPSettings, solve_pressures
from softbot_cli.experiment.protocol import Target
from softbot_cli.experiment.steplog import StepRecord
from softbot_cli.models.base import StaticModel
from softbot_cli.plants.base import Measurement, Plant


class ControlLoop:
    """The controller side of a run: controller, its model, the QP and the last command."""

    def __init__(self, controller: Controller, model: StaticModel, qp: QPSettings, n_pairs: int):
        self.controller, self.model, self.qp_settings = controller, model, qp
        self.command = np.zeros(n_pairs)
        self.saturated = False
        self.unreachable = False
        self.unreachable_steps = 0

    def start(self) -> None:
        """The model at rest, no pressure commanded, and one QP solved there (its compiled parts
        and the solver load before the first period, not inside it)."""
        self.command[:] = 0.0
        self.saturated = self.unreachable = False
        self.model.reset()
        self.model.solve(self.command)
        lin = self.model.linearization()
        solve_pressures(lin.tip, lin.W_ea, lin.W_aa, self.command, lin.tip, self.qp_settings)

    def step(self, target: Target, meas: Measurement, plant: Plant, dt: float) -> tuple[StepRecord, Measurement]:
        """Compute and send the command for `target` given the last measurement `meas`; returns
        the step's record and the plant's new measurement (taken at the end of the period)."""
        t0 = time.perf_counter()
        y_u = self.controller.update(target.desired, meas.tip, self.saturated, target, self.unreachable)
        t1 = time.perf_counter()
        lin = self.model.linearization()
        qp = solve_pressures(lin.tip, lin.W_ea, lin.W_aa, self.command, y_u, self.qp_settings)
        t2 = time.perf_counter()
        self.command, self.saturated, self.unreachable = qp.pressures, qp.saturated, qp.unreachable
        sim = self.model.solve(self.command)
        t3 = time.perf_counter()
        new = plant.step(self.command, dt)
        t4 = time.perf_counter()
        solver: dict[str, Any] = {
            "newton_iterations": sim.iterations,
            "residual": sim.residual,
            "qp_status": qp.status,
            "saturated": qp.saturated,
            "unreachable": qp.unreachable,
            "predicted_residual_mm": qp.residual_mm,
            **({"plant_newton_iterations": new.solver["newton_iterations"]} if new.solver else {}),
            **(new.timing_ms or {}),  # hardware: tracker_age_ms, board_reply_ms
            "step_ms": {
                "controller": 1e3 * (t1 - t0),
                "qp": 1e3 * (t2 - t1),
                "model": 1e3 * (t3 - t2),
                "plant": 1e3 * (t4 - t3),
            },
        }
        events = []
        if qp.unreachable:
            self.unreachable_steps += 1
            events.append({"event": "unreachable", "residual_mm": qp.bounded_residual_mm})
        rec = StepRecord(
            t=target.t + dt,
            target=target,
            command_kpa=self.command.copy(),
            applied_kpa=np.asarray(new.applied_kpa, float),
            input=y_u,
            simulated=sim.tip,
            measured=new.tip,
            truth=new.truth_tip,
            simulated_trackers=dict(sim.trackers),
            measured_trackers=dict(new.trackers),
            truth_trackers=dict(new.truth_trackers),
            solver=solver,
            events=events,
            plant_backbone=new.backbone,
        )
        state = getattr(self.model, "state", None)  # the reduced model's beam frames
        if state is not None and hasattr(state, "t") and hasattr(state, "R"):
            rec.model_backbone, rec.model_rotations = np.array(state.t), np.array(state.R)
        return rec, new
