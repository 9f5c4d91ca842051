"""Dispatch of the direct method's hot paths to the compiled kernels of
:mod:`planner.kernels`.

The compiled path covers the spaces that declare a ``kernel_id`` (the four built-in
groups Rⁿ, SO(3), SE(2), SE(3) with any inertia, and their subclasses such as the
Unicycle) and the obstacles that declare a ``kernel_kind`` ("sphere", and "orientation"
on a space with rotations), static ones only; the rest uses the numpy reference of
:mod:`planner.discretisation` (the tests run both and compare). Setting the environment
variable ``PLANNER_KERNELS=numpy`` forces the reference everywhere. The unicycle's
constrained transcription (:mod:`planner.constraint`) has kernels of its own
(:data:`CONSTRAINED_KERNELS`, with numpy twins), dispatched by
:func:`constrained_available` the same way.

The kernels are compiled once per installation, one signature each, into numba's disk
cache (later processes load them in a fraction of a second). On a first use
:func:`kernels_available` starts a background build (:func:`planner.kernels.start_build`,
detached processes, announced on stderr) and answers False until it is done: the dispatch
below then takes the numpy reference, which computes the same to rounding (the global
system's assembly, :mod:`planner.banded`, to the bit). ``PLANNER_COMPILE=wait`` compiles
in this process before the first call instead (:func:`planner.kernels.prepare`). Each call
picks its threads from its size and the idle cores (:func:`planner.kernels.thread_count`).
"""

from __future__ import annotations

import math
import contextlib
import os
import threading
import time
from collections.abc import MutableMapping

import numba
import numpy as np

from . import banded, kernels
from .evaluation import CurveEvaluation
from .interpolation import hermite_basis


#: the Newton matrix's evaluation time over the Gauss–Newton one's (measured at 187 SE(3)
#: intervals: 8.3 against 5.4 ms), for the thread choice
NEWTON_COST_RATIO = 1.6


def enabled() -> bool:
    """False when ``PLANNER_KERNELS=numpy`` is set."""
    return os.environ.get("PLANNER_KERNELS", "").lower() != "numpy"


def kernel_id(space):
    """The space's declared kernel id (``planner.kernels.EUCLIDEAN`` … ``SE3``), or None.
    Spaces declare it as the class attribute ``kernel_id``; subclasses inherit it."""
    return getattr(space, "kernel_id", None)


def supports_space(space) -> bool:
    """True if the space's group operations have compiled kernels and they are to be used
    now (:func:`kernels_available`: not while a background build compiles them)."""
    gid = kernel_id(space) if enabled() else None
    return gid is not None and kernels_available(gid)


def building(space) -> bool:
    """True if the space has compiled kernels but a background build is still compiling
    them (its solves use the numpy reference meanwhile)."""
    gid = kernel_id(space) if enabled() else None
    return gid is not None and not kernels_available(gid)


_AVAILABLE: dict = {}  # (group id, part) or "shared" -> whether its kernels are used (False: being built)
_LOOKED: dict = {}  # the same keys -> when _AVAILABLE was last looked at (time.monotonic)
_FIXED = threading.local()


@contextlib.contextmanager
def fixed_dispatch():
    """Within the block (a solve) this thread's dispatch does not look at a running build
    again: the whole solve takes one path (the numpy reference if it started on it), so
    its iterations do not depend on when the build ends."""
    outer = getattr(_FIXED, "answers", None)
    if outer is None:
        _FIXED.answers = {}
    try:
        yield
    finally:
        if outer is None:
            _FIXED.answers = None


def _available(key, look) -> bool:
    """The cached answer for ``key``, looked at again (``look()``) while False, at most every
    :data:`planner.kernels.BUILD_POLL_S` s; within :func:`fixed_dispatch` the block's first
    answer for ``key`` (even if another thread sees the build end meanwhile)."""
    fixed = getattr(_FIXED, "answers", None)
    if fixed is not None and key in fixed:
        return fixed[key]
    state = _AVAILABLE.get(key)
    if not state:
        now = time.monotonic()
        if state is None or now - _LOOKED[key] >= kernels.BUILD_POLL_S:
            _LOOKED[key] = now
            state = _AVAILABLE[key] = look()
    if fixed is not None:
        fixed[key] = state
    return state


