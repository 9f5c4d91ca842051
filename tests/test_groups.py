"""Batched group kernels against Pinocchio, and the group axioms."""

import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.groups import so3_exp, so3_log


@pytest.mark.parametrize("scale", [1e-7, 0.3, 1.5, 2.9])
def test_exp_log_roundtrip(space, rng, scale):
    xi = scale * rng.normal(size=(40, space.dim))
    if space.rotation_slice is not None:  # stay short of pi
        w = xi[:, space.rotation_slice]
        nrm = np.linalg.norm(w, axis=1, keepdims=True)
        xi[:, space.rotation_slice] = np.where(nrm > 3.0, w / nrm * 3.0, w)
    g = space.exp(xi)
    assert np.allclose(space.log(g), xi, atol=1e-12 * max(1, scale))


def test_group_axioms(space, rng):
    a, b, c = (space.random(rng, (10,)) for _ in range(3))
    e = space.identity((10,))
    ab_c = space.compose(space.compose(a, b), c)
    a_bc = space.compose(a, space.compose(b, c))
    assert np.allclose(space.difference(ab_c, a_bc), 0, atol=1e-12)
    assert np.allclose(space.difference(space.compose(a, space.inverse(a)), e), 0, atol=1e-12)
    assert np.allclose(space.difference(space.compose(e, a), a), 0, atol=1e-12)
    # exp of a sum of commuting elements (multiples of one xi)
    xi = rng.normal(size=space.dim) * 0.4
    assert np.allclose(space.difference(space.compose(space.exp(xi), space.exp(2 * xi)), space.exp(3 * xi)), 0, atol=1e-12)


def test_se3_against_pinocchio(rng):
    G = planner.SE3()
    for _ in range(20):
        xi = rng.normal(size=6)
        T = pin.exp6(xi)
        assert np.allclose(G.exp(xi), T.homogeneous, atol=1e-13)
        assert np.allclose(G.log(T.homogeneous), pin.log6(T).vector, atol=1e-10)
        u, w = rng.normal(size=6), rng.normal(size=6)
        assert np.allclose(G.metric.bracket(u, w), pin.Motion(u).cross(pin.Motion(w)).vector, atol=1e-13)
        assert np.allclose(G.metric.ad_matrix(u), pin.Motion(u).action, atol=1e-13)


def test_so3_against_pinocchio_including_near_pi(rng):
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    for th in [0.0, 1e-9, 1e-5, 0.7, 2.5, np.pi - 1e-3, np.pi - 1e-7, np.pi]:
        R = pin.exp3(th * axis)
        assert np.allclose(so3_exp(th * axis), R, atol=1e-14)
        got = so3_log(R)
        ref = pin.log3(R)
        # at exactly pi both signs are valid
        assert np.allclose(got, ref, atol=1e-9) or np.allclose(got, -ref, atol=1e-9)


def test_se2_against_pinocchio_liegroup(rng):
    G = planner.SE2()
    lg = pin.liegroups.SE2()
    for _ in range(10):
        xi = rng.normal(size=3)
        g = G.exp(xi)
        q = lg.integrate(lg.neutral, xi)  # (x, y, cos, sin)
        assert np.allclose(G.configuration(g), q, atol=1e-13)
        q1 = lg.integrate(q, 0.3 * rng.normal(size=3))
        g1 = np.array([q1[0], q1[1], g[2] + np.arctan2(*(np.array([[q[2], -q[3]], [q[3], q[2]]]).T @ q1[2:])[::-1])])
        assert np.allclose(G.difference(g, g1), lg.difference(q, q1), atol=1e-12)


def test_se2_heading_is_unwrapped():
    G = planner.SE2()
    g = G.exp(np.array([0.0, 0.0, 3 * np.pi]))
    assert g[2] == pytest.approx(3 * np.pi)


def test_closed_form_bracket_matches_structure_constants(space, rng):
    u, w = rng.normal(size=(2, 7, space.dim))
    c = space.metric.structure
    ref = np.einsum("...i,...j,ijk->...k", u, w, c)
    assert np.allclose(space.metric.bracket(u, w), ref, atol=1e-13)
    # and the structure constants are those of the matrix commutator of hat matrices
    if space.name == "Euclidean":
        return
    for i in range(space.dim):
        for j in range(space.dim):
            E = np.eye(space.dim)
            Xi, Xj = space.hat(E[i]), space.hat(E[j])
            if True:
                assert np.allclose(space.vee(Xi @ Xj - Xj @ Xi), c[i, j])
