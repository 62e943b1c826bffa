"""`softbot report`: statistics against hand-computed values, the exp1 rule, figures, bad inputs."""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from softbot_cli.cli.main import app
from softbot_cli.experiment.synthetic import write_synthetic_log
from softbot_cli.logs.mcap import MCAP_MAGIC, LogWriter, read_log
from softbot_cli.reporting.figures import lap_errors
from softbot_cli.reporting.metrics import box_stats, run_data
from softbot_cli.reporting.report import report

runner = CliRunner()
UNIT = np.array([0.6, 0.0, 0.8])  # |UNIT| = 1: an offset e * UNIT is an error of e mm


def _meta(experiment: str, loop: str, plant: str = "virtual", kind: str = "pi") -> dict[str, Any]:
    return {
        "experiment": experiment,
        "loop": loop,
        "plant": {"kind": plant},
        "seed": 1,
        "n_modules": 2 if experiment == "exp3" else 1,
        "dt": 0.1,
        "protocol": {"laps": 1},
        "controller": {"kp": [0.4, 0.4, 0.3], "ki": [0.1, 0.1, 0.1], "kind": kind},
        "calibration": {"young_kpa": 83.0},
        "model": {},
    }


def _pos(log: LogWriter, topic: str, t: float, k: int, p: np.ndarray) -> None:
    log.write(topic, t, {"step": k, "x": p[0], "y": p[1], "z": p[2]})


