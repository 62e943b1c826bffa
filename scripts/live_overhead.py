"""Control-step wall time with and without `--live` (docs/performance.md §8).

A control step is what the run loop does per target: `ControlLoop.step` (controller, QP, model,
plant) plus `StepLog.write` (every topic, the scene, one flush). Runs Exp 2 C40 (one lap, 120
steps) on the reduced rig (coarse meshes: the fastest step, where an overhead shows most) in turn
without the live view, with it but no viewer, and with a viewer subscribed to every channel, and
prints the median and p99 of each.

    python scripts/live_overhead.py [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

import softbot_cli.experiment.runner as runner
from softbot_cli.experiment.protocol import default_experiment
from softbot_cli.plants.simulated import SimulatedPlant, VirtualRigConfig

STEP_S: list[float] = []  # per control step: ControlLoop.step + StepLog.write
WRITE_S: list[float] = []  # per control step: StepLog.write alone
SERVERS: list = []


class TimedLoop(runner.ControlLoop):
    def step(self, target, meas, plant, dt):  # noqa: ANN001
        t0 = time.perf_counter()
        out = super().step(target, meas, plant, dt)
        STEP_S.append(time.perf_counter() - t0)
        return out


class TimedLog(runner.StepLog):
    def write(self, rec) -> None:  # noqa: ANN001
        t0 = time.perf_counter()
        super().write(rec)
        WRITE_S.append(time.perf_counter() - t0)
        STEP_S[-1] += WRITE_S[-1]


def _viewer(stop: threading.Event) -> None:
    """A client like the Foxglove app: subscribes to every channel as it is advertised, reads all."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    while not SERVERS and not stop.is_set():
        time.sleep(0.01)
    with connect(SERVERS[0].url, subprotocols=["foxglove.sdk.v1"], compression=None) as ws:
        n = 0
        while not stop.is_set():
            try:
                frame = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except ConnectionClosed:  # the run ended and stopped its server
                return
            if isinstance(frame, str) and json.loads(frame)["op"] == "advertise":
                subs = [{"id": (n := n + 1), "channelId": ch["id"]} for ch in json.loads(frame)["channels"]]
                ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))


def run(mode: str, model, folder: Path) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    STEP_S.clear()
    WRITE_S.clear()
    SERVERS.clear()
    stop = threading.Event()
    viewer = threading.Thread(target=_viewer, args=(stop,), daemon=True) if mode == "live+viewer" else None
    if viewer:
        viewer.start()
    plant = SimulatedPlant("reduced", 1, 0, VirtualRigConfig(mesh="coarse"))
    opts = runner.RunOptions(
        loop="closed",
        trajectory="C40",
        laps=1,
        out=folder / f"{mode}-{time.time_ns()}.mcap",
        progress=False,
        mesh="coarse",
        live_port=None if mode == "plain" else 0,
    )
    runner.run_experiment(default_experiment("exp2"), plant, opts, model=model)
    stop.set()
    if viewer:
        viewer.join(5)
    return 1e3 * np.array(STEP_S[5:]), 1e3 * np.array(WRITE_S[5:])  # the first steps warm the caches


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    runner.ControlLoop, runner.StepLog = TimedLoop, TimedLog  # type: ignore[misc]
    start = runner._start_live

    def capture(opts):  # noqa: ANN001
        live = start(opts)
        if live is not None:
            SERVERS.append(live)
        return live

    runner._start_live = capture  # type: ignore[assignment]
    model = runner.controller_model(1, "coarse", kind="plain")[0]
    modes = ("plain", "live", "live+viewer")
    times: dict[str, list[np.ndarray]] = {m: [] for m in modes}
    writes: dict[str, list[np.ndarray]] = {m: [] for m in modes}
    with tempfile.TemporaryDirectory() as d:
        run("plain", model, Path(d))  # warm-up (compiled kernels, caches)
        for _ in range(args.rounds):
            for m in modes:  # interleaved, so that a change of machine load hits all modes alike
                step, write = run(m, model, Path(d))
                times[m].append(step)
                writes[m].append(write)
    print(f"{'mode':<14}{'steps':>7}{'step median':>13}{'step p99':>10}{'write median':>14}{'write p99':>11}  [ms]")
    for m in modes:
        t, w = np.concatenate(times[m]), np.concatenate(writes[m])
        print(
            f"{m:<14}{len(t):7d}{np.median(t):13.2f}{np.percentile(t, 99):10.2f}"
            f"{np.median(w):14.2f}{np.percentile(w, 99):11.2f}"
        )


if __name__ == "__main__":
    main()
