"""The full FEM model: every mesh node free (but the clamp), fiber springs, solved in x.

Fast path: one compiled pass assembles the nodal forces and the CSR tangent (fem.assembly.
CompiledAssembly; the residual alone of linear Neo-Hookean tets has a kernel of its own);
`evaluate_reference` keeps the numpy kernels for the tests. A warm solve starts at an
extrapolation of the last solutions (newton.TrajectoryPredictor) and runs
newton.anderson_newton: Anderson-accelerated steps with one factorised tangent, a residual-only
line search on the energy, a new factorisation only when the iteration stalls or a step fails.
Whether a solve starts with the tangent at hand (no factorisation) or factorises at its start
state is decided by the work the last solves took, counted in residual evaluations
(newton.StartPolicy; a factorisation counts FACTORISATION_COST), not by timers, so a run is
reproducible to the bit whatever the load of the machine. The sparse solver keeps its symbolic
analysis for the fixed pattern (linsolve.SparseSolver). `solve_reference` is plain Newton with a
fresh factorisation at every iteration: the yardstick.
The virtual rig's plant (`configure_plant`) adds a Galerkin correction of each warm start on the
span of the last solutions (newton.SubspaceStart), single-precision factorisations, and a guard
on the last step's size besides the tolerance (docs/performance.md §9.2).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from softbot_cli.errors import ConvergenceError
from softbot_cli.fem.assembly import Assembler, CompiledAssembly
from softbot_cli.mesh.tetmesh import TetMesh
from softbot_cli.models.base import StaticResult
from softbot_cli.models.effectors import observers
from softbot_cli.models.system import ForceSystem, MechanicsConfig
from softbot_cli.numerics import linsolve
from softbot_cli.numerics.newton import (
    AndersonMixer,
    AnswerTest,
    NewtonResult,
    StartPolicy,
    SubspaceStart,
    TrajectoryPredictor,
    anderson_newton,
    newton,
    solve_in_load_steps,
    solve_with_load_steps,
)
from softbot_cli.units import KPA

# A factorisation (tangent assembly + sparse LU) costs about ten residual evaluations with their
# solves (medium mesh: ≈ 0.2 s against ≈ 10 ms + 9 ms on one idle core).
FACTORISATION_COST = 10.0

# The virtual rig's plant does not stop at ‖r‖ ≤ tol alone: its last step must also move no node by
# more than 1e-3 mm and no tracked point by more than 2e-4 mm (a tenth of the answer's bounds,
# 0.01 mm every node and 0.002 mm the tracked points). ‖r‖ is dominated by the stiff, nearly
# incompressible modes, so a state just below rtol can be 1e-3 mm off in the soft bending
# (measured against plain Newton's solution, which overshoots its tolerance: 1.4e-3 mm at the tip
# after a solve that the Galerkin start left one iteration from rtol 1e-6 on one module; 1.2e-3 mm
# on two modules even at rtol 1e-7); with the guard every step stayed within 7e-5 mm.
PLANT_SETTLE_MM = (1e-3, 2e-4)


@dataclass
class _Factor:
    """Exact tangent K at a state (for the pressures it was assembled with) and its factorisation."""

    x: NDArray[np.float64]
    pressures_kpa: NDArray[np.float64]
    K: object
    solve: Callable[[NDArray[np.float64]], NDArray[np.float64]]


def _largest(v: NDArray[np.float64]) -> float:
    """The largest Euclidean norm of the 3-vectors in v (flat, x y z per point)."""
    p = v.reshape(-1, 3)
    return float(np.sqrt(np.max(np.einsum("ij,ij->i", p, p))))


class FullModel:
    """Static equilibrium Σ g(x) = 0 on the free dofs, warm-started from the last solution."""

    def __init__(self, mesh: TetMesh, config: MechanicsConfig = MechanicsConfig(), solver: str = "auto"):
        self.mesh = mesh
        self.config = config
        self.system = ForceSystem(mesh, config, fibers=True)
        self.assembler = Assembler(mesh.n_nodes, mesh.fixed, self.system.conns)
        self.compiled = CompiledAssembly(self.assembler, self.system)
        self.observers = observers(mesh)
        self.solver = linsolve.resolve(solver)
        self.sparse = linsolve.SparseSolver(self.solver)
        self.x = mesh.nodes.copy()
        self.factorizations = 0
        self.residuals = 0  # residual evaluations (the unit of StartPolicy's work count)
        self._factor: _Factor | None = None
        self._load_basis: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self.last_newton: NewtonResult | None = None
        self.predictor = True  # start warm solves at an extrapolation of the last ones (solve.TrajectoryPredictor)
        self._predictor = TrajectoryPredictor()
        self.anderson = 5  # memory of the Anderson acceleration of reused-tangent steps (0: off)
        self._mixer = AndersonMixer(self.anderson, carry=True)
        self.stall = 0.8  # refactorise when the Newton decrement falls by less than this in a step
        self.tighten = 1.0  # the fast path's tolerance: tighten × tolerance() (solve_reference: 1)
        self._start = StartPolicy()  # reuse the last tangent or factorise at the start (measured)
        self._x_reference: NDArray[np.float64] | None = None  # last solution of solve_reference
        self._p_reference: NDArray[np.float64] | None = None  # and its pressures
        self._reference_solver: linsolve.SparseSolver | None = None
        self.timings: dict[str, float] = {"elements": 0.0, "factorization": 0.0, "linear_solve": 0.0}
        self.load_step_retries = 0  # solves that needed the load-step fallback
        self.answer: AnswerTest | None = None  # answer-based stop of the fast path (None: ‖r‖ ≤ tol only)
        # Galerkin correction of warm starts on the last solutions (None: off; the virtual rig's plant sets it)
        self.subspace: SubspaceStart | None = None
        self.subspace_inner = False  # a Galerkin chord step on its basis after every step too
        # with ‖r‖ ≤ tol, iterate until the last increment passes this too (None: ‖r‖ alone)
        self.settle: Callable[[NDArray[np.float64]], bool] | None = None

    # --- residual and tangent ------------------------------------------------------------------
    def evaluate(self, x: NDArray[np.float64]):
        """(r, K): force imbalance r = −g on the free dofs and the exact CSR tangent at x."""
        t0 = time.perf_counter()
        g, K = self.compiled.assemble(x, True)
        self.timings["elements"] += time.perf_counter() - t0
        return -(g - self.system.weights).ravel()[self.assembler.free], K

    def evaluate_reference(self, x: NDArray[np.float64]):
        """evaluate() by the reference numpy kernels and bincount assembly (for the tests)."""
        loc = self.system.local(x)
        g = self.assembler.vector([f for f, _ in loc]) - self.system.weights
        K = self.assembler.matrix([k for _, k in loc])
        return -g.ravel()[self.assembler.free], K

    def residual(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        self.residuals += 1
        t0 = time.perf_counter()
        g, _ = self.compiled.assemble(x, False)
        self.timings["elements"] += time.perf_counter() - t0
        return -(g - self.system.weights).ravel()[self.assembler.free]

    def tangent(self, x: NDArray[np.float64]) -> _Factor:
        f = self._factor
        p = self.system.pressures_kpa
        if f is not None and f.x is x and np.array_equal(f.pressures_kpa, p):
            return f
        t0 = time.perf_counter()
        _, K = self.compiled.assemble(x, True)
        t1 = time.perf_counter()
        solve = self.sparse.factorize(K)
        self.timings["elements"] += t1 - t0
        self.timings["factorization"] += time.perf_counter() - t1
        self.factorizations += 1
        self._factor = _Factor(x, p.copy(), K, solve)
        return self._factor

    def _step(self, f: _Factor, r):
        t0 = time.perf_counter()
        d = f.solve(r)
        self.timings["linear_solve"] += time.perf_counter() - t0
        return d

    def _retract(self, x, d):
        out = x.copy().ravel()
        out[self.assembler.free] += d
        return out.reshape(-1, 3)

    def tolerance(self) -> float:
        """rtol · ‖external load at rest‖₂ on the free dofs (linear in the pressures: the per-pair
        loads at rest are computed once)."""
        if self._load_basis is None:
            free = self.assembler.free
            Ha = self.system.pair_volume_gradients(self.mesh.nodes).reshape(self.mesh.n_pairs, -1)[:, free]
            self._load_basis = (Ha * KPA, self.system.weights.ravel()[free])
        per_pair, weights = self._load_basis
        load = self.system.pressures_kpa @ per_pair + weights
        # floor: the load of 1 kPa in every pair, so an unloaded solve has a reachable tolerance
        floor = float(np.linalg.norm(per_pair.sum(axis=0)))
        return self.config.rtol * max(float(np.linalg.norm(load)), floor)

    def solve(self, pressures_kpa: NDArray[np.float64], warm_start: bool = True) -> StaticResult:
        """Equilibrium at `pressures_kpa`, warm-started from the last one (or from rest); if Newton
        fails, the pressure change is retried in load steps (solve.solve_in_load_steps)."""
        return solve_with_load_steps(self, "x", lambda: self.mesh.nodes.copy(), pressures_kpa, warm_start)

    def _solve_once(self, pressures_kpa: NDArray[np.float64], warm_start: bool) -> StaticResult:
        t0 = time.perf_counter()
        self.system.set_pressures(np.asarray(pressures_kpa, float))
        x0 = self.x if warm_start else self.mesh.nodes.copy()
        tol = self.tolerance() * self.tighten
        work0 = self._work()
        start, f0, r0 = x0, self._factor, None
        guess = self._predictor.predict(self.system.pressures_kpa) if warm_start and self.predictor else None
        if guess is not None:
            try:  # an extrapolation that inverts an element is no start
                r0 = self.residual(guess)
                start = guess
            except ConvergenceError:
                pass
        corrected = None
        if warm_start and self.subspace is not None:
            start, r0 = self._subspace_start(start, r0, f0)
            corrected = start.ravel()[self.assembler.free]
        fresh = f0 is None or (warm_start and self._start.fresh())
        if fresh:
            f0 = self.tangent(start)
        if self.answer is not None:
            self.answer.restart()
        res = anderson_newton(
            start,
            self.residual,
            self.tangent,
            self._step,
            self._retract,
            tol,
            self.config.max_iterations,
            tangent0=f0,
            r0=r0,
            memory=self.anderson,
            stall=self.stall,
            mixer=self._mixer,
            answer=self.answer,
            coarse=self._coarse if self.subspace is not None and self.subspace_inner else None,
            settle=self.settle,
        )
        self._predictor.remember(self.system.pressures_kpa, res.state)
        if self.subspace is not None:
            self.subspace.remember(res.state.ravel()[self.assembler.free], corrected)
        self.last_newton = res
        self.x = res.state
        if warm_start:
            self._start.record(fresh, self._work() - work0)
        return StaticResult.of_newton(res.state, self.observers, res, tol, t0)

    def _subspace_start(self, start, r0, f: _Factor | None):
        """SubspaceStart.correct from `start` (its residual r0, if known), the factorisation at
        hand's step T⁻¹r among the basis."""
        assert self.subspace is not None
        if len(self.subspace.solutions) < 2:
            return start, r0
        r = self.residual(start) if r0 is None else r0
        extra = [self._step(f, r)] if f is not None else []
        return self.subspace.correct(start, r, self._moved, extra)

    def _coarse(self, x, r):
        assert self.subspace is not None
        return self.subspace.chord(x, r, self._moved)

    def _moved(self, x, inc):
        """(x moved by the free-dof increment inc, its residual)."""
        trial = self._retract(x, inc)
        return trial, self.residual(trial)

    def answer_test(self, node_mm: float, point_mm: float, safety: float = 1.0) -> AnswerTest:
        """An AnswerTest bounding the error left in every node (`node_mm`, Euclidean per node) and
        in every tracked point (`point_mm`) of a fast solve; set it as `self.answer` to use it."""
        free = self.assembler.free
        n = self.mesh.n_nodes
        H = sp.vstack([obs.matrix(n) for obs in self.observers.values()]).tocsr()[:, free]

        def measure(s: NDArray[np.float64]) -> NDArray[np.float64]:
            u = np.zeros(3 * n)
            u[free] = s
            return np.array([_largest(u), _largest(H @ s)])

        return AnswerTest(measure, np.array([node_mm, point_mm]), safety)

    def settle_test(self, node_mm: float, point_mm: float) -> Callable[[NDArray[np.float64]], bool]:
        """A `settle` guard: an increment moved no node by more than `node_mm` and no tracked
        point by more than `point_mm`."""
        measure = self.answer_test(node_mm, point_mm).measure
        bounds = np.array([node_mm, point_mm])
        return lambda s: bool(np.all(measure(s) <= bounds))

    def _work(self) -> float:
        """Work done so far in residual evaluations, a factorisation counting FACTORISATION_COST."""
        return self.residuals + FACTORISATION_COST * self.factorizations

    def solve_reference(
        self, pressures_kpa: NDArray[np.float64], warm_start: bool = True, load_steps: bool = True
    ) -> StaticResult:
        """The same equilibrium by plain Newton: a fresh tangent and factorisation at every iteration,
        no predictor, no reuse, the backtracking line search of `newton`; from the last solution (or
        rest). The yardstick of the fast path (tests, `softbot bench --plant`); leaves the fast
        path's state alone. With `load_steps`, a pressure change on which plain Newton does not
        converge (it can crawl: ‖r‖ is dominated by the stiff modes) is retried in load steps from
        the last reference solution (solve_in_load_steps), each again plain Newton at rtol."""
        p_new = np.asarray(pressures_kpa, float)
        x_old = self._x_reference if warm_start else None
        p_old = self._p_reference if x_old is not None and self._p_reference is not None else np.zeros_like(p_new)
        try:
            return self._reference_once(p_new, x_old)
        except ConvergenceError:
            if not load_steps:
                raise

            def restore() -> None:
                self._x_reference = x_old

            res, _ = solve_in_load_steps(lambda p: self._reference_once(p, self._x_reference), restore, p_old, p_new)
            return res

    def _reference_once(self, pressures_kpa: NDArray[np.float64], x_start) -> StaticResult:
        t0 = time.perf_counter()
        self.system.set_pressures(np.asarray(pressures_kpa, float))
        x0 = x_start if x_start is not None else self.mesh.nodes.copy()
        if self._reference_solver is None:  # its own solver: the fast path's factorisation stays valid
            self._reference_solver = linsolve.SparseSolver(self.solver)
        solver = self._reference_solver
        out = newton(
            x0,
            self.evaluate,
            lambda K, r: solver.factorize(K)(r),
            self._retract,
            self.tolerance(),
            self.config.max_iterations,
        )
        self._x_reference = out.state
        self._p_reference = self.system.pressures_kpa.copy()
        return StaticResult.of_newton(out.state, self.observers, out, self.tolerance(), t0)

    def reset(self) -> None:
        self.x = self.mesh.nodes.copy()
        self._predictor.reset()
        if self.subspace is not None:
            self.subspace.reset()

    def configure_plant(self, single_precision: bool = True) -> None:
        """The virtual rig's fast path: warm starts corrected on the last solutions' span
        (newton.SubspaceStart) and, with `single_precision`, tangents factorised in single
        precision (linsolve: the factor is only the iteration's preconditioner; convergence is
        still decided by the exact residual), and the settle guard PLANT_SETTLE_MM on the last step.
        `linearization` factorises its tangent in double precision when the factors are single
        (a single-precision solve refined against the exact tangent contracts only ≈ 0.07 per
        refinement on this model)."""
        self.subspace = SubspaceStart()
        self.settle = self.settle_test(*PLANT_SETTLE_MM)
        if single_precision != self.sparse.single:
            self.sparse = linsolve.SparseSolver(self.solver, single=single_precision)
            self._factor = None

    def linearization(self):
        """W_ea = H_e K⁻¹ H_aᵀ, W_aa = H_a K⁻¹ H_aᵀ at the current equilibrium (mm/kPa, mm³/kPa),
        with K the exact full tangent on the free dofs: the same quantities the reduced model gives."""
        from softbot_cli.models.base import Linearization

        f = self.tangent(self.x)
        free = self.assembler.free
        Ha = self.system.pair_volume_gradients(self.x).reshape(self.mesh.n_pairs, -1)[:, free]
        t0 = time.perf_counter()
        solve = f.solve
        if self.sparse.single:  # the sensitivities need exact solves: the same tangent in double
            if self._reference_solver is None:
                self._reference_solver = linsolve.SparseSolver(self.solver)
            solve = self._reference_solver.factorize(f.K)
        sol = solve(np.ascontiguousarray(Ha.T)).reshape(len(free), -1)  # K⁻¹ H_aᵀ
        self.timings["linear_solve"] += time.perf_counter() - t0

        def eff(key):
            H = self.observers[key].matrix(self.mesh.n_nodes)[:, free]
            return np.asarray(H @ sol) * KPA

        others = [key for key in self.observers if key != "tip"]
        points = {key: self.observers[key](self.x) for key in others}
        W = {key: eff(key) for key in others}
        W_aa = Ha @ sol * KPA
        return Linearization(
            self.observers["tip"](self.x),
            points.get("middle"),
            eff("tip"),
            W.get("middle"),
            0.5 * (W_aa + W_aa.T),
            points,
            W,
        )
