"""One control step as data (`StepRecord`) and the table that turns it into log messages.

Every run writes its steps through `StepLog.write`, and so does the synthetic log of the tests
(experiment/synthetic.py): what a topic contains is decided here only. Topics and fields are
listed in docs/design.md §16. A step is flushed as a whole, so a killed run keeps every step
it finished. Beside those topics, `StepLog` writes ``/error`` every step and, given a scene
(experiment/scene.py), the step's 3D scene in Foxglove's well-known types, before the same flush.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from softbot_cli.experiment.protocol import Target
from softbot_cli.logs import foxglove
from softbot_cli.logs.mcap import TOPIC_SCHEMAS, LogWriter, topic_schema, tracker_topic

Vec = NDArray[np.float64]


@dataclass
class StepRecord:
    """Everything one control step produced. `t` is the end of the period (the measurement time)."""

    t: float
    target: Target
    command_kpa: Vec
    applied_kpa: Vec
    input: Vec | None = None  # y_u, the controller's corrected target
    simulated: Vec | None = None  # the controller model's tip
    measured: Vec | None = None  # None: the tracker gave no tip this step
    truth: Vec | None = None  # noise-free tip (simulated plants)
    # the robot's other trackers by name, in its order (the paper's two modules: "middle"; three
    # modules: "junction-1", "junction-2"): the model's, the tracker's and the noise-free ones
    simulated_trackers: dict[str, Vec] = field(default_factory=dict)
    measured_trackers: dict[str, Vec] = field(default_factory=dict)
    truth_trackers: dict[str, Vec] = field(default_factory=dict)
    solver: dict[str, Any] = field(default_factory=dict)  # /solver fields (newton, QP, step_ms, …)
    events: list[dict[str, Any]] = field(default_factory=list)  # /events of this step
    model_backbone: Vec | None = None  # (F, 3) the controller model's beam-frame positions
    model_rotations: Vec | None = None  # (F, 3, 3) their rotations (frame -> experiment frame)
    plant_backbone: Vec | None = None  # (F, 3) simulated plants: the plant's deformed axis

    @property
    def step(self) -> int:
        return self.target.step


def _xyz(rec: StepRecord, p: Vec | None) -> dict[str, Any] | None:
    if p is None:
        return None
    return {"t": rec.t, "step": rec.step, "x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def _desired(rec: StepRecord) -> dict[str, Any]:
    tg = rec.target
    return {
        "t": rec.t,
        "step": rec.step,
        "x": float(tg.desired[0]),
        "y": float(tg.desired[1]),
        "z": float(tg.desired[2]),
        "trajectory": tg.trajectory,
        "lap": tg.lap,
        "point": tg.index,
        "scored": tg.scored,
        "phase": tg.phase,
        "hold_last": tg.hold_last,
    }


def _pressure(rec: StepRecord, kpa: Vec) -> dict[str, Any]:
    return {"t": rec.t, "step": rec.step, "kpa": np.asarray(kpa, float).tolist()}


def _points(kind: str, tip: Callable[[StepRecord], Vec | None], trackers: Callable[[StepRecord], dict[str, Vec]]):
    """`/<kind>` (the tip), then `/<kind>/<name>` for each of the record's other trackers."""

    def messages(r: StepRecord) -> list[tuple[str, dict[str, Any] | None]]:
        return [(f"/{kind}", _xyz(r, tip(r))), *((f"/{kind}/{k}", _xyz(r, p)) for k, p in trackers(r).items())]

    return messages


def _one(topic: str, message: Callable[[StepRecord], dict[str, Any] | None]):
    return lambda r: [(topic, message(r))]


#: the messages of a step, in write order: (topic, message) per topic (None: nothing on that topic
#: this step). Position topics: the tip, then one per other tracker (/measured/middle, /measured/junction-1, …).
STEP_TOPICS: tuple[Callable[[StepRecord], list[tuple[str, dict[str, Any] | None]]], ...] = (
    _one("/desired", _desired),
    _one("/input", lambda r: _xyz(r, r.input)),
    _points("simulated", lambda r: r.simulated, lambda r: r.simulated_trackers),
    _points("measured", lambda r: r.measured, lambda r: r.measured_trackers),
    _points("truth", lambda r: r.truth, lambda r: r.truth_trackers),
    _one("/pressure/command", lambda r: _pressure(r, r.command_kpa)),
    _one("/pressure/applied", lambda r: _pressure(r, r.applied_kpa)),
    _one("/solver", lambda r: {"t": r.t, "step": r.step, **r.solver} if r.solver else None),
)


def _distance(a: Vec | None, b: Vec) -> float | None:
    return None if a is None else float(np.linalg.norm(np.asarray(a, float) - b))


def _error(rec: StepRecord) -> dict[str, Any]:
    """/error: the tip's distance from the desired point (measured, and the noise-free truth)."""
    desired = np.asarray(rec.target.desired, float)
    msg: dict[str, Any] = {"t": rec.t, "step": rec.step, "tip_mm": _distance(rec.measured, desired)}
    if rec.truth is not None:
        msg["truth_mm"] = _distance(rec.truth, desired)
    return msg


class SceneSource(Protocol):
    """What a step shows in 3D: (topic, Foxglove schema name, message) per message (experiment/scene.py)."""

    topics: dict[str, str]  # every topic it writes -> its Foxglove schema name

    def messages(self, rec: StepRecord) -> Iterable[tuple[str, str, dict[str, Any]]]: ...


def run_channels(scene: SceneSource | None) -> list[tuple[str, str, bytes]]:
    """(topic, schema name, schema) of the topics a run writes, the trackers other than the tip
    aside (their names come with the records): what a live view announces before a viewer joins."""
    own = [(topic, None) for topic in TOPIC_SCHEMAS if tracker_topic(topic) is None]
    shown = [(topic, foxglove.schema(name)) for topic, name in (scene.topics.items() if scene else ())]
    return [(topic, *topic_schema(topic, schema)) for topic, schema in (*own, *shown)]


class StepLog:
    """Writes step records and events into a run log (and the 3D scene, given `scene`)."""

    def __init__(self, writer: LogWriter, scene: SceneSource | None = None):
        self.writer = writer
        self.scene = scene

    def event(self, t: float, step: int, event: str, **fields: Any) -> None:
        self.writer.write("/events", t, {"t": t, "step": step, "event": event, **fields})

    def write(self, rec: StepRecord) -> None:
        """All topics of `rec`, /error, the scene, then its events, then one flush."""
        for messages in STEP_TOPICS:
            for topic, msg in messages(rec):
                if msg is not None:
                    self.writer.write(topic, rec.t, msg)
        self.writer.write("/error", rec.t, _error(rec))
        if self.scene is not None:
            for topic, schema_name, scene_msg in self.scene.messages(rec):
                self.writer.write_foxglove(topic, rec.t, scene_msg, schema_name)
        for ev in rec.events:
            self.writer.write("/events", rec.t, {"t": rec.t, "step": rec.step, **ev})
        self.writer.flush()

    def vent(self, t: float, step: int, n_pairs: int, confirmed: bool) -> None:
        """The final vent record: pressures at 0 (applied only where the plant confirmed it)."""
        zeros = [0.0] * n_pairs
        self.writer.write("/pressure/command", t, {"t": t, "step": step, "kpa": zeros})
        if confirmed:
            self.writer.write("/pressure/applied", t, {"t": t, "step": step, "kpa": zeros})
        self.event(t, step, "vented", confirmed=confirmed)
        self.writer.flush()