def tracking_log(
    path: Path,
    loop: str,
    tip: Sequence[float],
    truth: Sequence[float] | None = None,
    middle: Sequence[float] | None = None,
    experiment: str = "exp2",
    trajectory: str = "C40",
    missing: Sequence[int] = (),
    lead_in: int = 3,
    events: Sequence[dict[str, Any]] = (),
    kind: str = "pi",
    lap_length: int | None = None,
) -> Path:
    """Lead-in steps with a 50 mm error (not scored), then one scored step per tip error (mm);
    scored steps listed in `missing` get no /measured; laps of `lap_length` scored steps (default
    one lap); `kind` the closed-loop controller in /meta."""
    with LogWriter(path, _meta(experiment, loop, kind=kind)) as log:
        k = 0
        for i in range(lead_in + len(tip)):
            t = 0.1 * k
            scored = i >= lead_in
            e = tip[i - lead_in] if scored else 50.0
            d = np.array([20.0 * np.cos(0.3 * k), 20.0 * np.sin(0.3 * k), 55.0])
            log.write(
                "/desired",
                t,
                {
                    "step": k,
                    "x": d[0],
                    "y": d[1],
                    "z": d[2],
                    "trajectory": trajectory,
                    "lap": ((i - lead_in) // lap_length if lap_length else 0) if scored else -1,
                    "point": i,
                    "scored": scored,
                    "phase": "track" if scored else "lead_in",
                    "hold_last": False,
                },
            )
            _pos(log, "/simulated", t, k, d)
            if not (scored and i - lead_in in missing):
                _pos(log, "/measured", t, k, d + e * UNIT)
            if truth is not None:
                _pos(log, "/truth", t, k, d + (truth[i - lead_in] if scored else 50.0) * UNIT)
            if middle is not None:
                m = np.array([0.3 * d[0], 0.3 * d[1], 50.0])
                _pos(log, "/simulated/middle", t, k, m)
                _pos(log, "/measured/middle", t, k, m + (middle[i - lead_in] if scored else 9.0) * UNIT)
            log.write("/pressure/command", t, {"step": k, "kpa": [10.0 * k, 5.0, 0.0]})
            log.flush()
            k += 1
        for e in events:
            log.write("/events", 0.1 * (k - 1), {"step": k - 1, **e})
    return path


def exp1_log(path: Path, loop: str, hold_errors: list[list[float]], hold: int = 3) -> Path:
    """hold_errors[rep][point]: error at the last step of each hold; earlier hold steps err 20 mm."""
    points = np.array([[0, 0, 50], [5, 5, 55], [10, 10, 55]], dtype=float)
    with LogWriter(path, _meta("exp1", loop)) as log:
        k = 0
        for rep, errs in enumerate(hold_errors):
            for p, e_last in enumerate(errs):
                for h in range(hold):
                    t = 0.1 * k
                    last = h == hold - 1
                    log.write(
                        "/desired",
                        t,
                        {
                            "step": k,
                            "x": points[p, 0],
                            "y": points[p, 1],
                            "z": points[p, 2],
                            "trajectory": "points",
                            "lap": rep,
                            "point": p,
                            "scored": True,
                            "phase": "hold",
                            "hold_last": last,
                        },
                    )
                    _pos(log, "/measured", t, k, points[p] + (e_last if last else 20.0) * UNIT)
                    k += 1
                    log.flush()
    return path


def rows(result: dict[str, Any], **match: Any) -> list[dict[str, Any]]:
    return [r for r in result["tables"]["tracking"] if all(r[k] == v for k, v in match.items())]


# --------------------------------------------------------------------------------------------


def test_box_stats_hand_computed() -> None:
    s = box_stats([1, 2, 3, 4, 5, 6, 7, 8, 9, 100, float("nan")])
    # numpy linear percentiles on 10 sorted values: p25 at 2.25 -> 3.25, p50 -> 5.5, p75 at 6.75 -> 7.75
    assert s["n"] == 10
    assert (s["p25"], s["median"], s["p75"]) == pytest.approx((3.25, 5.5, 7.75))
    # whisker limit Q3 + 1.5 IQR = 7.75 + 6.75 = 14.5: largest value below is 9; 100 is the outlier
    assert s["max_non_outlier"] == 9 and s["min_non_outlier"] == 1 and s["outliers"] == 1 and s["max"] == 100
    assert box_stats([])["median"] is None and box_stats([])["n"] == 0


def test_box_stats_agrees_with_matplotlib_boxplot() -> None:
    from matplotlib import cbook

    v = np.random.default_rng(5).lognormal(0.0, 0.8, 300)
    ours, theirs = box_stats(v), cbook.boxplot_stats(v, whis=1.5)[0]
    assert ours["median"] == pytest.approx(theirs["med"])
    assert (ours["p25"], ours["p75"]) == pytest.approx((theirs["q1"], theirs["q3"]))
    assert ours["max_non_outlier"] == pytest.approx(theirs["whishi"])
    assert ours["min_non_outlier"] == pytest.approx(theirs["whislo"])
    assert ours["outliers"] == len(theirs["fliers"]) > 0


def test_tracking_statistics_on_a_small_log(tmp_path: Path) -> None:
    tip = [1, 2, 3, 4, 5, 6, 7, 8, 9, 100, 77]
    log = tracking_log(
        tmp_path / "open.mcap", "open", tip, truth=[0.5] * 11, missing=[10]
    )  # step with 77 has no measurement
    result = report([log], tmp_path / "out", figures=False)
    (r,) = rows(result, quantity="tip")
    assert (r["experiment"], r["plant"], r["trajectory"], r["loop"]) == ("exp2", "virtual", "C40", "open")
    assert r["n"] == 10  # lead-in (50 mm) and the missing step excluded
    assert (r["median"], r["p25"], r["p75"], r["max_non_outlier"], r["outliers"], r["max"]) == pytest.approx(
        (5.5, 3.25, 7.75, 9, 1, 100)
    )
    assert r["paper_median"] == 4.8  # paper: C40 open loop
    (true,) = rows(result, quantity="tip_true")
    assert true["n"] == 11 and true["median"] == pytest.approx(0.5) and true["paper_median"] is None
    assert any("open.mcap" in w and "1 scored step" in w for w in result["warnings"])


def test_runs_of_different_controllers_are_compared_never_pooled(tmp_path: Path) -> None:
    pi = tracking_log(tmp_path / "pi.mcap", "closed", [3.0] * 6 + [2.0] * 6, lap_length=6)
    ilc = tracking_log(tmp_path / "ilc.mcap", "closed", [1.0] * 6 + [0.4] * 6, kind="ilc", lap_length=6)
    result = report([pi, ilc], tmp_path / "out", figures=True)
    by_loop = {r["loop"]: r for r in rows(result, quantity="tip")}
    assert set(by_loop) == {"closed", "closed-ilc"}
    assert by_loop["closed"]["median"] == pytest.approx(2.5) and by_loop["closed-ilc"]["median"] == pytest.approx(0.7)
    assert by_loop["closed"]["paper_median"] == by_loop["closed-ilc"]["paper_median"] == 0.8  # paper's closed loop
    laps, med = lap_errors(run_data(read_log(ilc)), "C40")
    assert list(laps) == [0, 1] and med == pytest.approx([1.0, 0.4])
    assert any(str(f).endswith("-error-lap.png") for f in result["figures"])


def test_exp3_middle_is_measured_vs_simulated_middle(tmp_path: Path) -> None:
    tip = [2.0, 2.0, 4.0, 4.0]
    log = tracking_log(
        tmp_path / "e3.mcap", "closed", tip, middle=[1.0, 2.0, 3.0, 4.0], experiment="exp3", trajectory="R60"
    )
    result = report([log], tmp_path / "out", figures=False)
    (tipr,) = rows(result, quantity="tip")
    (mid,) = rows(result, quantity="middle")
    assert tipr["median"] == pytest.approx(3.0) and tipr["paper_median"] == 1.9
    assert (mid["n"], mid["median"], mid["p25"], mid["p75"]) == (
        4,
        pytest.approx(2.5),
        pytest.approx(1.75),
        pytest.approx(3.25),
    )
    assert not rows(result, quantity="tip_true")  # no /truth in this log
    md = (tmp_path / "out" / "report.md").read_text()
    assert "there is no desired middle" in md


def test_exp1_point_rule(tmp_path: Path) -> None:
    log = exp1_log(tmp_path / "e1.mcap", "open", [[1.0, 2.0, 3.0], [3.0, 4.0, 5.0]])
    result = report([log], tmp_path / "out", figures=False)
    (s,) = result["tables"]["exp1"]
    assert s["n_holds"] == 6  # only the last step of each hold counts (the others err 20 mm)
    assert s["mean"] == pytest.approx(3.0) and s["max"] == pytest.approx(5.0)
    assert (
        s["worst_point"] == 2
        and s["worst_point_desired"] == [10, 10, 55]
        and s["worst_point_mean"] == pytest.approx(4.0)
    )
    assert (s["paper_mean"], s["paper_max"], s["paper_worst_point"]) == (3.4, 10.2, [-10, 10, 60])
    means = {p["point"]: p["mean"] for p in result["tables"]["exp1_points"]}
    assert means == pytest.approx({0: 2.0, 1: 3.0, 2: 4.0})
    assert result["tables"]["tracking"] == []


@pytest.mark.slow
def test_campaign_report_figures_markdown_html(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    logs = [
        write_synthetic_log(tmp_path / "exp2-open.mcap", "exp2", "open", ("C40",), laps=2, steps_per_lap=30),
        write_synthetic_log(tmp_path / "exp2-closed.mcap", "exp2", "closed", ("C40",), laps=2, steps_per_lap=30),
        write_synthetic_log(tmp_path / "exp1-closed.mcap", "exp1", "closed", laps=1, hold_steps=2),
    ]
    stamps = [(p.read_bytes(), p.stat().st_mtime_ns) for p in logs]
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["report", *map(str, logs), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)  # exactly one JSON object
    assert res.stdout.count("\n") == 1
    assert Path(out["out"]) == Path("reports") / "campaign"
    assert [(p.read_bytes(), p.stat().st_mtime_ns) for p in logs] == stamps
    figs = [Path(f) for f in out["figures"]]
    names = {f.name for f in figs}
    for stem in (
        "exp2-virtual-xy",
        "exp2-virtual-box",
        "exp2-virtual-pressure-C40",
        "exp2-virtual-error-time",
        "exp1-virtual-xy",
        "exp1-virtual-points",
    ):
        assert {f"{stem}.png", f"{stem}.svg"} <= names
    for f in figs:
        assert f.stat().st_size > 1000
        head = f.read_bytes()[:200]
        assert head.startswith(b"\x89PNG") if f.suffix == ".png" else b"<svg" in head
    md = Path(out["report_md"]).read_text()
    for f in figs:
        assert f"figures/{f.name}" in md
    assert "| C40 | open | tip |" in md and "| C40 | closed | tip |" in md
    html = Path(out["report_html"]).read_text()
    assert html.count("data:image/png;base64,") == len(figs) // 2
    # the configuration summary names seed, gains and the calibrated modulus
    assert re.search(
        r"\| exp2-open\.mcap \| exp2 \| virtual \| open \| 0 \| 1 \| \[0\.5, 0\.5, 0\.5\] \| \[0\.2, 0\.2, 0\.2\] \| 83\.0 \| 2 \|",
        md,
    )
    loops = {(r["trajectory"], r["loop"]) for r in out["tables"]["tracking"]}
    assert loops == {("C40", "open"), ("C40", "closed")}
    closed = rows(out, loop="closed", quantity="tip")[0]
    opened = rows(out, loop="open", quantity="tip")[0]
    assert closed["median"] < opened["median"]


def test_single_log_default_out_and_human_output(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    log = tracking_log(tmp_path / "exp2-open-virtual-20261213-193000.mcap", "open", [1.0, 2.0, 3.0])
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["report", str(log), "--no-figures"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "reports" / "exp2-open-virtual-20261213-193000" / "report.md").is_file()
    assert "C40" in res.stdout and "median 2.00" in res.stdout and "paper median 4.8" in res.stdout


def test_truncated_log_is_reported_with_a_warning(tmp_path: Path) -> None:
    log = write_synthetic_log(
        tmp_path / "killed.mcap",
        "exp2",
        "closed",
        ("C30",),
        laps=3,
        steps_per_lap=20,
        lead_in=2,
        stop_after=33,
        close=False,
    )
    before = (log.read_bytes(), log.stat().st_mtime_ns)
    res = runner.invoke(app, ["report", str(log), "--out", str(tmp_path / "r"), "--json", "--no-figures"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["logs"][0]["truncated"] is True
    assert any(w.startswith("killed.mcap: cut short at t = 3.20 s (step 32)") for w in out["warnings"])
    (r,) = rows(out, quantity="tip")
    assert r["n"] == 31  # 33 steps minus the 2 lead-in steps
    assert "cut short" in (tmp_path / "r" / "report.md").read_text()
    assert (log.read_bytes(), log.stat().st_mtime_ns) == before


def test_damaged_log_is_reported_with_the_damage_named(tmp_path: Path) -> None:
    from test_logs import _chunk_offsets

    log = write_synthetic_log(tmp_path / "d.mcap", "exp2", "open", ("R20",), laps=1, steps_per_lap=20, lead_in=2)
    data = bytearray(log.read_bytes())
    off, n = _chunk_offsets(bytes(data))[8]
    data[off + n - 30 : off + n - 10] = np.random.default_rng(0).integers(0, 256, 20, dtype=np.uint8).tobytes()
    log.write_bytes(bytes(data))
    before = (log.read_bytes(), log.stat().st_mtime_ns)
    res = runner.invoke(app, ["report", str(log), "--out", str(tmp_path / "r"), "--json", "--no-figures"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert any(f"d.mcap: skipped a damaged chunk record at byte {off}" in w for w in out["warnings"])
    assert (log.read_bytes(), log.stat().st_mtime_ns) == before


def _foreign_mcap(path: Path) -> None:
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        cid = w.register_channel("/camera", "json", w.register_schema("Img", "jsonschema", b"{}"))
        w.add_message(cid, log_time=0, data=b"{}", publish_time=0)
        w.finish()


@pytest.mark.parametrize(
    "kind, message",
    [
        ("empty", "empty file"),
        ("text", "not an MCAP file"),
        ("foreign", "without softbot topics"),
        ("header-only", "without softbot topics"),
        ("missing", "no such file"),
        ("dir", "no index.yaml"),
    ],
)
def test_bad_inputs_exit_2_with_one_line(tmp_path: Path, kind: str, message: str) -> None:
    p = tmp_path / f"{kind}.mcap"
    if kind == "empty":
        p.write_bytes(b"")
    elif kind == "text":
        p.write_text("this is a text file\nwith two lines\n")
    elif kind == "foreign":
        _foreign_mcap(p)
    elif kind == "header-only":
        p.write_bytes(MCAP_MAGIC + b"\x01" + (8).to_bytes(8, "little") + bytes(8))  # a killed writer: header only
    elif kind == "dir":
        p = tmp_path / "sweep"
        p.mkdir()
    before = (p.read_bytes(), p.stat().st_mtime_ns) if p.is_file() else None
    res = runner.invoke(app, ["report", str(p), "--out", str(tmp_path / "r"), "--json"])
    assert res.exit_code == 2
    assert res.stderr.count("\n") == 1 and message in res.stderr and "Traceback" not in res.output
    assert json.loads(res.stdout)["error"].endswith(res.stderr.strip().split(": ", 2)[-1])
    if before is not None:
        assert (p.read_bytes(), p.stat().st_mtime_ns) == before


def test_one_bad_log_among_good_ones_names_it(tmp_path: Path) -> None:
    good = tracking_log(tmp_path / "good.mcap", "open", [1.0, 2.0])
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a log")
    res = runner.invoke(app, ["report", str(good), str(bad), "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "notes.mcap: not an MCAP file" in res.stderr


def test_meta_only_log_and_run_events(tmp_path: Path) -> None:
    """A run killed before its first step leaves /meta only: reported, with warnings, exit 0.
    Fault / interrupt / unreachable events are warned about."""
    killed = LogWriter(tmp_path / "early.mcap", _meta("exp2", "open"))
    killed._file.close()  # as if SIGKILLed right after the /meta flush: no summary, no footer
    events = [{"event": "unreachable", "target": [40, 0, 55]}, {"event": "interrupted", "message": "Ctrl-C"}]
    stopped = tracking_log(tmp_path / "stopped.mcap", "closed", [1.0, 1.0], events=events)
    res = runner.invoke(
        app,
        ["report", str(tmp_path / "early.mcap"), str(stopped), "--out", str(tmp_path / "r"), "--json", "--no-figures"],
    )
    assert res.exit_code == 0, res.output
    warnings = json.loads(res.stdout)["warnings"]
    assert "early.mcap: cut short at t = 0.00 s; reported up to there" in warnings
    assert "early.mcap: no scored steps" in warnings
    assert "stopped.mcap: 1 target(s) flagged unreachable by the inverse model" in warnings
    assert "stopped.mcap: run interrupted at t = 0.40 s: Ctrl-C" in warnings