def kernels_available(gid: int, part: str = "direct") -> bool:
    """Whether group ``gid``'s compiled kernels of ``part`` ("direct": the direct method's,
    :data:`planner.kernels.DIRECT_KERNELS`; "flow": the shooting method's,
    :data:`planner.kernels.FLOW_KERNELS`) are to be used now. True once they are compiled
    in this process or in numba's disk cache, and whenever this process is to compile
    them itself (``PLANNER_COMPILE=wait``, no disk cache, or a background build that
    failed). On a first use (a kernel missing from the cache) this starts a background
    build of both parts (:func:`planner.kernels.start_build`) and answers False until
    the cache holds this part's, looked at again every
    :data:`planner.kernels.BUILD_POLL_S` seconds between solves: the solves meanwhile
    use the numpy reference, which computes the same (to rounding)."""
    return _available((gid, part), lambda: _look(gid, part))


_PARTS = {"direct": kernels.DIRECT_KERNELS, "flow": kernels.FLOW_KERNELS}
#: what a group's build compiles: both parts
_BOTH_PARTS = {k: c for part in _PARTS.values() for k, c in part.items()}


def _group_build(gid: int) -> tuple:
    """(build id, kernels, announcement) of group ``gid``'s background build."""
    return gid, _BOTH_PARTS, f"the kernels for {_GROUP_NAMES[gid]}"


def background_builds() -> list:
    """Every background build the dispatch may start, as (build id, kernels
    ``{"module:name": cost}``, what it is announced as): the four groups' (the SE(3)
    examples' first) and the constrained transcription's."""
    return [_group_build(g) for g in (kernels.SE3, kernels.SO3, kernels.SE2, kernels.EUCLIDEAN)] + [
        (CONSTRAINED_BUILD, CONSTRAINED_KERNELS, _CONSTRAINED_WHAT)]


def _look(gid: int, part: str) -> bool:
    if (part == "direct" and gid in _READY) or kernels.compile_mode() == "wait":
        return True
    build_id, builds, what = _group_build(gid)
    return _look_build(_PARTS[part], build_id, builds, what, report=part == "direct")


def _look_build(needed: dict, build_id: int | str, builds: dict, what: str, report: bool = True) -> bool:
    """Whether the kernels ``needed`` (``{"module:name": cost}``) of build ``build_id`` are
    usable now: in the cache (said once if ``report``), or to be compiled in this process
    (no disk cache; this process's build ended without them); False while a build runs,
    or once this starts one (of ``builds``, announced as ``what``)."""
    cached = kernels.cached_state([f"{q}@{build_id}" for q in needed])
    if cached is None:  # no disk cache: a background build could not hand them over
        return True
    if cached:
        if report:
            kernels.build_finished(build_id)
        return True
    if kernels.build_running(build_id):
        return False
    if build_id in kernels._BUILDS:  # this process's build ended without them: compile here
        return True
    return not kernels.start_build(builds, build_id, what)


#: the kernels that do not depend on the group (the global system's assembly, the
#: helpers' waits)
_SHARED = tuple(f"{kernels.__name__}:{k}@{kernels.EUCLIDEAN}"
                for k in ("assemble_gradient", "_assemble_banded_chunks", "band_cholesky", "band_solve",
                          "_await_chunks", "_await_job"))
#: the build id of the shared kernels built alone (by a space without group kernels)
_SHARED_BUILD = -1


def _shared_available() -> bool:
    """:func:`kernels_available` for the shared kernels, which every group's build
    compiles: False only while a background build runs and they are not in the cache
    (a build of them alone is started if none runs)."""
    return _available("shared", _look_shared)


