"""SO(3) kernels: exp/log round trips (tiny, generic, near-π angles), Jacobians against finite
differences of Exp, series/closed-form continuity, slerp endpoints and geodesic rate, batching."""

from __future__ import annotations

import numpy as np
import pytest

from softbot_cli.models.reduced import rotations as ro

RNG = np.random.default_rng(12345)


def random_axes(n: int) -> np.ndarray:
    v = RNG.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def random_rotations(n: int) -> np.ndarray:
    """Haar-random rotation matrices by QR."""
    Q, Rr = np.linalg.qr(RNG.normal(size=(n, 3, 3)))
    Q = Q * np.sign(np.einsum("nii->ni", Rr))[:, None, :]
    Q[np.linalg.det(Q) < 0, :, 0] *= -1
    return Q


def assert_rotation(R: np.ndarray, tol: float = 1e-13) -> None:
    I = np.broadcast_to(np.eye(3), R.shape)
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, I, atol=tol)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=tol)


def test_hat_vee() -> None:
    v, w = RNG.normal(size=(2, 7, 3))
    W = ro.hat(v)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", W, w), np.cross(v, w), atol=1e-14)
    np.testing.assert_array_equal(W, -np.swapaxes(W, -1, -2))
    np.testing.assert_array_equal(ro.vee(W), v)


@pytest.mark.parametrize(
    "angles",
    [
        np.array([1e-14, 1e-10, 1e-7, 1e-4, 1e-2]),
        RNG.uniform(0.0, np.pi - 1e-3, 50),
        np.pi - np.array([1e-3, 1e-5, 1e-7, 1e-9, 1e-12]),
    ],
)
def test_exp_log_round_trip(angles: np.ndarray) -> None:
    phi = random_axes(angles.size) * angles[:, None]
    R = ro.exp_so3(phi)
    assert_rotation(R)
    back = ro.log_so3(R)
    rel = np.linalg.norm(back - phi, axis=1) / angles  # relative accuracy, from 1e-14 rad to π⁻
    assert rel.max() < 1e-13
    np.testing.assert_allclose(ro.exp_so3(back), R, atol=1e-13)


def test_log_of_random_rotations_and_exactly_pi() -> None:
    R = random_rotations(200)
    phi = ro.log_so3(R)
    assert np.all(np.linalg.norm(phi, axis=1) <= np.pi + 1e-12)
    np.testing.assert_allclose(ro.exp_so3(phi), R, atol=1e-13)
    # rotations by exactly π about a few axes (R symmetric): either sign of the axis is a logarithm
    axes = np.vstack([np.eye(3), random_axes(5)])
    Rpi = 2.0 * np.einsum("ni,nj->nij", axes, axes) - np.eye(3)
    phi_pi = ro.log_so3(Rpi)
    np.testing.assert_allclose(np.linalg.norm(phi_pi, axis=1), np.pi, atol=1e-12)
    np.testing.assert_allclose(ro.exp_so3(phi_pi), Rpi, atol=1e-13)
    np.testing.assert_allclose(np.abs(np.einsum("ni,ni->n", phi_pi, axes)), np.pi, atol=1e-12)


def test_quaternion_is_unit_with_nonnegative_w() -> None:
    q = ro.rotation_to_quaternion(random_rotations(100))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    assert np.all(q[:, 0] >= 0)


