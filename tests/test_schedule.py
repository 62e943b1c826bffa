"""The fixed-rate schedule (plants/schedule.py) on a simulated clock: ticks on the grid whatever
the work took inside the period, an overrun counted and re-synchronised, no drift."""

from __future__ import annotations

import pytest

from softbot_cli.plants.schedule import FixedRate


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        assert s >= 0
        self.slept.append(s)
        self.now += s

    def work(self, s: float) -> None:
        self.now += s


def test_ticks_stay_on_the_grid_whatever_the_work_took():
    clock = FakeClock()
    sched = FixedRate(0.1, clock=clock, sleep=clock.sleep)
    sched.start()
    origin = clock.now
    for k, work in enumerate([0.01, 0.09, 0.0, 0.05, 0.099], start=1):
        clock.work(work)
        tick = sched.wait()
        assert clock.now == pytest.approx(origin + 0.1 * k)
        assert tick.period_ms == pytest.approx(100.0)
        assert not tick.deadline_missed and tick.lateness_ms == 0.0
        assert tick.target_ms == pytest.approx(100.0)
    assert sched.missed == 0


def test_an_overrun_is_counted_and_resynchronises_without_short_periods():
    clock = FakeClock()
    sched = FixedRate(0.1, clock=clock, sleep=clock.sleep)
    sched.start()
    clock.work(0.25)  # the controller took 2.5 periods
    late = sched.wait()
    assert late.deadline_missed and late.lateness_ms == pytest.approx(150.0)
    assert late.period_ms == pytest.approx(250.0)
    resync = clock.now
    for k in range(1, 4):  # full periods from the late tick on: no catching up
        clock.work(0.02)
        tick = sched.wait()
        assert not tick.deadline_missed
        assert tick.period_ms == pytest.approx(100.0)
        assert clock.now == pytest.approx(resync + 0.1 * k)
    assert sched.missed == 1


def test_sleep_overshoot_does_not_drift_the_schedule():
    clock = FakeClock()

    def sloppy_sleep(s: float) -> None:  # the OS wakes 2 ms late every time
        clock.sleep(s)
        clock.work(0.002)

    sched = FixedRate(0.1, clock=clock, sleep=sloppy_sleep)
    sched.start()
    origin = clock.now
    for _ in range(50):
        clock.work(0.01)
        sched.wait()
    assert clock.now == pytest.approx(origin + 5.0 + 0.002)  # one wake-up's overshoot, not fifty


def test_a_period_must_be_positive():
    with pytest.raises(ValueError):
        FixedRate(0.0)
