r"""Signed distances between a robot's collision geometry and world shapes, their
gradients in the joint tangent space, and the barrier potential built on them.

Pairs
    Every *moving* robot collision geometry (parent joint ≠ 0) × every world obstacle
    (Sphere with a 3-D centre, Box, Cylinder; :mod:`planner.shapes`), robot-major: pair
    ``g·O + j`` is (moving geometry g, obstacle j); then the given self pairs (indices into
    the robot's ``collision_model.geometryObjects``). Geometries on the universe joint (a
    robot's base link) are left out of the world pairs: their distance to a world shape is
    a constant, and a base that rests on a table would otherwise make every configuration
    infinitely costly.

Geometry
    Robot meshes (coal BVH models) are replaced by their convex hulls (scipy's qhull;
    coal's own is not compiled in), which contain them: distances are conservative and
    GJK/EPA give a true signed distance (negative = penetration depth) with a smooth
    witness-point Jacobian. Primitive geometries are used as they are.

Signed distance and its gradient
    coal returns, for the pair (o1, o2), the signed distance d, witness points p1 ∈ o1,
    p2 ∈ o2 and the unit normal n pointing from o1 towards o2, with d = nᵀ(p2 − p1) both
    when separated and when penetrating (checked numerically in the tests). Here o1 is
    always the robot geometry (the first geometry of a self pair). To first order the
    witness features stay put, so for q ⊕ εη = pin.integrate(q, εη)

        ∂d/∂q · η = nᵀ (v(p2) − v(p1)),   v(p) = J_lin(p) η,

    J_lin(p) the linear Jacobian of the material point at p on its link: with
    pinocchio's WORLD-frame joint Jacobian J = [J_v; J_ω] of the link's joint (the
    spatial velocity at the world origin), v(p) = J_v η + (J_ω η) × p, i.e. the row
    nᵀ J_lin(p) = [n, p × n]ᵀ J. Equivalently (the LOCAL_WORLD_ALIGNED Jacobian at the
    joint's origin o) v(p) = v_o + ω × (p − o). For a world pair p2 is fixed:
    ∂d/∂q = −nᵀ J_lin(p1).

``margin`` shifts every distance: d = d_coal − margin (an inflated robot).

Barrier (influence distance D > 0)

    b(d) = (D − d)³ / (d D³)   for 0 < d < D,      b = 0 for d ≥ D,   b = +inf for d ≤ 0,
    b'(d)  = −(D − d)² (2d + D) / (d² D³),
    b''(d) = 2 (D − d)(d² + dD + D²) / (d³ D³)  ≥ 0,

    so b, b', b'' all vanish at d = D (C², the third derivative jumps), b ~ 1/d at the
    surface and b is convex on (0, D). The potential is V(q) = Σ_p τ_p b(d_p(q)),
    dV = Σ τ_p b'(d_p) D_p (a covector, (nv,)), and its Gauss–Newton Hessian
    H = Σ τ_p b''(d_p) D_pᵀ D_p (PSD; the dropped part τ b' ∇²d has no sign).

Broad phase
    Each robot geometry has a bounding sphere (centre c, radius r in its joint's frame;
    about its vertices for hulls and boxes). A world pair is queried only if it passes
    two tests, both vectorised over the pairs: the robot sphere against the obstacle's
    bounding sphere, (G, O) from one matrix product, then, for the survivors,
    dist(c, obstacle) − r − margin < D with the point-to-shape distance in closed form
    for spheres, boxes and cylinders. Self pairs: |c_a − c_b| − r_a − r_b − margin < D.
    Pairs that fail are beyond the influence distance: :meth:`RobotCollision.potential`
    reports their distance as +inf.

Accuracy
    Polytope (hull, box) and sphere pairs are exact to rounding; on a cylinder GJK stops
    at its tolerance (1e-12 here): d is then accurate to ~1e-12 m but the witness points
    and normal only to ~1e-6 (the gap of a curved support is quadratic in the direction
    error), and they depend slightly on coal's cached support guesses (call history), so
    the Jacobian rows of cylinder pairs are accurate to ~1e-6 relative, the others to
    ~1e-9.

Batched queries (P configurations Q at once)
    :meth:`~RobotCollision.potentials` (V, per-obstacle terms, dV, H: what
    :meth:`~RobotCollision.potential` gives point by point, to rounding),
    :meth:`~RobotCollision.clearances` (the exact minimum per obstacle and over the self
    pairs at each configuration), :meth:`~RobotCollision.min_clearances` (those minima
    over all the configurations), :meth:`~RobotCollision.colliding` and
    :meth:`~RobotCollision.all_clear` (d ≤ margin anywhere; the latter stops at the first
    configuration). They share one pipeline:

    1. forward kinematics of every configuration at once in numpy (revolute, prismatic,
       planar, spherical, free-flyer joints; other models point by point in Pinocchio);
    2. sphere bounds for all (configuration, pair) in a few array operations (world
       pairs (P, G, O) from one product);
    3. tighter lower bounds for the survivors: the robot geometry's support (exact over
       its vertices, first over a dozen balls covering them) along the direction from the
       obstacle's closest point to its sphere centre, or along the line of the two
       centres of a self pair: min_A u·a − max_B u·b ≤ d for any unit u, penetration
       included;
    4. bounds carried from a configuration where the pair was queried exactly, for
       trajectories: d less the Lipschitz bound Σ W_i |Δq_i| (lever arms of the joint
       chains), d less the largest displacement |ΔR c + Δt| + ‖ΔR‖_F r of the geometry
       between the two relative placements, and the separation along the normal found
       there (tight when the robot barely moved);
    5. coal's exact query (pin.computeDistance on the cached request/result of each pair,
       one pin.forwardKinematics + updateGeometryPlacements per configuration queried)
       only for the pairs that may matter: d < D for the potential (every 16th
       configuration anchors the Lipschitz bounds of those between), or, for the minima, a
       branch and bound — pairs in ascending lower bound, skipped once the bound reaches
       the best distance found for their (configuration,) obstacle (within 3e-13 m, so the
       minima are exact to that).

    Polytope and sphere pairs are then exact to rounding; cylinder pairs to GJK's
    tolerance (~1e-11 m, depending on coal's warm starts). coal's EPA is unreliable deep
    inside a cylinder (it may return −DBL_MAX or an over-deep penetration); bounds there
    follow geometry, not coal.

Moving spheres
    A Sphere with a ``velocity`` ċ (``moving``) is at c + ċ t at time t [s since T_0]:
    every query takes the configurations' times ``t`` (one per configuration for the
    batched ones, a scalar for one q; None = t = 0, the centres as given; ignored without
    moving spheres). Its pairs go through the same pipeline: the sphere bounds (1.–3.) use
    the centre at each configuration's time, coal's queries (5.) are made with the
    sphere's placement set there (``GeometryData.oMg`` after updateGeometryPlacements),
    and no bound is carried between configurations (4.: the sphere moves between them).
    Their pairs are named "obstacle j (moving sphere)". The distance's Jacobian is the
    static one (the centre does not depend on q).

An instance owns its pin.Data and pin.GeometryData (not thread-safe; one per process or
thread). It pickles by its constructor arguments (rebuilt on unpickling).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from typing import NamedTuple

import coal
import numpy as np
import pinocchio as pin

from .errors import ProblemError
from .obstacles import _positive
from .shapes import Box, Cylinder, coal_shape

__all__ = ["RobotCollision", "barrier", "convex_hull", "hull_of", "mesh_hull"]


def _cross(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Row-wise a × b into out, (A, 3) (np.cross costs ~10 µs of overhead per call)."""
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def barrier(d, D: float):
    """b(d), b'(d), b''(d) of the barrier (D − d)³ / (d D³) on 0 < d < D (0 beyond D,
    +inf / nan at d ≤ 0), vectorised over d."""
    d = np.asarray(d, dtype=float)
    D = float(D)
    D3 = D**3
    inside = (d > 0) & (d < D)
    b = np.zeros_like(d)
    b1 = np.zeros_like(d)
    b2 = np.zeros_like(d)
    if np.any(inside):
        x = d[inside]
        u = D - x
        b[inside] = u**3 / (x * D3)
        b1[inside] = -(u**2) * (2 * x + D) / (x * x * D3)
        b2[inside] = 2 * u * (x * x + x * D + D * D) / (x**3 * D3)
    bad = d <= 0
    if np.any(bad):
        b[bad] = np.inf
        b1[bad] = np.nan
        b2[bad] = np.nan
    return b, b1, b2


def _barrier_inside(d: np.ndarray, D: float):
    """barrier() for 0 < d < D (no masks)."""
    u = D - d
    s = 1.0 / (d * D**3)
    u2 = u * u
    b = u2 * u * s
    s = s / d
    b1 = -u2 * (2 * d + D) * s
    b2 = 2 * u * (d * d + d * D + D * D) * (s / d)
    return b, b1, b2


class _Hull(NamedTuple):
    """A convex hull built once (:func:`hull_of`)."""

    convex: coal.Convex  #: the hull for coal, triangles oriented outwards (shared: do not modify)
    vertices: np.ndarray  #: (n, 3) its vertices (read-only)
    equations: np.ndarray  #: (m, 4) qhull's facet planes [n, d], n·x + d ≤ 0 inside (read-only)


#: hulls by their points' content (robot meshes): a Robot's checks at load
#: (contained geometries, reference contacts) and every RobotCollision of it share one
#: build per mesh. Bounded; the oldest entries go first.
_HULLS: dict[bytes, _Hull] = {}
#: the vertex clusters of the support bounds, by the same kind of key
_CLUSTER_CACHE: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
_CACHE_SIZE = 1024


def _content_key(pts: np.ndarray, *extra) -> bytes:
    h = hashlib.blake2b(digest_size=20)
    h.update(repr((pts.shape,) + extra).encode())
    h.update(pts.tobytes())
    return h.digest()


def _remember(cache: dict, key: bytes, value):
    if len(cache) >= _CACHE_SIZE:
        cache.pop(next(iter(cache)))
    cache[key] = value
    return value


def hull_of(points: np.ndarray) -> _Hull:
    """The convex hull of points (N, 3): a coal.Convex, its vertices and facet planes,
    built once per point set (cached by content; qhull's QhullError for degenerate sets)."""
    pts = np.ascontiguousarray(points, dtype=float)
    key = _content_key(pts)
    hit = _HULLS.get(key)
    if hit is not None:
        return hit
    from scipy.spatial import ConvexHull

    hull = ConvexHull(pts)
    used = np.unique(hull.simplices)
    remap = -np.ones(len(pts), dtype=int)
    remap[used] = np.arange(len(used))
    verts = pts[used]
    tris = remap[hull.simplices]
    # orient each triangle along the facet's outward normal
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) < 0
    tris[flip] = tris[flip][:, [0, 2, 1]]
    vec = coal.StdVec_Vec3s()
    for v in verts:
        vec.append(v)
    tv = coal.StdVec_Triangle()
    for t in tris:
        tv.append(coal.Triangle(int(t[0]), int(t[1]), int(t[2])))
    verts.setflags(write=False)
    eq = np.array(hull.equations, dtype=float)
    eq.setflags(write=False)
    return _remember(_HULLS, key, _Hull(coal.Convex(vec, tv), verts, eq))


def convex_hull(points: np.ndarray) -> coal.Convex:
    """A coal.Convex of the convex hull of points (N, 3), triangles oriented outwards
    (:func:`hull_of`: built once per point set, the object shared)."""
    return hull_of(points).convex


