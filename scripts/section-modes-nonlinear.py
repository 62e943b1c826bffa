"""Probe (not used by softbot): the beam-reduced model with deformable sections, at large loads.

Each beam frame k carries, beside its pose (t_k, R_k), M section amplitudes c_k; a node tied to
the point between frames k and k+1 at parameter s (docs/design.md §7) sits at

    x_n = t_b + R_b (r_n + Φ_n c_b),   c_b = (1 − s) c_k + s c_{k+1},

Φ_n (3 × M) the section modes in the section's own frame (`--basis`, comma-separated; the mode
sets of softbot_cli/models/reduced/section_modes.py: affine, anticlastic, chambers, chambers@P, podK).
softbot's deformable-section model (`--reduced-kinematics sections`) is this with `--frames
layers`; the probe also runs the section modes on the model's 5-mm frames, interpolated.

`--frames layers` puts a frame at every mesh layer (the finest axial resolution the mesh has),
`--frames beam` keeps the model's frames (every 5 mm). The forces are the full FEM's (fibers
included) at x = A(q); Newton in q with the exact tangent JᵀKJ − G (G: the mapping's geometric
term, analytic for the rigid part, the rotation × amplitude cross terms below; checked against
finite differences with `--check`).

The paper's three calibration tests at E (`--young`, default 100 kPa) are compared with the full
FEM at 100 kPa (the targets of the shipped calibration on `medium`, or a fresh solve).

    .venv/bin/python scripts/section-modes-nonlinear.py [--modules 1] [--mesh medium]
        [--young 100,98] [--frames layers|beam] [--basis affine,anticlastic,...] [--rigid] [--check]
        [--path RUN.mcap --every 4]

`--path` compares the tips along a run's commanded pressures instead (e.g. the log of
`softbot run exp2 --open-loop --trajectory C40 --laps 1 --plant reduced`), and the small-load W_ea.
"""

from __future__ import annotations

import argparse

import numpy as np
import scipy.sparse as sp
import yaml

from softbot_cli.logs.mcap import read_log
from softbot_cli.mesh.resolve import resolve_mesh
from softbot_cli.models.full import FullModel
from softbot_cli.models.loadcases import calibration_cases
from softbot_cli.models.reduced.beam import BeamMapping, BeamState, _point_frames, _segments, _velocity_map
from softbot_cli.models.reduced.model import ReducedModel
from softbot_cli.models.reduced.rotations import exp_so3
from softbot_cli.models.reduced.section_modes import build_modes
from softbot_cli.models.system import MechanicsConfig
from softbot_cli.resources import data_dir


def frame_heights(mesh, frames: str) -> np.ndarray:
    if frames == "beam":
        return mesh.geometry.frame_z()
    z = np.unique(np.round(mesh.nodes[:, 2], 6))
    return z[z >= 0]


