"""Inverse QP (docs/design.md §10): optimality against brute force, bounds, flags, ε' scaling, fallback."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.optimize import minimize

from softbot_cli.config import from_dict
from softbot_cli.control.qp import QPSettings, pressure_box, scaled_epsilon, solve_pressures
from softbot_cli.errors import UserError
from softbot_cli.numerics import boxqp

REST = np.array([0.0, 0.0, 50.0])


def one_module_like(n: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """W_ea (3, n) of a bending module: pair k bends towards 120°·k + 180° and elongates.

    For n = 6 the second module's pairs bend twice as far (longer lever) and elongate the same.
    """
    cols = []
    for j in range(n):
        a = np.deg2rad(120.0 * (j % 3) + 180.0)
        g = 0.08 if j < 3 else 0.16  # mm/kPa of lateral motion
        cols.append([g * np.cos(a), g * np.sin(a), 0.025])
    W_ea = np.array(cols).T
    W_aa = 0.2 * np.eye(n) + 0.02 * np.ones((n, n))  # SPD "compliance" of the cavities
    return W_ea, W_aa


def random_instance(rng: np.random.Generator, n: int):
    m = 3
    W_ea = rng.normal(size=(m, n)) * 0.05
    B = rng.normal(size=(n, n))
    W_aa = B @ B.T / n + 0.1 * np.eye(n)
    lam = rng.uniform(0.0, 250.0, n)
    y = REST + W_ea @ lam
    y_u = y + rng.normal(size=m) * 4.0
    return y, W_ea, W_aa, lam, y_u


def objective(W_ea, W_aa, y, lam, y_u, eps):
    y_free = y - W_ea @ lam

    def f(x):
        r = y_free + W_ea @ x - y_u
        return 0.5 * r @ r + 0.5 * eps * x @ W_aa @ x

    f.grad = lambda x: W_ea.T @ (y_free + W_ea @ x - y_u) + eps * W_aa @ x
    return f


@pytest.mark.slow
@pytest.mark.parametrize("n", [3, 6])
def test_matches_scipy_bounded_minimiser(n):
    rng = np.random.default_rng(10 + n)
    s = QPSettings()
    for _ in range(15):
        y, W_ea, W_aa, lam, y_u = random_instance(rng, n)
        res = solve_pressures(y, W_ea, W_aa, lam, y_u, s)
        eps = scaled_epsilon(W_ea, W_aa, s.epsilon)
        f = objective(W_ea, W_aa, y, lam, y_u, eps)
        lo, hi, _, _ = pressure_box(lam, s)
        best = min(
            (
                minimize(
                    f,
                    x0,
                    jac=f.grad,
                    method="L-BFGS-B",
                    bounds=list(zip(lo, hi)),
                    options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 5000},
                )
                for x0 in (lo, hi, (lo + hi) / 2)
            ),
            key=lambda r: r.fun,
        )
        assert res.status == "Solved"
        assert f(res.pressures) <= best.fun + 1e-9 * (1 + abs(best.fun))
        assert np.all(res.pressures >= lo - 1e-9) and np.all(res.pressures <= hi + 1e-9)
        np.testing.assert_allclose(res.predicted, y - W_ea @ lam + W_ea @ res.pressures, atol=1e-12)
        assert res.residual_mm == pytest.approx(np.linalg.norm(res.predicted - y_u))


def test_matches_dense_grid_n3():
    """Exhaustive grid over the box (2 kPa spacing): no grid point beats the QP solution."""
    W_ea, W_aa = one_module_like(3)
    lam = np.array([20.0, 60.0, 100.0])
    y = REST + W_ea @ lam
    y_u = y + np.array([-4.0, 3.0, 1.0])
    s = QPSettings(dp_max_kpa=30.0, epsilon=1e-2)
    res = solve_pressures(y, W_ea, W_aa, lam, y_u, s)
    f = objective(W_ea, W_aa, y, lam, y_u, scaled_epsilon(W_ea, W_aa, s.epsilon))
    lo, hi, _, _ = pressure_box(lam, s)
    axes = [np.linspace(a, b, 31) for a, b in zip(lo, hi)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    y_free = y - W_ea @ lam
    R = y_free + G @ W_ea.T - y_u
    F = 0.5 * np.sum(R * R, axis=1) + 0.5 * res.epsilon_eff * np.einsum("ki,ij,kj->k", G, W_aa, G)
    assert f(res.pressures) <= F.min() + 1e-12


def test_reachable_target_hit_exactly_without_regularisation():
    W_ea, W_aa = one_module_like(3)
    lam = np.array([50.0, 50.0, 50.0])
    y = REST + W_ea @ lam
    target_p = np.array([70.0, 40.0, 65.0])  # within the rate limit of 40 kPa
    y_u = REST + W_ea @ target_p
    res = solve_pressures(y, W_ea, W_aa, lam, y_u, QPSettings(epsilon=0.0))
    np.testing.assert_allclose(res.pressures, target_p, atol=1e-8)
    assert res.residual_mm < 1e-9
    assert not (res.saturated or res.rate_limited or res.unreachable)
    assert res.active == ("", "", "")


def test_bounds_and_rate_limit_hold_and_are_flagged():
    W_ea, W_aa = one_module_like(3)
    lam = np.array([0.0, 100.0, 240.0])
    y = REST + W_ea @ lam
    s = QPSettings()
    rng = np.random.default_rng(3)
    for _ in range(30):
        y_u = y + rng.normal(size=3) * 15.0
        res = solve_pressures(y, W_ea, W_aa, lam, y_u, s)
        p = res.pressures
        assert np.all(p >= s.p_min_kpa - 1e-9) and np.all(p <= s.p_max_kpa + 1e-9)
        assert np.all(np.abs(p - lam) <= s.dp_max_kpa + 1e-9)
        for i, a in enumerate(res.active):
            if a == "min":
                assert p[i] == pytest.approx(s.p_min_kpa, abs=1e-9)
            elif a == "max":
                assert p[i] == pytest.approx(s.p_max_kpa, abs=1e-9)
            elif a == "rate":
                assert abs(p[i] - lam[i]) == pytest.approx(s.dp_max_kpa, abs=1e-9)
        assert res.saturated == any(a in ("min", "max") for a in res.active)
        assert res.rate_limited == ("rate" in res.active)


def test_rate_limit_spreads_a_jump_but_target_is_reachable():
    W_ea, W_aa = one_module_like(3)
    lam = np.full(3, 60.0)
    y = REST + W_ea @ lam
    goal_p = np.array([160.0, 60.0, 60.0])
    y_u = REST + W_ea @ goal_p
    res = solve_pressures(y, W_ea, W_aa, lam, y_u)
    assert res.rate_limited and not res.saturated
    assert res.active[0] == "rate" and res.pressures[0] == pytest.approx(100.0)
    assert res.residual_mm > 1.0  # not there yet this step ...
    assert not res.unreachable  # ... but reachable within the pressure range
    assert res.bounded_residual_mm < 0.05


def test_unreachable_target_gives_nearest_bounded_solution():
    W_ea, W_aa = one_module_like(3)
    s = QPSettings(dp_max_kpa=400.0)  # no rate limit: compare with the bounded optimum directly
    lam = np.full(3, 100.0)
    y = REST + W_ea @ lam
    y_u = np.array([80.0, 0.0, 40.0])  # 80 mm sideways and above the rest length: far outside
    res = solve_pressures(y, W_ea, W_aa, lam, y_u, s)
    assert res.unreachable and res.saturated
    assert res.residual_mm > 30.0
    # the regularisation's trade is ignored by the test: a little less than the step's residual
    assert res.residual_mm - 0.5 < res.bounded_residual_mm <= res.residual_mm
    # pushing towards +x is pair 1 and 2 (bend towards 300° and 60°); pair 0 bends towards −x
    assert res.active[0] == "min"
    f = objective(W_ea, W_aa, y, lam, y_u, res.epsilon_eff)
    best = minimize(
        f,
        np.full(3, 125.0),
        jac=f.grad,
        method="L-BFGS-B",
        bounds=[(0, 250)] * 3,
        options={"ftol": 1e-15, "gtol": 1e-12},
    )
    assert f(res.pressures) <= best.fun + 1e-9 * abs(best.fun)
    np.testing.assert_allclose(res.pressures, best.x, atol=1e-3)


def test_unreachable_flag_ignores_rate_limit():
    """Far target with the rate limit active: unreachable is judged on the pressure-bounded QP."""
    W_ea, W_aa = one_module_like(3)
    lam = np.zeros(3)
    res = solve_pressures(REST, W_ea, W_aa, lam, np.array([80.0, 0.0, 40.0]))
    assert res.rate_limited and res.unreachable
    assert res.bounded_residual_mm < res.residual_mm


@pytest.mark.parametrize("n", [3, 6])
def test_reachability_ignores_the_regularisations_residual(n):
    """A target the pressures reach exactly, high in the range: the regularised step stops short
    of it by more than the tolerance, but the target is reachable and not flagged."""
    W_ea, W_aa = one_module_like(n)
    s = QPSettings(epsilon=0.05, dp_max_kpa=400.0)
    goal_p = np.linspace(200.0, 240.0, n)
    y_u = REST + W_ea @ goal_p
    res = solve_pressures(y_u, W_ea, W_aa, goal_p, y_u, s)  # already there
    assert res.residual_mm > 2 * s.unreachable_tol_mm  # the energy term pulls the step back
    assert not res.unreachable and res.bounded_residual_mm < 1e-6
    far = solve_pressures(y_u, W_ea, W_aa, goal_p, y_u + np.array([0.0, 0.0, 10.0]), s)
    assert far.unreachable  # 10 mm more elongation needs pressures above the range


def test_two_modules_underdetermined_regularisation_picks_least_energy():
    W_ea, W_aa = one_module_like(6)
    lam = np.full(6, 50.0)
    y = REST + np.array([0, 0, 55.0]) + W_ea @ lam
    y_u = y + np.array([5.0, -3.0, 0.5])
    s = QPSettings(dp_max_kpa=400.0)
    res = solve_pressures(y, W_ea, W_aa, lam, y_u, s)
    assert res.residual_mm < 0.2 and not res.unreachable  # the regularisation costs ≈ 1.5 % here
    # among all pressure sets reaching the same predicted tip, it has the least W_aa energy
    N = np.linalg.svd(W_ea)[2][3:].T  # null space of W_ea (6 × 3)
    e0 = res.pressures @ W_aa @ res.pressures
    rng = np.random.default_rng(0)
    for _ in range(50):
        p = res.pressures + N @ rng.normal(size=3) * 5.0
        if np.all(p >= 0) and np.all(p <= 250):
            assert p @ W_aa @ p >= e0 - 1e-9


def test_scaled_epsilon_formula():
    rng = np.random.default_rng(5)
    W_ea = rng.normal(size=(3, 6))
    W_aa = np.diag(rng.uniform(1, 2, 6))
    Q = W_ea.T @ W_ea
    assert scaled_epsilon(W_ea, W_aa, 1e-3) == pytest.approx(
        1e-3 * np.linalg.norm(Q, "fro") / np.linalg.norm(W_aa, "fro")
    )
    assert scaled_epsilon(W_ea, W_aa, 1e-3, "2") == pytest.approx(1e-3 * np.linalg.norm(Q, 2) / np.linalg.norm(W_aa, 2))
    assert scaled_epsilon(W_ea, W_aa, 1e-3, "inf") == pytest.approx(
        1e-3 * np.abs(Q).sum(axis=1).max() / np.abs(W_aa).sum(axis=1).max()
    )
    assert scaled_epsilon(W_ea, np.zeros((6, 6)), 1e-3) == 0.0
    # invariant to the units of W_aa
    assert scaled_epsilon(W_ea, 1e6 * W_aa, 1e-3) * 1e6 == pytest.approx(scaled_epsilon(W_ea, W_aa, 1e-3))
    y = REST
    res = solve_pressures(y, W_ea * 0.05, W_aa, np.zeros(6), y + 1.0)
    assert res.epsilon_eff == pytest.approx(scaled_epsilon(W_ea * 0.05, W_aa, 1e-3))


def test_fallback_when_clarabel_fails(monkeypatch):
    rng = np.random.default_rng(7)
    y, W_ea, W_aa, lam, y_u = random_instance(rng, 6)
    good = solve_pressures(y, W_ea, W_aa, lam, y_u)
    monkeypatch.setattr(boxqp, "_clarabel_solve", lambda *a: (None, None, "MaxIterations", 50))
    bad = solve_pressures(y, W_ea, W_aa, lam, y_u)
    assert bad.status == "fallback (MaxIterations)" and not bad.ok
    np.testing.assert_allclose(bad.pressures, good.pressures, atol=1e-6)
    assert bad.active == good.active


def test_box_collapses_onto_pressure_range():
    s = QPSettings()
    lo, hi, lk, hk = pressure_box(np.array([300.0, -60.0, 100.0, 230.0]), s)
    np.testing.assert_allclose(lo, [250.0, 0.0, 60.0, 190.0])
    np.testing.assert_allclose(hi, [250.0, 0.0, 140.0, 250.0])
    assert lk == ("max", "min", "rate", "rate") and hk == ("max", "min", "rate", "max")


def test_fast_enough_for_the_control_loop():
    W_ea, W_aa = one_module_like(6)
    lam = np.full(6, 80.0)
    y = REST + W_ea @ lam
    solve_pressures(y, W_ea, W_aa, lam, y + 1.0)
    t0 = time.perf_counter()
    for k in range(50):
        solve_pressures(y, W_ea, W_aa, lam, y + np.array([np.cos(k), np.sin(k), 0.1]))
    assert (time.perf_counter() - t0) / 50 < 5e-3  # ≈ 0.3 ms measured; generous for slow CI


def test_bad_inputs_are_rejected():
    W_ea, W_aa = one_module_like(3)
    with pytest.raises(ValueError):
        solve_pressures(REST, W_ea, W_aa, np.zeros(2), REST)
    with pytest.raises(ValueError):
        solve_pressures(REST, W_ea, W_aa, np.zeros(3), np.array([np.nan, 0, 0]))


@pytest.mark.parametrize(
    "data,key",
    [
        ({"p_max_kpa": 450.0}, "p_max_kpa"),
        ({"p_min_kpa": -1.0}, "p_min_kpa"),
        ({"p_min_kpa": 100.0, "p_max_kpa": 50.0}, "p_max_kpa"),
        ({"dp_max_kpa": 0.0}, "dp_max_kpa"),
        ({"epsilon": -1e-3}, "epsilon"),
        ({"epsilon_norm": "l1"}, "epsilon_norm"),
        ({"damping": -1e-3}, "damping"),
        ({"pmax": 200.0}, "pmax"),
    ],
)
def test_settings_validation(data, key):
    with pytest.raises(UserError, match=key):
        from_dict(QPSettings, data, where="qp.yaml", prefix="controller.qp")


def test_damping_keeps_the_fixed_point_and_matches_brute_force():
    """½ρ'‖λ' − λ‖² vanishes at λ' = λ: from the undamped solution the damped QP stays there; from
    elsewhere it solves the damped objective (checked against scipy) with a shorter step."""
    W_ea, W_aa = one_module_like(6)
    lam0 = np.full(6, 50.0)
    y = REST + np.array([0, 0, 55.0]) + W_ea @ lam0
    y_u = y + np.array([5.0, -3.0, 0.5])
    wide = QPSettings(dp_max_kpa=400.0)
    damped = QPSettings(dp_max_kpa=400.0, damping=1e-2)
    star = solve_pressures(y, W_ea, W_aa, lam0, y_u, wide).pressures
    y_star = y + W_ea @ (star - lam0)  # the (linear) model at the undamped solution
    again = solve_pressures(y_star, W_ea, W_aa, star, y_u, damped).pressures
    assert np.allclose(again, star, atol=1e-6)
    res = solve_pressures(y, W_ea, W_aa, lam0, y_u, damped)
    eps = scaled_epsilon(W_ea, W_aa, damped.epsilon, damped.epsilon_norm)
    rho = 1e-2 * np.linalg.norm(W_ea.T @ W_ea)
    f = objective(W_ea, W_aa, y, lam0, y_u, eps)
    g = lambda x: f(x) + 0.5 * rho * (x - lam0) @ (x - lam0)  # noqa: E731
    ref = minimize(
        g,
        lam0,
        jac=lambda x: f.grad(x) + rho * (x - lam0),
        bounds=[(0.0, 250.0)] * 6,
        method="L-BFGS-B",
        options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 10000},
    )
    assert g(res.pressures) <= g(ref.x) + 1e-9
    assert np.linalg.norm(res.pressures - lam0) < np.linalg.norm(star - lam0)
    assert not res.unreachable  # reachability is judged on the undamped problem


@pytest.mark.slow
def test_damping_stops_the_two_module_null_space_cycle():
    """Two modules, a held tip target: the undamped QP + model iteration falls into a period-2
    cycle of the null-space pressures (at the rate limit); with damping it settles."""
    from softbot_cli.experiment.runner import controller_model

    model, _ = controller_model(2, mesh="coarse", kind="plain")
    target = np.array([31.0, 23.5, 110.0])
    runs = {}
    for rho in (0.0, 1e-3):
        lam = np.array([14.4, 81.2, 221.6, 73.8, 96.7, 60.4])
        model.solve(lam, warm_start=False)
        seq, errs = [], []
        for _ in range(12):
            lin = model.linearization()
            lam = solve_pressures(lin.tip, lin.W_ea, lin.W_aa, lam, target, QPSettings(damping=rho)).pressures
            seq.append(lam)
            errs.append(float(np.linalg.norm(model.solve(lam).tip - target)))
        runs[rho] = (np.array(seq), np.array(errs))
    jumps = np.linalg.norm(np.diff(runs[0.0][0], axis=0), axis=1)
    assert np.all(jumps[-6:] > 20.0)  # still alternating by tens of kPa after 12 steps
    jumps_d = np.linalg.norm(np.diff(runs[1e-3][0], axis=0), axis=1)
    assert jumps_d[-1] < 0.5
    assert runs[1e-3][1][-1] < runs[0.0][1][-6:].min()
