"""The virtual rig's fast full-FEM step: Anderson-accelerated modified Newton with one factorisation
reused across control steps (numerics.newton), the refresh rule, and the equilibria it lands on
against plain Newton with a fresh factorisation at every iteration (FullModel.solve_reference)."""

from __future__ import annotations

import numpy as np
import pytest

from softbot_cli.campaigns.bench import plant_bench
from softbot_cli.mesh.resolve import resolve_mesh
from softbot_cli.models.full import FullModel
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.numerics.newton import (
    AndersonMixer,
    AnswerTest,
    StartPolicy,
    SubspaceStart,
    anderson_newton,
    energy_search,
)
from softbot_cli.plants.simulated import SimulatedPlant


def _linear_problem(n: int = 40, seed: int = 0):
    """A u = b with A SPD and a 'stale' tangent T = A at another state (a 30 % rank-3 change)."""
    rng = np.random.default_rng(seed)
    Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
    A = Q @ np.diag(np.linspace(1.0, 10.0, n)) @ Q.T
    V = rng.normal(size=(n, 3))
    T = A + 3.0 * V @ V.T / n
    return A, T, rng.normal(size=n)


def test_anderson_steps_converge_where_the_stale_tangent_alone_crawls():
    A, T, b = _linear_problem()
    Tinv = np.linalg.inv(T)
    runs = {}
    for m in (0, 5):  # memory 0: plain modified Newton with the stale tangent
        res = anderson_newton(
            np.zeros(len(b)),
            lambda u: b - A @ u,
            lambda u: np.linalg.inv(A),
            lambda Ti, r: Ti @ r,
            lambda u, d: u + d,
            1e-10,
            max_iterations=200,
            tangent0=Tinv,
            memory=m,
            stall=1.0,  # refresh only if the iteration diverges: the stale tangent is all there is
        )
        assert res.converged and np.linalg.norm(A @ res.state - b) <= 1e-10
        runs[m] = res
    assert runs[5].tangents == 0  # residuals and solves only
    assert runs[5].iterations < runs[0].iterations / 2, (runs[5].iterations, runs[0].iterations)


def test_anderson_mixer_is_exact_on_a_linear_map_within_its_memory():
    """On a linear fixed-point map with a k-dimensional error, k + 1 mixed steps reach the solution."""
    rng = np.random.default_rng(1)
    n, k = 30, 3
    U = np.linalg.qr(rng.normal(size=(n, k)))[0]
    M = U @ np.diag([0.9, -0.7, 1.5]) @ U.T  # f(u) = −M (u − u*) restricted to span U
    u_star = rng.normal(size=n)
    u = u_star + U @ rng.normal(size=k)
    mixer = AndersonMixer(memory=5)
    for _ in range(k + 1):
        s = mixer.propose(-M @ (u - u_star))
        mixer.accept(s)
        u = u + s
    assert np.linalg.norm(u - u_star) < 1e-10


def test_energy_search_cuts_an_overshoot_at_the_secant_root():
    """r(α) = r0 (1 − 2α) along the step: the full step overshoots the minimum by 2 (‖r‖ unchanged,
    dE/dα reversed); the second trial is the root α = ½ (regula falsi), without a new solve."""
    r0 = np.array([1.0, -2.0, 0.5])
    tried = []

    def evaluate(inc):
        alpha = float(inc[0] / r0[0])
        tried.append(alpha)
        return alpha, r0 * (1.0 - 2.0 * alpha)

    state, r, n, alpha = energy_search(evaluate, r0.copy(), r0, float(np.linalg.norm(r0)))
    assert tried == [1.0, 0.5] and alpha == 0.5 and n < 1e-12


def test_energy_search_accepts_a_step_that_raises_the_residual_but_lowers_the_energy():
    """σ(1) = −0.4 σ(0): past the minimum by less than 2x, E decreased; ‖r‖ grew (stiff modes)."""
    r0 = np.array([1.0, 0.0])
    d = np.array([1.0, 0.0])
    r1 = np.array([-0.4, 3.0])
    state, r, n, alpha = energy_search(lambda inc: ("x1", r1), d, r0, 1.0)
    assert state == "x1" and alpha == 1.0 and n > 1.0


def test_start_policy_takes_the_cheaper_start_and_explores_the_other():
    pol = StartPolicy(explore=4)
    assert pol.fresh() is False  # the reused tangent first
    pol.record(False, 1.0)
    assert pol.fresh() is True  # then a fresh one, once
    pol.record(True, 0.4)
    picks = [pol.fresh() for _ in range(6)]  # solves 3 … 8: fresh, except every 4th (4, 8)
    assert picks == [True, False, True, True, True, False]


@pytest.fixture(scope="module")
def coarse():
    return resolve_mesh(1, "coarse")


def _path(n: int, seed: int = 4) -> list[np.ndarray]:
    """Noisy closed-loop-like pressures: a circle in pressure space plus jitter."""
    rng = np.random.default_rng(seed)
    t = 0.1 * np.arange(n)
    return [np.clip(np.array([90 + 60 * np.sin(s), 90 + 60 * np.cos(s), 40]) + rng.normal(0, 3, 3), 0, None) for s in t]


