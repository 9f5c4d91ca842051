"""Configuration spaces: Lie groups with a left-invariant (inertia) metric.

Conventions (Pinocchio's): ``integrate(x, v) = x·exp(v)``, ``difference(x0, x1) =
log(x0⁻¹ x1)``, body velocities (dx/dt = x·v), twists ordered (linear, angular).

Every group works on batches: a point array has the group's point shape as trailing
axes (SO3: (3, 3) rotation; SE3: (4, 4) homogeneous matrix; SE2: (3,) = (x [m], y [m],
θ [rad]) with θ *unwrapped*, i.e. points of the universal cover, so windings are kept;
Euclidean(n): (n,)). Tangent vectors are (..., dim) arrays.

The batched exp/log kernels below exist because the solver works on all knots at once
(per-knot Python calls into Pinocchio would dominate the run time); the tests check
each of them against Pinocchio's ``exp3/log3/exp6/log6`` and ``Motion.cross``, which
are also what the structure constants of SE(3) are read from.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .errors import ProblemError
from .metric import LeftInvariantMetric
from .space import Space

_EPS_TAYLOR = 1e-4


def hat3(w: np.ndarray) -> np.ndarray:
    """Skew matrix ŵ with ŵ z = w × z, batched over leading axes."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1] = -w[..., 2]
    out[..., 0, 2] = w[..., 1]
    out[..., 1, 0] = w[..., 2]
    out[..., 1, 2] = -w[..., 0]
    out[..., 2, 0] = -w[..., 1]
    out[..., 2, 1] = w[..., 0]
    return out


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis, batched (faster than np.cross for small batches)."""
    a, b = np.broadcast_arrays(a, b)
    return a[..., _C1] * b[..., _C2] - a[..., _C2] * b[..., _C1]


_C1 = np.array([1, 2, 0])
_C2 = np.array([2, 0, 1])


def _bracket_so3(u, w):
    return cross3(u, w)


def _bracket_se3(u, w):
    """[(v1, ω1), (v2, ω2)] = (ω1 × v2 + v1 × ω2, ω1 × ω2) — Pinocchio's Motion.cross."""
    v1, w1 = u[..., :3], u[..., 3:]
    v2, w2 = w[..., :3], w[..., 3:]
    return np.concatenate([cross3(w1, v2) + cross3(v1, w2), cross3(w1, w2)], axis=-1)


def _bracket_se2(u, w):
    """[(v1, ω1), (v2, ω2)] = (−ω1 v2y + ω2 v1y, ω1 v2x − ω2 v1x, 0)."""
    u, w = np.broadcast_arrays(u, w)
    out = np.zeros(u.shape)
    out[..., 0] = -u[..., 2] * w[..., 1] + w[..., 2] * u[..., 1]
    out[..., 1] = u[..., 2] * w[..., 0] - w[..., 2] * u[..., 0]
    return out


def _bracket_zero(u, w):
    return np.zeros(np.broadcast_shapes(np.shape(u), np.shape(w)))


