"""Experiment protocols (docs/design.md §14): files, loading, validation, target generators."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from softbot_cli.control.pi import OpenLoop, PIController
from softbot_cli.errors import UserError
from softbot_cli.experiment.protocol import (
    Exp1Config,
    Exp2Config,
    Exp3Config,
    TrajectorySpec,
    count_steps,
    default_experiment,
    experiment_from_dict,
    experiment_to_dict,
    lap_points,
    load_experiment,
    make_controller,
    targets,
)
from softbot_cli.paper_results import PAPER
from softbot_cli.resources import data_dir


def signed_area(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


# --- files ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["exp1", "exp2", "exp3"])
def test_repository_files_spell_out_the_defaults(name):
    f = load_experiment(name)
    assert Path(f.source) == data_dir("experiments") / f"{name}.yaml"
    d = default_experiment(name)
    assert f.experiment == name and f.protocol == d.protocol and f.controller == d.controller
    # every number is written out: the protocol and controller sections list every field
    raw = yaml.safe_load(Path(f.source).read_text())
    assert set(raw["protocol"]) == {k for k in vars(d.protocol)}
    assert set(raw["controller"]["qp"]) == set(vars(d.controller.qp))
    assert set(raw["controller"]["gains"]) == set(vars(d.controller.gains))


@pytest.mark.parametrize("name", ["exp1", "exp2", "exp3"])
def test_plain_data_round_trip(name):
    f = load_experiment(name)
    d = experiment_to_dict(f)
    assert yaml.safe_load(yaml.safe_dump(d)) == d  # plain data only
    g = experiment_from_dict(d, "round-trip")
    assert g.experiment == name and g.protocol == f.protocol and g.controller == f.controller


def test_a_shipped_protocol_is_found_by_name_and_an_unknown_name_is_an_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # wherever the command runs, the shipped files are found
    assert load_experiment("exp3").protocol == Exp3Config()
    assert Path(load_experiment("exp2.yaml").source) == data_dir("experiments") / "exp2.yaml"
    with pytest.raises(UserError, match="no such file, and no shipped experiment file"):
        load_experiment("exp9.yaml")


def test_exp1_table_is_the_papers():
    p = load_experiment("exp1").protocol
    assert [list(map(float, pt)) for pt in p.points] == [list(map(float, pt)) for pt in PAPER["experiment_1"]["points"]]
    assert p.hold_steps == PAPER["experiment_1"]["hold_steps"] == 20
    assert p.repetitions == PAPER["experiment_1"]["repetitions"] == 10


# --- validation -----------------------------------------------------------------------------


def write(tmp_path, text):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text,key",
    [
        ("experiment: exp2\nprotocol: {lapz: 3}\n", "protocol.lapz"),
        ("experiment: exp2\nprotocol: {laps: three}\n", "protocol.laps"),
        ("experiment: exp2\nprotocol: {laps: 0}\n", "protocol.laps"),
        ("experiment: exp1\nprotocol: {}\ncontroller: {gains: {ki: [1, -2, 1]}}\n", r"controller.gains.ki\[1\]"),
        ("experiment: exp1\nprotocol: {}\ncontroller: {qp: {p_max_kpa: 500}}\n", "controller.qp.p_max_kpa"),
        ("experiment: exp1\nprotocol: {}\ncontroller: {loop: half}\n", "controller.loop"),
        (
            "experiment: exp2\nprotocol: {trajectories: [{name: X, shape: star, size: 3, z: 55}]}\n",
            r"protocol.trajectories\[0\].shape",
        ),
        (
            "experiment: exp2\nprotocol: {trajectories: [{name: X, shape: circle, size: -3, z: 55}]}\n",
            r"protocol.trajectories\[0\].size",
        ),
        ("experiment: exp1\nprotocol: {points: [[0, 0]]}\n", r"protocol.points\[0\]"),
        ("experiment: exp4\n", "experiment"),
        ("experimnt: exp1\n", "experimnt"),
        ("", "empty"),
        ("experiment: exp2\n", "protocol: missing"),
        ("experiment: exp2\nprotocol: {modules: 2}\n", "protocol.modules: exp2 is a 1-module experiment"),
        ("experiment: exp3\nprotocol: {modules: 1}\n", "protocol.modules: exp3 is a 2-module experiment"),
        ("experiment: exp1\nprotocol: {dt: 1.0e+300}\n", r"protocol.dt: 1e\+300 is out of range"),
        ("experiment: exp1\nprotocol: {dt: 20}\n", "protocol.dt: must be between 0.001 and 10 s"),
        ("experiment: exp2\nprotocol: {laps: 1, laps: 2}\n", "duplicate key 'laps'"),
        ("experiment: exp1\nprotocol: {}\ncontroller: {gains: {kp: [1.0e+308, 0, 0]}}\n", r"controller.gains.kp\[0\]"),
        ("experiment: exp1\nprotocol: {hold_steps: .inf}\n", "protocol.hold_steps: expected an integer"),
        ("experiment: exp1\nprotocol: {dt: .nan}\n", "protocol.dt: must be a finite number"),
        (
            "experiment: exp2\nprotocol: {trajectories: [{name: X, shape: circle, size: 3, z: 55, steps_per_lap: 1000000000000000}]}\n",
            r"protocol.trajectories\[0\].steps_per_lap",
        ),
        ("experiment: [exp1]\nprotocol: {}\n", "experiment: .* is not one of"),
        ("experiment: exp1\nprotocol: [1, 2]\n", "protocol: expected a mapping"),
    ],
)
def test_bad_yaml_names_file_and_key(tmp_path, text, key):
    p = write(tmp_path, text)
    with pytest.raises(UserError, match=key) as e:
        load_experiment(p)
    assert str(p) in str(e.value)


def test_file_for_another_experiment_is_rejected(tmp_path):
    p = write(tmp_path, "experiment: exp2\n")
    with pytest.raises(UserError, match="exp2.*not 'exp3'"):
        load_experiment(p, experiment="exp3")
    # a file without `experiment` takes the expected one; keys missing in the protocol take defaults
    q = write(tmp_path, "protocol: {laps: 2}\n")
    f = load_experiment(q, experiment="exp3")
    assert f.experiment == "exp3" and f.protocol.laps == 2 and f.protocol.home == (0.0, 0.0, 105.0)
    with pytest.raises(UserError, match="experiment: missing"):
        load_experiment(q)


def test_make_controller():
    c = default_experiment("exp2").controller
    assert isinstance(make_controller(replace(c, kind="pi"), 0.1), PIController)
    assert isinstance(make_controller(c, 0.1, loop="open"), OpenLoop)
    assert isinstance(
        make_controller(
            experiment_from_dict({"protocol": {}, "controller": {"loop": "open"}}, experiment="exp1").controller, 0.1
        ),
        OpenLoop,
    )


# --- Experiment 1 ---------------------------------------------------------------------------


def test_exp1_points_holds_and_repetitions():
    cfg = load_experiment("exp1")
    ts = list(targets(cfg))
    assert len(ts) == 4000 == count_steps(cfg)
    assert [t.step for t in ts] == list(range(4000))
    assert ts[-1].t == pytest.approx(399.9)
    pts = np.array(cfg.protocol.points)
    for t in ts[:40]:
        assert t.phase == "hold" and t.trajectory == "points" and t.lap == 0
    for t in ts:
        np.testing.assert_array_equal(t.desired, pts[t.index])
    last = [t for t in ts if t.hold_last]
    assert len(last) == 200 and all(t.scored for t in last) and sum(t.scored for t in ts) == 200
    assert [t.step % 20 for t in last] == [19] * 200
    assert [t.index for t in last[:20]] == list(range(20)) and {t.lap for t in last} == set(range(10))
    # each point held exactly 20 consecutive steps
    idx = np.array([t.index for t in ts[:400]])
    assert np.all(np.bincount(idx) == 20) and np.all(np.diff(idx) >= 0)


def test_exp1_laps_override_and_trajectory_name():
    assert len(list(targets(Exp1Config(), laps=2))) == 800
    assert len(list(targets(Exp1Config(), trajectory="points", laps=1))) == 400
    with pytest.raises(UserError, match="valid: points"):
        next(targets(Exp1Config(), trajectory="C40"))
    with pytest.raises(UserError, match="laps"):
        next(targets(Exp1Config(), laps=0))


# --- Experiments 2 and 3 --------------------------------------------------------------------


@pytest.mark.parametrize(
    "name,size,z,n,home",
    [
        ("C30", 30, 55, 100, (0, 0, 50)),
        ("C40", 40, 55, 100, (0, 0, 50)),
        ("R20", 20, 55, 100, (0, 0, 50)),
        ("R30", 30, 55, 100, (0, 0, 50)),
        ("C80", 80, 110, 200, (0, 0, 105)),
        ("R60", 60, 110, 200, (0, 0, 105)),
    ],
)
def test_trajectory_protocol(name, size, z, n, home):
    cfg = load_experiment("exp2" if z == 55 else "exp3")
    ts = list(targets(cfg, trajectory=name))
    assert len(ts) == 20 + 10 * n == count_steps(cfg, name)
    lead, track = ts[:20], ts[20:]
    # lead-in: linear from home, logged but not scored
    assert all(t.phase == "lead_in" and not t.scored and t.lap == -1 for t in lead)
    np.testing.assert_allclose(lead[0].desired, home)
    start = track[0].desired
    steps = np.diff(np.array([t.desired for t in lead] + [start]), axis=0)
    np.testing.assert_allclose(steps, np.tile((start - np.array(home)) / 20, (20, 1)), atol=1e-12)
    # tracking: scored, laps of n steps, at height z
    assert all(t.phase == "track" and t.scored for t in track)
    assert [t.lap for t in track] == [k // n for k in range(10 * n)]
    assert [t.index for t in track] == list(range(n)) * 10
    xyz = np.array([t.desired for t in track])
    np.testing.assert_allclose(xyz[:, 2], z)
    lap = xyz[:n]
    np.testing.assert_allclose(xyz[n : 2 * n], lap)  # every lap the same
    # start point: +x for circles, corner (+s/2, −s/2) for squares
    if name.startswith("C"):
        np.testing.assert_allclose(start, [size / 2, 0, z], atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(lap[:, :2], axis=1), size / 2)
        area = np.pi * (size / 2) ** 2
    else:
        np.testing.assert_allclose(start, [size / 2, -size / 2, z], atol=1e-12)
        assert lap[1, 0] == pytest.approx(size / 2) and lap[1, 1] > -size / 2  # first towards (+s/2, +s/2)
        np.testing.assert_allclose(np.max(np.abs(lap[:, :2]), axis=1), size / 2)  # on the square
        area = size**2
    # counter-clockwise about +z: positive signed area ≈ the shape's area
    a = signed_area(lap[:, :2])
    assert a > 0 and a == pytest.approx(area, rel=0.01)
    # constant speed: equal steps around the closed lap (corners are hit exactly: n % 4 == 0)
    d = np.linalg.norm(np.diff(np.vstack([lap, lap[:1]]), axis=0), axis=1)
    perimeter = np.pi * size if name.startswith("C") else 4 * size
    np.testing.assert_allclose(d, d[0], rtol=1e-9)
    assert d.sum() == pytest.approx(perimeter, rel=0.01)
    # time
    assert ts[-1].step == len(ts) - 1 and ts[-1].t == pytest.approx((len(ts) - 1) * 0.1)


def test_square_speed_constant_along_perimeter_when_corners_fall_between_steps():
    lap = lap_points(TrajectorySpec("R", "square", 10.0, 0.0, 7))
    # arc length from the start corner, measured along the square, grows by 40/7 per step
    h = 5.0

    def arc(p):
        x, y = p[0], p[1]
        if x == pytest.approx(h) and y < h:
            return y + h
        if y == pytest.approx(h):
            return 10 + (h - x)
        if x == pytest.approx(-h):
            return 20 + (h - y)
        return 30 + (x + h)

    s = np.array([arc(p) for p in lap])
    np.testing.assert_allclose(np.diff(s), 40 / 7)


def test_all_trajectories_in_sequence_and_overrides():
    cfg = Exp2Config(laps=1)
    ts = list(targets(cfg))
    assert len(ts) == 4 * (20 + 100)
    assert [t.trajectory for t in ts[::120]] == ["C30", "C40", "R20", "R30"]
    assert all(ts[k].phase == "lead_in" for k in (0, 120, 240, 360))
    np.testing.assert_allclose(ts[120].desired, [0, 0, 50])  # each lead-in restarts at home
    assert [t.step for t in ts] == list(range(480))
    assert len(list(targets(Exp2Config(), "C40", laps=3))) == 320
    assert len(list(targets(Exp2Config(), "c40", laps=1))) == 120  # case-insensitive match
    with pytest.raises(UserError, match="valid: C30, C40, R20, R30"):
        next(targets(Exp2Config(), trajectory="C50"))
    with pytest.raises(UserError, match="valid: C80, R60"):
        count_steps(Exp3Config(), "C40")


def test_exp3_defaults():
    p = Exp3Config()
    assert p.modules == 2 and p.home == (0.0, 0.0, 105.0) and p.lead_in_steps == 20 and p.laps == 10
    assert [(t.name, t.shape, t.size, t.z, t.steps_per_lap) for t in p.trajectories] == [
        ("C80", "circle", 80.0, 110.0, 200),
        ("R60", "square", 60.0, 110.0, 200),
    ]


def test_zero_lead_in_starts_on_the_trajectory():
    ts = list(targets(Exp2Config(lead_in_steps=0, laps=1), "R20"))
    assert len(ts) == 100 and ts[0].phase == "track"
    np.testing.assert_allclose(ts[0].desired, [10, -10, 55])


def test_duplicate_trajectory_names_rejected():
    tr = TrajectorySpec("A", "circle", 10.0, 55.0)
    with pytest.raises(UserError, match=r"trajectories\[1\].name"):
        experiment_from_dict({"protocol": {"trajectories": [vars(tr), vars(tr)]}}, "x.yaml", "exp2")
