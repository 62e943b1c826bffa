"""Box-constrained QP (numerics/boxqp.py): optimality against scipy, binding bounds, the fallback."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from softbot_cli.numerics import boxqp
from softbot_cli.numerics.boxqp import active_set_box_qp, binding_bounds, solve_box_qp


def random_box_qp(rng: np.random.Generator, n: int):
    B = rng.normal(size=(n, n))
    P = B @ B.T + 1e-3 * np.eye(n)
    q = rng.normal(size=n) * 5
    lo, hi = -np.abs(rng.normal(size=n)), np.abs(rng.normal(size=n))
    return P, q, lo, hi


def scipy_minimum(P, q, lo, hi) -> float:
    n = len(q)
    ref = minimize(
        lambda z: 0.5 * z @ P @ z + q @ z,
        np.zeros(n),
        jac=lambda z: P @ z + q,
        method="L-BFGS-B",
        bounds=list(zip(lo, hi)),
        options={"ftol": 1e-15, "gtol": 1e-12},
    )
    return float(ref.fun)


@pytest.mark.parametrize("n", [3, 6])
def test_active_set_solver_alone_matches_scipy(n):
    rng = np.random.default_rng(20 + n)
    for _ in range(20):
        P, q, lo, hi = random_box_qp(rng, n)
        x, _, ok = active_set_box_qp(P, q, lo, hi)
        assert ok and 0.5 * x @ P @ x + q @ x <= scipy_minimum(P, q, lo, hi) + 1e-9


@pytest.mark.parametrize("n", [3, 6])
def test_clarabel_with_polish_matches_scipy(n):
    rng = np.random.default_rng(40 + n)
    for _ in range(10):
        P, q, lo, hi = random_box_qp(rng, n)
        x, status, _ = solve_box_qp(P, q, lo, hi, 1.0, x0=np.zeros(n))
        assert status in ("Solved", "AlmostSolved")
        assert np.all(x >= lo) and np.all(x <= hi)
        assert 0.5 * x @ P @ x + q @ x <= scipy_minimum(P, q, lo, hi) + 1e-9


def test_fallback_when_clarabel_fails(monkeypatch):
    P, q, lo, hi = random_box_qp(np.random.default_rng(7), 6)
    good, _, _ = solve_box_qp(P, q, lo, hi, 1.0, x0=np.zeros(6))
    monkeypatch.setattr(boxqp, "_clarabel_solve", lambda *a: (None, None, "MaxIterations", 50))
    x, status, iterations = solve_box_qp(P, q, lo, hi, 1.0, x0=np.zeros(6))
    assert status == "fallback (MaxIterations)" and iterations > 50
    np.testing.assert_allclose(x, good, atol=1e-9)


def test_binding_bounds_need_an_outward_gradient():
    P = np.eye(3)
    q = np.array([1.0, -1.0, 0.0])  # unconstrained minimum (−1, 1, 0)
    lo, hi = np.array([0.0, -2.0, 0.0]), np.array([2.0, 0.5, 2.0])
    x, status, _ = solve_box_qp(P, q, lo, hi, 1.0, x0=np.zeros(3))
    np.testing.assert_allclose(x, [0.0, 0.5, 0.0], atol=1e-12)
    at_lo, at_hi = binding_bounds(P, q, x, lo, hi)
    # x_2 sits on its lower bound with zero gradient: active, but not binding
    assert at_lo.tolist() == [True, False, False] and at_hi.tolist() == [False, True, False]