def _so3_coeffs(theta2: np.ndarray):
    """Return a = sinθ/θ, b = (1−cosθ)/θ², c = (θ−sinθ)/θ³ with Taylor near 0."""
    theta = np.sqrt(theta2)
    small = theta < _EPS_TAYLOR
    ts = np.where(small, 1.0, theta)
    a = np.where(small, 1 - theta2 / 6 + theta2**2 / 120, np.sin(ts) / ts)
    b = np.where(small, 0.5 - theta2 / 24 + theta2**2 / 720, (1 - np.cos(ts)) / ts**2)
    c = np.where(small, 1 / 6 - theta2 / 120 + theta2**2 / 5040, (ts - np.sin(ts)) / ts**3)
    return a, b, c


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula exp(ŵ), batched."""
    w = np.asarray(w, dtype=float)
    th2 = np.sum(w * w, axis=-1)
    a, b, _ = _so3_coeffs(th2)
    W = hat3(w)
    return np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector φ with exp(φ̂) = R and |φ| ≤ π, batched; robust near 0 and π."""
    R = np.asarray(R, dtype=float)
    batch = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    tr = np.trace(R, axis1=-2, axis2=-1)
    cos = np.clip((tr - 1) / 2, -1.0, 1.0)
    s = 0.5 * np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    sin = np.linalg.norm(s, axis=-1)
    theta = np.arctan2(sin, cos)
    small = theta < _EPS_TAYLOR
    near_pi = theta > np.pi - 1e-3
    ts = np.where(small | near_pi, 1.0, theta)
    factor = np.where(small, 1 + theta**2 / 6, ts / np.where(small | near_pi, 1.0, np.sin(ts)))
    phi = factor[..., None] * s
    if np.any(near_pi):
        idx = np.nonzero(near_pi)
        Rn = R[idx]
        th = theta[idx]
        B = (Rn + np.swapaxes(Rn, -1, -2)) / 2 - np.cos(th)[..., None, None] * np.eye(3)
        diag = np.diagonal(B, axis1=-2, axis2=-1)
        col = np.argmax(diag, axis=-1)
        axis = np.take_along_axis(B, col[..., None, None].repeat(3, axis=-1), axis=-2)[..., 0, :]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        sgn = np.sign(np.sum(axis * s[idx], axis=-1))
        sgn = np.where(sgn == 0, 1.0, sgn)
        phi[idx] = (sgn * th)[..., None] * axis
    return phi.reshape(batch + (3,))


def so3_left_jacobian(w: np.ndarray) -> np.ndarray:
    """V(w) = Σ ŵⁿ/(n+1)!, the SE(3) translation factor (left Jacobian of SO(3))."""
    th2 = np.sum(w * w, axis=-1)
    _, b, c = _so3_coeffs(th2)
    W = hat3(w)
    return np.eye(3) + b[..., None, None] * W + c[..., None, None] * (W @ W)


def so3_left_jacobian_inv(w: np.ndarray) -> np.ndarray:
    """V(w)⁻¹ = I − ½ŵ + (1/θ²)(1 − θ sinθ / (2(1−cosθ))) ŵ², batched."""
    th2 = np.sum(w * w, axis=-1)
    th = np.sqrt(th2)
    small = th < 1e-3
    ts = np.where(small, 1.0, th)
    d = np.where(
        small,
        1 / 12 + th2 / 720 + th2**2 / 30240,
        (1 - ts * np.sin(ts) / (2 * (1 - np.cos(ts)))) / ts**2,
    )
    W = hat3(w)
    return np.eye(3) - 0.5 * W + d[..., None, None] * (W @ W)


# Closed-form inverse right Jacobians J_r(ξ)⁻¹ (Pinocchio's Jlog3/Jlog6 formulas, with
# Taylor series for θ < _TAYLOR_JINV and 1 − cos θ = 2 sin²(θ/2) to avoid cancellation).
# β(θ) = 1/θ² − sin θ/(2θ(1 − cos θ)) = Σ_{n≥1} |B_2n|/(2n)! θ^{2n−2} (Bernoulli numbers)
_B2N_ABS = (1 / 6, 1 / 30, 1 / 42, 1 / 30, 5 / 66, 691 / 2730, 7 / 6, 3617 / 510, 43867 / 798)
_BETA_TAYLOR = np.array([b / np.prod(np.arange(1.0, 2 * n + 3)) for n, b in enumerate(_B2N_ABS)])
_BDOT_TAYLOR = np.array([2 * n * _BETA_TAYLOR[n] for n in range(1, _BETA_TAYLOR.size)])  # β'(θ)/θ
# c(θ) = (θ − sin θ)/θ³ = Σ (−1)ⁿ θ^{2n}/(2n + 3)!
_C_TAYLOR = np.array([(-1) ** n / np.prod(np.arange(1.0, 2 * n + 4)) for n in range(9)])
_TAYLOR_JINV = 0.5


