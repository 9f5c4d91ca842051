"""Numpy reference twin of the compiled kernels of :mod:`planner.constraint.shooting`.

The same computation as the numba kernels ``flows`` and ``dense`` (same signatures, same
outputs, same operations in the same order, so the same results to rounding: the only
differences are the last bits of cos/sin and of the compiled code's instruction
selection; on the tests' random problems they agree bitwise), and :func:`grids` for what
``ShootingTrajectory`` gets from the compiled ``_rk4`` one interval at a time, written in
plain numpy so that a solve can run before (or without) the compiler: nothing here calls
a compiled function, and it imports nothing of the planner (the shooting module imports
it: it picks these twins while its kernels are being built). The mathematics (the normal
extremals' vector field, RK4 with fixed substeps, the flow Jacobians by central
differences) is in the docstring of :mod:`planner.constraint.shooting`.

Vectorised rather than looped: :func:`rk4` steps any number of states together as one
(n, 10) array, each row with its own start time and step (the shooting intervals start at
different times and have different lengths), and :func:`rhs` evaluates the vector field
row by row in one pass (a loop over the disks only, in the compiled kernel's summation
order). :func:`flows` stacks all intervals and, with ``jac``, their 2·10 perturbed copies
into one array of J·21 rows; :func:`dense` steps all requested times at once; only the
RK4 steps are a Python loop. ``dense`` locates the interval as
``transcription.knot_before`` does (:func:`knot_before` here).
"""

from __future__ import annotations

import numpy as np

#: the state's size (:data:`planner.constraint.shooting.NSTATE`)
NSTATE = 10



