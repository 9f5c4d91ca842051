"""Dispatch of the direct method's hot paths to the compiled kernels of
:mod:`planner.kernels`.

The compiled path covers the four built-in groups (Rⁿ, SO(3), SE(2), SE(3)) with any
inertia, Sphere and ForbiddenOrientation obstacles; other obstacle types use the numpy reference
of :mod:`planner.discretisation` (the tests run both and compare). Setting the
environment variable ``PLANNER_KERNELS=numpy`` forces the reference everywhere.
"""

from __future__ import annotations

import os

import numba
import numpy as np

from . import kernels
from .interpolation import hermite_basis

_GROUP_IDS = {"Euclidean": kernels.EUCLIDEAN, "SO3": kernels.SO3, "SE2": kernels.SE2, "SE3": kernels.SE3}


def enabled() -> bool:
    """False when ``PLANNER_KERNELS=numpy`` is set."""
    return os.environ.get("PLANNER_KERNELS", "").lower() != "numpy"


def supports_space(space) -> bool:
    """True if the space's group operations have compiled kernels."""
    return enabled() and type(space).__name__ in _GROUP_IDS


def supports(problem) -> bool:
    """True if the problem's space and obstacles have compiled kernels (Sphere, and
    ForbiddenOrientation on SO(3)/SE(3))."""
    from .obstacles import ForbiddenOrientation, Sphere

    if not supports_space(problem.space):
        return False
    if any(ob.moving for ob in problem.obstacles):  # moving obstacles: the numpy reference
        return False
    rot = type(problem.space).__name__ in ("SO3", "SE3")
    return all(type(ob) is Sphere or (rot and type(ob) is ForbiddenOrientation) for ob in problem.obstacles)


def _coo(T: np.ndarray, tol: float = 0.0):
    """Coordinate list (indices, values) of the nonzero entries of a tensor."""
    idx = np.argwhere(np.abs(T) > tol)
    return np.ascontiguousarray(idx.astype(np.int64)), np.ascontiguousarray(T[tuple(idx.T)])


class SpaceConstants:
    """Per-space arrays the kernels read (built once and cached on the space)."""

    def __init__(self, space):
        m = space.metric
        self.gid = _GROUP_IDS[type(space).__name__]
        self.gi, self.gv = _coo(m.gamma)
        self.ri, self.rv = _coo(m.curvature_tensor)
        self.inertia = np.ascontiguousarray(m.inertia)
        self.cholT = np.ascontiguousarray(m.chol.T)


def space_constants(space) -> SpaceConstants:
    c = space.__dict__.get("_kernel_constants")
    if c is None:
        c = space._kernel_constants = SpaceConstants(space)
    return c


class ObstacleArrays:
    """The problem's obstacles as the kernels read them: spheres (centers, ρ², ρ, τ and
    their index in ``problem.obstacles``) and forbidden orientations (Q flat, ρ², ρ, τ,
    index)."""

    def __init__(self, problem):
        from .obstacles import Sphere

        obs = problem.obstacles
        sph = [(j, ob) for j, ob in enumerate(obs) if type(ob) is Sphere]
        ori = [(j, ob) for j, ob in enumerate(obs) if type(ob) is not Sphere]
        pd = problem.space.position_dim if sph else 0
        self.count = len(obs)
        self.centers = np.array([ob.center for _, ob in sph], dtype=float).reshape(len(sph), pd)
        self.r2 = np.array([ob.radius**2 for _, ob in sph], dtype=float)
        self.radii = np.array([ob.radius for _, ob in sph], dtype=float)
        self.taus = np.array([ob.tau for _, ob in sph], dtype=float)
        self.sidx = np.array([j for j, _ in sph], dtype=np.int64)
        self.Qs = np.array([ob.Q.reshape(-1) for _, ob in ori], dtype=float).reshape(len(ori), 9)
        self.rho2 = np.array([ob.radius**2 for _, ob in ori], dtype=float)
        self.rhos = np.array([ob.radius for _, ob in ori], dtype=float)
        self.otaus = np.array([ob.tau for _, ob in ori], dtype=float)
        self.oidx = np.array([j for j, _ in ori], dtype=np.int64)