def _look_shared() -> bool:
    if kernels.compile_mode() == "wait" or kernels.cached_state(_SHARED) is not False:
        return True
    if any(kernels.build_running(g) for g in (*_GROUP_NAMES, _SHARED_BUILD)):
        return False
    if _SHARED_BUILD in kernels._BUILDS:
        return True
    costs = {k.split("@")[0]: kernels.DIRECT_KERNELS[k.split("@")[0]] for k in _SHARED}
    return not kernels.start_build(costs, _SHARED_BUILD, "the direct method's assembly kernels")


#: the constrained transcription's kernels (:mod:`planner.constraint`: the unicycle's
#: direct method, its SQP and its shooting method), with the CPU seconds compiling each
#: takes on a quiet 2.6 GHz core (a callee compiled by an earlier kernel costs less):
#: built as one group of their own, build id :data:`CONSTRAINED_BUILD`. Each has a numpy
#: twin (``transcription_reference``, ``sqp_reference``, ``shooting_reference``) that
#: the solves use while they are being built.
CONSTRAINED_KERNELS = {f"{__name__.rpartition('.')[0]}.constraint.{k}": c for k, c in (
    ("transcription:evaluate_kernel", 13.0), ("shooting:flows", 7.0), ("transcription:curve_kernel", 4.5),
    ("shooting:dense", 2.3), ("sqp:assemble_kkt", 1.6), ("sqp:kkt_scaling", 1.1), ("shooting:_rk4", 1.0),
    ("sqp:lagrangian_gradient", 0.4), ("sqp:local_forms", 0.3))}
#: the build id (lock, log, ``"module:name@id"`` keys) of :data:`CONSTRAINED_KERNELS`
CONSTRAINED_BUILD = "constrained"
_CONSTRAINED_WHAT = "the unicycle's kernels"
#: True once this process compiled the constrained kernels (``PLANNER_COMPILE=wait``)
COMPILED_CONSTRAINED = False


def constrained_available() -> bool:
    """Whether the constrained kernels (:data:`CONSTRAINED_KERNELS`) are to be used now,
    as :func:`kernels_available` for a group: False with ``PLANNER_KERNELS=numpy``, and
    while a background build compiles them (a first use starts it); with
    ``PLANNER_COMPILE=wait`` this process compiles them on the first look
    (:func:`planner.kernels.prepare`: two processes on two cores, a line on stderr)."""
    return enabled() and not numba.config.DISABLE_JIT and _available("constrained", _look_constrained)


def constrained_building() -> bool:
    """True if the constrained kernels are used but not now: a background build compiles
    them (not with ``PLANNER_KERNELS=numpy`` or ``NUMBA_DISABLE_JIT``, where the twins are
    the choice, not a wait)."""
    return enabled() and not numba.config.DISABLE_JIT and not constrained_available()


def constrained(compiled_impl, twin):
    """``compiled_impl`` (a module or function of compiled constrained kernels) if
    :func:`constrained_available`, else its numpy ``twin``."""
    return compiled_impl if constrained_available() else twin


def _look_constrained() -> bool:
    global COMPILED_CONSTRAINED
    what = _CONSTRAINED_WHAT
    if kernels.compile_mode() != "wait":
        use = _look_build(CONSTRAINED_KERNELS, CONSTRAINED_BUILD, CONSTRAINED_KERNELS, what)
        keys = [f"{q}@{CONSTRAINED_BUILD}" for q in CONSTRAINED_KERNELS]
        if not use or kernels.cached_state(keys) is True:
            return use
    # compiled in this process (wait mode, no disk cache, or a build that ended without
    # them): announced, two processes on two cores
    if kernels.prepare(CONSTRAINED_KERNELS, CONSTRAINED_BUILD, what):
        COMPILED_CONSTRAINED = True
    return True


def assemble_gradient(grad: np.ndarray, free: np.ndarray, out: np.ndarray) -> None:
    """:func:`planner.kernels.assemble_gradient` (compiled) or its numpy reference
    :func:`planner.banded.assemble_gradient`."""
    if enabled() and _shared_available():
        kernels.assemble_gradient(grad, free, out)
    else:
        banded.assemble_gradient(grad, free, out)