def mesh_hull(geom) -> _Hull:
    """:func:`hull_of` a coal mesh's (BVH model's) vertices."""
    return hull_of(np.asarray(geom.vertices(), dtype=float))


def _geometry_points(geom) -> np.ndarray | None:
    """Points whose convex hull is the geometry (meshes, convex, boxes), or None."""
    if isinstance(geom, coal.BVHModelBase):
        return np.array(geom.vertices(), dtype=float)
    if isinstance(geom, coal.ConvexBase):
        return np.array(geom.points(), dtype=float)
    if isinstance(geom, coal.Box):
        h = np.asarray(geom.halfSide, dtype=float)
        s = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
        return s * h
    return None


#: vertex clusters per geometry for the coarse support bounds
_CLUSTERS = 12


def _clusters(points: np.ndarray, k: int = _CLUSTERS):
    """Balls (centres (K, 3), radii (K,)) covering the points (N, 3): k-means from a
    farthest-point start (deterministic); the points themselves (radius 0) if N ≤ k.
    Computed once per point set (cached by content; the arrays read-only)."""
    pts = np.ascontiguousarray(points, dtype=float)
    key = _content_key(pts, k)
    hit = _CLUSTER_CACHE.get(key)
    if hit is None:
        C, r = (np.array(x) for x in _k_means_balls(pts, k))  # copies: pts is the caller's
        C.setflags(write=False)
        r.setflags(write=False)
        hit = _remember(_CLUSTER_CACHE, key, (C, r))
    return hit


def _k_means_balls(pts: np.ndarray, k: int):
    if len(pts) <= k:
        return np.ascontiguousarray(pts), np.zeros(len(pts))
    idx = [int(np.argmax(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))]
    dmin = np.linalg.norm(pts - pts[idx[0]], axis=1)
    for _ in range(k - 1):
        idx.append(int(np.argmax(dmin)))
        dmin = np.minimum(dmin, np.linalg.norm(pts - pts[idx[-1]], axis=1))
    C = pts[idx].copy()
    for _ in range(20):
        lab = np.argmin(((pts[:, None, :] - C[None]) ** 2).sum(-1), axis=1)
        for j in range(k):
            if np.any(lab == j):
                C[j] = pts[lab == j].mean(axis=0)
    lab = np.argmin(((pts[:, None, :] - C[None]) ** 2).sum(-1), axis=1)
    r = np.array([np.linalg.norm(pts[lab == j] - C[j], axis=1).max(initial=0.0) for j in range(k)])
    used = np.array([np.any(lab == j) for j in range(k)])
    return np.ascontiguousarray(C[used]), r[used] * (1 + 1e-12) + 1e-15


def _bounding_sphere(geom) -> tuple[np.ndarray, float]:
    """A sphere (centre in the geometry's frame, radius) containing the geometry."""
    pts = _geometry_points(geom)
    if isinstance(geom, coal.Sphere):
        return np.zeros(3), float(geom.radius)
    if pts is None:
        geom.computeLocalAABB()
        c = np.array(geom.aabb_center, dtype=float)
        r = float(geom.aabb_radius)
    else:
        c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        r = float(np.max(np.linalg.norm(pts - c, axis=1)))
    swept = getattr(geom, "getSweptSphereRadius", None)
    if swept is not None:
        r += float(swept())
    return c, r * (1 + 1e-9) + 1e-12


# ---- forward kinematics at many configurations -----------------------------------------------
#: Pinocchio joint models whose placement the batched kinematics computes in numpy
_JOINT_KINDS = {
    "JointModelRX": "rev", "JointModelRY": "rev", "JointModelRZ": "rev",
    "JointModelRevoluteUnaligned": "rev",
    "JointModelRUBX": "rub", "JointModelRUBY": "rub", "JointModelRUBZ": "rub",
    "JointModelRevoluteUnboundedUnaligned": "rub",
    "JointModelPX": "prism", "JointModelPY": "prism", "JointModelPZ": "prism",
    "JointModelPrismaticUnaligned": "prism",
    "JointModelTranslation": "trans", "JointModelPlanar": "planar",
    "JointModelSpherical": "quat", "JointModelFreeFlyer": "ff",
}


_ONES3 = np.ones(3)  # row sums of (..., 3) arrays by matmul (faster than .sum(-1))
#: largest m·n·k of one matrix product: OpenBLAS starts threads above ~2^17, which on
#: small inner dimensions (k = 3) is several times slower once the cores are shared
_MM_WORK = 1 << 16


def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for a (..., m, k) and b (k, n) or (k,), in row blocks small enough that
    OpenBLAS stays on one thread."""
    n = b.shape[1] if b.ndim == 2 else 1
    lead = a.shape[:-1]
    a2 = a.reshape(-1, a.shape[-1])
    rows = max(1, _MM_WORK // (n * a.shape[-1]))
    if len(a2) <= rows:
        return a @ b
    out = np.empty((len(a2),) + b.shape[1:])
    for s in range(0, len(a2), rows):
        np.matmul(a2[s : s + rows], b, out=out[s : s + rows])
    return out.reshape(lead + b.shape[1:])


def _skew(u: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])


def _quat_matrices(xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices (P, 3, 3) of quaternions (P, 4) in Pinocchio's (x, y, z, w)
    order (Eigen's toRotationMatrix: unit quaternions assumed)."""
    x, y, z, w = xyzw.T
    R = np.empty((len(xyzw), 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


class _Kinematics:
    """World placements of every joint, oMi, at P configurations at once: rotations
    (njoints, P, 3, 3) and translations (njoints, P, 3), joint-major (joint 0 the
    identity).

    Revolute (aligned, unaligned, unbounded), prismatic, translation, planar, spherical
    and free-flyer joints are composed in numpy, all points together (about 0.3 µs per
    point for the Panda against ~5 µs for pin.forwardKinematics plus reading data.oMi
    from Python); a model with any other joint, or one that disagrees with Pinocchio on
    the check made at construction (3 configurations, 1e-9), is done point by point with
    pin.forwardKinematics. ``vectorised`` tells which.
    """

    def __init__(self, model: pin.Model):
        self.model = model
        self.data = model.createData()
        self.plan = self._make_plan(model)
        if self.plan is not None:
            rng = np.random.default_rng(0)
            q0 = pin.neutral(model)
            Q = np.array([pin.integrate(model, q0, 0.8 * rng.normal(size=model.nv))
                          for _ in range(3)])
            R, t = self._numpy(Q)
            R0, t0 = self._pinocchio(Q)
            tol = 1e-9 * (1 + np.abs(t0).max())
            if not (np.max(np.abs(R - R0)) < 1e-9 and np.max(np.abs(t - t0)) < tol):
                self.plan = None  # pragma: no cover - a joint convention not understood
        self.vectorised = self.plan is not None

    @staticmethod
    def _make_plan(model):
        data = model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model))
        plan = []
        for i in range(1, model.njoints):
            jm = model.joints[i]
            kind = _JOINT_KINDS.get(jm.shortname())
            if kind is None:
                return None
            Mp = model.jointPlacements[i]
            Rp, tp = np.array(Mp.rotation), np.array(Mp.translation)
            S = np.asarray(data.joints[i].S, dtype=float).reshape(6, -1)
            if kind in ("rev", "rub"):
                u = S[3:, 0]
                if np.abs(S[:3, 0]).max() > 1e-12 or abs(np.linalg.norm(u) - 1) > 1e-12:
                    return None
                K = _skew(u)
                cols = np.hstack([Rp, Rp @ K, Rp @ K @ K, tp[:, None]])  # (3, 10)
            elif kind == "prism":
                u = S[:3, 0]
                if np.abs(S[3:, 0]).max() > 1e-12 or abs(np.linalg.norm(u) - 1) > 1e-12:
                    return None
                cols = np.hstack([Rp, (Rp @ u)[:, None], tp[:, None]])  # (3, 5)
            else:
                cols = np.hstack([Rp, tp[:, None]])  # (3, 4)
            plan.append((i, int(model.parents[i]), kind, int(jm.idx_q), cols))
        return plan

    def placements(self, Q: np.ndarray):
        """(R, t) of every joint at the configurations Q (P, nq)."""
        return self._numpy(Q) if self.plan is not None else self._pinocchio(Q)

    def _pinocchio(self, Q: np.ndarray):
        model, data = self.model, self.data
        P, nj = len(Q), model.njoints
        R = np.empty((nj, P, 3, 3))
        t = np.empty((nj, P, 3))
        for p in range(P):
            pin.forwardKinematics(model, data, Q[p])
            Ms = np.array([M.np for M in data.oMi.tolist()])
            R[:, p] = Ms[:, :3, :3]
            t[:, p] = Ms[:, :3, 3]
        return R, t

    def _numpy(self, Q: np.ndarray):
        P, nj = len(Q), self.model.njoints
        R = np.empty((nj, P, 3, 3))
        t = np.empty((nj, P, 3))
        R[0] = np.eye(3)
        t[0] = 0.0
        for i, par, kind, iq, cols in self.plan:
            if par == 0:
                C = np.broadcast_to(cols, (P,) + cols.shape)
                tpar = 0.0
            else:
                C = _mm(R[par].reshape(3 * P, 3), cols).reshape(P, 3, cols.shape[1])
                tpar = t[par]
            B = C[:, :, :3]
            Ri, ti = R[i], t[i]
            if kind == "rev" or kind == "rub":
                if kind == "rev":
                    th = Q[:, iq]
                    s, c1 = np.sin(th), 1.0 - np.cos(th)
                else:
                    s, c1 = Q[:, iq + 1], 1.0 - Q[:, iq]
                np.multiply(C[:, :, 3:6], s[:, None, None], out=Ri)
                Ri += B
                Ri += c1[:, None, None] * C[:, :, 6:9]
                np.add(C[:, :, 9], tpar, out=ti)
            elif kind == "prism":
                Ri[:] = B
                ti[:] = C[:, :, 4] + tpar + C[:, :, 3] * Q[:, iq, None]
            elif kind == "trans":
                Ri[:] = B
                ti[:] = C[:, :, 3] + tpar + np.einsum("pij,pj->pi", B, Q[:, iq : iq + 3])
            elif kind == "planar":
                x, y, c, s = (Q[:, iq + k, None] for k in range(4))
                Ri[:, :, 0] = c * B[:, :, 0] + s * B[:, :, 1]
                Ri[:, :, 1] = c * B[:, :, 1] - s * B[:, :, 0]
                Ri[:, :, 2] = B[:, :, 2]
                ti[:] = C[:, :, 3] + tpar + x * B[:, :, 0] + y * B[:, :, 1]
            else:  # quat (spherical) or ff (free flyer: translation then quaternion)
                off = 3 if kind == "ff" else 0
                Ri[:] = B @ _quat_matrices(Q[:, iq + off : iq + off + 4])
                ti[:] = C[:, :, 3] + tpar
                if off:
                    ti += np.einsum("pij,pj->pi", B, Q[:, iq : iq + 3])
        return R, t