def obstacle_arrays(problem) -> ObstacleArrays:
    """The problem's :class:`ObstacleArrays` (kept with it: :meth:`Problem.derived`)."""
    return problem.derived("kernel obstacles", ObstacleArrays)


_SCRATCH: dict = {}
_SCRATCH_MAX_BYTES = 64 * 2**20


def trim_scratch(max_bytes: int = _SCRATCH_MAX_BYTES, max_total: int = 4 * _SCRATCH_MAX_BYTES) -> None:
    """Drop the reused work arrays larger than ``max_bytes``, and all of them if together
    they exceed ``max_total`` (the direct solver calls this when it returns: the arrays of
    meshes up to ~6,000 intervals stay for the next solve, larger ones are released)."""
    for key in [k for k, a in _SCRATCH.items() if a.nbytes > max_bytes]:
        del _SCRATCH[key]
    if sum(a.nbytes for a in _SCRATCH.values()) > max_total:
        _SCRATCH.clear()


def scratch(name: str, shape: tuple, order: str = "C") -> np.ndarray:
    """A reused work array (uninitialised) for ``name`` and ``shape``. The direct method's
    Gauss–Newton blocks and banded matrix are rebuilt every few iterations, on each level
    of its coarse-to-fine ladder; allocating them afresh costs a page fault per 4 KiB
    (the allocator returns such blocks to the system), which on a virtual machine took
    about a third of a 0.01 s-step solve. One array per (name, shape): the levels of a
    ladder keep theirs. Contents are valid until the next call with the same name and
    shape; :func:`trim_scratch` releases the large ones."""
    key = (name, shape, order)
    a = _SCRATCH.get(key)
    if a is None:
        a = _SCRATCH[key] = np.empty(shape, order=order)
    return a


_BASIS_CACHE: dict = {}


def _unit_basis(tau: np.ndarray, order: int) -> np.ndarray:
    """Hermite basis at h = 1 (see :func:`planner.interpolation.hermite_basis`), cached."""
    key = (tau.tobytes(), order)
    B = _BASIS_CACHE.get(key)
    if B is None:
        if len(_BASIS_CACHE) > 64:
            _BASIS_CACHE.clear()
        B = _BASIS_CACHE[key] = np.ascontiguousarray(hermite_basis(tau, 1.0, order=order))
    return B