def assemble_banded(hess: np.ndarray, free: np.ndarray, damping: float, ab: np.ndarray, s: np.ndarray) -> None:
    """:func:`planner.kernels.assemble_banded` (compiled) or its numpy reference
    :func:`planner.banded.assemble_banded`."""
    if enabled() and _shared_available():
        kernels.assemble_banded(hess, free, damping, ab, s)
    else:
        banded.assemble_banded(hess, free, damping, ab, s)


def band_cholesky(ab: np.ndarray, b: int) -> tuple[np.ndarray, int]:
    """The Cholesky factor of the block-tridiagonal matrix (blocks b × b) in lower band
    storage ``ab`` (2b, N), in place where ab is Fortran-ordered float64:
    :func:`planner.kernels.band_cholesky` (compiled) or its reference, LAPACK's dpbtrf
    (:func:`planner.banded.band_cholesky`). Returns (factor, info): info 0, or j > 0 where
    the leading minor of order j is not positive definite."""
    if ab.shape[0] != 2 * b or ab.shape[1] % b:
        raise ValueError(f"band_cholesky: band {ab.shape} is not that of {b} × {b} blocks")
    if enabled() and _shared_available():
        if not (ab.flags.f_contiguous and ab.dtype == np.float64):
            ab = np.asfortranarray(ab, dtype=np.float64)
        return ab, int(kernels.band_cholesky(ab, int(b)))
    return banded.band_cholesky(ab, b)


def band_solve(cb: np.ndarray, b: int, rhs: np.ndarray) -> np.ndarray:
    """H⁻¹ rhs (a new array) from the factor of :func:`band_cholesky`:
    :func:`planner.kernels.band_solve` (compiled) or LAPACK's dpbtrs. Either factor
    serves either solve (the same lower band layout, with exact zeros outside H's
    blocks)."""
    if rhs.shape != (cb.shape[1],):
        raise ValueError(f"band_solve: right-hand side {rhs.shape} for a matrix of order {cb.shape[1]}")
    if enabled() and _shared_available():
        x = np.array(rhs, dtype=np.float64)
        kernels.band_solve(cb if cb.flags.f_contiguous else np.asfortranarray(cb), int(b), x)
        return x
    return banded.band_solve(cb, b, rhs)


def supports(problem) -> bool:
    """True if the problem's space and obstacles have compiled kernels: static obstacles
    that declare ``kernel_kind`` "sphere" (on a space with a position), or "orientation"
    on a space with rotations (SO(3), SE(3))."""
    if not supports_space(problem.space):
        return False
    rot = kernel_id(problem.space) in (kernels.SO3, kernels.SE3)
    for ob in problem.obstacles:
        kind = getattr(ob, "kernel_kind", None)
        if ob.moving or not (kind == "sphere" or (kind == "orientation" and rot)):
            return False
    return True


def _coo(T: np.ndarray, tol: float = 0.0):
    """Coordinate list (indices, values) of the nonzero entries of a tensor."""
    idx = np.argwhere(np.abs(T) > tol)
    return np.ascontiguousarray(idx.astype(np.int64)), np.ascontiguousarray(T[tuple(idx.T)])


def kernel_array(a, dtype=float) -> np.ndarray:
    """``a`` as the kernels take it: C-contiguous, of ``dtype``, writeable (a copy only if
    needed), so every call matches the kernel's one compiled signature."""
    a = np.ascontiguousarray(a, dtype=dtype)
    return a if a.flags.writeable else a.copy()


class SpaceConstants:
    """Per-space arrays the kernels read (built once and cached on the space)."""

    def __init__(self, space):
        m = space.metric
        self.gid = int(kernel_id(space))
        #: the group markers the kernels take (planner.kernels.group_markers)
        self.marks = kernels.group_markers(self.gid)
        self.gi, self.gv = _coo(m.gamma)
        self.ri, self.rv = _coo(m.curvature_tensor)
        self.inertia = kernel_array(m.inertia)


