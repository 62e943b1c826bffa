"""`softbot bench table2` and `softbot bench scaling`: the Table II run and the scaling study run end to end (few steps, coarse
meshes), their JSON has every field, the numbers are consistent with each other, bad input exits 2."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from softbot_cli.campaigns.bench import PAPER_TABLE_II, fit_exponent, scenario
from softbot_cli.cli.main import app
from softbot_cli.numerics import linsolve

pytestmark = pytest.mark.slow  # physics and end-to-end checks: `make test`, not `make test-fast`

runner = CliRunner()

MODEL_FIELDS = {
    "seconds",
    "seconds_std",
    "seconds_runs",
    "cpu_seconds",
    "fps",
    "fps_std",
    "fps_runs",
    "step_ms",
    "breakdown_ms_per_step",
    "breakdown_share",
    "newton_iterations",
    "tangent_evaluations_per_step",
    "unconverged_steps",
    "load_step_retries",
    "tip_error_mm",
    "young_kpa",
    "young_source",
    "dofs",
}
BREAKDOWN = {"force_stiffness", "projection", "linear_solve", "qp", "other"}


def test_bench_json_has_every_field() -> None:
    result = runner.invoke(app, ["bench", "table2", "--steps", "3", "--mesh", "coarse", "--repeat", "2", "--json"])
    assert result.exit_code == 0, result.output
    r = json.loads(result.stdout)
    assert {
        "benchmark",
        "modules",
        "steps",
        "repeat",
        "scenario",
        "mesh",
        "rtol",
        "material",
        "models",
        "speedup",
        "control_step",
        "targets",
        "paper",
        "machine",
        "solver",
        "wall_seconds",
    } <= set(r)
    assert r["modules"] == 1 and r["steps"] == 3 and r["repeat"] == 2
    assert r["scenario"]["trajectory"] == "C40" and r["scenario"]["dt_s"] == 0.1
    assert {"nodes", "tetrahedra", "full_dofs", "reduced_dofs"} <= set(r["mesh"])
    assert r["mesh"]["reduced_dofs"] < r["mesh"]["full_dofs"]
    for kind in ("full", "reduced"):
        m = r["models"][kind]
        assert MODEL_FIELDS <= set(m), kind
        assert set(m["breakdown_ms_per_step"]) == BREAKDOWN
        assert len(m["seconds_runs"]) == 2 and m["seconds_std"] is not None
        assert m["fps"] == pytest.approx(np.mean([3 / s for s in m["seconds_runs"]]), rel=1e-3)
        assert m["step_ms"]["median"] <= m["step_ms"]["p99"] <= m["step_ms"]["max"] + 1e-9
        # the breakdown adds up to the measured step time
        assert sum(m["breakdown_ms_per_step"].values()) == pytest.approx(1e3 * m["seconds"] / 3, rel=1e-6)
        assert sum(m["breakdown_share"].values()) == pytest.approx(1.0)
        assert m["newton_iterations"]["mean"] >= 0 and m["unconverged_steps"] == 0
    assert r["models"]["full"]["solver"] in linsolve.available()
    assert r["solver"] == r["models"]["full"]["solver"]
    assert set(r["models"]["full"]["solver_selection_ms"]) == set(linsolve.available())
    assert {"frames", "node_groups", "group_pairs"} <= set(r["models"]["reduced"])
    sp = r["speedup"]
    assert sp["mean"] == pytest.approx(np.mean(sp["runs"]), rel=1e-2) and len(sp["runs"]) == 2
    assert r["paper"]["full"] == PAPER_TABLE_II["one_module"]["full"]
    assert r["paper"]["speedup"] == pytest.approx(26.16 / 5.56)
    assert {"median_ms", "p99_ms", "max_ms", "pi_update_us"} <= set(r["control_step"])
    assert r["control_step"]["p99_ms"] == r["models"]["reduced"]["step_ms"]["p99"]
    mc = r["machine"]
    assert {
        "cpu",
        "logical_cores",
        "numpy",
        "scipy",
        "numba",
        "numba_threads",
        "load_average",
        "load_average_before",
    } <= set(mc)


def test_bench_human_output_shows_the_table_beside_the_paper() -> None:
    result = runner.invoke(app, ["bench", "--steps", "2", "--mesh", "coarse", "--solver", "superlu-colamd", "--quiet"])
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert "full" in out and "reduced" in out and "speedup" in out and "paper" in out
    assert "179.69" in out and "26.16" in out  # the paper's Table II beside ours
    assert "force+stiff" in out and "p99" in out and "superlu-colamd" in out


def test_scaling_runs_and_fits_an_exponent(tmp_path) -> None:
    plot = tmp_path / "scaling.png"
    solver = "pardiso" if "pardiso" in linsolve.available() else "superlu-colamd"
    result = runner.invoke(
        app,
        [
            "bench",
            "scaling",
            "--steps",
            "2",
            "--mesh",
            "coarse",
            "--mesh",
            "coarse:max_area=0.9",
            "--solver",
            solver,
            "--plot",
            str(plot),
            "--json",
            "--quiet",
        ],
    )
    assert result.exit_code == 0, result.output
    r = json.loads(result.stdout)
    assert {
        "benchmark",
        "modules",
        "steps",
        "meshes",
        "element_span",
        "exponent",
        "fit",
        "fit_force_stiffness",
        "targets",
        "machine",
        "plot",
        "wall_seconds",
    } <= set(r)
    assert len(r["meshes"]) == 2 and r["meshes"][1]["tetrahedra"] > r["meshes"][0]["tetrahedra"]
    for row in r["meshes"]:
        assert {"mesh", "nodes", "tetrahedra", "full", "reduced", "speedup"} <= set(row)
        assert row["full"]["solver"] == solver
    for kind in ("full", "reduced"):
        assert np.isfinite(r["exponent"][kind])
        f = r["fit"][kind]
        el = [row["tetrahedra"] for row in r["meshes"]]
        cost = [row[kind]["step_ms_mean"] for row in r["meshes"]]
        assert f["exponent"] == pytest.approx(np.log(cost[1] / cost[0]) / np.log(el[1] / el[0]), rel=1e-9)
    assert r["element_span"] == pytest.approx(r["meshes"][1]["tetrahedra"] / r["meshes"][0]["tetrahedra"])
    assert plot.is_file() and plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and r["plot"] == str(plot)


def test_fit_exponent_recovers_a_power_law() -> None:
    el = np.array([1e3, 4e3, 1.6e4, 6.4e4])
    f = fit_exponent(el, 3.0 * el**1.25)
    assert (
        f["exponent"] == pytest.approx(1.25)
        and f["coefficient"] == pytest.approx(3.0)
        and f["r2"] == pytest.approx(1.0)
    )


def test_scenario_is_the_experiments_lead_in_then_laps() -> None:
    exp, name, ys = scenario(1, 250)
    assert name == "C40" and ys.shape == (250, 3)
    assert np.allclose(ys[0], exp.protocol.home)  # the lead-in starts at home
    assert np.allclose(ys[20], [20.0, 0.0, 55.0]) and np.allclose(ys[120], ys[20])  # C40 laps of 100 steps
    _, name2, ys2 = scenario(2, 30)
    assert name2 == "C80" and np.allclose(ys2[20], [40.0, 0.0, 110.0])


def test_an_unknown_mesh_exits_2_with_one_line(run_main) -> None:
    """(The option checks before any benchmark: tests/test_bench_cli.py.)"""
    code, _, err = run_main("bench", "table2", "--mesh", "nonsense", "--quiet")
    assert code == 2, err
    assert "nonsense" in err and "Traceback" not in err


def test_bench_human_output_notes_the_extra_models() -> None:
    """The --hyper and --sections rows, from a saved run of `bench table2 --sections --hyper`."""
    from softbot_cli.cli.bench_text import table2_text

    r = json.loads((Path(__file__).parents[1] / "docs/bench/bench-sections-hyper-1module.json").read_text())
    out = table2_text(r)
    assert "350 of 35676 tets, speedup 414.4" in out
    assert "460 dofs, 17 section modes per frame; median step 4.84× the rigid model's" in out
    assert "sect.hyper" in out and "2827 of 35676 tets; median step 35.42× the rigid hyper-reduced" in out
