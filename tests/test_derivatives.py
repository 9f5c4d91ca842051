"""Finite-difference checks of every derivative the direct solver uses."""

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.discretisation import Mesh, evaluate_curve, variation_matrices
from planner.interpolation import (
    chart_curve, chart_end_data, curve_state, hermite_basis, right_jacobian_apply,
    right_jacobian_derivative_apply, right_jacobian_matrix,
)


def _matrix_point(space, g):
    """Homogeneous/rotation matrix of a point (for the adjoint)."""
    if space.name == "SE2":
        c, s = np.cos(g[2]), np.sin(g[2])
        return np.array([[c, -s, g[0]], [s, c, g[1]], [0, 0, 1.0]])
    return g


def _adjoint(space, g, u):
    if space.name == "Euclidean":
        return u
    G = _matrix_point(space, g)
    return space.vee(G @ space.hat(u) @ np.linalg.inv(G))


def test_right_jacobian_against_pinocchio(rng):
    G6, G3 = planner.SE3(), planner.SO3()
    for _ in range(5):
        xi = rng.normal(size=6)
        assert np.allclose(right_jacobian_matrix(G6, xi), pin.Jexp6(pin.Motion(xi)), atol=1e-12)
        w = rng.normal(size=3)
        assert np.allclose(right_jacobian_matrix(G3, w), pin.Jexp3(w), atol=1e-12)


def test_right_jacobian_derivative_fd(space, rng):
    xi, z, y = rng.normal(size=(3, space.dim)) * 0.7
    e = 1e-6
    fd = (right_jacobian_apply(space, xi + e * z, y) - right_jacobian_apply(space, xi - e * z, y)) / (2 * e)
    assert np.allclose(right_jacobian_derivative_apply(space, xi, z, y), fd, atol=1e-8)


def test_body_velocity_of_exp_chart(space, rng):
    """d/dt Exp(ξ(t)) = Exp(ξ)·(J_r(ξ) ξ')."""
    xi0, dxi = rng.normal(size=(2, space.dim)) * 0.6
    e = 1e-6
    gp, gm = space.exp(xi0 + e * dxi), space.exp(xi0 - e * dxi)
    v_fd = space.difference(gm, gp) / (2 * e)
    assert np.allclose(right_jacobian_apply(space, xi0, dxi), v_fd, atol=1e-8)


def _obstacles_for(space):
    obs = []
    if space.position_dim:
        obs.append(planner.Sphere(np.full(space.position_dim, 3.0), 0.5, 1.3))
    if space.rotation_slice is not None:
        obs.append(planner.ForbiddenOrientation(pin.exp3(np.array([2.0, 0.5, -0.3])), 0.7, radius=0.2))
    return obs


def test_potential_differential_fd(space, rng):
    for ob in _obstacles_for(space):
        for _ in range(5):
            g = space.random(rng, scale=0.8)
            eta = rng.normal(size=space.dim)
            e = 1e-6
            fd = (ob.value(space, space.integrate(g, e * eta)) - ob.value(space, space.integrate(g, -e * eta))) / (2 * e)
            assert ob.differential(space, g) @ eta == pytest.approx(fd, rel=1e-6, abs=1e-9)
            # level differential too
            fd = (ob.level(space, space.integrate(g, e * eta)) - ob.level(space, space.integrate(g, -e * eta))) / (2 * e)
            assert ob.level_differential(space, g) @ eta == pytest.approx(fd, rel=1e-6, abs=1e-9)
            H = ob.gauss_newton_hessian(space, g)
            assert np.all(np.linalg.eigvalsh(H) > -1e-12)


def _curve_fixture(space, rng):
    h = 0.4
    x0 = space.random(rng, scale=0.5)
    x1 = space.integrate(x0, 0.5 * rng.normal(size=space.dim))
    v0, a0, v1, a1 = rng.normal(size=(4, space.dim))
    chart = chart_end_data(space, x0, x1, v1, a1)

    def state(t):
        B = hermite_basis(np.array(t / h), h)
        xi, dxi, ddxi = chart_curve(space, B, v0, a0, *chart)
        return curve_state(space, x0, xi, dxi, ddxi)

    return state


def test_linearised_covariant_acceleration(space, rng):
    """Milnor's lemma in body coordinates: for y_ε(t) = x(t)·Exp(εη(t)),
    ∂/∂ε w₂(y_ε) + ∇_η w₂ = η'' + A1 η' + A0 η (and the same for the velocity)."""
    state = _curve_fixture(space, rng)
    c = rng.normal(size=(3, space.dim))
    eta = lambda t: c[0] + c[1] * t + c[2] * t**2
    deta = lambda t: c[1] + 2 * c[2] * t
    m = space.metric

    def vel(t, eps):
        x, v, _, _ = state(t)
        E = eps * eta(t)
        return _adjoint(space, space.exp(-E), v) + right_jacobian_apply(space, E, eps * deta(t))

    def w2(t, eps, d=1e-5):
        v = vel(t, eps)
        dv = (vel(t + d, eps) - vel(t - d, eps)) / (2 * d)
        return dv + m.connection(v, v)

    t = 0.23
    e = 1e-5
    x, v, a, w = state(t)
    plain = (w2(t, e) - w2(t, -e)) / (2 * e)
    A0, A1, Gv = variation_matrices(m, v, a)
    ours = 2 * c[2] + A1 @ deta(t) + A0 @ eta(t)
    assert np.allclose(plain + m.connection(eta(t), w), ours, rtol=1e-4, atol=1e-4)
    dv_plain = (vel(t, e) - vel(t, -e)) / (2 * e)
    assert np.allclose(dv_plain + m.connection(eta(t), v), deta(t) + Gv @ eta(t), atol=1e-7)


def test_galerkin_gradient_is_exact_derivative_on_rn(rng):
    """On Rⁿ the curve is linear in the nodal data: the gradient is the exact derivative of J_h."""
    space = planner.Euclidean(2)
    ob = planner.Sphere([0.5, 2.0], 0.3, 0.4)
    p = planner.Problem(space, [0, 1, 2], [[0, 0], [1, 1], [2, 0]], [1, 0], [0, 1], sigma=0.7, obstacles=[ob])
    mesh = Mesh.build(p.times, 0.25)
    K = mesh.knots.size
    X = rng.normal(size=(K, 2)) * 0.1 + np.linspace(0, 2, K)[:, None] * [1, 0]
    V, A = rng.normal(size=(2, K, 2))
    ev = evaluate_curve(p, mesh, X, V, A, derivatives=True)
    k = 3  # interval 3: local data blocks (η_3, η'_3, η''_3, η_4, η'_4, η''_4)
    e = 1e-6
    for j in range(12):
        blk, comp = divmod(j, 2)
        knot = k + blk // 3
        arrs = [X.copy(), V.copy(), A.copy()]
        arrs[blk % 3][knot, comp] += e
        Jp = evaluate_curve(p, mesh, *arrs).cost
        arrs[blk % 3][knot, comp] -= 2 * e
        Jm = evaluate_curve(p, mesh, *arrs).cost
        fd = (Jp - Jm) / (2 * e)
        glob = ev.gradient[k - 1, 6 + j] + ev.gradient[k, j] if blk < 3 else ev.gradient[k, j] + ev.gradient[k + 1, j - 6]
        assert glob == pytest.approx(fd, rel=1e-6, abs=1e-6)