def flat_points(X: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(X.reshape(X.shape[0], -1), dtype=float)


_ANNOUNCED = False
#: True once this process found the kernels missing from numba's cache (its first solve
#: then includes their compilation; the solver notes it in SolverInfo.notes)
COMPILING = False


def _announce_compilation() -> None:
    """Say so on stderr, once per process, when the kernels are not in numba's disk cache
    yet (first use after installing or upgrading: compiling takes about 30 s)."""
    global _ANNOUNCED
    if _ANNOUNCED:
        return
    _ANNOUNCED = True
    try:  # numba's cache index (private API: only used for this message)
        cached = bool(kernels.evaluate._cache._cache_file._load_index())
    except Exception:
        return
    if not cached:
        import sys

        global COMPILING
        COMPILING = True
        print("planner: compiling the direct method's kernels (first use only, about 30 s; "
              "cached afterwards)", file=sys.stderr, flush=True)


def evaluate(problem, mesh, X, V, A, gradient: bool, hessian: bool, tau, weights):
    """The compiled :func:`planner.discretisation._evaluate` (same CurveEvaluation)."""
    from .evaluation import CurveEvaluation

    _announce_compilation()

    space = problem.space
    k = space_constants(space)
    n = space.dim
    M = mesh.num_intervals
    Q = tau.size
    ob = obstacle_arrays(problem)
    Xf = flat_points(X)
    V = np.ascontiguousarray(V, dtype=float)
    A = np.ascontiguousarray(A, dtype=float)
    chart = np.empty((M, 3, n))
    want = gradient or hessian
    grad = np.empty((M, 6 * n)) if want else np.empty((0, 0))
    hess = scratch("hessian", (M, 6 * n, 6 * n)) if hessian else np.empty((0, 0, 0))
    vq = np.empty((M, Q, n))
    w2q = np.empty((M, Q, n))
    pots = np.empty(len(problem.obstacles))
    args = (k.gid, Xf, V, A, mesh.h, _unit_basis(tau, 2), weights, k.gi, k.gv, k.ri, k.rv,
            k.inertia, k.cholT, float(problem.sigma), ob.centers, ob.r2, ob.taus, ob.sidx,
            ob.Qs, ob.rho2, ob.otaus, ob.oidx, want, hessian, chart, grad, hess, vq, w2q, pots)
    acc, vel, feasible = kernels.evaluate(*args, numba.get_num_threads())
    terms = {"acceleration": acc, "velocity": vel}
    pot_total = 0.0
    for j in range(len(problem.obstacles)):
        terms[f"obstacle {j}"] = float(pots[j])
        if np.isfinite(pots[j]):
            pot_total += float(pots[j])
    cost = acc + vel + pot_total if feasible else np.inf
    chart_t = (chart[:, 0], chart[:, 1], chart[:, 2])
    ev = CurveEvaluation(cost, terms, bool(feasible), None, vq, w2q, chart=chart_t)
    if want and feasible:
        ev.gradient = grad
        ev.matrix_builder = lambda: evaluate(problem, mesh, X, V, A, True, True, tau, weights).hessian
        if hessian:
            ev.hessian = hess
    return ev


def clearance(problem, mesh, X, V, A, samples_per_interval: int, chart) -> np.ndarray:
    """Compiled :func:`planner.discretisation.fine_clearance` (Sphere obstacles)."""
    space = problem.space
    k = space_constants(space)
    ob = obstacle_arrays(problem)
    tau = np.linspace(0.0, 1.0, samples_per_interval + 1)
    B0 = _unit_basis(tau, 0)[0]
    ch = np.ascontiguousarray(np.stack(chart, axis=1))
    return kernels.clearance_grid(k.gid, flat_points(X), np.ascontiguousarray(V, float),
                                  np.ascontiguousarray(A, float), mesh.h, ch, B0, ob.centers, ob.radii,
                                  ob.sidx, ob.Qs, ob.rhos, ob.oidx, ob.count, numba.get_num_threads())


def retract(space, X, V, A, c, alpha: float):
    """Compiled :func:`planner.direct._retract`."""
    k = space_constants(space)
    Xf = flat_points(X)
    Xn = np.empty_like(Xf)
    Vn = np.empty_like(V)
    An = np.empty_like(A)
    kernels.retract(k.gid, Xf, np.ascontiguousarray(V, float), np.ascontiguousarray(A, float),
                    np.ascontiguousarray(c, float), float(alpha), Xn, Vn, An)
    return Xn.reshape(X.shape), Vn, An


def curve_states(space, mesh, X, V, A, chart, t: np.ndarray):
    """Compiled ``Trajectory.state``: (x, v, v', D²x) at the times t (any shape)."""
    k_const = space_constants(space)
    shape = t.shape
    k, tau = mesh.locate(t.reshape(-1))
    Bt = np.ascontiguousarray(hermite_basis(tau, 1.0, order=2))
    T = k.size
    n = space.dim
    xo = np.empty((T, int(np.prod(space.point_shape))))
    vo = np.empty((T, n))
    ao = np.empty((T, n))
    w2o = np.empty((T, n))
    ch = np.ascontiguousarray(np.stack(chart, axis=1))
    kernels.curve_states(k_const.gid, flat_points(X), np.ascontiguousarray(V, float), np.ascontiguousarray(A, float),
                         mesh.h, ch, k.astype(np.int64), Bt, k_const.gi, k_const.gv, xo, vo, ao, w2o)
    return (xo.reshape(shape + space.point_shape), vo.reshape(shape + (n,)), ao.reshape(shape + (n,)),
            w2o.reshape(shape + (n,)))


def integrate(space, X: np.ndarray, xis: np.ndarray) -> np.ndarray:
    """Compiled ``space.compose(X, space.exp(xis))`` for stacks of points (K, …)."""
    Xf = flat_points(X)
    out = np.empty_like(Xf)
    kernels.integrate(space_constants(space).gid, Xf, np.ascontiguousarray(xis, dtype=float), out)
    return out.reshape(X.shape)