def rhs(Y: np.ndarray, t, m: float, Jz: float, sig: float, cen: np.ndarray, vel: np.ndarray,
        r2: np.ndarray, taus: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """The normal extremals' vector field, vectorised over the leading axes of ``Y``.

    Args:
        Y: states (..., 10): (x, y, θ, u, u', u'', ω, ω', ω'', λ).
        t: time [s since T_0] of each state, broadcasting against ``Y[..., 0]`` (a scalar,
            or one time per row): disk j is centred at cen[j] + t·vel[j].
        m, Jz, sig: mass, rotational inertia, σ.
        cen, vel: the disks' centres at T_0 and velocities, (O, 2).
        r2, taus: the disks' ρ² and τ, (O,).
        out: where to write dY/dt (same shape as ``Y``), or None for a new array.

    Returns:
        dY/dt (..., 10) (``out`` if given).
    """
    Y = np.asarray(Y, float)
    if out is None:
        out = np.empty(Y.shape)
    _field(np.moveaxis(Y, -1, 0), np.asarray(t, float), m, Jz, sig, cen, vel, r2, taus,
           np.moveaxis(out, -1, 0))
    return out


def _field(Z, tt, m, Jz, sig, cen, vel, r2, taus, out):
    """:func:`rhs` on component-major states Z (10, ...) into out (10, ...): the compiled
    ``_rhs_t`` expression by expression (same operations, same order)."""
    th = Z[2]
    u, u1, u2, r, r1, r2_, lam = Z[3], Z[4], Z[5], Z[6], Z[7], Z[8], Z[9]
    c = np.cos(th)
    s = np.sin(th)
    gx = np.zeros(np.shape(th))
    gy = np.zeros(np.shape(th))
    for j in range(len(cen)):  # the disks, in the compiled kernel's summation order
        cx, cy = cen[j]
        vx, vy = vel[j]
        dx = Z[0] - cx - tt * vx
        dy = Z[1] - cy - tt * vy
        f = dx * dx + dy * dy - r2[j]
        w = -2.0 * taus[j] / (f * f)
        gx += w * dx
        gy += w * dy
    ge = c * gx + s * gy
    gn = -s * gx + c * gy
    a = u2 - u * r * r
    b = 2.0 * u1 * r + u * r1
    out[0] = u * c
    out[1] = u * s
    out[2] = r
    out[3] = u1
    out[4] = u2
    out[5] = -lam * r / m + u1 * r * r + 2.0 * u * r * r1 + b * r + sig * u1 - ge / (2.0 * m)
    out[6] = r1
    out[7] = r2_
    out[8] = lam * u / Jz + sig * r1
    out[9] = m * (2.0 * u2 * r + 3.0 * u1 * r1 + u * r2_ + a * r - sig * u * r) + 0.5 * gn


def rk4(Y: np.ndarray, t0, h, steps: int, m: float, Jz: float, sig: float, cen: np.ndarray,
        vel: np.ndarray, r2: np.ndarray, taus: np.ndarray, grid: np.ndarray | None = None) -> np.ndarray:
    """``steps`` classical RK4 steps of all rows of ``Y`` together (in place).

    Args:
        Y: states (n, 10), overwritten by the states after ``steps`` steps.
        t0: start time of each row [s since T_0], scalar or (n,).
        h: step of each row [s], scalar or (n,).
        steps: the number of steps (the same for all rows).
        m, Jz, sig, cen, vel, r2, taus: the problem, as in :func:`rhs`.
        grid: None, or (n, steps + 1, 10) to receive every row's states after 0..steps steps.

    Returns:
        ``Y``.
    """
    n = Y.shape[0]
    t0 = np.broadcast_to(np.asarray(t0, float), (n,))
    h = np.broadcast_to(np.asarray(h, float), (n,))
    Z = np.ascontiguousarray(Y.T)  # component-major (10, n): contiguous component rows
    k1, k2, k3, k4, tmp = (np.empty_like(Z) for _ in range(5))
    hh = 0.5 * h
    h6 = h / 6.0
    keep = grid is not None and grid.shape[0] > 0
    if keep:
        grid[:, 0] = Y
    for k in range(steps):
        tn = t0 + k * h
        tm = tn + 0.5 * h
        _field(Z, tn, m, Jz, sig, cen, vel, r2, taus, k1)
        np.add(Z, hh * k1, out=tmp)
        _field(tmp, tm, m, Jz, sig, cen, vel, r2, taus, k2)
        np.add(Z, hh * k2, out=tmp)
        _field(tmp, tm, m, Jz, sig, cen, vel, r2, taus, k3)
        np.add(Z, h * k3, out=tmp)
        _field(tmp, tn + h, m, Jz, sig, cen, vel, r2, taus, k4)
        Z += h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if keep:
            grid[:, k + 1] = Z.T
    Y[...] = Z.T
    return Y


def grids(Y: np.ndarray, starts: np.ndarray, h: np.ndarray, steps: int, m: float, Jz: float, sig: float,
          cen: np.ndarray, vel: np.ndarray, r2: np.ndarray, taus: np.ndarray, grid: np.ndarray) -> None:
    """All intervals' stored grids at once: grid[j] (steps + 1, 10) = the RK4 states from
    Y[j] at starts[j] with step h[j] (what ``ShootingTrajectory`` gets from one ``_rk4``
    call per interval; ``Y`` is not modified)."""
    rk4(np.array(Y[: grid.shape[0]], float), starts, h, steps, m, Jz, sig, cen, vel, r2, taus, grid)


def flows(Y0: np.ndarray, starts: np.ndarray, durations: np.ndarray, steps: int, m: float, Jz: float,
          sig: float, cen: np.ndarray, vel: np.ndarray, r2: np.ndarray, taus: np.ndarray, jac: bool,
          eps: float, Phi: np.ndarray, dPhi: np.ndarray) -> None:
    """Twin of the compiled ``flows``: Phi[j] = Φ_j(Y0[j]), the RK4 flow from time starts[j]
    [s since T_0] over durations[j] in ``steps`` steps of durations[j]/steps, and with
    ``jac`` the Jacobians dPhi[j] (10×10) by central differences, column i from Y0[j] ± e
    in component i, e = eps·(1 + |Y0[j, i]|).

    All J intervals (and their 20 perturbed copies each) are stepped as one array.
    ``dPhi`` is not touched without ``jac``.
    """
    Y0 = np.asarray(Y0, float)
    J = Y0.shape[0]
    h = np.asarray(durations, float)[:J] / steps
    st = np.asarray(starts, float)[:J]
    if not jac:
        Y = Y0.copy()
        rk4(Y, st, h, steps, m, Jz, sig, cen, vel, r2, taus)
        Phi[:J] = Y
        return
    e = eps * (1.0 + np.abs(Y0))  # (J, 10): column i's step
    i = np.arange(NSTATE)
    B = np.repeat(Y0[:, None, :], 1 + 2 * NSTATE, axis=1)  # (J, 21, 10): y, y + e_i, y − e_i
    B[:, 1 + i, i] = Y0 + e
    B[:, 1 + NSTATE + i, i] = Y0 - e
    Y = B.reshape(J * (1 + 2 * NSTATE), NSTATE)
    rk4(Y, np.repeat(st, 1 + 2 * NSTATE), np.repeat(h, 1 + 2 * NSTATE), steps, m, Jz, sig, cen, vel, r2, taus)
    Phi[:J] = B[:, 0]
    # dPhi[j, a, i] = (y+_i[a] − y−_i[a]) / (2 e[j, i])
    dPhi[:J] = np.swapaxes(B[:, 1 : 1 + NSTATE] - B[:, 1 + NSTATE :], 1, 2) / (2.0 * e[:, None, :])


def knot_before(knots: np.ndarray, x) -> np.ndarray:
    """Twin of ``transcription.knot_before``, vectorised over x: the last k with knots[k] ≤ x,
    −1 if none (``np.searchsorted(knots, x, "right") − 1``; also −1 for a NaN x, as the
    compiled bisection gives)."""
    x = np.asarray(x, float)
    k = np.searchsorted(knots, x, "right") - 1
    return np.where(np.isnan(x), -1, k)


def dense(grid: np.ndarray, knots: np.ndarray, h: np.ndarray, t: np.ndarray, t_ref: float, m: float,
          Jz: float, sig: float, cen: np.ndarray, vel: np.ndarray, r2: np.ndarray, taus: np.ndarray,
          out: np.ndarray, dout: np.ndarray) -> None:
    """Twin of the compiled ``dense``: the states out[n] at times t[n] and their derivatives
    dout[n], by one RK4 step from the last grid point before t[n]. grid (J, steps+1, 10),
    knots (J+1,), h (J,) the substeps; t_ref = T_0 (the disks' time origin). Times outside
    [knots[0], knots[-1]] extrapolate from the first / last grid step, as compiled."""
    J = grid.shape[0]
    steps = grid.shape[1] - 1
    t = np.asarray(t, float)
    j = np.clip(knot_before(knots, t), 0, J - 1)
    q = np.floor((t - knots[j]) / h[j] + 1e-12)
    # a non-finite quotient: the compiled int() gives the most negative integer, clamped to 0
    k = np.clip(np.where(np.isfinite(q), q, 0.0), 0, steps - 1).astype(np.intp)
    tk = knots[j] + k * h[j]
    dt = t - tk
    y = grid[j, k]  # fancy indexing: a copy
    rk4(y, tk - t_ref, dt, 1, m, Jz, sig, cen, vel, r2, taus)
    out[: t.shape[0]] = y
    rhs(y, t - t_ref, m, Jz, sig, cen, vel, r2, taus, dout[: t.shape[0]])
