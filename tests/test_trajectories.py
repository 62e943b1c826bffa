"""Trajectory kinds of experiment files (softbot_cli.experiment.trajectory, .paths): the shape of
each generated path, arc-length and time resampling, waypoint files and their errors, the
reachability check before a run, and a path run once in closed loop on the reduced plant."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import yaml

from softbot_cli.errors import UserError
from softbot_cli.experiment.protocol import (
    Exp2Config,
    TrajectorySpec,
    count_steps,
    default_experiment,
    experiment_from_dict,
    experiment_to_dict,
    lap_points,
    load_experiment,
    targets,
    with_trajectory_file,
)
from softbot_cli.experiment.reachability import check_trajectories
from softbot_cli.experiment.runner import RunOptions, controller_model, run_experiment
from softbot_cli.plants import make_plant

DT = 0.1


def paper_lap(shape: str, size: float, z: float, n: int) -> np.ndarray:
    """The paper's circle and square, written out independently (protocol module docstring)."""
    j = np.arange(n)
    if shape == "circle":
        th = 2.0 * np.pi * j / n
        xy = np.stack([0.5 * size * np.cos(th), 0.5 * size * np.sin(th)], axis=1)
    else:
        h = 0.5 * size
        corners = np.array([[h, -h], [h, h], [-h, h], [-h, -h]])
        dirs = np.roll(corners, -1, axis=0) - corners
        arc = 4.0 * size * j / n
        side = np.minimum((arc // size).astype(int), 3)
        xy = corners[side] + ((arc - side * size) / size)[:, None] * dirs[side]
    return np.column_stack([xy, np.full(n, z)])


def spec(shape: str, **kw) -> TrajectorySpec:
    return TrajectorySpec("T", shape, **kw)  # type: ignore[arg-type]


def steps(points: np.ndarray, closed: bool) -> np.ndarray:
    pts = np.vstack([points, points[:1]]) if closed else points
    return np.linalg.norm(np.diff(pts, axis=0), axis=1)


# --------------------------------------------------------------------------------------------
# shapes
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["exp2", "exp3"])
def test_paper_circles_and_squares_are_bit_identical(name):
    for tr in load_experiment(name).protocol.trajectories:
        assert lap_points(tr).tobytes() == paper_lap(tr.shape, tr.size, tr.z, tr.steps_per_lap).tobytes()


def test_circle_centre_start_and_tilt():
    pts = lap_points(spec("circle", size=20.0, z=55.0, centre=(8.0, -5.0), start_deg=90.0, steps_per_lap=40))
    assert np.allclose(np.linalg.norm(pts[:, :2] - [8.0, -5.0], axis=1), 10.0) and np.allclose(pts[:, 2], 55.0)
    assert np.allclose(pts[0], [8.0, 5.0, 55.0])  # starts at 90° from +x about its centre
    a, b = pts[1, :2] - [8, -5], pts[2, :2] - [8, -5]
    assert a[0] * b[1] - a[1] * b[0] > 0  # counter-clockwise
    tilted = lap_points(spec("circle", size=20.0, z=55.0, tilt_deg=30.0, steps_per_lap=40))
    normal = np.cross(tilted[1] - tilted[0], tilted[11] - tilted[0])
    normal /= np.linalg.norm(normal)
    assert np.allclose(np.abs(normal), [0.0, np.sin(np.radians(30)), np.cos(np.radians(30))], atol=1e-9)
    assert np.allclose(tilted.mean(axis=0), [0.0, 0.0, 55.0], atol=1e-9)
    assert np.isclose(np.ptp(tilted[:, 2]), 20.0 * np.sin(np.radians(30)), rtol=1e-2)


def test_square_start_moves_along_the_perimeter():
    base = lap_points(spec("square", size=20.0, z=50.0, steps_per_lap=40))
    moved = lap_points(spec("square", size=20.0, z=50.0, start_deg=90.0, steps_per_lap=40))
    assert np.allclose(moved, np.roll(base, -10, axis=0))  # a quarter lap = one side = 10 samples


def test_figure8_is_a_gerono_lemniscate_at_constant_speed():
    n = 100
    pts = lap_points(spec("figure8", size=30.0, z=55.0, steps_per_lap=n))
    x, y, a = pts[:, 0], pts[:, 1], 15.0
    assert np.allclose(x**4, a**2 * (x**2 - y**2), atol=1e-6 * a**4)  # Gerono: x⁴ = a²(x² − y²)
    d = steps(pts, True)
    assert np.isclose(x.max(), a) and np.isclose(-x.min(), a, rtol=1e-3) and abs(y.max() - a / 2) < d.mean()
    assert d.std() < 1e-3 * d.mean()
    assert np.allclose(pts[0], [a, 0.0, 55.0]) and pts[1, 1] > 0  # from the +x end towards +y
    near = np.flatnonzero(np.linalg.norm(pts[:, :2], axis=1) < 0.6 * d.mean())
    assert len(near) == 2 and abs(int(near[1] - near[0]) - n // 2) <= 1  # the crossing, twice


def test_lissajous_helix_and_spiral():
    lis = lap_points(spec("lissajous", a=12.0, b=8.0, ratio=(3, 2), z=55.0, steps_per_lap=300))
    assert np.isclose(np.abs(lis[:, 0]).max(), 12.0, rtol=1e-3) and np.isclose(np.abs(lis[:, 1]).max(), 8.0, rtol=1e-3)
    assert steps(lis, True).std() < 1e-2 * steps(lis, True).mean()

    helix = spec("helix", size=30.0, z=50.0, rise=5.0, steps_per_lap=50)
    s = helix.samples(DT)
    assert not s.closed and s.repeats and np.allclose(s.lap_offset, [0, 0, 5])
    proto = Exp2Config(lead_in_steps=4, laps=2, trajectories=(helix,))
    ys = np.array([t.desired for t in targets(proto) if t.phase == "track"])
    assert len(ys) == 100 and np.allclose(ys[:, 2], 50.0 + 5.0 * np.arange(100) / 50)
    assert np.allclose(np.linalg.norm(ys[:, :2], axis=1), 15.0)
    d = np.linalg.norm(np.diff(ys, axis=0), axis=1)
    assert np.allclose(d, d[0])  # constant speed, across the start of the second lap too

    sp = spec("spiral", r_start=2.0, r_end=12.0, turns=2.0, z=55.0, steps_per_lap=50)
    pts = lap_points(sp)
    r = np.linalg.norm(pts[:, :2], axis=1)
    assert len(pts) == 101 and np.isclose(r[0], 2.0) and np.isclose(r[-1], 12.0) and np.all(np.diff(r) > 0)
    proto = Exp2Config(lead_in_steps=4, laps=10, trajectories=(sp,))
    assert count_steps(proto) == 4 + 101  # a path that does not close runs once


# --------------------------------------------------------------------------------------------
# waypoints
# --------------------------------------------------------------------------------------------


def test_waypoints_resampled_by_arc_length_speed_time_and_rows():
    corner = ((0.0, 0.0, 55.0), (10.0, 0.0, 55.0), (10.0, 10.0, 55.0))
    pts = lap_points(spec("waypoints", points=corner, steps_per_lap=21))
    assert np.allclose(pts[0], corner[0]) and np.allclose(pts[-1], corner[-1]) and np.allclose(pts[10], corner[1])
    assert np.allclose(steps(pts, False), 1.0)
    fast = spec("waypoints", points=corner, speed_mm_s=20.0).samples(DT).points  # 2 mm per period
    assert len(fast) == 11 and np.allclose(steps(fast, False), 2.0)
    rows = spec("waypoints", points=corner).samples(DT).points
    assert np.array_equal(rows, np.array(corner))  # neither: one row per control period
    timed = spec("waypoints", points=((0, 0, 55, 0.0), (10, 0, 55, 2.0))).samples(DT).points
    assert len(timed) == 21 and np.allclose(timed[:, 0], 0.5 * np.arange(21))
    loop = corner + (corner[0],)
    s = spec("waypoints", points=loop, steps_per_lap=30).samples(DT)
    d, lap = steps(s.points, True), (20.0 + np.sqrt(200.0)) / 30  # equal arc, shorter chords at corners
    assert s.closed and s.repeats and len(s.points) == 30
    assert np.isclose(np.median(d), lap) and np.all(d <= lap + 1e-9)


def test_spline_waypoints_follow_the_curve_they_sample():
    th = 2 * np.pi * np.arange(12) / 12
    ring = tuple((10 * np.cos(a), 10 * np.sin(a), 55.0) for a in th) + ((10.0, 0.0, 55.0),)
    lin = spec("waypoints", points=ring, steps_per_lap=120).samples(DT).points
    spl = spec("waypoints", points=ring, steps_per_lap=120, interpolation="spline").samples(DT).points
    err_lin = np.abs(np.linalg.norm(lin[:, :2], axis=1) - 10).max()
    err_spl = np.abs(np.linalg.norm(spl[:, :2], axis=1) - 10).max()
    assert err_spl < 0.05 * err_lin and err_lin > 0.2


def write_exp(tmp_path, csv_text: str | None, **traj) -> str:
    if csv_text is not None:
        (tmp_path / "path.csv").write_text(csv_text)
        traj.setdefault("file", "path.csv")
    data = {"experiment": "exp2", "protocol": {"trajectories": [{"name": "P", "shape": "waypoints", **traj}]}}
    path = tmp_path / "exp.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("x,y\n1,2\n3,4\n", "missing column z"),
        ("x,y,z\n1,2,55\n1,nan,55\n", r"line 3, column y: 'nan' is not a finite number"),
        ("x,y,z\n1,2,55\n1,abc,55\n", r"line 3, column y: 'abc' is not a number"),
        ("x,y,z\n1,2,55\n", "needs at least 2 points, got 1"),
        ("x,y,z,speed\n1,2,55,3\n", "unknown column 'speed'"),
        ("x,y,z,t\n1,2,55,0\n2,2,55,0\n", "t must increase"),
        ("x,y,z\n1,2,55\n1,2\n", "line 3: 2 values, the header has 3"),
    ],
)
def test_waypoint_file_errors_name_the_key_the_line_and_the_column(tmp_path, text, message):
    path = write_exp(tmp_path, text)
    with pytest.raises(UserError, match=r"protocol\.trajectories\[0\]\.file: .*path\.csv: " + message):
        load_experiment(path)


