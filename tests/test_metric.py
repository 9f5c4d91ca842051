"""Levi-Civita connection and curvature of the inertia metrics: the identities that
define them, checked numerically on every space."""

import numpy as np
import pinocchio as pin

import planner


def _rand(space, rng, k=4):
    return [rng.normal(size=space.dim) for _ in range(k)]


def test_torsion_free(space, rng):
    m = space.metric
    for _ in range(5):
        u, w, *_ = _rand(space, rng)
        assert np.allclose(m.connection(u, w) - m.connection(w, u), m.bracket(u, w), atol=1e-12)


def test_metric_compatible(space, rng):
    """⟨∇_u w, z⟩ + ⟨w, ∇_u z⟩ = 0 for left-invariant fields (constant inner products)."""
    m = space.metric
    for _ in range(5):
        u, w, z, _ = _rand(space, rng)
        assert abs(m.inner(m.connection(u, w), z) + m.inner(w, m.connection(u, z))) < 1e-11


def test_curvature_symmetries(space, rng):
    m = space.metric
    for _ in range(5):
        x, y, z, w = _rand(space, rng)
        R = m.curvature
        assert np.allclose(R(x, y, z), -R(y, x, z), atol=1e-11)
        assert abs(m.inner(R(x, y, z), w) + m.inner(R(x, y, w), z)) < 1e-10
        assert np.allclose(R(x, y, z) + R(y, z, x) + R(z, x, y), 0, atol=1e-10)  # Bianchi
        assert abs(m.inner(R(x, y, z), w) - m.inner(R(z, w, x), y)) < 1e-10  # pair symmetry
        # the matrix form used by the solver
        assert np.allclose(m.curvature_matrix_first(y) @ x, R(x, y, y), atol=1e-11)
        assert np.allclose(m.connection_matrix(x) @ y, m.connection(x, y), atol=1e-12)


def test_bi_invariant_formulas(rng):
    """For a bi-invariant metric ∇_u w = ½[u, w] and R(u, w)z = −¼[[u, w], z]."""
    m = planner.SO3().metric
    for _ in range(5):
        u, w, z = rng.normal(size=(3, 3))
        assert np.allclose(m.connection(u, w), 0.5 * np.cross(u, w), atol=1e-13)
        assert np.allclose(m.curvature(u, w, z), -0.25 * np.cross(np.cross(u, w), z), atol=1e-13)


def test_flat_spaces(rng):
    """Rⁿ and SE(2) with any (m, m, J) metric are flat (the paper: SE(2) curvature is zero)."""
    for space in (planner.Euclidean(3), planner.SE2(2.0, 0.3)):
        x, y, z = rng.normal(size=(3, space.dim))
        assert np.allclose(space.metric.curvature(x, y, z), 0, atol=1e-12)


def test_newton_euler_bias(rng):
    """∇_v v = 𝕀⁻¹(v ×* 𝕀v): Pinocchio's dual cross product."""
    I = pin.Inertia(1.7, np.array([0.2, 0.0, -0.1]), np.diag([0.3, 0.5, 0.9]))
    G = planner.SE3(I)
    for _ in range(5):
        v = rng.normal(size=6)
        bias = pin.Motion(v).cross(pin.Force(I.matrix() @ v)).vector
        assert np.allclose(G.metric.connection(v, v), np.linalg.solve(I.matrix(), bias), atol=1e-12)


def test_covariant_acceleration_is_rnea(rng):
    """For a free flyer with the body's inertia and no gravity: D²x = M⁻¹ rnea(q, v, v')."""
    model = pin.Model()
    I = pin.Inertia(1.4, np.array([0.05, 0.1, -0.2]), np.array([[0.4, 0.02, 0], [0.02, 0.6, 0.05], [0, 0.05, 0.7]]))
    jid = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
    model.appendBodyToJoint(jid, I, pin.SE3.Identity())
    model.gravity = pin.Motion.Zero()
    data = model.createData()
    G = planner.SE3(I)
    for _ in range(5):
        q = pin.integrate(model, pin.neutral(model), rng.normal(size=6))
        v, dv = rng.normal(size=6), rng.normal(size=6)
        tau = pin.rnea(model, data, q, v, dv)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        assert np.allclose(M, I.matrix(), atol=1e-12)
        assert np.allclose(dv + G.metric.connection(v, v), np.linalg.solve(M, tau), atol=1e-11)