def _lipschitz(model, joints, centres, radii, first, second):
    """Per pair k (first[k], second[k] ≥ 0 or −1 for an obstacle) the weights W (P, nq)
    with |d(q) − d(q')| ≤ Σ_i W[k, i] |q_i − q'_i|: moving a revolute joint by Δθ moves a
    point at distance ρ from its axis by at most ρ|Δθ|, and ρ is at most the length of
    the chain from the joint to the geometry's bounding sphere (joint offsets, plus the
    range of any prismatic joint between) plus its radius; a prismatic joint moves it by
    |Δq|. Joints common to the pair's two chains move both rigidly. Pairs moved by any
    other joint: ok False."""
    nq = model.nq
    kind = {}
    for i in range(1, model.njoints):
        jm = model.joints[i]
        kd = _JOINT_KINDS.get(jm.shortname())
        kind[i] = kd if kd in ("rev", "prism") and jm.nq == 1 else None
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    off = np.array([np.linalg.norm(M.translation) for M in model.jointPlacements])
    for i in range(1, model.njoints):
        if kind[i] == "prism":
            iq = model.joints[i].idx_q
            bounded = np.isfinite(lo[iq]) and np.isfinite(hi[iq])
            off[i] += max(abs(lo[iq]), abs(hi[iq])) if bounded else np.inf

    def chain(x):
        """{joint: weight} of geometry x's chain (root excluded), None if unsupported."""
        path = [int(j) for j in model.supports[int(joints[x])] if j != 0]
        reach = np.linalg.norm(centres[x]) + radii[x]
        w = {}
        for n, i in enumerate(path):
            if kind[i] is None:
                return None
            w[i] = 1.0 if kind[i] == "prism" else reach + sum(off[m] for m in path[n + 1 :])
        return w

    cache = {}
    W = np.zeros((len(first), nq))
    ok = np.ones(len(first), dtype=bool)
    for k, (a, b) in enumerate(zip(first.tolist(), second.tolist())):
        for x in (a, b):
            if x >= 0 and x not in cache:
                cache[x] = chain(x)
        wa = cache[a]
        wb = cache[b] if b >= 0 else {}
        if wa is None or wb is None:
            ok[k] = False
            continue
        common = set(wa) & set(wb)
        for w in (wa, wb):
            for i, v in w.items():
                if i not in common:
                    W[k, model.joints[i].idx_q] += v
    ok &= np.isfinite(W).all(axis=1)
    W[~ok] = 0.0
    return W, ok