def space_constants(space) -> SpaceConstants:
    c = space.__dict__.get("_kernel_constants")
    if c is None:
        c = space._kernel_constants = SpaceConstants(space)
    return c


class ObstacleArrays:
    """The problem's obstacles as the kernels read them: spheres (centers, ρ², ρ, τ and
    their index in ``problem.obstacles``) and forbidden orientations (Q flat, ρ², ρ, τ,
    index), sorted by their declared ``kernel_kind``."""

    def __init__(self, problem):
        obs = problem.obstacles
        sph = [(j, ob) for j, ob in enumerate(obs) if getattr(ob, "kernel_kind", None) == "sphere"]
        ori = [(j, ob) for j, ob in enumerate(obs) if getattr(ob, "kernel_kind", None) == "orientation"]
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


class _ThreadScratch(MutableMapping):
    """The reused work arrays, one dict per Python thread (solves running at once in
    several threads never share a buffer)."""

    def __init__(self):
        self._local = threading.local()

    def _d(self) -> dict:
        d = getattr(self._local, "d", None)
        if d is None:
            d = self._local.d = {}
        return d

    def __getitem__(self, key):
        return self._d()[key]

    def __setitem__(self, key, value):
        self._d()[key] = value

    def __delitem__(self, key):
        del self._d()[key]

    def __iter__(self):
        return iter(self._d())

    def __len__(self):
        return len(self._d())


_SCRATCH = _ThreadScratch()
_SCRATCH_MAX_BYTES = 64 * 2**20


def trim_scratch(max_bytes: int = _SCRATCH_MAX_BYTES, max_total: int = 4 * _SCRATCH_MAX_BYTES) -> None:
    """Drop this thread's reused work arrays larger than ``max_bytes``, and all of them if
    together they exceed ``max_total`` (the direct solver calls this when it returns: the
    arrays of meshes up to ~6,000 intervals stay for the next solve, larger ones are
    released)."""
    d = _SCRATCH._d()
    for key in [k for k, a in d.items() if a.nbytes > max_bytes]:
        del d[key]
    if sum(a.nbytes for a in d.values()) > max_total:
        d.clear()


def scratch(name: str, shape: tuple, order: str = "C") -> np.ndarray:
    """A reused work array (uninitialised) for ``name`` and ``shape``. The direct method's
    Gauss–Newton blocks and banded matrix are rebuilt every few iterations, on each level
    of its coarse-to-fine ladder; allocating them afresh costs a page fault per 4 KiB
    (the allocator returns such blocks to the system), which on a virtual machine took
    about a third of a 0.01 s-step solve. One array per (name, shape): the levels of a
    ladder keep theirs. Contents are valid until the next call with the same name and
    shape in the same thread (each thread has its own); :func:`trim_scratch` releases the
    large ones."""
    d = _SCRATCH._d()
    key = (name, shape, order)
    a = d.get(key)
    if a is None:
        a = d[key] = np.empty(shape, order=order)
    return a


_BASIS_CACHE: dict = {}


def _unit_basis(tau: np.ndarray, order: int) -> np.ndarray:
    """Hermite basis at h = 1 (see :func:`planner.interpolation.hermite_basis`), cached."""
    key = (tau.tobytes(), order)
    B = _BASIS_CACHE.get(key)
    if B is None:
        if len(_BASIS_CACHE) > 64:
            _BASIS_CACHE.clear()
        B = _BASIS_CACHE[key] = kernel_array(hermite_basis(tau, 1.0, order=order))
    return B


def flat_points(X: np.ndarray) -> np.ndarray:
    return kernel_array(X.reshape(X.shape[0], -1))


#: True once this process compiled the kernels (its first solve then includes their
#: compilation; the solver notes it in SolverInfo.notes)
COMPILING = False
_READY: set = set()  # groups whose kernels this process has ready
_PENDING: set = set()
_LOCK = threading.Lock()
_PREPARING = threading.RLock()
_GROUP_NAMES = {kernels.EUCLIDEAN: "Rn", kernels.SO3: "SO(3)", kernels.SE2: "SE(2)", kernels.SE3: "SE(3)"}


