"""Exact answers on Rⁿ: clamped cubic splines (σ = 0) and exponential splines in
tension (σ > 0)."""

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

import planner

TIMES = np.array([0.0, 0.7, 1.5, 2.0])
WAYPOINTS = np.array([[0.0, 0.0], [1.0, 2.0], [2.0, 1.0], [3.0, 3.0]])
V0, VT = np.array([1.0, 0.0]), np.array([0.0, -1.0])


def tension_spline(times, points, v0, vT, sigma):
    """Closed form: on each segment x(t) = c0 + c1 s + c2 cosh(k s) + c3 sinh(k s), s = t − T_i,
    k = √σ; interpolation, C¹ and C² at interior waypoints, clamped ends."""
    k = np.sqrt(sigma)
    N = len(times) - 1
    dim = points.shape[1]

    def basis(s, d):
        if d == 0:
            return np.array([1.0, s, np.cosh(k * s), np.sinh(k * s)])
        if d == 1:
            return np.array([0.0, 1.0, k * np.sinh(k * s), k * np.cosh(k * s)])
        return np.array([0.0, 0.0, k**2 * np.cosh(k * s), k**2 * np.sinh(k * s)])

    A = np.zeros((4 * N, 4 * N))
    b = np.zeros((4 * N, dim))
    r = 0
    for i in range(N):
        h = times[i + 1] - times[i]
        A[r, 4 * i:4 * i + 4] = basis(0, 0); b[r] = points[i]; r += 1
        A[r, 4 * i:4 * i + 4] = basis(h, 0); b[r] = points[i + 1]; r += 1
        if i < N - 1:
            for d in (1, 2):
                A[r, 4 * i:4 * i + 4] = basis(h, d)
                A[r, 4 * i + 4:4 * i + 8] = -basis(0, d)
                r += 1
    A[r, 0:4] = basis(0, 1); b[r] = v0; r += 1
    A[r, 4 * N - 4:] = basis(times[-1] - times[-2], 1); b[r] = vT
    coef = np.linalg.solve(A, b)

    def ev(t, d=0):
        i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, N - 1)
        return np.array([basis(tt - times[j], d) @ coef[4 * j:4 * j + 4] for tt, j in zip(t, i)])

    return ev


def _problem(sigma):
    return planner.Problem(planner.Euclidean(2), TIMES, WAYPOINTS, V0, VT, sigma=sigma)


def test_cubic_spline_exact():
    traj = planner.solve(_problem(0.0), dt=0.05)
    cs = CubicSpline(TIMES, WAYPOINTS, bc_type=((1, V0), (1, VT)))
    t = np.linspace(0, 2, 2001)
    assert np.max(np.abs(traj.points(t) - cs(t))) < 1e-12
    assert np.max(np.abs(traj.velocity(t) - cs(t, 1))) < 1e-11
    assert np.max(np.abs(traj.covariant_acceleration(t) - cs(t, 2))) < 1e-9
    # J of the spline by its own exact integral (piecewise-linear second derivative)
    J = 0.0
    for i in range(3):
        a, b = cs(TIMES[i], 2), cs(TIMES[i + 1], 2)
        J += 0.5 * (TIMES[i + 1] - TIMES[i]) * np.sum(a * a + a * b + b * b) / 3
    assert traj.cost == pytest.approx(J, rel=1e-12)


def test_tension_spline_converges_with_high_order():
    sigma = 4.0
    exact = tension_spline(TIMES, WAYPOINTS, V0, VT, sigma)
    t = np.linspace(0, 2, 1001)
    ref = exact(t)
    errs = []
    dts = [0.1, 0.05, 0.025]
    for dt in dts:
        traj = planner.solve(_problem(sigma), dt=dt)
        errs.append(np.max(np.abs(traj.points(t) - ref)))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    print("tension spline max errors", errs, "observed orders", orders)
    assert errs[0] < 1e-6  # dt = 0.1 already
    assert np.all(orders > 3.5)
    # and the derivatives
    traj = planner.solve(_problem(sigma), dt=0.01)
    assert np.max(np.abs(traj.points(t) - ref)) < 1e-9
    assert np.max(np.abs(traj.velocity(t) - exact(t, 1))) < 1e-7
    assert np.max(np.abs(traj.covariant_acceleration(t) - exact(t, 2))) < 1e-5