@pytest.mark.parametrize("modules", [1, 2])
def test_reused_factorisations_land_on_the_plain_newton_equilibria(modules, mesh2):
    """Neo-Hookean, fibers, gravity (the virtual rig's material): along a noisy pressure path the
    fast path factorises clearly less often than plain Newton with a fresh factorisation at
    every iteration, and its tips equal plain Newton's to 1e-3 mm."""
    mesh = resolve_mesh(1, "coarse") if modules == 1 else mesh2
    model = FullModel(mesh, MechanicsConfig(material="neohookean"))
    model.solve(np.zeros(3 * modules))
    model.solve_reference(np.zeros(3 * modules), warm_start=False)
    f0 = model.factorizations
    path = _path(25 if modules == 1 else 12)
    worst, ref_factorizations = 0.0, 0
    for p in path:
        p = np.tile(p, modules) * (0.6 if modules == 2 else 1.0)
        fast = model.solve(p)
        ref = model.solve_reference(p)
        assert fast.converged and ref.converged
        ref_factorizations += ref.iterations  # one per iteration
        worst = max(worst, float(np.linalg.norm(fast.tip - ref.tip)))
    assert worst < 1e-3, worst  # mm
    assert model.factorizations - f0 < 0.75 * ref_factorizations, (model.factorizations - f0, ref_factorizations)


@pytest.mark.slow
def test_virtual_rig_tips_equal_plain_newton_along_a_closed_loop_c40_lap(monkeypatch):
    """`softbot bench --plant` on coarse: a closed-loop C40 lap (a quarter of the protocol's
    steps: larger steps between solves) on the virtual rig; every step's noiseless tip against
    plain Newton on the same applied pressures."""
    from dataclasses import replace

    from softbot_cli.experiment import protocol

    full = protocol.load_experiment

    def short(name, experiment=None):
        exp = full(name, experiment)
        c40 = replace(next(t for t in exp.protocol.trajectories if t.name == "C40"), steps_per_lap=25)
        return replace(exp, protocol=replace(exp.protocol, lead_in_steps=5, trajectories=(c40,)))

    monkeypatch.setattr(protocol, "load_experiment", short)
    r = plant_bench(1, 1, "coarse", reference=True)
    assert r["scenario"]["steps"] == 30
    assert r["reference"]["tip_difference_mm"]["max"] < 1e-3
    ms = r["plant_step_ms"]
    assert 0 < ms["median"] <= ms["p90"] <= ms["max"]


# The applied pressures (kPa) of the first 36 steps of a closed-loop C40 run on the virtual rig
# (coarse mesh, seed 0): the lead-in ramp and the first lap steps, to 0.1 kPa.
CLOSED_LOOP_C40 = np.array(
    [[0.8, 0.0, 1.8], [0.4, 1.6, 5.1], [0.2, 7.1, 10.8], [0.1, 15.8, 20.2], [1.1, 28.2, 32.8], [3.0, 41.7, 46.6],
     [6.2, 56.9, 60.8], [9.3, 70.7, 74.9], [14.2, 86.6, 90.1], [17.5, 101.1, 104.2], [21.9, 115.7, 118.2],
     [25.1, 127.8, 129.4], [28.6, 140.5, 141.5], [30.8, 149.9, 150.9], [35.8, 162.7, 162.2], [38.7, 174.2, 172.1],
     [43.9, 185.6, 182.4], [49.6, 199.0, 195.6], [55.3, 211.7, 207.4], [61.3, 222.4, 218.3], [64.7, 232.1, 227.7],
     [59.3, 223.2, 222.6], [55.2, 212.4, 219.7], [55.3, 204.3, 222.8], [54.9, 192.7, 224.5], [59.5, 187.1, 233.1],
     [64.0, 181.0, 239.0], [68.0, 173.6, 244.3], [70.0, 165.4, 247.1], [72.2, 155.5, 248.5], [74.9, 147.7, 249.2],
     [76.8, 138.5, 249.6], [80.6, 130.3, 249.8], [83.2, 122.4, 249.9], [87.2, 114.4, 249.9], [91.3, 107.8, 249.9]]
)  # fmt: skip


def test_subspace_start_is_exact_when_the_new_solution_lies_in_the_span_of_the_last_ones():
    """A linear problem A u = b whose loads move in a 2-dimensional affine family: after three
    solutions the Galerkin correction from the last solution lands on the new one (the finite
    differences of a linear residual are exact up to rounding)."""
    rng = np.random.default_rng(2)
    n = 50
    Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
    A = Q @ np.diag(np.linspace(1.0, 50.0, n)) @ Q.T
    b0, B = rng.normal(size=n), rng.normal(size=(n, 2))
    start = SubspaceStart(depth=4, steps=1)
    for c in ([0.0, 0.0], [1.0, 0.0], [0.0, 1.0]):
        start.remember(np.linalg.solve(A, b0 + B @ np.array(c)))
    b = b0 + B @ np.array([0.7, -1.3])
    u0 = start.solutions[0]
    u, r = start.correct(u0, b - A @ u0, lambda u, d: (u + d, b - A @ (u + d)))
    exact = np.linalg.solve(A, b)
    assert np.linalg.norm(u0 - exact) > 1.0
    assert np.linalg.norm(u - exact) < 1e-6 * np.linalg.norm(exact)
    assert np.allclose(r, b - A @ u)
    assert SubspaceStart().correct(u0, r, lambda u, d: (u + d, b - A @ (u + d)))[0] is u0  # no basis yet