def _use(k: SpaceConstants) -> None:
    """Before a kernel call on the space of constants ``k``: its group's kernels ready."""
    if k.gid not in _READY:
        with _LOCK:
            _PENDING.add(k.gid)
    _announce_compilation()


def _announce_compilation() -> None:
    """Make the direct method's kernels ready for the groups in use
    (:func:`planner.kernels.prepare`: loaded from numba's disk cache, or compiled on first
    use with a line on stderr and progress on the ``planner.kernels`` logger), noting in
    :data:`COMPILING` that this process compiled them. One thread prepares, the others
    wait for it."""
    global COMPILING
    if not _PENDING:
        return
    with _PREPARING:
        while _PENDING:
            gid = min(_PENDING)
            name = f"the direct method's kernels for {_GROUP_NAMES[gid]}"
            if kernels.prepare(kernels.DIRECT_KERNELS, gid, name):
                COMPILING = True
            _READY.add(gid)
            _PENDING.discard(gid)


def _evaluate_constants(problem, mesh, k: SpaceConstants, tau, weights) -> tuple:
    """The arguments of :func:`planner.kernels.evaluate` that do not change between the
    solver's evaluations on ``mesh`` (interval lengths, basis, weights, the space's and
    the obstacles' arrays, σ), kept with the mesh (one entry per problem and quadrature;
    rebuilt if the problem's space, obstacles or σ were replaced, as Problem.derived)."""
    cache = mesh.__dict__.setdefault("_kernel_constants", {})
    key = (id(problem), id(tau), id(weights))
    hit = cache.get(key)
    state = (problem, problem.space, problem.obstacles, tau, weights, float(problem.sigma), k)
    if hit is not None and all(a is b for a, b in zip(hit[0][:5], state[:5])) and hit[0][5:] == state[5:]:
        return hit[1]
    if len(cache) > 8:
        cache.clear()
    ob = obstacle_arrays(problem)
    const = (kernel_array(mesh.h), _unit_basis(tau, 2), kernel_array(weights), k.gi, k.gv, k.ri, k.rv, k.inertia,
             float(problem.sigma), ob.centers, ob.r2, ob.taus, ob.sidx, ob.Qs, ob.rho2, ob.otaus, ob.oidx)
    cache[key] = (state, const)
    return const


def evaluate(problem, mesh, X, V, A, gradient: bool, hessian: bool, tau, weights):
    """The compiled :func:`planner.discretisation._evaluate` (same CurveEvaluation)."""
    space = problem.space
    k = space_constants(space)
    _use(k)
    n = space.dim
    M = mesh.num_intervals
    Q = tau.size
    O = len(problem.obstacles)
    const = _evaluate_constants(problem, mesh, k, tau, weights)
    Xf = flat_points(X)
    V = kernel_array(V)
    A = kernel_array(A)
    chart = np.empty((M, 3, n))
    want = bool(gradient or hessian)
    kind = hessian if isinstance(hessian, str) else "newton"
    # the Newton terms only where a matrix is built (not in the line search's evaluations)
    newton = bool(hessian) and kind == "newton"
    grad = np.empty((M, 6 * n)) if want else _EMPTY2
    hess = scratch("hessian", (M, 6 * n, 6 * n)) if hessian else _EMPTY3
    # with Newton's matrix, the Gauss–Newton one too (the fallback, no second evaluation)
    gnh = scratch("gauss-newton", (M, 6 * n, 6 * n)) if hessian and newton else _EMPTY3
    vq = np.empty((M, Q, n))
    w2q = np.empty((M, Q, n))
    nchunk = kernels.chunk_count(M, 4)
    acc_c = np.empty(nchunk)
    vel_c = np.empty(nchunk)
    feas_c = np.empty(nchunk, dtype=np.bool_)
    pots_c = np.empty((nchunk, O))
    threads = kernels.thread_count(M * kernels.COST_US["chart"])
    kernels.run_chunks(kernels.chart_data, nchunk, (*k.marks, Xf, V, A, chart), threads)
    cost_us = M * kernels.COST_US["hessian" if hessian else ("gradient" if want else "energy")]
    if hessian and newton:
        cost_us *= NEWTON_COST_RATIO
    args = (*k.marks, Xf, V, A, *const, want, bool(hessian), newton, chart, grad, hess, gnh, vq, w2q,
            acc_c, vel_c, feas_c, pots_c)
    kernels.run_chunks(kernels.evaluate, nchunk, args, kernels.thread_count(cost_us))
    # the chunks' sums, correctly rounded (math.fsum: the same on every Python version and
    # for every chunking; cheaper than numpy's dispatch on these few entries)
    acc = math.fsum(acc_c.tolist())
    vel = math.fsum(vel_c.tolist())
    feasible = all(feas_c.tolist())
    pots = [math.fsum(col) for col in zip(*pots_c.tolist())] if O else []
    terms = {"acceleration": acc, "velocity": vel}
    pot_total = 0.0
    for j in range(O):
        terms[f"obstacle {j}"] = pots[j]
        if math.isfinite(pots[j]):
            pot_total += pots[j]
    cost = acc + vel + pot_total if feasible else np.inf
    chart_t = (chart[:, 0], chart[:, 1], chart[:, 2])
    ev = CurveEvaluation(cost, terms, feasible, None, vq, w2q, chart=chart_t)
    if want and feasible:
        ev.gradient = grad
        ev.matrix_builder = lambda: evaluate(problem, mesh, X, V, A, True, kind, tau, weights).hessian
        ev.matrix_kind = kind
        if hessian:
            ev.hessian = hess
            if newton:
                ev.gauss_newton = lambda: gnh
    return ev