def test_waypoint_file_is_found_beside_the_experiment_file_and_round_trips(tmp_path, monkeypatch):
    path = write_exp(tmp_path, "x,y,z\n0,0,55\n5,0,55\n5,5,55\n0,0,55\n", steps_per_lap=20)
    monkeypatch.chdir("/")
    exp = load_experiment(path)
    tr = exp.protocol.trajectories[0]
    assert tr.file == str((tmp_path / "path.csv").resolve()) and exp.protocol.samples("P").closed
    again = experiment_from_dict(experiment_to_dict(exp), "again")
    assert np.array_equal(again.protocol.samples("P").points, exp.protocol.samples("P").points)


@pytest.mark.parametrize(
    ("traj", "message"),
    [
        ({"shape": "figure8", "z": 55}, r"trajectories\[0\]\.size: missing \(required for shape figure8\)"),
        (
            {"shape": "circle", "size": 20, "z": 55, "rise": 2},
            r"trajectories\[0\]\.rise: does not apply to shape circle",
        ),
        ({"shape": "helix", "size": 20, "z": 55}, r"trajectories\[0\]\.rise: missing"),
        ({"shape": "spiral", "r_start": 5, "r_end": 5, "z": 55}, r"trajectories\[0\]\.r_end: must differ"),
        (
            {"shape": "circle", "size": 20, "z": 55, "steps_per_lap": 50, "speed_mm_s": 5},
            r"trajectories\[0\]\.speed_mm_s: give steps_per_lap or speed_mm_s",
        ),
        ({"shape": "circle", "size": 20, "z": 55, "centre": [1, 2, 3]}, r"trajectories\[0\]\.centre: expected 2"),
        ({"shape": "waypoints"}, r"trajectories\[0\]\.points: give points or file"),
        ({"shape": "waypoints", "points": [[0, 0, 55], [1, 0]]}, r"trajectories\[0\]\.points\[1\]: must be"),
        ({"shape": "wave", "size": 20, "z": 55}, r"trajectories\[0\]\.shape"),
    ],
)
def test_experiment_file_errors_name_the_key(traj, message):
    data = {"experiment": "exp2", "protocol": {"trajectories": [{"name": "A", **traj}]}}
    with pytest.raises(UserError, match=r"config: protocol\." + message):
        experiment_from_dict(data)


