"""Beam mapping x = A(q) (paper eqs. 1–10): rest positions, Jacobian and geometric stiffness
against central finite differences through retract, virtual work, rigid motions, the clamp,
uneven frame spacing. Random material points in the robot's cylinder stand in for a mesh."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from softbot_cli.errors import UserError
from softbot_cli.models.reduced import BeamMapping, BeamState
from softbot_cli.models.reduced.rotations import exp_so3, log_so3
from softbot_cli.robot.geometry import RobotGeometry

H = 1e-6  # central-difference step (mm and rad)


def cylinder_points(n: int, z_top: float, seed: int) -> np.ndarray:
    """Random points in r ≤ 5.75 mm, z ∈ [−5, z_top], plus the axis points at the clamp and tip."""
    rng = np.random.default_rng(seed)
    r = 5.75 * np.sqrt(rng.random(n))
    a = 2 * np.pi * rng.random(n)
    X = np.column_stack([r * np.cos(a), r * np.sin(a), rng.uniform(-5.0, z_top, n)])
    return np.vstack([X, [[0.0, 0.0, 0.0], [1.0, -2.0, 0.0], [0.0, 0.0, z_top], [3.0, 0.0, 25.0]]])


@pytest.fixture(params=[1, 2], ids=["one-module", "two-modules"])
def mapping(request: pytest.FixtureRequest) -> BeamMapping:
    geom = RobotGeometry(n_modules=request.param)
    return BeamMapping(cylinder_points(250, geom.tip_z, seed=request.param), geom.frame_z())


def bent_state(m: BeamMapping, seed: int = 7) -> BeamState:
    """Strongly bent and twisted: ~2π of bending plus twist and random perturbations over the length
    (segment angles up to ~1 rad), frames displaced by several mm."""
    rng = np.random.default_rng(seed)
    F = m.n_frames
    k = np.arange(F)[:, None]
    bend = (2 * np.pi / (F - 1)) * np.array([0.8, 0.6, 0.0]) + np.array([0.0, 0.0, 0.25])
    phi = k * bend + 0.3 * rng.normal(size=(F, 3))
    phi[0] = 0.0
    t = np.column_stack([np.zeros(F), np.zeros(F), m.frame_z]) + 4.0 * rng.normal(size=(F, 3))
    t[0] = (0.0, 0.0, m.frame_z[0])
    R = np.stack([exp_so3(p) for p in phi])
    state = BeamState(t, R)
    seg = log_so3(np.swapaxes(R[:-1], -1, -2) @ R[1:])
    assert np.linalg.norm(seg, axis=1).max() > 0.8  # really bent
    return state


def fd_jacobian(m: BeamMapping, state: BeamState) -> np.ndarray:
    cols = []
    for j in range(m.n_dofs):
        e = np.zeros(m.n_dofs)
        e[j] = H
        cols.append((m.positions(m.retract(state, e)) - m.positions(m.retract(state, -e))).ravel() / (2 * H))
    return np.stack(cols, axis=1)


def test_rest_positions_are_the_rest_nodes(mapping: BeamMapping) -> None:
    np.testing.assert_allclose(mapping.positions(mapping.rest_state()), mapping.rest_nodes, rtol=0, atol=1e-13)


def test_node_assignment() -> None:
    fz = np.array([0.0, 5.0, 10.0])
    m = BeamMapping([[1, 0, -3.0], [0, 1, 0.0], [0, 0, 5.0], [2, 0, 7.5], [0, 0, 10.0]], fz)
    np.testing.assert_array_equal(m.frame_of_node, [0, 0, 1, 1, 1])
    np.testing.assert_array_equal(m.s_of_node, [0.0, 0.0, 0.0, 0.5, 1.0])
    np.testing.assert_array_equal(m.offsets, [[1, 0, -3.0], [0, 1, 0], [0, 0, 0], [2, 0, 0], [0, 0, 0]])
    np.testing.assert_array_equal(m.columns[0], [-1] * 6 + list(range(6)))
    np.testing.assert_array_equal(m.columns[3], list(range(12)))
    assert m.n_dofs == 12


@pytest.mark.parametrize("which", ["rest", "bent"])
def test_jacobian_matches_finite_differences(mapping: BeamMapping, which: str) -> None:
    state = mapping.rest_state() if which == "rest" else bent_state(mapping)
    J = mapping.jacobian(state)
    assert isinstance(J, sp.csr_matrix) and J.shape == (3 * mapping.n_nodes, mapping.n_dofs)
    Jd = J.toarray()
    Jfd = fd_jacobian(mapping, state)
    rel = np.abs(Jd - Jfd).max() / np.abs(Jfd).max()
    assert rel < 1e-6
    rot = np.arange(mapping.n_dofs) % 6 >= 3  # the rotation columns carry the lever arms
    assert np.abs(Jfd[:, rot]).max() > 1.0
    assert np.abs(Jd[:, rot] - Jfd[:, rot]).max() / np.abs(Jfd[:, rot]).max() < 1e-6


def test_node_blocks_assemble_to_the_jacobian(mapping: BeamMapping) -> None:
    state = bent_state(mapping)
    blocks, cols = mapping.node_blocks(state)
    assert blocks.shape == (mapping.n_nodes, 3, 12) and cols.shape == (mapping.n_nodes, 12)
    J = np.zeros((3 * mapping.n_nodes, mapping.n_dofs))
    rows = 3 * np.arange(mapping.n_nodes)[:, None, None] + np.arange(3)[None, :, None]
    rows = np.broadcast_to(rows, blocks.shape)
    c = np.broadcast_to(cols[:, None, :], blocks.shape)
    keep = c >= 0
    np.add.at(J, (rows[keep], c[keep]), blocks[keep])
    np.testing.assert_allclose(mapping.jacobian(state).toarray(), J, atol=1e-13)


def test_sparsity_pattern_is_fixed(mapping: BeamMapping) -> None:
    J0 = mapping.jacobian(mapping.rest_state())
    J1 = mapping.jacobian(bent_state(mapping))
    np.testing.assert_array_equal(J0.indptr, J1.indptr)
    np.testing.assert_array_equal(J0.indices, J1.indices)
    n_first = int(np.sum(mapping.frame_of_node == 0))
    assert J1.nnz == 36 * (mapping.n_nodes - n_first) + 18 * n_first
    assert J1.has_sorted_indices


def test_virtual_work(mapping: BeamMapping) -> None:
    """dxᵀ f = dqᵀ (Jᵀ f) + O(|dq|²) with dx = A(q ⊕ dq) − A(q) (paper eq. 7)."""
    rng = np.random.default_rng(3)
    state = bent_state(mapping)
    f = rng.normal(size=(mapping.n_nodes, 3))
    tau = mapping.generalized_forces(state, f)
    x0 = mapping.positions(state)
    direction = rng.normal(size=mapping.n_dofs)
    errors = []
    for eps in (1e-3, 1e-4):
        dq = eps * direction
        work_x = np.sum((mapping.positions(mapping.retract(state, dq)) - x0) * f)
        work_q = dq @ tau
        errors.append(abs(work_x - work_q))
        assert errors[-1] < 1e-2 * abs(work_q)
    assert 50 < errors[0] / errors[1] < 200  # second order


def test_rigid_motion_of_all_frames_is_rigid(mapping: BeamMapping) -> None:
    state = bent_state(mapping)
    Q = exp_so3([0.4, -1.1, 2.0])
    c = np.array([3.0, -7.0, 11.0])
    moved = BeamState(state.t @ Q.T + c, Q @ state.R)
    x = mapping.positions(state)
    y = mapping.positions(moved)
    np.testing.assert_allclose(y, x @ Q.T + c, atol=1e-11)
    i, j = np.random.default_rng(0).integers(0, mapping.n_nodes, size=(2, 500))
    np.testing.assert_allclose(np.linalg.norm(y[i] - y[j], axis=1), np.linalg.norm(x[i] - x[j], axis=1), atol=1e-11)


def test_clamp_nodes_never_move(mapping: BeamMapping) -> None:
    clamp = mapping.rest_nodes[:, 2] <= 0.0
    assert clamp.sum() >= 4
    state = bent_state(mapping)
    np.testing.assert_allclose(mapping.positions(state)[clamp], mapping.rest_nodes[clamp], atol=1e-13)
    J = mapping.jacobian(state).toarray().reshape(mapping.n_nodes, 3, -1)
    assert np.abs(J[clamp]).max() == 0.0


def test_tip_point_follows_the_last_frame(mapping: BeamMapping) -> None:
    tip = mapping.point_mapping([[0.0, 0.0, mapping.frame_z[-1]], [0.0, 0.0, mapping.frame_z[-1] + 2.0]])
    state = bent_state(mapping)
    p = tip.positions(state)
    np.testing.assert_allclose(p[0], state.t[-1], atol=1e-12)
    np.testing.assert_allclose(p[1], state.t[-1] + 2.0 * state.R[-1][:, 2], atol=1e-12)
    # the same points inside the big mapping move the same way
    i = int(np.argmin(np.linalg.norm(mapping.rest_nodes - [0.0, 0.0, mapping.frame_z[-1]], axis=1)))
    np.testing.assert_allclose(mapping.positions(state)[i], p[0], atol=1e-12)
    assert tip.jacobian(state).shape == (6, mapping.n_dofs)


@pytest.mark.parametrize("which", ["rest", "bent"])
def test_geometric_stiffness_matches_finite_differences(mapping: BeamMapping, which: str) -> None:
    rng = np.random.default_rng(11)
    state = mapping.rest_state() if which == "rest" else bent_state(mapping)
    f = rng.normal(size=(mapping.n_nodes, 3))
    G = mapping.geometric_stiffness(state, f)
    assert G.shape == (mapping.n_dofs, mapping.n_dofs)
    fd = np.empty_like(G)
    for j in range(mapping.n_dofs):
        e = np.zeros(mapping.n_dofs)
        e[j] = H
        fd[:, j] = (
            mapping.generalized_forces(mapping.retract(state, e), f)
            - mapping.generalized_forces(mapping.retract(state, -e), f)
        ) / (2 * H)
    assert np.abs(G).max() > 1.0
    assert np.abs(G - fd).max() / np.abs(fd).max() < 1e-6
    trans = np.arange(mapping.n_dofs) % 6 < 3
    assert np.abs(G[trans]).max() == 0.0 and np.abs(G[:, trans]).max() == 0.0


@pytest.mark.parametrize(
    "frame_z",
    [np.array([0.0, 3.0, 10.0, 12.0, 20.0, 33.0, 41.0, 50.0]), np.linspace(0.0, 50.0, 21), np.array([-1.0, 50.0])],
)
def test_other_frame_spacings(frame_z: np.ndarray) -> None:
    m = BeamMapping(cylinder_points(120, 50.0, seed=5), frame_z)
    assert m.n_dofs == 6 * (frame_z.size - 1)
    assert np.all((m.s_of_node >= 0) & (m.s_of_node <= 1))
    np.testing.assert_allclose(m.positions(m.rest_state()), m.rest_nodes, atol=1e-13)
    state = bent_state(m) if frame_z.size > 3 else m.retract(m.rest_state(), np.r_[1.0, -2.0, 3.0, 0.9, -0.4, 0.7])
    Jfd = fd_jacobian(m, state)
    assert np.abs(m.jacobian(state).toarray() - Jfd).max() / np.abs(Jfd).max() < 1e-6
    f = np.random.default_rng(2).normal(size=(m.n_nodes, 3))
    e = np.zeros(m.n_dofs)
    e[-1] = H
    col = (m.generalized_forces(m.retract(state, e), f) - m.generalized_forces(m.retract(state, -e), f)) / (2 * H)
    np.testing.assert_allclose(m.geometric_stiffness(state, f)[:, -1], col, atol=1e-6 * np.abs(col).max())


def test_retract_moves_only_free_frames(mapping: BeamMapping) -> None:
    state = mapping.rest_state()
    dq = np.random.default_rng(1).normal(size=mapping.n_dofs)
    new = mapping.retract(state, dq)
    np.testing.assert_array_equal(new.t[0], state.t[0])
    np.testing.assert_array_equal(new.R[0], np.eye(3))
    np.testing.assert_allclose(new.t[1:] - state.t[1:], dq.reshape(-1, 6)[:, :3])
    np.testing.assert_allclose(log_so3(new.R[1:]), dq.reshape(-1, 6)[:, 3:], atol=1e-12)
    np.testing.assert_array_equal(state.t[1:, :2], 0.0)  # the input is not modified


def test_bad_inputs_are_rejected() -> None:
    with pytest.raises(UserError):
        BeamMapping(np.zeros((4, 2)), [0.0, 5.0])
    with pytest.raises(UserError):
        BeamMapping(np.zeros((4, 3)), [0.0, 5.0, 5.0])
    with pytest.raises(UserError):
        BeamMapping(np.zeros((4, 3)), [0.0])