_EMPTY2 = np.empty((0, 0))
_EMPTY3 = np.empty((0, 0, 0))


def clearance(problem, mesh, X, V, A, samples_per_interval: int, chart) -> np.ndarray:
    """Compiled :func:`planner.discretisation.fine_clearance`."""
    k = space_constants(problem.space)
    _use(k)
    ob = obstacle_arrays(problem)
    tau = np.linspace(0.0, 1.0, samples_per_interval + 1)
    B0 = _unit_basis(tau, 0)[0]
    M = mesh.num_intervals
    nchunk = kernels.chunk_count(M, 4)
    mins = np.empty((nchunk, ob.count))
    args = (*k.marks, flat_points(X), kernel_array(V), kernel_array(A), kernel_array(mesh.h), kernel_array(np.stack(chart, axis=1)), B0,
            ob.centers, ob.radii, ob.sidx, ob.Qs, ob.rhos, ob.oidx, mins)
    cost_us = M * tau.size * max(1, ob.count) * kernels.COST_US["clearance sample"]
    kernels.run_chunks(kernels.clearance_grid, nchunk, args, kernels.thread_count(cost_us))
    return np.min(mins, axis=0)


def interval_clearance(problem, mesh, X, V, A, samples_per_interval: int, chart, intervals: np.ndarray) -> np.ndarray:
    """The minimum signed clearance to each obstacle on each of the knot ``intervals``
    (indices into the mesh's) over the grid ``samples_per_interval`` times finer than the
    knots, shape (len(obstacles), len(intervals)): :func:`clearance`'s kernel on those
    intervals' data, one chunk per interval."""
    k = space_constants(problem.space)
    _use(k)
    ob = obstacle_arrays(problem)
    tau = np.linspace(0.0, 1.0, samples_per_interval + 1)
    B0 = _unit_basis(tau, 0)[0]
    sel = np.asarray(intervals, dtype=np.intp)
    nchunk = sel.size
    mins = np.empty((nchunk, ob.count))
    if nchunk == 0:
        return mins.T
    chart_sel = np.stack([c[sel] for c in chart], axis=1)
    args = (*k.marks, flat_points(X)[sel], kernel_array(V)[sel], kernel_array(A)[sel], kernel_array(mesh.h)[sel],
            chart_sel, B0, ob.centers, ob.radii, ob.sidx, ob.Qs, ob.rhos, ob.oidx, mins)
    cost_us = nchunk * tau.size * max(1, ob.count) * kernels.COST_US["clearance sample"]
    kernels.run_chunks(kernels.clearance_grid, nchunk, args, kernels.thread_count(cost_us))
    return mins.T