def test_answer_test_needs_two_consecutive_estimates_within_the_bound():
    """Increments halving each step: the geometric estimate of the error left equals the increment;
    the test passes at the second step whose estimate is within the bound, not at the first."""
    test = AnswerTest(lambda s: np.array([abs(s[0])]), np.array([0.1]))
    passed = [test(np.array([0.5**k])) for k in range(6)]  # estimates -, .5, .25, .125, .0625, .03125
    assert passed == [False, False, False, False, False, True]  # within the bound from k = 4: passes at k = 5
    test.restart()
    assert not test(np.array([0.01]))  # no contraction known after a restart
    assert not test(np.array([0.02]))  # growing: no evidence


def test_virtual_rig_plant_stays_within_the_answer_tolerance_of_plain_newton():
    """The virtual rig's plant (coarse; Galerkin start, single-precision factors, the settle guard)
    on the applied pressures of 36 closed-loop C40 steps: at every step the tracked points within
    0.002 mm and every node within 0.01 mm of plain Newton at rtol 1e-6 (FullModel.solve_reference,
    a fresh factorisation at every iteration), and the Galerkin start on the last solutions takes
    fewer than 60 % of the Newton iterations the extrapolated start alone needs."""
    plant = SimulatedPlant("virtual", 1, mesh="coarse")
    model = plant.model
    assert isinstance(model.subspace, SubspaceStart) and model.sparse.single and model.settle is not None
    iterations = {}
    for with_subspace in (True, False):
        model.subspace = SubspaceStart() if with_subspace else None
        model.reset()
        iterations[with_subspace] = 0
        for k, p in enumerate(CLOSED_LOOP_C40):
            fast = model.solve(p, warm_start=k > 0)
            iterations[with_subspace] += fast.iterations
            if not with_subspace:
                continue
            ref = model.solve_reference(p, warm_start=k > 0)
            assert fast.converged and ref.converged
            assert np.linalg.norm(fast.tip - ref.tip) <= 0.002, k
            for key in ref.trackers:
                assert np.linalg.norm(fast.trackers[key] - ref.trackers[key]) <= 0.002, (k, key)
            assert np.sqrt(np.max(np.sum((fast.x - ref.x) ** 2, axis=1))) <= 0.01, k
    assert iterations[True] < 0.6 * iterations[False], iterations


def test_single_precision_factor_leaves_the_linearisation_exact(coarse):
    """A model with single-precision factorisations (the plant's) linearises with a double
    factorisation of its tangent: W_ea and W_aa equal the double-precision model's to 1e-9
    relative at the same equilibrium, and W_ea matches a finite difference of the equilibria."""
    cfg = MechanicsConfig(material="neohookean")
    p = np.array([60.0, 20.0, 0.0])
    double, single = FullModel(coarse, cfg), FullModel(coarse, cfg)
    single.configure_plant(single_precision=True)
    assert single.sparse.single and not double.sparse.single
    x = double.solve_reference(p, warm_start=False).x
    for m in (double, single):
        m.system.set_pressures(p)
        m.x = x.copy()
    a, b = double.linearization(), single.linearization()
    scale = np.abs(a.W_ea).max()
    assert np.abs(a.W_ea - b.W_ea).max() <= 1e-9 * scale
    assert np.abs(a.W_aa - b.W_aa).max() <= 1e-9 * np.abs(a.W_aa).max()
    h = 0.5  # kPa, central difference of the tip in pair 0's pressure
    tips = [double.solve_reference(p + s * h * np.eye(3)[0], warm_start=False).tip for s in (1, -1)]
    fd = (tips[0] - tips[1]) / (2 * h)
    assert np.linalg.norm(fd - b.W_ea[:, 0]) <= 1e-3 * np.linalg.norm(fd)


def test_reference_retries_in_load_steps_where_plain_newton_does_not_converge(coarse):
    """Plain Newton limited to 4 iterations cannot take the robot from rest to 150 kPa in one
    solve; solve_reference then reaches the same equilibrium in load steps, each converged at rtol."""
    from softbot_cli.errors import ConvergenceError

    p = np.array([150.0, 0.0, 0.0])
    model = FullModel(coarse, MechanicsConfig(material="neohookean", max_iterations=4))
    with pytest.raises(ConvergenceError):
        model.solve_reference(p, warm_start=False, load_steps=False)
    res = model.solve_reference(p, warm_start=False)
    assert res.converged
    r = model.residual(res.x)
    assert np.linalg.norm(r) <= model.tolerance()
    exact = FullModel(coarse, MechanicsConfig(material="neohookean")).solve_reference(p, warm_start=False)
    assert np.linalg.norm(res.tip - exact.tip) < 2e-3