class RobotCollision:
    """Signed distances between a robot's collision geometries and world obstacles (and the
    robot's enabled self pairs), with gradients in the joint tangent space.

    Args:
        model: the robot's pin.Model.
        collision_model: its pin.GeometryModel (collision geometries).
        obstacles: world shapes: Sphere (3-D centre), Box, Cylinder.
        self_pairs: pairs (a, b) of indices into ``collision_model.geometryObjects``.
        influence: D [m] > 0, the barrier's influence distance.
        margin: subtracted from every distance [m] (≥ 0).
        self_tau: τ of the self pairs; default the mean τ of the world obstacles (1
            without any).

    See the module docstring for the pairs, the sign conventions and the barrier.
    """

    def __init__(
        self,
        model: pin.Model,
        collision_model: pin.GeometryModel,
        obstacles: Sequence,
        self_pairs: Sequence[tuple[int, int]] = (),
        influence: float = 0.2,
        margin: float = 0.0,
        self_tau: float | None = None,
    ):
        self._args = (model, collision_model, list(obstacles), [tuple(p) for p in self_pairs])
        self._self_tau_arg = self_tau
        influence = float(influence)
        if not np.isfinite(influence) or influence <= 0:
            raise ProblemError(f"influence: must be a finite distance > 0 [m], got {influence!r}")
        margin = float(margin)
        if not np.isfinite(margin) or margin < 0:
            raise ProblemError(f"margin: must be a finite distance >= 0 [m], got {margin!r}")
        self.influence = influence
        self.margin = margin
        self.model = model
        self.obstacles = list(obstacles)
        n_robot = len(collision_model.geometryObjects)

        gm = pin.GeometryModel()
        centres, radii, joints = [], [], []
        for go in collision_model.geometryObjects:
            g = go.copy()
            if isinstance(g.geometry, coal.BVHModelBase):
                g.geometry = mesh_hull(g.geometry).convex
            gm.addGeometryObject(g)
            c, r = _bounding_sphere(g.geometry)
            centres.append(g.placement.act(c))
            radii.append(r)
            joints.append(int(g.parentJoint))
        centres = np.array(centres).reshape(-1, 3)
        radii = np.array(radii)
        joints = np.array(joints, dtype=int)
        self._robot_names = [go.name for go in collision_model.geometryObjects]

        moving = np.flatnonzero(joints != 0)
        self._moving = moving
        O = len(self.obstacles)
        # obstacle data for the broad phase: local frame, half extents, kind
        self._ob_R = np.zeros((O, 3, 3))
        self._ob_t = np.zeros((O, 3))
        self._ob_h = np.zeros((O, 3))  # box half sides; cylinder (ρ, 0, L/2); sphere 0
        self._ob_round = np.zeros(O)  # sphere radius
        self._ob_cyl = np.zeros(O, dtype=bool)
        self._ob_v = np.zeros((O, 3))  # a moving sphere's velocity (0 for the others)
        ob_ids = []
        for j, ob in enumerate(self.obstacles):
            shape, M = coal_shape(ob, f"obstacles[{j}]")
            if getattr(ob, "moving", False):
                self._ob_v[j] = np.asarray(ob.velocity, dtype=float)
            self._ob_R[j] = M.rotation
            self._ob_t[j] = M.translation
            if isinstance(ob, Box):
                self._ob_h[j] = 0.5 * np.asarray(ob.size, dtype=float)
            elif isinstance(ob, Cylinder):
                self._ob_h[j] = (ob.radius, 0.0, 0.5 * ob.length)
                self._ob_cyl[j] = True
            else:
                self._ob_round[j] = ob.radius
            gid = gm.addGeometryObject(
                pin.GeometryObject(f"obstacle {j} ({ob.kind})", 0, 0, M, shape)
            )
            ob_ids.append(gid)
        self._ob_tau = np.array([ob.tau for ob in self.obstacles], dtype=float)
        # moving spheres: their indices, geometry ids, and a name that says so
        self._ob_moving = np.array([bool(getattr(ob, "moving", False)) for ob in self.obstacles], dtype=bool)
        self._mov_ob = np.flatnonzero(self._ob_moving)
        self._mov_gid = [int(ob_ids[j]) for j in self._mov_ob]
        kinds = [("moving " if m else "") + ob.kind for ob, m in zip(self.obstacles, self._ob_moving)]

        names, pair_ob, tau, first, second = [], [], [], [], []
        for g in moving:
            for j in range(O):
                gm.addCollisionPair(pin.CollisionPair(int(g), int(ob_ids[j])))
                names.append((self._robot_names[g], f"obstacle {j} ({kinds[j]})"))
                pair_ob.append(j)
                tau.append(self._ob_tau[j])
                first.append(g)
                second.append(-1)
        self_pairs = self._args[3]
        for k, (a, b) in enumerate(self_pairs):
            for v in (a, b):
                if not (isinstance(v, (int, np.integer)) and 0 <= v < n_robot):
                    raise ProblemError(
                        f"self_pairs[{k}]: {v!r} is not a geometry index (0..{n_robot - 1})"
                    )
            if a == b:
                raise ProblemError(f"self_pairs[{k}]: a geometry paired with itself ({a})")
            gm.addCollisionPair(pin.CollisionPair(int(a), int(b)))
            names.append((self._robot_names[a], self._robot_names[b]))
            pair_ob.append(-1)
            first.append(int(a))
            second.append(int(b))
        self.num_world_pairs = len(moving) * O
        self.num_pairs = len(names)
        self._names = names
        self._pair_ob = np.array(pair_ob, dtype=int)
        if self_tau is None:
            st = float(np.mean(self._ob_tau)) if O else 1.0
        else:
            st = _positive(self_tau, "self_tau")
        self._tau = np.array(tau + [st] * len(self_pairs), dtype=float)
        self._first = np.array(first, dtype=int)
        self._second = np.array(second, dtype=int)
        self._self_a = self._first[self.num_world_pairs :]
        self._self_b = self._second[self.num_world_pairs :]

        self._gmodel = gm
        self._data = model.createData()
        self._gdata = pin.GeometryData(gm)
        for req in self._gdata.distanceRequests:
            req.enable_signed_distance = True
            # GJK's stopping tolerance: on curved shapes (cylinders) the distance is as
            # accurate as this (polytopes and spheres are exact); 1e-12 keeps the
            # finite-difference noise of d below 1e-12 m at no measurable cost
            req.gjk_tolerance = 1e-12
            req.epa_tolerance = 1e-12
        self._oMi = self._data.oMi  # a live reference, indexed per call

        # bounding spheres in the joint frames, and the joints that move each geometry
        self._radii = radii
        self._joints = joints
        self._geom_range = np.arange(n_robot)
        self._centres_h = np.vstack([centres.T, np.ones((1, n_robot))])  # (4, N)
        self._cyl = np.flatnonzero(self._ob_cyl)
        mask = np.zeros((model.njoints, model.nv))
        for i in range(1, model.njoints):
            for s in model.supports[i]:
                if s == 0:
                    continue
                jm = model.joints[s]
                mask[i, jm.idx_v : jm.idx_v + jm.nv] = 1.0
        self._neg_support_first = -mask[joints[self._first]]
        second = np.where(self._second >= 0, joints[np.maximum(self._second, 0)], 0)
        self._support_second = mask[second] * (self._second >= 0)[:, None]
        self._sp_r = radii[self._self_a] + radii[self._self_b]
        # obstacles' bounding spheres (about their centres) for the first broad-phase stage
        cyl_r = np.hypot(self._ob_h[:, 0], self._ob_h[:, 2])
        box_r = np.linalg.norm(self._ob_h, axis=1)
        self._ob_bradius = np.where(self._ob_cyl, cyl_r, box_r) + self._ob_round
        self._ob_c2 = np.einsum("oi,oi->o", self._ob_t, self._ob_t)[None, :]
        self._thr2_bsphere = (
            influence + margin + self._ob_bradius[None, :] + radii[moving, None]
        ) ** 2 * (1 + 1e-9) + 1e-12
        self._r_w = np.repeat(radii[moving], O)  # (G·O,) robot-major
        self._ob_round_w = np.tile(self._ob_round, len(moving))
        # squared thresholds of the centre gaps for within = influence (a pair inside is
        # queried): gap < D + margin + r_robot + r_obstacle
        self._thr2_world = np.maximum(influence + margin + self._ob_round_w + self._r_w, 0.0) ** 2
        self._thr2_self = np.maximum(influence + margin + self._sp_r, 0.0) ** 2

        # ---- batched queries: kinematics, support vertices, Lipschitz constants ----------
        self._kin = _Kinematics(model)
        verts, rho = [], []
        for g in range(n_robot):
            go = gm.geometryObjects[g]
            geom = go.geometry
            swept = getattr(geom, "getSweptSphereRadius", None)
            sr = float(swept()) if swept is not None else 0.0
            pts = _geometry_points(geom)
            if isinstance(geom, coal.Sphere):
                pts, r = np.zeros((1, 3)), float(geom.radius) + sr
            elif pts is not None:  # hulls, convex, boxes: the vertices (rounded by sr)
                r = sr
            else:  # another primitive: its bounding sphere
                c0, r = _bounding_sphere(geom)
                pts = c0[None, :]
            R0, t0 = np.array(go.placement.rotation), np.array(go.placement.translation)
            verts.append(np.ascontiguousarray(pts @ R0.T + t0))  # in the joint's frame
            rho.append(r)
        # support bounds: the vertices (n, 3), and balls covering them ((K, 3), (K,))
        self._verts = [(v, None) for v in verts]
        self._clusters = [_clusters(v) for v in verts]
        self._verts_exact = np.array([len(v) <= _CLUSTERS for v in verts], dtype=bool)
        self._rho = np.array(rho)
        self._centres_j = centres  # bounding-sphere centres in the joint frames (N, 3)
        self._by_joint = []  # per joint: its geometries and their centres (3, n)
        for j in np.unique(joints):
            idx = np.flatnonzero(joints == j)
            self._by_joint.append((int(j), idx, np.ascontiguousarray(centres[idx].T)))
        # Lipschitz constants of every pair's distance in the joint coordinates:
        # |d(q) − d(q')| ≤ Σ_i W[k, i] |q_i − q'_i| (revolute and prismatic joints; a pair
        # that other joints move gets none: _lip_ok False)
        self._lip, self._lip_ok = _lipschitz(model, joints, centres, radii, self._first,
                                             self._second)
        # a moving sphere's pairs: no bound carried between configurations (the sphere
        # moves between them), only the per-configuration ones
        self._pair_moving = np.zeros(self.num_pairs, dtype=bool)
        self._pair_moving[: self.num_world_pairs] = np.tile(self._ob_moving, len(moving))
        self._lip_ok &= ~self._pair_moving
        self._lip[self._pair_moving] = 0.0
        self._n_moving = len(moving)
        self._pair_col = np.where(self._pair_ob < 0, O, self._pair_ob)

    # ---- bookkeeping ---------------------------------------------------------------------
    def __reduce__(self):
        model, cm, obstacles, self_pairs = self._args
        return (
            RobotCollision,
            (model, cm, obstacles, self_pairs, self.influence, self.margin, self._self_tau_arg),
        )

    def pair_names(self) -> list[tuple[str, str]]:
        """(robot geometry, "obstacle j (kind)") for the world pairs, (geometry a,
        geometry b) for the self pairs."""
        return list(self._names)

    def pair_obstacle(self) -> np.ndarray:
        """Index of each pair's world obstacle, −1 for a self pair."""
        return self._pair_ob.copy()

    def pair_tau(self) -> np.ndarray:
        """τ of each pair (the obstacle's; self pairs ``self_tau``)."""
        return self._tau.copy()

    def __repr__(self):
        return (
            f"RobotCollision({len(self._moving)} moving geometries x {len(self.obstacles)} "
            f"obstacles + {len(self._self_a)} self pairs, influence={self.influence}, "
            f"margin={self.margin})"
        )

    # ---- kinematics ----------------------------------------------------------------------
    def _q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise ProblemError(f"q: expected shape ({self.model.nq},), got {q.shape}")
        return q

    # ---- moving spheres ----------------------------------------------------------------------
    def _times(self, t, P: int):
        """The configurations' times (P,) [s since T_0], or None when nothing moves or t is
        None (every centre as given, t = 0)."""
        if t is None or not self._mov_ob.size:
            return None
        t = np.asarray(t, dtype=float).reshape(-1)
        if t.size == 1:
            return np.full(P, float(t[0]))
        if t.size != P:
            raise ProblemError(f"t: expected {P} times (one per configuration), got {t.size}")
        return t

    def _time(self, t):
        """A single configuration's time, or None (see :meth:`_times`)."""
        if t is None or not self._mov_ob.size:
            return None
        t = np.asarray(t, dtype=float).reshape(-1)
        if t.size != 1:
            raise ProblemError(f"t: expected one time, got {t.size}")
        return float(t[0])

    def _move_spheres(self, tt: float) -> None:
        """The moving spheres' placements (after updateGeometryPlacements, which puts them
        at their centres at t = 0) at time tt."""
        oMg = self._gdata.oMg
        for j, gid in zip(self._mov_ob.tolist(), self._mov_gid):
            oMg[gid] = pin.SE3(self._ob_R[j], self._ob_t[j] + tt * self._ob_v[j])

    def _sphere_centres(self, T: np.ndarray) -> np.ndarray:
        """The moving spheres' centres at the times T (P,), (P, n_moving, 3)."""
        m = self._mov_ob
        return self._ob_t[m][None] + T[:, None, None] * self._ob_v[m][None]

    def _centre_gaps2(self, cm: np.ndarray, T) -> np.ndarray:
        """Squared distances (P, G, O) between the moving geometries' bounding-sphere
        centres cm (P, G, 3) and the obstacles' centres, the moving spheres' at the times T
        (None: t = 0)."""
        g2 = _mm(cm * cm, _ONES3)[:, :, None] + self._ob_c2[None] - 2.0 * _mm(cm, self._ob_t.T)
        if T is not None:
            diff = cm[:, :, None, :] - self._sphere_centres(T)[:, None, :, :]
            g2[:, :, self._mov_ob] = np.einsum("pgsi,pgsi->pgs", diff, diff)
        return g2

    def _world_centres(self) -> np.ndarray:
        """World positions (N, 3) of every robot geometry's bounding-sphere centre at the
        current q in self._data."""
        # every joint's placement (tolist + .np: ~2 µs for the Panda, indexing oMi[i] is
        # ~4x slower), then M_{j(g)} c_g for all (j, g) in one product
        Ms = np.array([M.np for M in self._oMi.tolist()])  # (njoints, 4, 4)
        cw = (Ms.reshape(-1, 4) @ self._centres_h).reshape(len(Ms), 4, -1)
        return cw[self._joints, :3, self._geom_range]

    def _shape_gaps(self, c: np.ndarray, idx: np.ndarray, ob_t=None) -> np.ndarray:
        """Squared distance from the points c[g] to obstacle o, for the robot-major pair
        indices idx = g·O + o (the obstacle's rounding radius — a sphere's — not
        subtracted). Boxes and cylinders in closed form in their own frames. ``ob_t``: the
        obstacles' translations (O, 3) (default: at t = 0)."""
        gi, oi = np.divmod(idx, len(self.obstacles))
        ob_t = self._ob_t if ob_t is None else ob_t
        x = np.einsum("ai,aij->aj", c[gi] - ob_t[oi], self._ob_R[oi])
        e = np.abs(x)
        e -= self._ob_h[oi]
        np.maximum(e, 0.0, out=e)
        if self._cyl.size:
            cyl = self._ob_cyl[oi]
            if cyl.any():
                xc = x[cyl]
                rad = np.sqrt(xc[:, 0] ** 2 + xc[:, 1] ** 2)
                e[cyl, 0] = np.maximum(rad - self._ob_h[oi[cyl], 0], 0.0)
                e[cyl, 1] = 0.0
        return np.einsum("ai,ai->a", e, e)

    def _ob_t_at(self, tt):
        """The obstacles' translations (O, 3) at time tt (None: t = 0)."""
        return self._ob_t if tt is None else self._ob_t + tt * self._ob_v

    def _lower_bounds(self, t=None) -> np.ndarray:
        """Lower bounds (P,) of the coal distances at the current q (bounding spheres; a
        centre inside a shape counts its depth), the moving spheres at time t."""
        cw = self._world_centres()
        parts = []
        if self.num_world_pairs:
            gi, oi = np.divmod(np.arange(self.num_world_pairs), len(self.obstacles))
            xl, xs, depth = self._obstacle_local(cw[self._moving][gi], oi, self._ob_t_at(self._time(t))[oi])
            gap = np.sqrt(np.einsum("ai,ai->a", xl - xs, xl - xs)) - depth
            parts.append(gap - self._ob_round_w - self._r_w)
        if len(self._self_a):
            diff = cw[self._self_a] - cw[self._self_b]
            parts.append(np.sqrt(np.einsum("ai,ai->a", diff, diff)) - self._sp_r)
        return np.concatenate(parts) if parts else np.zeros(0)

    def _candidates(self, within: float, tt=None) -> np.ndarray:
        """Indices (ascending) of the pairs the broad phase cannot prove farther than
        ``within`` (margin included): first the robot spheres against the obstacles'
        bounding spheres, (G, O) in one product, then the survivors against the shapes
        themselves; the moving spheres at time tt (None: t = 0)."""
        cw = self._world_centres()
        ob_t = self._ob_t_at(tt)
        if within == self.influence:
            ts, tw, ts_self = self._thr2_bsphere, self._thr2_world, self._thr2_self
        else:
            ext = within + self.margin
            ts = ext + self._ob_bradius[None, :] + self._radii[self._moving, None]
            ts = np.maximum(ts, 0.0) ** 2
            tw = np.maximum(ext + self._ob_round_w + self._r_w, 0.0) ** 2
            ts_self = np.maximum(ext + self._sp_r, 0.0) ** 2
        out = []
        if self.num_world_pairs:
            c = cw[self._moving]
            c2 = self._ob_c2 if tt is None else np.einsum("oi,oi->o", ob_t, ob_t)[None, :]
            g2 = np.einsum("gi,gi->g", c, c)[:, None] + c2 - 2.0 * (c @ ob_t.T)
            idx = np.flatnonzero(g2 < ts)
            if idx.size:
                out.append(idx[self._shape_gaps(c, idx, ob_t) < tw[idx]])
        if len(self._self_a):
            diff = cw[self._self_a] - cw[self._self_b]
            gap2 = np.einsum("ai,ai->a", diff, diff)
            out.append(np.flatnonzero(gap2 < ts_self) + self.num_world_pairs)
        if not out:
            return np.zeros(0, dtype=int)
        return out[0] if len(out) == 1 else np.concatenate(out)

    def _narrow(self, pairs, want_points: bool):
        """coal queries of the given pairs: d (A,) (margin subtracted) and, if want_points,
        normals n (A, 3) from o1 to o2, witness points p1 (A, 3) on o1 and p2 (A, 3) on o2
        (p2 for self pairs only; world pairs do not need it). Needs updated geometry
        placements."""
        gm, gd = self._gmodel, self._gdata
        comp = pin.computeDistance
        A = len(pairs)
        d = np.empty(A)
        plist = pairs.tolist()
        if not want_points:
            for a, k in enumerate(plist):
                d[a] = comp(gm, gd, k).min_distance
            return d - self.margin, None, None, None
        n = np.empty((A, 3))
        p1 = np.empty((A, 3))
        p2 = np.zeros((A, 3))
        nw = self.num_world_pairs
        for a, k in enumerate(plist):
            res = comp(gm, gd, k)
            d[a] = res.min_distance
            n[a] = res.normal
            p1[a] = res.getNearestPoint1()
            if k >= nw:
                p2[a] = res.getNearestPoint2()
        return d - self.margin, n, p1, p2

    def _jacobian_rows(self, pairs, n, p1, p2) -> np.ndarray:
        """∂d/∂q rows (A, nv) from normals and witness points; needs data.J of q.

        World pair: −[n, p1 × n]ᵀ J restricted to the joints that move o1; self pair: plus
        [n, p2 × n]ᵀ J restricted to the joints that move o2 (J: WORLD-frame Jacobian).
        """
        J = self._data.J  # (6, nv)
        w = np.empty((len(pairs), 6))
        w[:, :3] = n
        _cross(p1, n, w[:, 3:])
        rows = w @ J
        rows *= self._neg_support_first[pairs]
        if len(pairs) and pairs[-1] >= self.num_world_pairs:
            s = pairs >= self.num_world_pairs
            ns = n[s]
            w2 = np.empty((len(ns), 6))
            w2[:, :3] = ns
            _cross(p2[s], ns, w2[:, 3:])
            rows[s] += (w2 @ J) * self._support_second[pairs[s]]
        return rows

    # ---- public queries ------------------------------------------------------------------
    def distances(self, q, t=None) -> np.ndarray:
        """Signed distances of every pair at q [m] (negative = penetration), exact (no
        broad phase), shape (P,), the moving spheres at time ``t`` [s since T_0] (None:
        t = 0)."""
        q = self._q(q)
        tt = self._time(t)
        pin.forwardKinematics(self.model, self._data, q)
        pin.updateGeometryPlacements(self.model, self._data, self._gmodel, self._gdata)
        if tt is not None:
            self._move_spheres(tt)
        d, *_ = self._narrow(np.arange(self.num_pairs), False)
        return d

    def distances_and_jacobians(self, q, within: float | None = None, t=None):
        """Signed distances d (P,) and their Jacobians D (P, nv):
        d(q ⊕ εη) = d + ε D η + o(ε), q ⊕ v = pin.integrate(q, v); the moving spheres at
        time ``t`` (their centres do not depend on q).

        With ``within`` set, pairs the broad phase proves farther than ``within`` are not
        queried: their d is +inf and their row of D zero.
        """
        q = self._q(q)
        tt = self._time(t)
        pin.computeJointJacobians(self.model, self._data, q)
        pin.updateGeometryPlacements(self.model, self._data, self._gmodel, self._gdata)
        if tt is not None:
            self._move_spheres(tt)
        if within is None:
            pairs = np.arange(self.num_pairs)
        else:
            pairs = self._candidates(float(within), tt)
        d = np.full(self.num_pairs, np.inf)
        Dq = np.zeros((self.num_pairs, self.model.nv))
        if len(pairs):
            da, n, p1, p2 = self._narrow(pairs, True)
            d[pairs] = da
            Dq[pairs] = self._jacobian_rows(pairs, n, p1, p2)
        return d, Dq

    def _zero(self, want: bool, d: np.ndarray):
        nv = self.model.nv
        if want:
            return 0.0, np.zeros(nv), np.zeros((nv, nv)), d
        return 0.0, None, None, d

    def potential(self, q, want: bool = True, t=None):
        """V = Σ_p τ_p b(d_p) and, if ``want``, dV (nv,) and the Gauss–Newton H (nv, nv),
        the moving spheres at time ``t`` (None: t = 0).

        Returns:
            (V, dV, H, d): d (P,) the signed distances, +inf for pairs the broad phase
            puts beyond the influence distance (not queried). If some d ≤ 0, V = inf and
            dV = H = None; without ``want`` dV = H = None.
        """
        q = self._q(q)
        tt = self._time(t)
        D = self.influence
        if want:
            pin.computeJointJacobians(self.model, self._data, q)
        else:
            pin.forwardKinematics(self.model, self._data, q)
        d = np.full(self.num_pairs, np.inf)
        pairs = self._candidates(D, tt) if self.num_pairs else np.zeros(0, dtype=int)
        if len(pairs) == 0:
            return self._zero(want, d)
        pin.updateGeometryPlacements(self.model, self._data, self._gmodel, self._gdata)
        if tt is not None:
            self._move_spheres(tt)
        da, n, p1, p2 = self._narrow(pairs, want)
        d[pairs] = da
        if da.min() <= 0:
            return np.inf, None, None, d
        near = np.flatnonzero(da < D)
        if len(near) < len(da):
            pairs, da = pairs[near], da[near]
            if want:
                n, p1, p2 = n[near], p1[near], p2[near]
        if len(pairs) == 0:
            return self._zero(want, d)
        tau = self._tau[pairs]
        b, b1, b2 = _barrier_inside(da, D)
        V = float(tau @ b)
        if not want:
            return V, None, None, d
        rows = self._jacobian_rows(pairs, n, p1, p2)
        dV = (tau * b1) @ rows
        H = rows.T @ ((tau * b2)[:, None] * rows)
        return V, dV, H, d

    # ---- batched queries ---------------------------------------------------------------------
    #: [m] subtracted from every broad-phase lower bound (rounding)
    _SLACK = 1e-13
    #: [m] the branch and bound skips a pair whose lower bound is within _TAU of the best
    #: distance found: the minima are exact to _TAU
    _TAU = 3e-13
    #: points x pairs per broad-phase block (bounds the temporaries to a few MB)
    _BLOCK = 1 << 18
    #: every _ANCHOR-th point anchors the Lipschitz bounds of the points between
    _ANCHOR = 16

    def _Qs(self, Q) -> np.ndarray:
        Q = np.asarray(Q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != self.model.nq:
            raise ProblemError(f"Q: expected shape (P, {self.model.nq}), got {Q.shape}")
        return np.ascontiguousarray(Q)

    def _blocks(self, P: int):
        """Blocks of points (start, stop), starts multiples of _ANCHOR."""
        width = max(self._n_moving * len(self.obstacles), len(self._self_a), 1)
        step = max(self._ANCHOR, (self._BLOCK // width) // self._ANCHOR * self._ANCHOR)
        for s in range(0, P, step):
            yield s, min(P, s + step)

    def _frames(self, Q: np.ndarray):
        """Joint placements R (nj, P, 3, 3), t (nj, P, 3) and the world positions (P, N, 3)
        of the bounding-sphere centres."""
        R, t = self._kin.placements(Q)
        P = len(Q)
        c = np.empty((P, len(self._joints), 3))
        for j, idx, X in self._by_joint:  # X (3, n): the centres in the joint's frame
            Y = _mm(R[j].reshape(3 * P, 3), X).reshape(P, 3, -1).transpose(0, 2, 1)
            c[:, idx] = Y + t[j][:, None, :]
        return R, t, c

    def _support_min(self, g: np.ndarray, U: np.ndarray, exact: bool) -> np.ndarray:
        """A lower bound of min over geometry g[a] (in its joint's frame) of U[a]·x, (A,):
        exact (over its vertices) or, without ``exact``, over its vertex clusters
        (min_k U·c_k − r_k, a dozen balls instead of ~150 vertices)."""
        out = np.empty(len(g))
        if not len(g):
            return out
        pts = self._verts if exact else self._clusters
        order = np.argsort(g, kind="stable")
        gs = g[order]
        cut = np.flatnonzero(gs[1:] != gs[:-1]) + 1
        for s, e in zip(np.r_[0, cut].tolist(), np.r_[cut, len(g)].tolist()):
            V, r = pts[gs[s]]  # points (n, 3) and, for the clusters, radii (n,)
            step = max(16, _MM_WORK // (3 * len(V)))
            for b in range(s, e, step):
                idx = order[b : min(e, b + step)]
                x = V @ U[idx].T  # (n, A): the minimum over axis 0 is the fast one
                if r is not None:
                    x -= r[:, None]
                out[idx] = x.min(axis=0)
        return out

    def _support_lb(self, g, U, base, cutoff):
        """base + min_g U·x: the cluster bound, refined over the vertices where it does
        not exceed cutoff (scalar or (A,)); geometries of few vertices are exact at once."""
        v = base + self._support_min(g, U, False)
        ref = np.flatnonzero((v <= cutoff) & ~self._verts_exact[g])
        if ref.size:
            v[ref] = base[ref] + self._support_min(g[ref], U[ref], True)
        return v

    def _obstacle_local(self, x: np.ndarray, o: np.ndarray, ot=None):
        """Points x (A, 3) in obstacle o's frame: xl, the closest point xs of the core
        (box, cylinder; a sphere's centre) in that frame, and the depth (A,) of the points
        inside the core (distance to its boundary; 0 outside). ``ot``: the obstacles'
        translations per item (A, 3) (default: at t = 0)."""
        xl = np.einsum("ai,aij->aj", x - (self._ob_t[o] if ot is None else ot), self._ob_R[o])
        h = self._ob_h[o]
        xs = np.clip(xl, -h, h)
        depth = np.maximum(np.min(h - np.abs(xl), axis=1), 0.0)
        if self._cyl.size:
            cyl = self._ob_cyl[o]
            if cyl.any():
                xc = xl[cyl]
                rad = np.hypot(xc[:, 0], xc[:, 1])
                rho = h[cyl, 0]
                scale = np.where(rad > rho, rho / np.maximum(rad, 1e-300), 1.0)
                xs[cyl, 0] = xc[:, 0] * scale
                xs[cyl, 1] = xc[:, 1] * scale
                depth[cyl] = np.maximum(np.minimum(rho - rad, h[cyl, 2] - np.abs(xc[:, 2])), 0.0)
        return xl, xs, depth

    def _world_lb(self, R, t, c, p, gl, o, cutoff, T=None) -> np.ndarray:
        """Lower bounds of the world pairs (moving geometry gl, obstacle o) at points p
        (margin included): the robot geometry's support along the direction u from the
        obstacle's point closest to its bounding-sphere centre, min_A u·a − max_B u·b, at
        least the sphere-to-shape bound. Bounds above ``cutoff`` may be left looser. T: the
        points' times (moving spheres; None: t = 0)."""
        g = self._moving[gl]
        ot = self._ob_t[o] if T is None else self._ob_t[o] + T[p][:, None] * self._ob_v[o]
        xl, xs, depth = self._obstacle_local(c[p, g], o, ot)
        diff = xl - xs
        dist = np.sqrt(np.einsum("ai,ai->a", diff, diff))
        # the bounding sphere against the shape (a centre inside it: minus its depth)
        lb = dist - depth - self._radii[g] - self._ob_round[o] - (self.margin + self._SLACK)
        ok = np.flatnonzero((dist > 1e-9) & (lb <= cutoff))
        if ok.size:
            go, oo, po = g[ok], o[ok], p[ok]
            Ro = self._ob_R[oo]
            u = np.einsum("aij,aj->ai", Ro, diff[ok] / dist[ok, None])  # obstacle -> robot
            j = self._joints[go]
            ul = np.einsum("aji,aj->ai", R[j, po], u)
            pstar = np.einsum("aij,aj->ai", Ro, xs[ok]) + ot[ok]
            base = np.einsum("ai,ai->a", u, t[j, po] - pstar)
            base -= self._rho[go] + self._ob_round[oo] + (self.margin + self._SLACK)
            cut = cutoff[ok] if np.ndim(cutoff) else cutoff
            lb[ok] = np.maximum(lb[ok], self._support_lb(go, ul, base, cut))
        return lb

    def _self_lb(self, R, t, c, p, s, cutoff) -> np.ndarray:
        """Lower bounds of the self pairs s at points p (margin included): the two
        supports along the line of the bounding-sphere centres, at least the sphere
        bound. Bounds above ``cutoff`` may be left looser."""
        a, b = self._self_a[s], self._self_b[s]
        diff = c[p, a] - c[p, b]
        dist = np.sqrt(np.einsum("ai,ai->a", diff, diff))
        lb = dist - self._sp_r[s] - (self.margin + self._SLACK)
        ok = np.flatnonzero((dist > 1e-9) & (lb <= cutoff))
        if ok.size:
            ao, bo, po = a[ok], b[ok], p[ok]
            u = diff[ok] / dist[ok, None]  # b -> a
            ja, jb = self._joints[ao], self._joints[bo]
            ua = np.einsum("aji,aj->ai", R[ja, po], u)
            ub = np.einsum("aji,aj->ai", R[jb, po], -u)
            base = np.einsum("ai,ai->a", u, t[ja, po] - t[jb, po])
            base -= self._rho[ao] + self._rho[bo] + (self.margin + self._SLACK)
            cut = cutoff[ok] if np.ndim(cutoff) else cutoff
            # coarse on both sides, then the exact a side, then the exact b side
            va = self._support_min(ao, ua, False)
            vb = self._support_min(bo, ub, False)
            ref = np.flatnonzero((base + va + vb <= cut) & ~self._verts_exact[ao])
            va[ref] = self._support_min(ao[ref], ua[ref], True)
            ref = np.flatnonzero((base + va + vb <= cut) & ~self._verts_exact[bo])
            vb[ref] = self._support_min(bo[ref], ub[ref], True)
            lb[ok] = np.maximum(lb[ok], base + va + vb)
        return lb

    def _sphere_items(self, c, cutoff: float, world: bool = True, selfp: bool = True, T=None):
        """(point, pair) of the pairs whose bounding spheres are within cutoff (margin
        included) at the block's points (times T: the moving spheres' centres): world pairs
        from one (P, G, O) product."""
        ext = cutoff + self.margin + self._SLACK
        O = len(self.obstacles)
        ps, ks = [], []
        if world and self.num_world_pairs:
            g2 = self._centre_gaps2(np.take(c, self._moving, axis=1), T)
            thr = ext + self._ob_bradius[None, :] + self._radii[self._moving, None]
            p, gl, o = np.nonzero(g2 <= np.where(thr > 0, thr * thr, -1.0))
            ps.append(p)
            ks.append(gl * O + o)
        if selfp and len(self._self_a):
            diff = np.take(c, self._self_a, axis=1) - np.take(c, self._self_b, axis=1)
            gap2 = _mm(diff * diff, _ONES3)
            thr = ext + self._sp_r
            p, s = np.nonzero(gap2 <= np.where(thr > 0, thr * thr, -1.0)[None, :])
            ps.append(p)
            ks.append(s + self.num_world_pairs)
        if not ps:
            z = np.zeros(0, dtype=int)
            return z, z
        return np.concatenate(ps), np.concatenate(ks)

    def _near_items(self, R, t, c, cutoff: float, world: bool = True, selfp: bool = True, T=None):
        """(point, pair, lower bound) of the pairs whose lower bound is ≤ cutoff at the
        block's points (times T): spheres first, then the support bounds of the survivors."""
        p, k = self._sphere_items(c, cutoff, world, selfp, T)
        lb = self._tight_lb(R, t, c, p, k, np.full(len(p), float(cutoff)), T)
        keep = lb <= cutoff
        return p[keep], k[keep], lb[keep]

    def _distances_at(self, Q, p, k, T=None) -> np.ndarray:
        """Exact d (margin included) of the items (global point p, pair k), p sorted; T:
        the points' times (None: t = 0)."""
        model, data, gm, gd = self.model, self._data, self._gmodel, self._gdata
        fk, upd, comp = pin.forwardKinematics, pin.updateGeometryPlacements, pin.computeDistance
        out = []
        cur = -1
        for pp, kk in zip(p.tolist(), k.tolist()):
            if pp != cur:
                fk(model, data, Q[pp])
                upd(model, data, gm, gd)
                if T is not None:
                    self._move_spheres(T[pp])
                cur = pp
            out.append(comp(gm, gd, kk).min_distance)
        return np.array(out) - self.margin

    def _coherent_items(self, Q, s, e, R, t, c, cutoff: float, T=None):
        """(block point, pair) of the pairs at points s..e whose distance may be < cutoff.

        Every _ANCHOR-th point is an anchor: its pairs that pass the sphere test are
        queried exactly (those below cutoff are returned); the distances there bound the
        pairs at the points between through the Lipschitz constants in q (the sphere
        bound at the anchor stands in for a pair not queried there), the support bounds
        then test what remains. Along a trajectory most pairs are settled by the anchors;
        for unrelated points the anchors cost one exact query per pair every _ANCHOR
        points (a moving sphere's pairs have no Lipschitz bound: the support bounds only).
        R, t, c: the block's frames; T: all the points' times (None: t = 0)."""
        n = e - s
        Tb = None if T is None else T[s:e]
        p, k = self._sphere_items(c, cutoff, T=Tb)
        if not len(p):
            return p, k
        step = self._ANCHOR
        at = (p % step) == 0  # blocks start at multiples of step
        pa, ka = p[at], k[at]
        order = np.argsort(pa, kind="stable")
        pa, ka = pa[order], ka[order]
        da = self._distances_at(Q, pa + s, ka, T)
        rows = np.arange(0, n, step)
        val = self._pair_table(*self._sphere_bounds(c[rows], T=None if Tb is None else Tb[rows]))
        val[pa // step, ka] = da
        # the points between the anchors
        pr, kr = p[~at], k[~at]
        lo = pr // step
        W, ok = self._lip[kr], self._lip_ok[kr]
        Qb = Q[s:e]
        Qa = Qb[rows]
        lip = val[lo, kr] - np.einsum("ai,ai->a", W, np.abs(Qb[pr] - Qa[lo]))
        h = np.flatnonzero(lo + 1 < len(rows))
        if h.size:
            hi = lo[h] + 1
            v = val[hi, kr[h]] - np.einsum("ai,ai->a", W[h], np.abs(Qb[pr[h]] - Qa[hi]))
            lip[h] = np.maximum(lip[h], v)
        keep = ~ok | (lip <= cutoff)
        pr, kr = pr[keep], kr[keep]
        lb = self._tight_lb(R, t, c, pr, kr, np.full(len(pr), float(cutoff)), Tb)
        keep = lb <= cutoff
        near = da < cutoff
        return np.concatenate([pa[near], pr[keep]]), np.concatenate([ka[near], kr[keep]])

    def _sphere_bounds(self, c, world: bool = True, selfp: bool = True, T=None):
        """Sphere lower bounds (margin included): world (P, G, O), self (P, S) (None when
        not asked for or without pairs); T: the points' times (moving spheres)."""
        lw = ls = None
        if world and self.num_world_pairs:
            g2 = self._centre_gaps2(np.take(c, self._moving, axis=1), T)
            lw = np.sqrt(np.maximum(g2, 0.0))
            lw -= self._ob_bradius[None, None, :] + self._radii[self._moving, None][None]
            lw -= self.margin + self._SLACK
        if selfp and len(self._self_a):
            diff = np.take(c, self._self_a, axis=1) - np.take(c, self._self_b, axis=1)
            ls = np.sqrt(_mm(diff * diff, _ONES3)) - self._sp_r - (self.margin + self._SLACK)
        return lw, ls

    def _pair_table(self, lw, ls) -> np.ndarray:
        """The sphere bounds as a (P, num_pairs) table (+inf for the parts not computed)."""
        P = len(lw) if lw is not None else len(ls)
        out = np.full((P, self.num_pairs), np.inf)
        if lw is not None:
            out[:, : self.num_world_pairs] = lw.reshape(P, -1)
        if ls is not None:
            out[:, self.num_world_pairs :] = ls
        return out

    def _tight_lb(self, R, t, c, p, k, cutoff, T=None):
        """Centre-direction support bounds of the items (block point p, pair k; T the
        points' times)."""
        lb = np.empty(len(p))
        nw, O = self.num_world_pairs, len(self.obstacles)
        w = np.flatnonzero(k < nw)
        if w.size:
            gl, o = np.divmod(k[w], O)
            lb[w] = self._world_lb(R, t, c, p[w], gl, o, cutoff[w], T)
        s = np.flatnonzero(k >= nw)
        if s.size:
            lb[s] = self._self_lb(R, t, c, p[s], k[s] - nw, cutoff[s])
        return lb

    def _separation(self, R, t, p, k, u, cutoff):
        """min over o1 of u·x − max over o2 of u·x for the items (point p with placements R,
        t; pair k; unit directions u (A, 3) pointing from o2 to o1), margin included: a
        lower bound of d along any direction (tight along the normal)."""
        nw, O = self.num_world_pairs, len(self.obstacles)
        out = np.empty(len(p))
        w = np.flatnonzero(k < nw)
        if w.size:
            gl, o = np.divmod(k[w], O)
            g = self._moving[gl]
            j = self._joints[g]
            uw = u[w]
            ul = np.einsum("aji,aj->ai", R[j, p[w]], uw)
            uo = np.einsum("aji,aj->ai", self._ob_R[o], uw)
            h = self._ob_h[o]
            sup = np.einsum("ai,ai->a", np.abs(uo), h)
            cyl = self._ob_cyl[o]
            if cyl.any():
                hc, uc = h[cyl], uo[cyl]
                sup[cyl] = hc[:, 0] * np.hypot(uc[:, 0], uc[:, 1]) + hc[:, 2] * np.abs(uc[:, 2])
            base = np.einsum("ai,ai->a", uw, t[j, p[w]] - self._ob_t[o]) - sup
            base -= self._rho[g] + self._ob_round[o] + (self.margin + self._SLACK)
            out[w] = self._support_lb(g, ul, base, cutoff[w])
        s = np.flatnonzero(k >= nw)
        if s.size:
            a, b = self._self_a[k[s] - nw], self._self_b[k[s] - nw]
            ja, jb = self._joints[a], self._joints[b]
            us = u[s]
            ua = np.einsum("aji,aj->ai", R[ja, p[s]], us)
            ub = np.einsum("aji,aj->ai", R[jb, p[s]], -us)
            base = np.einsum("ai,ai->a", us, t[ja, p[s]] - t[jb, p[s]])
            base -= self._rho[a] + self._rho[b] + (self.margin + self._SLACK)
            va = self._support_min(a, ua, False)
            vb = self._support_min(b, ub, False)
            cut = cutoff[s]
            ref = np.flatnonzero((base + va + vb <= cut) & ~self._verts_exact[a])
            va[ref] = self._support_min(a[ref], ua[ref], True)
            ref = np.flatnonzero((base + va + vb <= cut) & ~self._verts_exact[b])
            vb[ref] = self._support_min(b[ref], ub[ref], True)
            out[s] = base + va + vb
        return out

    def _make_hints(self, rec, R, t):
        """Hints from recorded queries [(pair, point, world normal, d)]: sorted by (pair,
        point), the normal kept in the world frame for world pairs and in the frame of the
        first geometry's joint for self pairs (so that it follows the robot)."""
        if not rec:
            return None
        k = np.array([r[0] for r in rec])
        p = np.array([r[1] for r in rec])
        n = np.array([r[2] for r in rec])
        d = np.array([r[3] for r in rec])
        order = np.lexsort((p, k))
        k, p, n, d = k[order], p[order], n[order], d[order]
        s = np.flatnonzero(k >= self.num_world_pairs)
        if s.size:
            ja = self._joints[self._self_a[k[s] - self.num_world_pairs]]
            n[s] = np.einsum("aji,aj->ai", R[ja, p[s]], n[s])
        return (k, p, n, d) + self._relative_pose(R, t, p, k)

    def _relative_pose(self, R, t, i, k):
        """Placement (A, 3, 3), (A, 3) that moves the second geometry of the pairs k at
        the frame rows i, seen from the first: a world pair's robot joint in the world;
        a self pair's second joint in the first joint's frame."""
        nw = self.num_world_pairs
        Rr = np.empty((len(i), 3, 3))
        tr = np.empty((len(i), 3))
        w = np.flatnonzero(k < nw)
        if w.size:
            j = self._joints[self._first[k[w]]]
            Rr[w] = R[j, i[w]]
            tr[w] = t[j, i[w]]
        s = np.flatnonzero(k >= nw)
        if s.size:
            ja, jb = self._joints[self._first[k[s]]], self._joints[self._second[k[s]]]
            Ra = R[ja, i[s]]
            Rr[s] = np.matmul(Ra.transpose(0, 2, 1), R[jb, i[s]])
            tr[s] = np.einsum("aji,aj->ai", Ra, t[jb, i[s]] - t[ja, i[s]])
        return Rr, tr

    def _moved(self, k) -> tuple[np.ndarray, np.ndarray]:
        """Bounding sphere (centre in its joint's frame, radius) of the geometry that
        _relative_pose moves for the pairs k."""
        g = np.where(k < self.num_world_pairs, self._first[k], self._second[k])
        return self._centres_j[g], self._radii[g]

    def _hint_lb(self, Q, p, k, hints, cutoff, R, t):
        """Lower bounds from the queries of the same pair at the hinted points just before
        and after each item (p global point indices; −inf without a hint), the largest
        of: their distances less the Lipschitz bound of the change in q; their distances
        less the largest displacement of the moving geometry between the two relative
        placements, |ΔR c + Δt| + ‖ΔR‖_F r; and (where those leave the bound below
        cutoff) the separation along the nearer one's normal. R, t: the joint placements
        at every point."""
        out = np.full(len(p), -np.inf)
        if hints is None or not len(p):
            return out
        hk, hp, hn, hd, hR, ht = hints
        span = len(Q) + 1
        hkey = hk.astype(np.int64) * span + hp
        key = k.astype(np.int64) * span + p
        i = np.searchsorted(hkey, key)
        big = np.iinfo(np.int64).max
        lo = np.clip(i - 1, 0, len(hk) - 1)
        hi = np.clip(i, 0, len(hk) - 1)
        dlo = np.where(hk[lo] == k, np.abs(hp[lo] - p), big)
        dhi = np.where(hk[hi] == k, np.abs(hp[hi] - p), big)
        if self._mov_ob.size:  # a moving sphere's distance elsewhere bounds nothing here
            mv = self._pair_moving[k]
            dlo[mv] = big
            dhi[mv] = big
        if not np.any(np.minimum(dlo, dhi) < big):
            return out
        ip = p
        W, ok = self._lip[k], self._lip_ok[k]
        c, r = self._moved(k)
        Rp, tp = self._relative_pose(R, t, ip, k)
        for h, dh in ((lo, dlo), (hi, dhi)):
            sel = np.flatnonzero(dh < big)
            if not sel.size:
                continue
            hs = h[sel]
            lip = np.einsum("ai,ai->a", W[sel], np.abs(Q[p[sel]] - Q[hp[hs]]))
            bound = hd[hs] - np.where(ok[sel], lip, np.inf)
            dR = Rp[sel] - hR[hs]
            v = np.einsum("aij,aj->ai", dR, c[sel]) + tp[sel] - ht[hs]
            disp = np.sqrt(np.einsum("ai,ai->a", v, v))
            disp += np.sqrt(np.einsum("aij,aij->a", dR, dR)) * r[sel]
            bound = np.maximum(bound, hd[hs] - disp)
            out[sel] = np.maximum(out[sel], bound)
        h = np.where(dhi < dlo, hi, lo)
        has = np.flatnonzero((np.minimum(dlo, dhi) < big) & (out < cutoff))
        if not has.size:
            return out
        inv = ip[has]
        kk, n = k[has], hn[h[has]]
        u = -n  # coal's normal points from o1 to o2; u from o2 to o1
        s = np.flatnonzero(kk >= self.num_world_pairs)
        if s.size:
            ja = self._joints[self._self_a[kk[s] - self.num_world_pairs]]
            u[s] = -np.einsum("aij,aj->ai", R[ja, inv[s]], n[s])
        out[has] = np.maximum(out[has], self._separation(R, t, inv, kk, u, cutoff[has]))
        return out

    def _branch_and_bound(self, Q, p, k, key, lb, best, arg, record=None, T=None):
        """Exact minima by key over items sorted by (key, lb): within a key the items are
        queried in ascending lower bound until the bound comes within _TAU of the best
        distance found. best, arg (flat by key): updated in place (distance, point).
        ``record``: a list that receives (pair, point, normal) of every query. T: the
        points' times (None: t = 0)."""
        A = len(p)
        if not A:
            return
        model, data, gm, gd = self.model, self._data, self._gmodel, self._gdata
        fk, upd, comp = pin.forwardKinematics, pin.updateGeometryPlacements, pin.computeDistance
        margin, tau = self.margin, self._TAU
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        pl, kl, lbl = p.tolist(), k.tolist(), lb.tolist()
        cur = -1
        for s0, e0 in zip(starts.tolist(), np.r_[starts[1:], A].tolist()):
            kk = int(key[s0])
            b, ba = float(best[kk]), int(arg[kk])
            for a in range(s0, e0):
                if lbl[a] >= b - tau:
                    break
                pp = pl[a]
                if pp != cur:
                    fk(model, data, Q[pp])
                    upd(model, data, gm, gd)
                    if T is not None:
                        self._move_spheres(T[pp])
                    cur = pp
                res = comp(gm, gd, kl[a])
                v = res.min_distance - margin
                if record is not None:
                    record.append((kl[a], pp, res.normal.copy(), v))
                if v < b:
                    b, ba = v, pp
            best[kk], arg[kk] = b, ba

    def _point_minima(self, Q, s, R, t, c, lw, ls, rows, best, arg, hints, record, frames, T=None):
        """Per-point branch and bound at the block's rows (block point indices; the block
        starts at point s): one query per (point, column) at its smallest sphere bound,
        then the other pairs whose bounds (hints, centre direction) stay below the best.
        frames: the (R, t) of all the points; T: all the points' times."""
        O = len(self.obstacles)
        ncol = O + 1
        nw = self.num_world_pairs
        sp, sk = [], []
        if lw is not None:
            g = np.argmin(lw[rows], axis=1)  # (R, O)
            pr, o = np.indices(g.shape)
            sp.append(rows[pr.ravel()])
            sk.append(g.ravel() * O + o.ravel())
        if ls is not None:
            sp.append(rows)
            sk.append(np.argmin(ls[rows], axis=1) + nw)
        sp, sk = np.concatenate(sp), np.concatenate(sk)
        skey = (sp + s) * ncol + self._pair_col[sk]
        order = np.argsort(skey, kind="stable")
        sp, sk, skey = sp[order], sk[order], skey[order]
        self._branch_and_bound(Q, sp + s, sk, skey, np.full(len(sp), -np.inf), best, arg, record, T)
        # the other pairs below the best of their (point, column)
        bw = best.reshape(-1, ncol)
        ps, ks = [], []
        if lw is not None:
            sub = lw[rows] < bw[rows + s, None, :O] - self._TAU
            g = sk[sk < nw] // O if O else np.zeros(0, dtype=int)
            sub[np.repeat(np.arange(len(rows)), O), g, np.tile(np.arange(O), len(rows))] = False
            pr, gl, o = np.nonzero(sub)
            ps.append(rows[pr])
            ks.append(gl * O + o)
        if ls is not None:
            sub = ls[rows] < bw[rows + s, O, None] - self._TAU
            sub[np.arange(len(rows)), sk[sk >= nw] - nw] = False
            pr, si = np.nonzero(sub)
            ps.append(rows[pr])
            ks.append(si + nw)
        p, k = np.concatenate(ps), np.concatenate(ks)
        if not len(p):
            return
        key = (p + s) * ncol + self._pair_col[k]
        cut = best[key] - self._TAU
        lb = self._pair_table(*(x[rows] if x is not None else None for x in (lw, ls)))
        lb = lb[np.searchsorted(rows, p), k]
        if hints is not None:
            lb = np.maximum(lb, self._hint_lb(Q, p + s, k, hints, cut, *frames))
            keep = lb < cut
            p, k, key, lb, cut = p[keep], k[keep], key[keep], lb[keep], cut[keep]
        lb = np.maximum(lb, self._tight_lb(R, t, c, p, k, cut, None if T is None else T[s:]))
        keep = lb < cut
        p, k, key, lb = p[keep], k[keep], key[keep], lb[keep]
        order = np.lexsort((lb, key))
        self._branch_and_bound(Q, p[order] + s, k[order], key[order], lb[order], best, arg, record, T)

    def clearances(self, Q, t=None) -> np.ndarray:
        """Exact minimum signed distance [m] per obstacle at each configuration, (P,
        n_obstacles + 1), the last column over the self pairs (+inf where a column has no
        pairs): the per-obstacle minima of :meth:`distances` (to 1e-12), by branch and
        bound. At each configuration the pair of smallest sphere bound of each column is
        queried; another pair is queried only if its lower bound is below the best
        distance found for its column. Every 8th configuration goes first, and the normals
        found there bound the same pairs at the configurations between (tight where the
        robot moves little: trajectories). ``t`` (P,): the configurations' times, where
        the moving spheres are (None: t = 0)."""
        Q = self._Qs(Q)
        P, O = len(Q), len(self.obstacles)
        T = self._times(t, P)
        ncol = O + 1
        best = np.full(P * ncol, np.inf)
        arg = np.full(P * ncol, -1)
        if P == 0 or self.num_pairs == 0:
            return best.reshape(P, ncol)
        Rg, tg, cg = self._frames(Q)
        for s, e in self._blocks(P):
            R, tb, c = Rg[:, s:e], tg[:, s:e], cg[s:e]
            lw, ls = self._sphere_bounds(c, T=None if T is None else T[s:e])
            rows = np.arange(e - s)
            first = rows[::8]
            rec = []
            self._point_minima(Q, s, R, tb, c, lw, ls, first, best, arg, None, rec, (Rg, tg), T)
            rest = rows[rows % 8 != 0]
            if rest.size:
                hints = self._make_hints(rec, Rg, tg)
                self._point_minima(Q, s, R, tb, c, lw, ls, rest, best, arg, hints, None, (Rg, tg), T)
        return best.reshape(P, ncol)

    def min_clearances(self, Q, pairs: str = "all", t=None):
        """The smallest exact signed distance [m] per obstacle over all the configurations
        (the last entry over the self pairs; +inf without pairs), and the index of the
        configuration where it occurs (−1 without pairs): ``clearances(Q).min(axis=0)``
        (to 1e-12) by one branch and bound over every (configuration, pair), so that only
        pairs whose lower bound is below the best distance found anywhere are queried.
        ``pairs``: "all", "world" (the self entry is then +inf) or "self"; ``t`` (P,) the
        configurations' times (moving spheres; None: t = 0)."""
        world, selfp = self._pair_selection(pairs)
        Q = self._Qs(Q)
        P, O = len(Q), len(self.obstacles)
        T = self._times(t, P)
        ncol = O + 1
        nw = self.num_world_pairs
        best = np.full(ncol, np.inf)
        arg = np.full(ncol, -1)
        world = world and nw > 0
        selfp = selfp and len(self._self_a) > 0
        if P == 0 or not (world or selfp):
            return best, arg
        rec = []
        items = []
        Rg, tg, cg = self._frames(Q)
        for s, e in self._blocks(P):
            Tb = None if T is None else T[s:e]
            lw, ls = self._sphere_bounds(cg[s:e], world, selfp, Tb)
            # seeds: per column the (point, pair) of the block with the smallest sphere bound
            sp, sk = [], []
            if world:
                flat = np.argmin(lw.reshape(-1, O), axis=0)
                pr, gl = np.divmod(flat, self._n_moving)
                sp.append(pr)
                sk.append(gl * O + np.arange(O))
            if selfp:
                pr, si = np.divmod(int(np.argmin(ls)), len(self._self_a))
                sp.append([pr])
                sk.append([nw + si])
            sp, sk = np.concatenate(sp), np.concatenate(sk)
            order = np.argsort(sp, kind="stable")
            sp, sk = sp[order] + s, sk[order]
            forced = np.full(len(sp), -np.inf)
            self._branch_and_bound(Q, sp, sk, self._pair_col[sk], forced, best, arg, rec, T)
            # the pairs whose sphere bound is below the best so far, then their tight bounds
            ps, ks = [], []
            if world:
                pr, gl, o = np.nonzero(lw < best[None, None, :O] - self._TAU)
                ps.append(pr)
                ks.append(gl * O + o)
            if selfp:
                pr, si = np.nonzero(ls < best[O] - self._TAU)
                ps.append(pr)
                ks.append(si + nw)
            p, k = np.concatenate(ps), np.concatenate(ks)
            lb = self._pair_table(lw, ls)[p, k]
            w = np.flatnonzero(k < nw)  # the sphere against the shape itself
            if w.size:
                gl, o = np.divmod(k[w], O)
                lb[w] = self._world_lb(Rg[:, s:e], tg[:, s:e], cg[s:e], p[w], gl, o, -np.inf, Tb)
            keep = lb < best[self._pair_col[k]] - self._TAU
            items.append((p[keep] + s, k[keep], lb[keep]))
        p, k, lb = (np.concatenate(x) for x in zip(*items))
        col = self._pair_col[k]
        keep = lb < best[col] - self._TAU
        p, k, col, lb = p[keep], k[keep], col[keep], lb[keep]
        if len(p):
            # rounds: each remaining pair queried once per window of 256 points, then of
            # 32, at its smallest bound there; the distances and normals found bound the
            # same pair at the points around (Lipschitz, displacement, separation)
            for window in (256, 32):
                if len(p) <= 64:
                    break
                win = p // window
                order = np.lexsort((lb, win, k))
                ks, ws = k[order], win[order]
                new = np.r_[True, (ks[1:] != ks[:-1]) | (ws[1:] != ws[:-1])]
                first = order[np.flatnonzero(new)]
                so = first[np.lexsort((lb[first], col[first]))]
                self._branch_and_bound(Q, p[so], k[so], col[so], lb[so], best, arg, rec, T)
                rest = np.ones(len(p), dtype=bool)
                rest[first] = False
                rest &= lb < best[col] - self._TAU
                p, k, col, lb = p[rest], k[rest], col[rest], lb[rest]
                cut = best[col] - self._TAU
                hints = self._make_hints(rec, Rg, tg)
                lb = np.maximum(lb, self._hint_lb(Q, p, k, hints, cut, Rg, tg))
                keep = lb < cut
                p, k, col, lb = p[keep], k[keep], col[keep], lb[keep]
            # the support bounds of what remains
            cut = best[col] - self._TAU
            lb = np.maximum(lb, self._tight_lb(Rg, tg, cg, p, k, cut, T))
            keep = lb < cut
            p, k, col, lb = p[keep], k[keep], col[keep], lb[keep]
            order = np.lexsort((lb, col))
            self._branch_and_bound(Q, p[order], k[order], col[order], lb[order], best, arg, T=T)
        return best, arg

    def _hits(self, Q, p, k, key, margin: float, first: bool, T=None):
        """Keys (sorted items) with some queried d ≤ margin; with ``first`` stop at the
        first one (T: the points' times). Returns the list of keys hit."""
        A = len(p)
        hits = []
        if not A:
            return hits
        model, data, gm, gd = self.model, self._data, self._gmodel, self._gdata
        fk, upd, comp = pin.forwardKinematics, pin.updateGeometryPlacements, pin.computeDistance
        thr = margin + self.margin
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        pl, kl = p.tolist(), k.tolist()
        cur = -1
        for s0, e0 in zip(starts.tolist(), np.r_[starts[1:], A].tolist()):
            for a in range(s0, e0):
                pp = pl[a]
                if pp != cur:
                    fk(model, data, Q[pp])
                    upd(model, data, gm, gd)
                    if T is not None:
                        self._move_spheres(T[pp])
                    cur = pp
                if comp(gm, gd, kl[a]).min_distance <= thr:
                    hits.append(int(key[s0]))
                    break
            if hits and first:
                break
        return hits

    def _pair_selection(self, pairs: str):
        if pairs not in ("all", "world", "self"):
            raise ProblemError(f"pairs: expected 'all', 'world' or 'self', got {pairs!r}")
        return pairs != "self", pairs != "world"

    def potentials(self, Q, want: bool = True, stop_at_collision: bool = False, t=None) -> dict:
        """The barrier potential at P configurations at once (what :meth:`potential` gives
        point by point, to rounding).

        Args:
            Q: configurations (P, nq).
            want: also dV and the Gauss–Newton H.
            stop_at_collision: stop at the first configuration (in order) found in
                collision; then ``V`` and ``terms`` of the later configurations that had
                pairs to query are nan.
            t: the configurations' times (P,) [s since T_0], where the moving spheres are
                (None: t = 0).

        Returns:
            dict: ``feasible`` (every d > 0), ``V`` (P,), ``terms`` (P, n_obstacles + 1):
            Σ τ b(d) per obstacle, the last column over the self pairs (a collision puts
            +inf in its column and in V), ``colliding`` (P,) bool, and with ``want``
            ``dV`` (P, nv) and ``H`` (P, nv, nv) (zero where colliding).
        """
        Q = self._Qs(Q)
        P, nv, O, D = len(Q), self.model.nv, len(self.obstacles), self.influence
        T = self._times(t, P)
        ncol = O + 1
        out = {"feasible": True, "V": np.zeros(P), "terms": np.zeros((P, ncol)),
               "colliding": np.zeros(P, dtype=bool)}
        if want:
            out["dV"] = np.zeros((P, nv))
            out["H"] = np.zeros((P, nv, nv))
        if P == 0 or self.num_pairs == 0:
            return out
        ps, ks = [], []
        R, t, c = self._frames(Q)
        for s, e in self._blocks(P):
            p, k = self._coherent_items(Q, s, e, R[:, s:e], t[:, s:e], c[s:e], D, T)
            ps.append(p + s)
            ks.append(k)
        p, k = np.concatenate(ps), np.concatenate(ks)
        order = np.lexsort((k, p))
        p, k = p[order], k[order]
        A = len(p)
        if not A:
            return out
        # narrow phase, point by point
        model, data, gm, gd = self.model, self._data, self._gmodel, self._gdata
        fk, upd, comp = pin.forwardKinematics, pin.updateGeometryPlacements, pin.computeDistance
        jac = pin.computeJointJacobians
        margin, nw = self.margin, self.num_world_pairs
        zero3 = np.zeros(3)
        starts = np.flatnonzero(np.r_[True, p[1:] != p[:-1]])
        pl, kl = p.tolist(), k.tolist()
        dl, near, nl, p1l, p2l, jl, Js = [], [], [], [], [], [], []
        for s0, e0 in zip(starts.tolist(), np.r_[starts[1:], A].tolist()):
            q = Q[pl[s0]]
            fk(model, data, q)
            upd(model, data, gm, gd)
            if T is not None:
                self._move_spheres(T[pl[s0]])
            mark = len(near)
            hit = False
            for a in range(s0, e0):
                kk = kl[a]
                res = comp(gm, gd, kk)
                v = res.min_distance - margin
                dl.append(v)
                if v < D:
                    if v <= 0:
                        hit = True
                    elif want and not hit:
                        near.append(a)
                        nl.append(res.normal.copy())  # a view of coal's result
                        p1l.append(res.getNearestPoint1())
                        p2l.append(res.getNearestPoint2() if kk >= nw else zero3)
            if hit:
                del near[mark:], nl[mark:], p1l[mark:], p2l[mark:]
                if stop_at_collision:
                    break
            elif len(near) > mark:
                jac(model, data, q)
                Js.append(data.J.copy())
                jl.extend([len(Js) - 1] * (len(near) - mark))
        d = np.array(dl)
        A = len(d)
        if A < len(p):  # stopped: the points not reached are unknown
            late = np.unique(p[A:])
            late = late[late != p[A - 1]]
            out["V"][late] = np.nan
            out["terms"][late] = np.nan
            p, k = p[:A], k[:A]
        col = self._pair_col[k]
        coll = d <= 0
        if coll.any():
            out["feasible"] = False
            out["colliding"][p[coll]] = True
        inside = (d < D) & ~out["colliding"][p]
        pi, ki, di = p[inside], k[inside], d[inside]
        tau = self._tau[ki]
        b, b1, b2 = _barrier_inside(di, D)
        flat = pi * ncol + col[inside]
        terms = out["terms"].reshape(-1)
        terms += np.bincount(flat, weights=tau * b, minlength=P * ncol)
        if coll.any():
            terms[p[coll] * ncol + col[coll]] = np.inf
        out["V"] += out["terms"].sum(axis=1)
        if want and near:
            # every inside item of a feasible point has its witness data, in order
            ia = np.array(near)
            kn, pn = k[ia], p[ia]
            n, p1, p2 = np.array(nl), np.array(p1l), np.array(p2l)
            J = np.array(Js)[np.array(jl)]  # (An, 6, nv)
            w = np.empty((len(ia), 6))
            w[:, :3] = n
            _cross(p1, n, w[:, 3:])
            rows = np.einsum("ak,akv->av", w, J) * self._neg_support_first[kn]
            sp = np.flatnonzero(kn >= nw)
            if sp.size:
                w2 = np.empty((sp.size, 6))
                w2[:, :3] = n[sp]
                _cross(p2[sp], n[sp], w2[:, 3:])
                rows[sp] += np.einsum("ak,akv->av", w2, J[sp]) * self._support_second[kn[sp]]
            _, b1n, b2n = _barrier_inside(d[ia], D)
            tn = self._tau[kn]
            g = (tn * b1n)[:, None] * rows
            Hn = rows[:, :, None] * ((tn * b2n)[:, None] * rows)[:, None, :]
            st = np.flatnonzero(np.r_[True, pn[1:] != pn[:-1]])
            out["dV"][pn[st]] = np.add.reduceat(g, st, axis=0)
            out["H"][pn[st]] = np.add.reduceat(Hn, st, axis=0)
        return out

    def colliding(self, Q, margin: float = 0.0, pairs: str = "all", t=None) -> np.ndarray:
        """(P, n_obstacles + 1) bool: some pair of that obstacle (last column: self pair)
        has d ≤ margin at that configuration (exact; only pairs whose lower bound is ≤
        margin are queried). ``pairs``: "all", "world" or "self"; ``t`` (P,) the
        configurations' times (moving spheres; None: t = 0)."""
        world, selfp = self._pair_selection(pairs)
        Q = self._Qs(Q)
        P, O = len(Q), len(self.obstacles)
        T = self._times(t, P)
        ncol = O + 1
        out = np.zeros(P * ncol, dtype=bool)
        for s, e in self._blocks(P):
            R, tb, c = self._frames(Q[s:e])
            p, k, lb = self._near_items(R, tb, c, float(margin), world, selfp, None if T is None else T[s:e])
            key = (p + s) * ncol + self._pair_col[k]
            order = np.lexsort((lb, key))
            out[self._hits(Q, p[order] + s, k[order], key[order], float(margin), False, T)] = True
        return out.reshape(P, ncol)

    def all_clear(self, Q, margin: float = 0.0, pairs: str = "all", t=None):
        """(True, −1) if every pair has d > margin at every configuration, else (False,
        index of the first configuration with some d ≤ margin). Exact, with an early exit;
        ``pairs``: "all", "world" or "self"; ``t`` (P,) the configurations' times."""
        world, selfp = self._pair_selection(pairs)
        Q = self._Qs(Q)
        T = self._times(t, len(Q))
        for s, e in self._blocks(len(Q)):
            R, tb, c = self._frames(Q[s:e])
            p, k, lb = self._near_items(R, tb, c, float(margin), world, selfp, None if T is None else T[s:e])
            order = np.lexsort((lb, p))
            hit = self._hits(Q, p[order] + s, k[order], p[order] + s, float(margin), True, T)
            if hit:
                return False, hit[0]
        return True, -1