def test_trajectory_file_option_errors_exit_2(tmp_path, run_main):
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,z\n1,2,55\n1,abc,55\n")
    code, _, err = run_main("run", "exp2", "--plant", "reduced", "--trajectory-file", str(bad))
    assert code == 2 and "line 3, column y: 'abc' is not a number" in err and "Traceback" not in err
    code, _, err = run_main("run", "exp2", "--speed", "5")
    assert code == 2 and "--speed: only with --trajectory-file" in err


def test_with_trajectory_file_runs_the_shipped_recording_once():
    from softbot_cli import resources

    path = resources.data_dir(resources.EXPERIMENTS) / "recorded-path.csv"
    exp = with_trajectory_file(default_experiment("exp2"), path)
    s = exp.protocol.samples("recorded-path")
    assert not s.repeats and len(s.points) == 601  # 60 s at the 0.1 s control period
    assert count_steps(exp) == exp.protocol.lead_in_steps + 601
    slower = with_trajectory_file(default_experiment("exp2"), path, None)
    assert np.array_equal(slower.protocol.samples("recorded-path").points, s.points)


# --------------------------------------------------------------------------------------------
# reachability and closed loop on the reduced plant
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def model():
    return controller_model(1, "coarse")[0]


def path_exp(rows: list[tuple[float, float, float]], **kw) -> object:
    tr = TrajectorySpec("P", "waypoints", points=tuple(rows), **kw)
    return replace(default_experiment("exp2"), protocol=Exp2Config(lead_in_steps=10, laps=1, trajectories=(tr,)))