def speed_bound(h, V, A, chart, bernstein, basis_speed, basis_reach) -> np.ndarray:
    """Compiled :func:`planner.clearance_bound.speed_bound` (its constants passed in:
    ``bernstein`` (K, 5), ``basis_speed`` and ``basis_reach`` (5,)), shape (M,)."""
    out = np.empty(np.shape(h)[0])
    kernels.speed_bound(kernel_array(h), kernel_array(V), kernel_array(A), np.stack(chart, axis=1),
                        kernel_array(bernstein), kernel_array(basis_speed), kernel_array(basis_reach), out)
    return out


def retract(space, X, V, A, c, alpha: float):
    """Compiled :func:`planner.direct._retract`."""
    k = space_constants(space)
    _use(k)
    Xf = flat_points(X)
    V = kernel_array(V)
    Xn = np.empty(Xf.shape)
    Vn = np.empty(V.shape)
    An = np.empty(V.shape)
    kernels.retract(*k.marks, Xf, V, kernel_array(A), kernel_array(c), float(alpha), Xn, Vn, An)
    return Xn.reshape(X.shape), Vn, An


def curve_states(space, mesh, X, V, A, chart, t: np.ndarray):
    """Compiled ``Trajectory.state``: (x, v, v', D²x) at the times t (any shape)."""
    k_const = space_constants(space)
    _use(k_const)
    shape = t.shape
    k, tau = mesh.locate(t.reshape(-1))
    Bt = kernel_array(hermite_basis(tau, 1.0, order=2))
    T = k.size
    n = space.dim
    xo = np.empty((T, int(np.prod(space.point_shape))))
    vo = np.empty((T, n))
    ao = np.empty((T, n))
    w2o = np.empty((T, n))
    args = (*k_const.marks, flat_points(X), kernel_array(V), kernel_array(A), kernel_array(mesh.h), kernel_array(np.stack(chart, axis=1)),
            kernel_array(k, np.int64), Bt, k_const.gi, k_const.gv, xo, vo, ao, w2o)
    kernels.run_chunks(kernels.curve_states, kernels.chunk_count(T, 16), args,
                       kernels.thread_count(T * kernels.COST_US["curve sample"]))
    return (xo.reshape(shape + space.point_shape), vo.reshape(shape + (n,)), ao.reshape(shape + (n,)),
            w2o.reshape(shape + (n,)))


def difference(space, X0: np.ndarray, X1: np.ndarray) -> np.ndarray:
    """Compiled ``space.difference(X0, X1)`` = Log(X0⁻¹ X1) for stacks of points (K, …)."""
    if np.shape(X0) != np.shape(X1):
        raise ValueError(f"difference: stacks of shapes {np.shape(X0)} and {np.shape(X1)}")
    k = space_constants(space)
    _use(k)
    A = flat_points(X0)
    out = np.empty((A.shape[0], space.dim))
    kernels.difference(*k.marks, A, flat_points(X1), out)
    return out


def integrate(space, X: np.ndarray, xis: np.ndarray) -> np.ndarray:
    """Compiled ``space.compose(X, space.exp(xis))`` for stacks of points (K, …): the
    point update of :func:`retract` with α = 1 (the same arithmetic; the velocities it
    also updates are discarded)."""
    k = space_constants(space)
    _use(k)
    Xf = flat_points(X)
    K, n = Xf.shape[0], space.dim
    c = np.zeros((K, 3, n))
    c[:, 0] = np.reshape(xis, (K, n))
    Z = np.zeros((K, n))
    Xn = np.empty(Xf.shape)
    kernels.retract(*k.marks, Xf, Z, Z, c.reshape(-1), 1.0, Xn, np.empty((K, n)), np.empty((K, n)))
    return Xn.reshape(X.shape)
