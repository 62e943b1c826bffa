"""No solver decision reads a clock: a sequence of solves gives the same numbers, bit for bit,
whatever the time each step appears to take (a loaded machine, a cold compile, another computer
of the same kind). A closed loop amplifies a 1e-12 difference in one solve to 1e-3 mm over a lap
(12-bit pressure quantisation), so 'the same to the solvers' tolerance' is not enough."""

from __future__ import annotations

import time

import numpy as np
import pytest

from softbot_cli.models.full import FullModel
from softbot_cli.models.reduced.model import ReducedModel
from softbot_cli.models.system import MechanicsConfig


class _ErraticClock:
    """perf_counter as on a machine whose load changes at every call: increments drawn from
    0.1 µs to 10 s (seeded)."""

    def __init__(self) -> None:
        self.t = 0.0
        self.rng = np.random.default_rng(7)

    def __call__(self) -> float:
        self.t += float(10.0 ** self.rng.uniform(-7.0, 1.0))
        return self.t


def _solve_sequence(model, n_pairs: int) -> tuple[np.ndarray, list[int]]:
    rng = np.random.default_rng(3)
    model.solve(np.zeros(n_pairs))
    tips, iterations = [], []
    for _ in range(8):
        res = model.solve(rng.uniform(0.0, 80.0, n_pairs))
        tips.append(res.tip)
        iterations.append(res.iterations)
    return np.array(tips), iterations


@pytest.mark.parametrize("kind", ["reduced", "full"])
def test_a_solve_sequence_does_not_depend_on_the_clock(kind, mesh1, monkeypatch):
    config = MechanicsConfig(material="neohookean")

    def build():
        return ReducedModel(mesh1, config) if kind == "reduced" else FullModel(mesh1, config)

    steady = _solve_sequence(build(), mesh1.n_pairs)
    monkeypatch.setattr(time, "perf_counter", _ErraticClock())
    erratic = _solve_sequence(build(), mesh1.n_pairs)
    assert steady[1] == erratic[1]
    assert np.array_equal(steady[0], erratic[0])