def test_reachability_names_the_first_sample_out_of_reach(model, tmp_path):
    rows = [(2.0 * k, 0.0, 55.0) for k in range(30)]  # out to 58 mm from the axis
    (reach,) = check_trajectories(path_exp(rows), model)
    assert reach.unreachable > 0 and reach.reason == "pressure bounds"
    i = reach.first_index
    assert 5 < i < 29 and reach.first_position == [2.0 * i, 0.0, 55.0]
    (inside,) = check_trajectories(path_exp(rows[:5]), model)
    assert inside.unreachable == 0 and inside.samples == 5
    exp = path_exp(rows)
    plant = make_plant("reduced", 1, 0, None, mesh="coarse")
    opts = RunOptions(out=tmp_path / "r.mcap", progress=False, mesh="coarse", reachability="refuse")
    with pytest.raises(UserError, match=rf"trajectory P: sample {i} at \({2.0 * i:.2f}, 0.00, 55.00\) mm"):
        run_experiment(exp, plant, opts, model=model)
    assert not (tmp_path / "r.mcap").exists()  # refused before the log and the first command


def test_reachability_check_leaves_the_model_untouched(model):
    exp = replace(
        default_experiment("exp2"),
        protocol=Exp2Config(lead_in_steps=5, laps=1, trajectories=(TrajectorySpec("C", "circle", 16.0, 55.0, 12),)),
    )
    model.reset()
    model.solve(np.array([30.0, 0.0, 10.0]))
    before = (np.array(model.state.t), np.array(model.state.R))
    (reach,) = check_trajectories(exp, model)
    assert reach.unreachable == 0 and reach.samples == 12
    assert model.state.t.tobytes() == before[0].tobytes() and model.state.R.tobytes() == before[1].tobytes()