def test_exp_of_known_rotation() -> None:
    R = ro.exp_so3([0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(ro.rotate_exp([0.0, 0.0, np.pi / 2], [1.0, 0.0, 0.0]), [0, 1, 0], atol=1e-15)


def fd_jacobian(phi: np.ndarray, side: str, h: float = 1e-6) -> np.ndarray:
    """Columns: Log(Exp(φ)ᵀ Exp(φ + h e_j)) (right) or Log(Exp(φ + h e_j) Exp(φ)ᵀ) (left), central."""
    R = ro.exp_so3(phi)
    cols = []
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        if side == "right":
            d = ro.log_so3(R.T @ ro.exp_so3(phi + e)) - ro.log_so3(R.T @ ro.exp_so3(phi - e))
        else:
            d = ro.log_so3(ro.exp_so3(phi + e) @ R.T) - ro.log_so3(ro.exp_so3(phi - e) @ R.T)
        cols.append(d / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("angle", [0.0, 1e-5, 0.3, ro.SERIES_THRESHOLD, 1.3, 2.5, 3.1])
def test_jacobians_against_finite_differences(angle: float) -> None:
    phi = random_axes(1)[0] * angle
    np.testing.assert_allclose(ro.right_jacobian(phi), fd_jacobian(phi, "right"), atol=1e-8)
    np.testing.assert_allclose(ro.left_jacobian(phi), fd_jacobian(phi, "left"), atol=1e-8)
    np.testing.assert_allclose(ro.left_jacobian(phi), ro.right_jacobian(phi).T, atol=1e-15)
    np.testing.assert_allclose(ro.left_jacobian(phi), ro.exp_so3(phi) @ ro.right_jacobian(phi), atol=1e-14)


def test_jacobian_inverses() -> None:
    angles = np.concatenate([[0.0, 1e-9, 1e-4], RNG.uniform(0.0, 2 * np.pi - 0.5, 40)])
    phi = random_axes(angles.size) * angles[:, None]
    I = np.broadcast_to(np.eye(3), (angles.size, 3, 3))
    np.testing.assert_allclose(ro.right_jacobian(phi) @ ro.right_jacobian_inv(phi), I, atol=1e-12)
    np.testing.assert_allclose(ro.left_jacobian(phi) @ ro.left_jacobian_inv(phi), I, atol=1e-12)


@pytest.mark.parametrize(
    "name", ["sinc", "coef_alpha", "coef_beta", "coef_gamma", "coef_dalpha_over_theta", "coef_dbeta_over_theta"]
)
def test_coefficients_continuous_at_series_threshold(name: str) -> None:
    f = getattr(ro, name)
    t = ro.SERIES_THRESHOLD
    below, above = f(np.array([t * (1 - 1e-12), t * (1 + 1e-12)]))
    assert abs(below - above) <= 1e-12 * abs(below)


@pytest.mark.parametrize("theta", [1e-3, 0.2, 0.49, 0.51, 1.0, 2.5])
def test_coefficient_derivatives(theta: float) -> None:
    h = 1e-5
    for f, df in [(ro.coef_alpha, ro.coef_dalpha_over_theta), (ro.coef_beta, ro.coef_dbeta_over_theta)]:
        fd = (f(np.array(theta + h)) - f(np.array(theta - h))) / (2 * h) / theta
        np.testing.assert_allclose(df(np.array(theta)), fd, rtol=1e-6, atol=1e-10)


def test_slerp_endpoints_identity_and_geodesic() -> None:
    R0, R1 = random_rotations(2)
    np.testing.assert_allclose(ro.slerp(R0, R1, 0.0), R0, atol=1e-14)
    np.testing.assert_allclose(ro.slerp(R0, R1, 1.0), R1, atol=1e-13)
    s = np.linspace(0.0, 1.0, 4)
    np.testing.assert_allclose(ro.slerp(R0, R0, s), np.broadcast_to(R0, (4, 3, 3)), atol=1e-14)
    # constant angular rate: equal steps in s give the same body increment along the whole path
    s = np.linspace(0.0, 1.0, 11)
    path = ro.slerp(R0, R1, s)
    assert_rotation(path)
    steps = ro.log_so3(np.swapaxes(path[:-1], -1, -2) @ path[1:])
    np.testing.assert_allclose(steps, np.broadcast_to(steps[0], steps.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(steps[0]) * 10, np.linalg.norm(ro.log_so3(R0.T @ R1)), rtol=1e-12)


def test_batched_shapes() -> None:
    phi = RNG.normal(size=(2, 5, 3))
    R = ro.exp_so3(phi)
    assert R.shape == (2, 5, 3, 3)
    assert ro.log_so3(R).shape == (2, 5, 3)
    for fn in (ro.right_jacobian, ro.right_jacobian_inv, ro.left_jacobian, ro.left_jacobian_inv):
        assert fn(phi).shape == (2, 5, 3, 3)
    np.testing.assert_allclose(R[1, 3], ro.exp_so3(phi[1, 3]), atol=1e-15)
    assert ro.exp_so3(np.zeros(3)).shape == (3, 3)
    assert ro.slerp(R[0], R[1], np.linspace(0, 1, 5)).shape == (5, 3, 3)
    assert ro.slerp(R[0, 0], R[1, 0], 0.5).shape == (3, 3)