class SectionBeam:
    """x = A(t, R, c) over the full FEM's forces; q = [frames' (δt, δθ) | amplitudes]."""

    def __init__(self, mesh, cfg: MechanicsConfig, Phi: np.ndarray, frame_z: np.ndarray):
        self.full = FullModel(mesh, cfg)
        self.beam = BeamMapping(mesh.nodes, frame_z)
        self.Phi = Phi
        self.M, self.F = self.Phi.shape[2], self.beam.n_frames
        self.k, self.s = self.beam.frame_of_node, self.beam.s_of_node
        self.nb = self.beam.n_dofs
        self.nq = self.nb + (self.F - 1) * self.M
        self.free = self.full.assembler.free

    def rest(self) -> tuple[BeamState, np.ndarray]:
        return self.beam.rest_state(), np.zeros((self.F, self.M))

    def retract(self, state: BeamState, c: np.ndarray, dq: np.ndarray) -> tuple[BeamState, np.ndarray]:
        c = c.copy()
        c[1:] += dq[self.nb :].reshape(self.F - 1, self.M)
        return self.beam.retract(state, dq[: self.nb]), c

    def _frames(self, state: BeamState, c: np.ndarray):
        cb = (1 - self.s)[:, None] * c[self.k] + self.s[:, None] * c[self.k + 1]
        off = self.beam.offsets + np.einsum("nim,nm->ni", self.Phi, cb)
        self.beam._offsets_t = np.ascontiguousarray(off.T)  # the rigid map about the deformed offsets
        seg = _segments(state)
        pf = _point_frames(seg, self.k, self.s, self.beam._offsets_t)
        Rb = state.R[self.k] @ exp_so3(pf.psi.T)
        return seg, pf, np.einsum("nij,njm->nim", Rb, self.Phi)  # R_b Φ_n (N, 3, M)

    def positions(self, state: BeamState, c: np.ndarray) -> np.ndarray:
        self._frames(state, c)
        return self.beam.positions(state)

    def _amplitude_slots(self):
        """(rows' node mask, amplitude column, weight) of the two frames of each node."""
        for kk, w in ((self.k, 1 - self.s), (self.k + 1, self.s)):
            ok = kk >= 1
            yield ok, self.nb + (kk[ok] - 1)[:, None] * self.M + np.arange(self.M)[None, :], w[ok]

    def jacobian(self, state: BeamState, c: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
        _, _, RPhi = self._frames(state, c)
        x, n = self.beam.positions(state), self.full.mesh.n_nodes
        J = sp.hstack([self.beam.jacobian(state), sp.csr_matrix((3 * n, self.nq - self.nb))]).tocsr()
        for ok, cols, w in self._amplitude_slots():
            nodes = np.flatnonzero(ok)
            rows = 3 * nodes[:, None, None] + np.arange(3)[None, :, None]
            vals = w[:, None, None] * RPhi[ok]
            shape = vals.shape
            J = J + sp.csr_matrix(
                (
                    vals.ravel(),
                    (np.broadcast_to(rows, shape).ravel(), np.broadcast_to(cols[:, None, :], shape).ravel()),
                ),
                shape=J.shape,
            )
        return x, J.tocsr()

    def geometric(self, state: BeamState, c: np.ndarray, f: np.ndarray) -> np.ndarray:
        """G = ∂(J(q)ᵀ f)/∂q at fixed nodal forces f (N, 3). Beside the rigid term (about the
        deformed offsets), ∂(R_bΦ_n)/∂θ = [ω_b]^ R_bΦ_n with ω_b = (I − B) a + B b gives the
        amplitude × rotation blocks w (v_nm × f_n)ᵀ [(I − B) | B] and their transposes."""
        seg, pf, RPhi = self._frames(state, c)
        G = np.zeros((self.nq, self.nq))
        G[: self.nb, : self.nb] = self.beam.geometric_stiffness(state, f)
        if self.M == 0:
            return G
        B = _velocity_map(seg, self.k, self.s, pf).transpose(2, 0, 1)
        vxf = np.cross(RPhi.transpose(0, 2, 1), f[:, None, :])  # (N, M, 3)
        for ok, cols, w in self._amplitude_slots():
            for fk, W in ((self.k, np.eye(3) - B), (self.k + 1, B)):
                sel = fk[ok] >= 1
                blk = w[sel, None, None] * np.einsum("nmi,nij->nmj", vxf[ok][sel], W[ok][sel])
                rot = 6 * (fk[ok][sel] - 1)[:, None] + 3 + np.arange(3)[None, :]
                np.add.at(G, (cols[sel][:, :, None], rot[:, None, :]), blk)
                np.add.at(G, (rot[:, None, :], cols[sel][:, :, None]), blk)
        return G

    def solve(self, state: BeamState, c: np.ndarray, p: np.ndarray, rtol: float = 1e-7, max_iter: int = 60):
        """Equilibrium at pressures p from (state, c): Newton with backtracking on ‖Jᵀr‖."""
        self.full.system.set_pressures(np.asarray(p, dtype=float))
        g0 = None
        x, J = self.jacobian(state, c)
        for it in range(max_iter):
            r, K = self.full.evaluate(x)
            Jf = J[self.free]
            g = Jf.T @ r
            g0 = np.linalg.norm(g) if g0 is None else g0
            if np.linalg.norm(g) <= rtol * g0:
                return state, c, x, it
            rf = np.zeros(3 * len(x))
            rf[self.free] = r
            dq = np.linalg.solve((Jf.T @ (K @ Jf)).toarray() - self.geometric(state, c, rf.reshape(-1, 3)), g)
            step = 1.0
            while True:
                st2, c2 = self.retract(state, c, step * dq)
                x, J = self.jacobian(st2, c2)  # kept: the next iteration's mapping
                if np.linalg.norm(J[self.free].T @ self.full.residual(x)) < np.linalg.norm(g) or step < 0.1:
                    break
                step *= 0.5
            state, c = st2, c2
        raise RuntimeError(f"no equilibrium at {p} kPa in {max_iter} iterations")


def check(model: SectionBeam) -> None:
    rng = np.random.default_rng(0)
    st, c = model.retract(*model.rest(), rng.normal(size=model.nq) * 0.05)
    f = rng.normal(size=(model.full.mesh.n_nodes, 3))
    _, J = model.jacobian(st, c)
    G = model.geometric(st, c, f)
    e = 1e-6
    Jfd, Gfd = np.zeros(J.shape), np.zeros(G.shape)
    for j in range(model.nq):
        d = np.zeros(model.nq)
        d[j] = e
        plus, minus = model.retract(st, c, d), model.retract(st, c, -d)
        Jfd[:, j] = (model.positions(*plus).ravel() - model.positions(*minus).ravel()) / (2 * e)
        Gfd[:, j] = (model.jacobian(*plus)[1].T @ f.ravel() - model.jacobian(*minus)[1].T @ f.ravel()) / (2 * e)
    print(
        f"finite differences: J {np.abs(J.toarray() - Jfd).max() / np.abs(Jfd).max():.1e}, G {np.abs(G - Gfd).max() / np.abs(Gfd).max():.1e} (relative)"
    )


BASIS = "affine,anticlastic,chambers,pod3,chambers@100,chambers@200"


def compare_path(mesh, models: dict[float, SectionBeam], log: str, every: int, poisson: float) -> None:
    """Tip distance to the full FEM (E = 100 kPa) along a run's commanded pressures (every `every`-th
    step), for the rigid model at the shipped `medium` calibration's E and each enriched model, all
    three warm-started along the path; first the small-load W_ea (tip per kPa at rest, 5 kPa steps)."""

    def lin(young: float) -> MechanicsConfig:
        return MechanicsConfig(material="linear", young_kpa=young, poisson=poisson)

    shipped = yaml.safe_load((data_dir("calibration") / f"reduced-{mesh.geometry.n_modules}module.yaml").read_text())
    full, rigid = FullModel(mesh, lin(100.0)), ReducedModel(mesh, lin(shipped["young_kpa"]))

    def enriched_tip(m: SectionBeam, start, p):
        st, c, x, _ = m.solve(*start, p)
        return (st, c), m.full.observers["tip"](x)

    tips = {"full": lambda p: full.solve(p, warm_start=False).tip, "rigid": lambda p: rigid.solve(p).tip}
    tips |= {f"E {young:g}": lambda p, m=m: enriched_tip(m, m.rest(), p)[1] for young, m in models.items()}
    cols = {}
    for name, tip in tips.items():
        at_rest = tip(np.zeros(mesh.n_pairs))
        cols[name] = np.array([tip(5.0 * e) - at_rest for e in np.eye(mesh.n_pairs)]).T / 5.0
    for name, W in cols.items():
        print(
            f"W_ea {name}: relative difference to the full FEM's {np.linalg.norm(W - cols['full']) / np.linalg.norm(cols['full']):.4f}"
        )
    pressures = np.array([m["kpa"] for m in read_log(log).messages["/pressure/command"]])[::every]
    full.reset()
    starts = {young: m.rest() for young, m in models.items()}
    dist: dict[str, list[float]] = {"rigid": [], **{f"E {young:g}": [] for young in models}}
    for p in pressures:
        tf = full.solve(p).tip
        dist["rigid"].append(float(np.linalg.norm(rigid.solve(p).tip - tf)))
        for young, m in models.items():
            starts[young], tip = enriched_tip(m, starts[young], p)
            dist[f"E {young:g}"].append(float(np.linalg.norm(tip - tf)))
    for name, d in dist.items():
        v = np.asarray(d)
        print(
            f"path {name}: tip − full FEM's median {np.median(v):.3f} mm, p90 {np.percentile(v, 90):.3f}, max {v.max():.3f} ({len(v)} points)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--modules", type=int, default=1)
    ap.add_argument("--mesh", default="medium")
    ap.add_argument("--young", default="100")
    ap.add_argument("--poisson", type=float, default=0.45)
    ap.add_argument("--frames", choices=("layers", "beam"), default="layers")
    ap.add_argument("--basis", default=BASIS, help=f"section modes, comma-separated (default {BASIS})")
    ap.add_argument("--rigid", action="store_true", help="no section modes, the model's frames (the model as it is)")
    ap.add_argument("--check", action="store_true", help="finite-difference check of J and G (coarse)")
    ap.add_argument("--path", help="a run log: compare the tips along its commanded pressures instead")
    ap.add_argument("--every", type=int, default=4, help="with --path: every n-th step")
    args = ap.parse_args()
    mesh = resolve_mesh(args.modules, args.mesh)
    basis, frames = ([], "beam") if args.rigid else (args.basis.split(","), args.frames)
    Phi = build_modes(mesh, MechanicsConfig(poisson=args.poisson), tuple(basis))  # once for every E
    frame_z = frame_heights(mesh, frames)

    def model(young: float) -> SectionBeam:
        return SectionBeam(
            mesh, MechanicsConfig(material="linear", young_kpa=young, poisson=args.poisson), Phi, frame_z
        )

    youngs = [float(e) for e in args.young.split(",")]
    if args.check:
        check(model(30.0))
        return
    if args.path:
        compare_path(mesh, {young: model(young) for young in youngs}, args.path, args.every, args.poisson)
        return
    cases = calibration_cases(args.modules)
    if args.mesh == "medium":
        shipped = yaml.safe_load((data_dir("calibration") / f"reduced-{args.modules}module.yaml").read_text())
        targets = {name: np.asarray(v) for name, v in shipped["targets_mm"].items()}
    else:
        full = FullModel(mesh, MechanicsConfig(material="linear", poisson=args.poisson))
        targets = {}
        for name, p in cases.items():
            full.reset()
            targets[name] = full.solve(p, warm_start=False).tip
    for young in youngs:
        m = model(young)
        cells = []
        for name, p in cases.items():
            _, _, x, it = m.solve(*m.rest(), p)
            tip = m.full.observers["tip"](x)
            cells.append(f"{name} {np.linalg.norm(tip - targets[name]):.3f} mm ({it} its)")
        print(f"E {young:g} kPa, {m.nq} coordinates: tip − full FEM's: " + ", ".join(cells), flush=True)


if __name__ == "__main__":
    main()