def _poly(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Σ c_k x^k by Horner's scheme."""
    r = np.full_like(x, c[-1])
    for a in c[-2::-1]:
        r = r * x + a
    return r


def _jinv_coeffs(t2: np.ndarray):
    """β(θ) and β'(θ)/θ of Pinocchio's Jlog6, and the SO(3) coefficients b = (1 − cos θ)/θ²,
    c = (θ − sin θ)/θ³ of V(w), all to rounding accuracy for every θ."""
    t = np.sqrt(t2)
    small = t < _TAYLOR_JINV
    ts = np.where(small, 1.0, t)
    st = np.sin(ts)
    sh = np.sin(0.5 * ts)
    inv_2_2ct = 0.25 / (sh * sh)  # 1/(2(1 − cos θ))
    t2s = ts * ts
    beta = np.where(small, _poly(_BETA_TAYLOR, t2), 1 / t2s - st / ts * inv_2_2ct)
    bdot = np.where(small, _poly(_BDOT_TAYLOR, t2), -2 / (t2s * t2s) + (1 + st / ts) * inv_2_2ct / t2s)
    half = np.where(t > 0, np.sin(0.5 * t) / np.where(t > 0, 0.5 * t, 1.0), 1.0)
    b = 0.5 * half * half
    c = np.where(small, _poly(_C_TAYLOR, t2), (ts - st) / (t2s * ts))
    return beta, bdot, b, c


def so3_right_jacobian_inv(w: np.ndarray) -> np.ndarray:
    """J_r(w)⁻¹ = I + ½ŵ + β(θ) ŵ² (Pinocchio's Jlog3), batched."""
    w = np.asarray(w, dtype=float)
    beta = _jinv_coeffs(np.sum(w * w, axis=-1))[0]
    W = hat3(w)
    return np.eye(3) + 0.5 * W + beta[..., None, None] * (W @ W)


def se3_right_jacobian_inv(xi: np.ndarray) -> np.ndarray:
    """J_r(ξ)⁻¹ for ξ = (ρ, w) in (linear, angular) order (Pinocchio's Jlog6 of Exp(ξ)),
    batched: [[A, C A], [0, A]] with A = J_r(w)⁻¹, p = V(w) ρ the translation of Exp(ξ) and
    C = (β' wᵀp/θ) w wᵀ − (θ β'/θ + 2β) p wᵀ + β w pᵀ + β wᵀp I + ½ p̂ (β' = dβ/dθ)."""
    xi = np.asarray(xi, dtype=float)
    rho, w = xi[..., :3], xi[..., 3:]
    t2 = np.sum(w * w, axis=-1)
    beta, bdot, b, c = _jinv_coeffs(t2)
    W = hat3(w)
    wr = cross3(w, rho)
    p = rho + b[..., None] * wr + c[..., None] * cross3(w, wr)
    A = np.eye(3) + 0.5 * W + beta[..., None, None] * (W @ W)
    wTp = np.sum(w * p, axis=-1)
    v3 = (bdot * wTp)[..., None] * w - (t2 * bdot + 2 * beta)[..., None] * p
    C = v3[..., :, None] * w[..., None, :] + beta[..., None, None] * (w[..., :, None] * p[..., None, :])
    C += (wTp * beta)[..., None, None] * np.eye(3) + 0.5 * hat3(p)
    out = np.zeros(xi.shape[:-1] + (6, 6))
    out[..., :3, :3] = A
    out[..., 3:, 3:] = A
    out[..., :3, 3:] = C @ A
    return out


class LieGroup(Space):
    """A Lie group with a left-invariant metric, batched.

    Subclasses define the point representation, exp/log, composition and the user-facing
    point/velocity types. Attributes: ``dim`` (tangent dimension), ``metric``
    (:class:`LeftInvariantMetric`), ``point_shape``.
    """

    dim: int
    point_shape: tuple[int, ...]
    name: str = "group"
    #: indices of the tangent coordinates that move the position (for Sphere obstacles)
    position_dim: int = 0
    #: index slice of the angular (so(3)) tangent coordinates, or None
    rotation_slice: slice | None = None

    def __init__(self, inertia: np.ndarray):
        self.metric = LeftInvariantMetric(self.structure_constants(), inertia, self.closed_form_bracket)

    #: closed-form batched bracket, or None to use the structure constants
    closed_form_bracket = None
    #: closed-form batched J_r(ξ)⁻¹, or None to invert the series (planner.interpolation)
    closed_form_right_jacobian_inv = None
    #: closed-form batched upper bound of the operator norm ‖ad_ξ‖₂, or None (the series
    #: of planner.interpolation then bound it by the Frobenius norm)
    ad_norm_bound = None

    # ---- algebra ------------------------------------------------------------------------
    def hat(self, xi: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def structure_constants(self) -> np.ndarray:
        """c[i, j] = [e_i, e_j], from the matrix commutator of the hat matrices."""
        n = self.dim
        E = self.hat(np.eye(n))
        c = np.zeros((n, n, n))
        for i in range(n):
            for j in range(n):
                c[i, j] = self.vee(E[i] @ E[j] - E[j] @ E[i])
        return c

    def vee(self, X: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    # ---- group --------------------------------------------------------------------------
    def identity(self, shape: tuple[int, ...] = ()) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def compose(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def inverse(self, a: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def exp(self, xi: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def log(self, g: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def integrate(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """x·exp(v)."""
        return self.compose(x, self.exp(v))

    def difference(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        """log(x0⁻¹ x1)."""
        return self.log(self.compose(self.inverse(x0), x1))

    def distance(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        """Metric norm of difference(x0, x1) (the geodesic distance for bi-invariant metrics)."""
        d = self.difference(x0, x1)
        return np.sqrt(np.maximum(self.metric.inner(d, d), 0.0))

    @property
    def algebra(self):
        """The Lie bracket of the algebra (the metric object carries ad and the bracket)."""
        return self.metric

    def covariant_acceleration(self, x, v, a):
        """v' + ∇_v v (left-invariant: independent of x), batched."""
        return a + self.metric.connection(v, v)

    def configuration_distance(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        """Distance between the configurations (not their representatives): on SE(2) the
        heading difference is taken modulo 2π."""
        return self.distance(x0, self.nearest_representative(x1, x0))

    # ---- obstacles' view of a point -------------------------------------------------------
    def position(self, g: np.ndarray) -> np.ndarray:
        """Position part p(x) [m], shape (..., position_dim)."""
        raise ProblemError(f"{self.name} has no position: Sphere obstacles do not apply")

    def position_jacobian(self, g: np.ndarray) -> np.ndarray:
        """P with dp = P η for x → x·exp(η), shape (..., position_dim, dim)."""
        raise ProblemError(f"{self.name} has no position")

    def with_position(self, g: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Copy of the points g with their position part replaced by p."""
        raise ProblemError(f"{self.name} has no position")

    def with_rotation(self, g: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Copy of the points g with their rotation part replaced by R."""
        raise ProblemError(f"{self.name} has no 3-D rotation")

    def rotation(self, g: np.ndarray) -> np.ndarray:
        """Rotation part R(x), shape (..., 3, 3)."""
        raise ProblemError(f"{self.name} has no 3-D rotation: ForbiddenOrientation does not apply")

    # ---- user types -----------------------------------------------------------------------
    def parse_point(self, p, name: str) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def parse_velocity(self, v, name: str) -> np.ndarray:
        """Body velocity from user input: array-like of shape (dim,)."""
        arr = _as_float_array(v, name)
        if arr.shape != (self.dim,):
            raise ProblemError(
                f"{name}: expected a body velocity of shape ({self.dim},) for {self.name}, "
                f"got shape {arr.shape}"
            )
        return arr

    def random(self, rng: np.random.Generator, shape: tuple[int, ...] = (), scale: float = 1.0):
        """A random point integrate(identity, scale·N(0, I)) — for tests."""
        return self.exp(scale * rng.normal(size=shape + (self.dim,)))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dim={self.dim})"


def _as_float_array(value, name: str) -> np.ndarray:
    if isinstance(value, (pin.SE3, pin.Motion, pin.Inertia, pin.Force)):
        raise ProblemError(f"{name}: got a {type(value).__name__}, expected an array")
    if isinstance(value, str):
        raise ProblemError(f"{name}: got a string {value!r}, expected numbers")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ProblemError(f"{name}: cannot be read as numbers ({exc})") from None
    if not np.all(np.isfinite(arr)):
        raise ProblemError(f"{name}: contains NaN or inf: {arr}")
    return arr


def check_rotation(R: np.ndarray, name: str, tol: float = 1e-6) -> np.ndarray:
    """Raise ProblemError unless R is 3x3 orthonormal with det +1."""
    R = _as_float_array(R, name)
    if R.shape != (3, 3):
        raise ProblemError(f"{name}: a rotation must be 3x3, got shape {R.shape}")
    err = np.linalg.norm(R.T @ R - np.eye(3))
    if err > tol:
        raise ProblemError(f"{name}: rotation is not orthonormal (|RᵀR − I| = {err:.2e})")
    det = np.linalg.det(R)
    if det < 0:
        raise ProblemError(f"{name}: rotation has determinant {det:.3f} (a reflection), not +1")
    # re-orthonormalise to machine precision
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def check_spd(M, name: str, n: int) -> np.ndarray:
    """Raise ProblemError unless M is an n×n symmetric positive-definite matrix."""
    M = _as_float_array(M, name)
    if M.shape != (n, n):
        raise ProblemError(f"{name}: expected a {n}x{n} matrix, got shape {M.shape}")
    asym = np.linalg.norm(M - M.T) / max(1.0, np.linalg.norm(M))
    if asym > 1e-9:
        raise ProblemError(f"{name}: inertia is not symmetric (relative asymmetry {asym:.1e})")
    eig = np.linalg.eigvalsh(0.5 * (M + M.T))
    if eig[0] <= 0:
        raise ProblemError(
            f"{name}: inertia is not positive definite (smallest eigenvalue {eig[0]:.3g})"
        )
    return 0.5 * (M + M.T)


class Euclidean(LieGroup):
    """Rⁿ with the Euclidean metric: point and velocity are ndarrays of shape (n,).

    Args:
        dim: dimension n ≥ 1.
    """

    name = "Euclidean"
    kernel_id = 0  # planner.kernels.EUCLIDEAN
    group_kind = "Euclidean"
    closed_form_bracket = staticmethod(_bracket_zero)

    def __init__(self, dim: int):
        if not isinstance(dim, (int, np.integer)) or dim < 1:
            raise ProblemError(f"dim: expected a positive integer, got {dim!r}")
        self.dim = int(dim)
        self.point_shape = (self.dim,)
        self.position_dim = self.dim
        super().__init__(np.eye(self.dim))

    def structure_constants(self) -> np.ndarray:
        return np.zeros((self.dim,) * 3)

    def identity(self, shape=()):
        return np.zeros(shape + (self.dim,))

    def compose(self, a, b):
        return a + b

    def inverse(self, a):
        return -a

    def exp(self, xi):
        return np.array(xi, dtype=float)

    def log(self, g):
        return np.array(g, dtype=float)

    def position(self, g):
        return g

    def with_position(self, g, p):
        return np.array(np.broadcast_to(p, np.shape(g)), dtype=float)

    def position_jacobian(self, g):
        return np.broadcast_to(np.eye(self.dim), g.shape[:-1] + (self.dim, self.dim))

    def parse_point(self, p, name):
        arr = _as_float_array(p, name)
        if arr.shape != (self.dim,):
            raise ProblemError(f"{name}: expected a point of shape ({self.dim},), got {arr.shape}")
        return arr

    def __repr__(self):
        return f"Euclidean({self.dim})"


class SO3(LieGroup):
    """SO(3) with the metric of a rotational inertia: point 3x3 rotation matrix, velocity
    body angular velocity ω [rad/s] (3,).

    Args:
        inertia: 3x3 SPD rotational inertia [kg m²]; None = identity (bi-invariant metric).
    """

    name = "SO3"
    kernel_id = 1  # planner.kernels.SO3
    group_kind = "SO3"
    homotopy = "rotation"
    closed_form_bracket = staticmethod(_bracket_so3)
    closed_form_right_jacobian_inv = staticmethod(so3_right_jacobian_inv)
    #: ‖ad_w‖₂ = ‖ŵ‖₂ = |w|
    ad_norm_bound = staticmethod(lambda w: np.linalg.norm(w, axis=-1))
    dim = 3
    point_shape = (3, 3)
    rotation_slice = slice(0, 3)

    def __init__(self, inertia=None):
        J = np.eye(3) if inertia is None else check_spd(inertia, "inertia", 3)
        super().__init__(J)

    def hat(self, xi):
        return hat3(xi)

    def vee(self, X):
        return np.stack([X[..., 2, 1], X[..., 0, 2], X[..., 1, 0]], axis=-1)

    def identity(self, shape=()):
        return np.broadcast_to(np.eye(3), shape + (3, 3)).copy()

    def compose(self, a, b):
        return a @ b

    def inverse(self, a):
        return np.swapaxes(a, -1, -2)

    def exp(self, xi):
        return so3_exp(xi)

    def log(self, g):
        return so3_log(g)

    def rotation(self, g):
        return g

    def with_rotation(self, g, R):
        return np.array(np.broadcast_to(R, np.shape(g)), dtype=float)

    def parse_point(self, p, name):
        return check_rotation(p, name)

    def configuration(self, g):
        """Unit quaternions (x, y, z, w), Pinocchio's spherical-joint layout."""
        g = np.asarray(g)
        flat = g.reshape(-1, 3, 3)
        q = np.array([pin.Quaternion(R).coeffs() for R in flat])
        return q.reshape(g.shape[:-2] + (4,))

    def __repr__(self):
        return f"SO3(inertia={self.metric.inertia.tolist()})"


class SE2(LieGroup):
    """SE(2) with the metric diag(m, m, J): point (x [m], y [m], θ [rad]), velocity body
    twist (vx [m/s], vy [m/s], ω [rad/s]).

    θ is kept unwrapped (the universal cover), so a trajectory's heading is continuous and
    its winding is visible; θ(T_i) equals the waypoint's θ_i up to a multiple of 2π.

    Args:
        mass: m [kg] > 0.
        inertia: J [kg m²] > 0, rotational inertia about the vertical axis.
    """

    name = "SE2"
    kernel_id = 2  # planner.kernels.SE2 (inherited by the Unicycle)
    group_kind = "SE2"
    homotopy = "winding"
    unwrapped_heading = True
    closed_form_bracket = staticmethod(_bracket_se2)
    dim = 3
    point_shape = (3,)
    position_dim = 2

    def __init__(self, mass: float = 1.0, inertia: float = 1.0):
        for label, val in (("mass", mass), ("inertia", inertia)):
            if not np.isscalar(val) or not np.isfinite(val) or val <= 0:
                raise ProblemError(f"{label}: expected a positive number, got {val!r}")
        self.mass = float(mass)
        self.inertia_scalar = float(inertia)
        super().__init__(np.diag([mass, mass, inertia]))

    def hat(self, xi):
        xi = np.asarray(xi, dtype=float)
        out = np.zeros(xi.shape[:-1] + (3, 3))
        out[..., 0, 1] = -xi[..., 2]
        out[..., 1, 0] = xi[..., 2]
        out[..., 0, 2] = xi[..., 0]
        out[..., 1, 2] = xi[..., 1]
        return out

    def vee(self, X):
        return np.stack([X[..., 0, 2], X[..., 1, 2], X[..., 1, 0]], axis=-1)

    def identity(self, shape=()):
        return np.zeros(shape + (3,))

    @staticmethod
    def _rot(th):
        c, s = np.cos(th), np.sin(th)
        return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)

    def compose(self, a, b):
        a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
        p = a[..., :2] + np.einsum("...ij,...j->...i", self._rot(a[..., 2]), b[..., :2])
        return np.concatenate([p, (a[..., 2] + b[..., 2])[..., None]], axis=-1)

    def inverse(self, a):
        a = np.asarray(a, float)
        Rt = np.swapaxes(self._rot(a[..., 2]), -1, -2)
        p = -np.einsum("...ij,...j->...i", Rt, a[..., :2])
        return np.concatenate([p, -a[..., 2:3]], axis=-1)

    @staticmethod
    def _v_coeffs(w):
        small = np.abs(w) < _EPS_TAYLOR
        ws = np.where(small, 1.0, w)
        a = np.where(small, 1 - w**2 / 6, np.sin(ws) / ws)
        b = np.where(small, w / 2 - w**3 / 24, (1 - np.cos(ws)) / ws)
        return a, b

    def exp(self, xi):
        xi = np.asarray(xi, float)
        a, b = self._v_coeffs(xi[..., 2])
        vx, vy = xi[..., 0], xi[..., 1]
        return np.stack([a * vx - b * vy, b * vx + a * vy, xi[..., 2]], axis=-1)

    def log(self, g):
        g = np.asarray(g, float)
        w = g[..., 2]
        a, b = self._v_coeffs(w)
        det = a * a + b * b
        x, y = g[..., 0], g[..., 1]
        return np.stack([(a * x + b * y) / det, (-b * x + a * y) / det, w], axis=-1)

    def position(self, g):
        return g[..., :2]

    def nearest_representative(self, g, reference):
        out = np.array(g, dtype=float)
        ref = np.broadcast_to(reference, out.shape)
        out[..., 2] += 2 * np.pi * np.round((ref[..., 2] - out[..., 2]) / (2 * np.pi))
        return out

    def with_position(self, g, p):
        out = np.array(g, dtype=float)
        out[..., :2] = p
        return out

    def position_jacobian(self, g):
        R = self._rot(np.asarray(g)[..., 2])
        out = np.zeros(R.shape[:-2] + (2, 3))
        out[..., :, :2] = R
        return out

    def parse_point(self, p, name):
        arr = _as_float_array(p, name)
        if arr.shape != (3,):
            raise ProblemError(f"{name}: expected an SE(2) point (x, y, theta), got shape {arr.shape}")
        return arr

    def configuration(self, g):
        """Pinocchio planar-joint layout (x, y, cos θ, sin θ)."""
        g = np.asarray(g)
        return np.stack([g[..., 0], g[..., 1], np.cos(g[..., 2]), np.sin(g[..., 2])], axis=-1)

    def __repr__(self):
        return f"SE2(mass={self.mass}, inertia={self.inertia_scalar})"


class SE3(LieGroup):
    """SE(3) with the metric of a spatial inertia: point ``pin.SE3``, velocity body twist
    ``pin.Motion`` (linear [m/s], angular [rad/s]); internally 4x4 matrices and 6-vectors
    in Pinocchio's (linear, angular) order.

    Args:
        inertia: ``pin.Inertia`` (mass, centre of mass, rotational inertia) or a 6x6 SPD
            matrix in (linear, angular) order; None = unit mass and identity rotational
            inertia about the origin (the paper's J = M = I).
    """

    name = "SE3"
    kernel_id = 3  # planner.kernels.SE3
    group_kind = "SE3"
    homotopy = "rotation"
    closed_form_bracket = staticmethod(_bracket_se3)
    closed_form_right_jacobian_inv = staticmethod(se3_right_jacobian_inv)
    #: ad_ξ = diag(ŵ, ŵ) + [[0, ρ̂], [0, 0]], so ‖ad_ξ‖₂ ≤ |w| + |ρ|
    ad_norm_bound = staticmethod(lambda xi: np.linalg.norm(xi[..., 3:], axis=-1) + np.linalg.norm(xi[..., :3], axis=-1))
    dim = 6
    point_shape = (4, 4)
    position_dim = 3
    rotation_slice = slice(3, 6)

    def __init__(self, inertia=None):
        if inertia is None:
            M = np.eye(6)
        elif isinstance(inertia, pin.Inertia):
            if not inertia.mass > 0:
                raise ProblemError(f"inertia: mass must be positive, got {inertia.mass}")
            M = check_spd(inertia.matrix(), "inertia", 6)
        else:
            M = check_spd(inertia, "inertia", 6)
        self.pin_inertia = inertia if isinstance(inertia, pin.Inertia) else None
        super().__init__(M)

    def hat(self, xi):
        xi = np.asarray(xi, float)
        out = np.zeros(xi.shape[:-1] + (4, 4))
        out[..., :3, :3] = hat3(xi[..., 3:])
        out[..., :3, 3] = xi[..., :3]
        return out

    def vee(self, X):
        return np.concatenate(
            [X[..., :3, 3], np.stack([X[..., 2, 1], X[..., 0, 2], X[..., 1, 0]], -1)], axis=-1
        )

    def structure_constants(self) -> np.ndarray:
        """Read from Pinocchio: [e_i, e_j] = Motion(e_i).cross(Motion(e_j))."""
        c = np.zeros((6, 6, 6))
        E = np.eye(6)
        for i in range(6):
            for j in range(6):
                c[i, j] = pin.Motion(E[i]).cross(pin.Motion(E[j])).vector
        return c

    def identity(self, shape=()):
        return np.broadcast_to(np.eye(4), shape + (4, 4)).copy()

    def compose(self, a, b):
        return a @ b

    def inverse(self, a):
        a = np.asarray(a, float)
        out = np.zeros(a.shape)
        Rt = np.swapaxes(a[..., :3, :3], -1, -2)
        out[..., :3, :3] = Rt
        out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, a[..., :3, 3])
        out[..., 3, 3] = 1.0
        return out

    def exp(self, xi):
        # R = I + a ŵ + b ŵ², t = V(w) ρ = ρ + b (w × ρ) + c w × (w × ρ), sharing a, b, c
        xi = np.asarray(xi, float)
        rho, w = xi[..., :3], xi[..., 3:]
        th2 = np.sum(w * w, axis=-1)
        a, b, c = _so3_coeffs(th2)
        out = np.zeros(xi.shape[:-1] + (4, 4))
        W = hat3(w)
        out[..., :3, :3] = np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)
        Wr = W @ rho[..., None]
        out[..., :3, 3] = rho + b[..., None] * Wr[..., 0] + c[..., None] * (W @ Wr)[..., 0]
        out[..., 3, 3] = 1.0
        return out

    def log(self, g):
        g = np.asarray(g, float)
        w = so3_log(g[..., :3, :3])
        v = np.einsum("...ij,...j->...i", so3_left_jacobian_inv(w), g[..., :3, 3])
        return np.concatenate([v, w], axis=-1)

    def position(self, g):
        return g[..., :3, 3]

    def position_jacobian(self, g):
        g = np.asarray(g)
        out = np.zeros(g.shape[:-2] + (3, 6))
        out[..., :, :3] = g[..., :3, :3]
        return out

    def rotation(self, g):
        return g[..., :3, :3]

    def with_position(self, g, p):
        out = np.array(g, dtype=float)
        out[..., :3, 3] = p
        return out

    def with_rotation(self, g, R):
        out = np.array(g, dtype=float)
        out[..., :3, :3] = R
        return out

    def parse_point(self, p, name):
        if isinstance(p, pin.SE3):
            R = check_rotation(p.rotation, name + ".rotation")
            t = _as_float_array(p.translation, name + ".translation")
        else:
            arr = _as_float_array(p, name)
            if arr.shape != (4, 4):
                raise ProblemError(f"{name}: expected a pin.SE3 (or a 4x4 matrix), got shape {arr.shape}")
            if np.linalg.norm(arr[3] - [0, 0, 0, 1]) > 1e-9:
                raise ProblemError(f"{name}: last row of a homogeneous matrix must be (0, 0, 0, 1)")
            R = check_rotation(arr[:3, :3], name + ".rotation")
            t = arr[:3, 3]
        out = np.eye(4)
        out[:3, :3] = R
        out[:3, 3] = t
        return out

    def parse_velocity(self, v, name):
        if isinstance(v, pin.Motion):
            arr = np.array(v.vector, dtype=float)
            if not np.all(np.isfinite(arr)):
                raise ProblemError(f"{name}: contains NaN or inf: {arr}")
            return arr
        return super().parse_velocity(v, name)

    def to_user_point(self, g):
        g = np.asarray(g)
        return pin.SE3(g[:3, :3].copy(), g[:3, 3].copy())

    def to_user_points(self, g):
        return [self.to_user_point(T) for T in np.asarray(g).reshape(-1, 4, 4)]

    def to_user_velocity(self, v):
        return pin.Motion(np.array(v, dtype=float))

    def configuration(self, g):
        """Pinocchio free-flyer layout (x, y, z, qx, qy, qz, qw)."""
        g = np.asarray(g)
        flat = g.reshape(-1, 4, 4)
        q = np.array([pin.SE3ToXYZQUAT(pin.SE3(T[:3, :3], T[:3, 3])) for T in flat])
        return q.reshape(g.shape[:-2] + (7,))

    def __repr__(self):
        return "SE3(inertia=...)"