def test_a_recorded_path_run_once_in_closed_loop(model, tmp_path):
    rng = np.random.default_rng(3)
    t = np.arange(0, 4.05, 0.1)
    xy = np.cumsum(rng.normal(0.0, 0.4, (len(t), 2)), axis=0)
    xy = 6.0 * np.stack([np.sin(0.8 * t + 0.3), np.sin(1.1 * t)], axis=1) + 0.3 * xy
    rows = np.column_stack([xy, 55.0 + np.sin(0.5 * t), t])
    csv = tmp_path / "walk.csv"
    csv.write_text("x,y,z,t\n" + "\n".join(",".join(f"{v:.5f}" for v in r) for r in rows))
    exp = with_trajectory_file(replace(default_experiment("exp2"), protocol=Exp2Config(lead_in_steps=10)), csv)
    errors = {}
    for kind in ("ilc", "pi"):
        plant = make_plant("reduced", 1, 0, None, mesh="coarse")
        opts = RunOptions(out=tmp_path / f"{kind}.mcap", progress=False, mesh="coarse", reachability="refuse")
        s = run_experiment(replace(exp, controller=replace(exp.controller, kind=kind)), plant, opts, model=model)
        errors[kind] = s.trajectories["walk"]["median_mm"]
        assert s.trajectories["walk"]["n"] == len(rows)  # run once: one scored step per row
        if kind == "ilc":
            assert s.correction["table"]["steps"] == 0  # nothing came back: no learned table
            assert s.correction["regression"]["steps"] == s.steps and s.correction["regression"]["mean_mm"] > 0
    assert errors["ilc"] < errors["pi"], errors


def test_scene_and_report_draw_every_kind():
    from softbot_cli.experiment.scene import desired_paths
    from softbot_cli.reporting.figures import _closed_ring

    trs = (
        TrajectorySpec("F", "figure8", 30.0, 55.0, 40),
        TrajectorySpec("H", "helix", 30.0, 51.0, 40, rise=4.0),
        TrajectorySpec("S", "spiral", z=55.0, r_start=2.0, r_end=10.0, steps_per_lap=40),
    )
    exp = replace(default_experiment("exp2"), protocol=Exp2Config(laps=2, trajectories=trs))
    paths = desired_paths(exp)
    f, closed_f = paths("F", 0)
    h1, closed_h = paths("H", 1)
    s, closed_s = paths("S", 0)
    assert closed_f and not closed_h and not closed_s
    assert np.allclose(h1[:, 2], 55.0 + 4.0 * np.arange(40) / 40)  # the second lap at its own height
    assert len(_closed_ring(f)) == 41 and len(_closed_ring(h1)) == 40 and len(_closed_ring(s)) == len(s)


def test_a_csv_path_outside_the_workspace_is_refused_before_the_run(tmp_path, run_main):
    far = tmp_path / "far.csv"
    far.write_text("x,y,z\n0,0,55\n60,0,55\n")  # out to 60 mm from the axis, at 10 mm/s: 1 mm a step
    out = tmp_path / "far.mcap"
    args = ("run", "exp2", "--plant", "reduced", "--mesh", "coarse", "--model-mesh", "coarse")
    code, _, err = run_main(*args, "--trajectory-file", str(far), "--speed", "10", "--out", str(out))
    assert code == 2 and "Traceback" not in err, err
    assert "trajectory far: sample " in err and "pressure bounds" in err and "--allow-unreachable" in err
    index = int(err.split("sample ")[1].split()[0])
    assert 15 < index < 40 and f"({float(index):.2f}, 0.00, 55.00) mm" in err  # 1 mm per sample from the axis
    assert not out.exists()


def test_workspace_command_maps_the_reach_at_a_height(tmp_path, run_main):
    import json

    plot = tmp_path / "ws.png"
    args = ("workspace", "--model-mesh", "coarse", "--z", "55", "--rays", "6", "--plot", str(plot), "--json")
    code, out, err = run_main(*args)
    assert code == 0, err
    r = json.loads(out)
    (sl,) = r["slices"]
    assert sl["z"] == 55.0 and len(sl["angle_deg"]) == 6 and plot.stat().st_size > 0
    assert all(ri == 0.0 for ri in sl["r_inner_mm"])  # above the rest height the region holds the axis
    assert all(15.0 < ro < 40.0 for ro in sl["r_outer_mm"]), sl["r_outer_mm"]
    lo, hi = r["axis_z_mm"]
    assert 49.0 < lo < 51.0 < 55.0 < hi
    code, _, err = run_main("workspace", "--plot", str(tmp_path / "ws.txt"))
    assert code == 2 and "--plot: expected a .png, .svg or .pdf" in err
