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

An instance owns its pin.Data and pin.GeometryData (not thread-safe; one per process or
thread). It pickles by its constructor arguments (rebuilt on unpickling).
"""

from __future__ import annotations

from collections.abc import Sequence

import coal
import numpy as np
import pinocchio as pin

from .errors import ProblemError
from .obstacles import _positive
from .shapes import Box, Cylinder, coal_shape

__all__ = ["RobotCollision", "barrier", "convex_hull"]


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


def convex_hull(points: np.ndarray) -> coal.Convex:
    """A coal.Convex of the convex hull of points (N, 3), triangles oriented outwards."""
    from scipy.spatial import ConvexHull

    pts = np.asarray(points, dtype=float)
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
    return coal.Convex(vec, tv)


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
                g.geometry = convex_hull(np.array(g.geometry.vertices(), dtype=float))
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
        ob_ids = []
        for j, ob in enumerate(self.obstacles):
            shape, M = coal_shape(ob, f"obstacles[{j}]")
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

        names, pair_ob, tau, first, second = [], [], [], [], []
        for g in moving:
            for j in range(O):
                gm.addCollisionPair(pin.CollisionPair(int(g), int(ob_ids[j])))
                names.append((self._robot_names[g], f"obstacle {j} ({self.obstacles[j].kind})"))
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

    def _world_centres(self) -> np.ndarray:
        """World positions (N, 3) of every robot geometry's bounding-sphere centre at the
        current q in self._data."""
        # every joint's placement (tolist + .np: ~2 µs for the Panda, indexing oMi[i] is
        # ~4x slower), then M_{j(g)} c_g for all (j, g) in one product
        Ms = np.array([M.np for M in self._oMi.tolist()])  # (njoints, 4, 4)
        cw = (Ms.reshape(-1, 4) @ self._centres_h).reshape(len(Ms), 4, -1)
        return cw[self._joints, :3, self._geom_range]

    def _shape_gaps(self, c: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Squared distance from the points c[g] to obstacle o, for the robot-major pair
        indices idx = g·O + o (the obstacle's rounding radius — a sphere's — not
        subtracted). Boxes and cylinders in closed form in their own frames."""
        gi, oi = np.divmod(idx, len(self.obstacles))
        x = np.einsum("ai,aij->aj", c[gi] - self._ob_t[oi], self._ob_R[oi])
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

    def _lower_bounds(self) -> np.ndarray:
        """Lower bounds (P,) of the coal distances at the current q (bounding spheres)."""
        cw = self._world_centres()
        parts = []
        if self.num_world_pairs:
            gaps = self._shape_gaps(cw[self._moving], np.arange(self.num_world_pairs))
            parts.append(np.sqrt(gaps) - self._ob_round_w - self._r_w)
        if len(self._self_a):
            diff = cw[self._self_a] - cw[self._self_b]
            parts.append(np.sqrt(np.einsum("ai,ai->a", diff, diff)) - self._sp_r)
        return np.concatenate(parts) if parts else np.zeros(0)

    def _candidates(self, within: float) -> np.ndarray:
        """Indices (ascending) of the pairs the broad phase cannot prove farther than
        ``within`` (margin included): first the robot spheres against the obstacles'
        bounding spheres, (G, O) in one product, then the survivors against the shapes
        themselves."""
        cw = self._world_centres()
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
            g2 = np.einsum("gi,gi->g", c, c)[:, None] + self._ob_c2 - 2.0 * (c @ self._ob_t.T)
            idx = np.flatnonzero(g2 < ts)
            if idx.size:
                out.append(idx[self._shape_gaps(c, idx) < tw[idx]])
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
    def distances(self, q) -> np.ndarray:
        """Signed distances of every pair at q [m] (negative = penetration), exact (no
        broad phase), shape (P,)."""
        q = self._q(q)
        pin.forwardKinematics(self.model, self._data, q)
        pin.updateGeometryPlacements(self.model, self._data, self._gmodel, self._gdata)
        d, *_ = self._narrow(np.arange(self.num_pairs), False)
        return d

    def distances_and_jacobians(self, q, within: float | None = None):
        """Signed distances d (P,) and their Jacobians D (P, nv):
        d(q ⊕ εη) = d + ε D η + o(ε), q ⊕ v = pin.integrate(q, v).

        With ``within`` set, pairs the broad phase proves farther than ``within`` are not
        queried: their d is +inf and their row of D zero.
        """
        q = self._q(q)
        pin.computeJointJacobians(self.model, self._data, q)
        pin.updateGeometryPlacements(self.model, self._data, self._gmodel, self._gdata)
        if within is None:
            pairs = np.arange(self.num_pairs)
        else:
            pairs = self._candidates(float(within))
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

    def potential(self, q, want: bool = True):
        """V = Σ_p τ_p b(d_p) and, if ``want``, dV (nv,) and the Gauss–Newton H (nv, nv).

        Returns:
            (V, dV, H, d): d (P,) the signed distances, +inf for pairs the broad phase
            puts beyond the influence distance (not queried). If some d ≤ 0, V = inf and
            dV = H = None; without ``want`` dV = H = None.
        """
        q = self._q(q)
        D = self.influence
        if want:
            pin.computeJointJacobians(self.model, self._data, q)
        else:
            pin.forwardKinematics(self.model, self._data, q)
        d = np.full(self.num_pairs, np.inf)
        pairs = self._candidates(D) if self.num_pairs else np.zeros(0, dtype=int)
        if len(pairs) == 0:
            return self._zero(want, d)
        pin.updateGeometryPlacements(self.model, self._data, self._gmodel, self._gdata)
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
