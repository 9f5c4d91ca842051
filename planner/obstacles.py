"""Obstacle potentials V = τ / f(x, t), with f > 0 outside the obstacle and f = 0 on it.

``t`` is the time since the problem's first waypoint time T_0 [s] (the obstacles that
move — a Sphere with a ``velocity`` — depend on it; the others ignore it). Every method
takes it as an optional argument broadcastable against the points' batch shape.

Derivatives are body-frame covectors: for x → x·exp(εη), dV(x)·η = d/dε V(x·exp(εη)).
The Riemannian gradient is 𝕀⁻¹ dV. The solver's Gauss–Newton model keeps the
positive-semidefinite part of the Hessian, 2τ df dfᵀ / f³ (the dropped part is
−τ ∇²f / f², whose sign is indefinite).
"""

from __future__ import annotations

import numpy as np

from .errors import ProblemError
from .groups import LieGroup, _as_float_array, check_rotation, so3_log



def segment_distance(p: np.ndarray, a: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Distance of points p (..., d) to the segments a + s·u, s ∈ [0, 1] (a, u broadcast
    with p: one segment (d,), or a stack (S, d) against p (..., 1, d)); a zero u is the
    point a. The core of a capsule (a sphere's ball swept along u)."""
    uu = np.maximum(np.sum(u * u, axis=-1), 1e-300)
    s = np.clip(np.sum((p - a) * u, axis=-1) / uu, 0.0, 1.0)
    return np.linalg.norm(p - a - s[..., None] * u, axis=-1)

class Obstacle:
    """Base class: a potential V = τ / f(x) ≥ 0 outside the obstacle."""

    tau: float
    kind: str = "obstacle"
    unit: str = ""

    def check_space(self, space: LieGroup, name: str) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    #: True if the obstacle moves (its level depends on t)
    moving: bool = False
    kernel_kind: str | None = None  # compiled potential (planner.kernels): none by default

    def level(self, space: LieGroup, g: np.ndarray, t=None) -> np.ndarray:  # pragma: no cover
        """f(x, t), batched; > 0 outside."""
        raise NotImplementedError

    def level_differential(self, space: LieGroup, g: np.ndarray, t=None) -> np.ndarray:  # pragma: no cover
        """df(x) as a body covector, shape (..., dim)."""
        raise NotImplementedError

    def clearance(self, space: LieGroup, g: np.ndarray, t=None) -> np.ndarray:  # pragma: no cover
        """Signed clearance (distance outside the obstacle) in the obstacle's unit."""
        raise NotImplementedError

    def value(self, space: LieGroup, g: np.ndarray, t=None) -> np.ndarray:
        """V(x) = τ / f(x), batched (inf on the surface, negative inside)."""
        f = self.level(space, g, t)
        with np.errstate(divide="ignore"):
            return self.tau / f

    def differential(self, space: LieGroup, g: np.ndarray, t=None) -> np.ndarray:
        """dV(x) = −τ df / f², body covector, batched."""
        f = self.level(space, g, t)
        return -self.tau * self.level_differential(space, g, t) / (f**2)[..., None]

    def gauss_newton_hessian(self, space: LieGroup, g: np.ndarray, t=None) -> np.ndarray:
        """PSD part of the body Hessian of V: 2τ df dfᵀ / f³, shape (..., dim, dim)."""
        f = self.level(space, g, t)
        df = self.level_differential(space, g, t)
        return 2 * self.tau * df[..., :, None] * df[..., None, :] / (f**3)[..., None, None]

    def gradient(self, space: LieGroup, g: np.ndarray, t=None) -> np.ndarray:
        """Riemannian gradient grad V = 𝕀⁻¹ dV in body coordinates, batched."""
        return space.metric.sharp(self.differential(space, g, t))


def potential_gradient_at(space: LieGroup, obstacles, x: np.ndarray, t=None) -> np.ndarray:
    """Σ_r grad V_r(x, t) = 𝕀⁻¹ Σ_r dV_r(x, t) in body coordinates, batched; ``t``: the
    points' times since T_0 (a moving sphere's centre there; broadcast against x's batch
    shape, None = the centres as given)."""
    shape = np.shape(x)[: np.ndim(x) - len(space.point_shape)] + (space.dim,)
    dV = np.zeros(shape)
    for ob in obstacles:
        dV = dV + ob.differential(space, x, t)
    return space.metric.sharp(dV)


def _positive(value, name: str) -> float:
    if not np.isscalar(value) and np.ndim(value) != 0:
        raise ProblemError(f"{name}: expected a number, got {value!r}")
    v = float(value)
    if not np.isfinite(v):
        raise ProblemError(f"{name}: must be finite, got {v}")
    if v <= 0:
        raise ProblemError(f"{name}: must be > 0, got {v}")
    return v


class Sphere(Obstacle):
    """A ball |p − c(t)| < ρ for the position part p of the point (an Rⁿ point, the (x, y)
    of SE(2) — a disk — the translation of SE(3), or every collision geometry of a robot),
    with V = τ / (|p − c(t)|² − ρ²).

    Args:
        center: c [m] at the problem's first waypoint time T_0, of the space's position
            dimension.
        radius: ρ [m] > 0.
        tau: τ > 0, the strength of the potential [J s⁻¹ m²] in the cost's units.
        velocity: optional constant world velocity ċ [m/s] (same dimension as center): the
            centre at time T_0 + t is c(t) = c + ċ t.
    """

    kind = "sphere"
    kernel_kind = "sphere"
    unit = "m"

    def __init__(self, center, radius: float, tau: float, velocity=None):
        self.center = _as_float_array(center, "center")
        if self.center.ndim != 1:
            raise ProblemError(f"center: expected a vector, got shape {self.center.shape}")
        self.radius = _positive(radius, "radius")
        self.tau = _positive(tau, "tau")
        if velocity is None:
            self.velocity = np.zeros_like(self.center)
        else:
            self.velocity = _as_float_array(velocity, "velocity")
            if self.velocity.shape != self.center.shape:
                raise ProblemError(
                    f"velocity: expected {self.center.size} components like center, got shape "
                    f"{self.velocity.shape}"
                )
        self.moving = bool(np.any(self.velocity != 0))

    def center_at(self, t=None) -> np.ndarray:
        """c(t) = c + ċ t [m], shape t.shape + (dim,) (the fixed centre when t is None)."""
        if t is None or not self.moving:
            return self.center
        return self.center + np.asarray(t, dtype=float)[..., None] * self.velocity

    def check_space(self, space, name):
        if space.position_dim == 0:
            raise ProblemError(f"{name}: a Sphere needs a space with a position; {space.name} has none")
        if self.center.shape != (space.position_dim,):
            raise ProblemError(
                f"{name}.center: expected {space.position_dim} coordinates for {space.name}, "
                f"got {self.center.shape[0]}"
            )

    def level(self, space, g, t=None):
        d = space.position(g) - self.center_at(t)
        return np.sum(d * d, axis=-1) - self.radius**2

    def level_differential(self, space, g, t=None):
        d = space.position(g) - self.center_at(t)
        P = space.position_jacobian(g)
        return 2 * np.einsum("...i,...ij->...j", d, P)

    def clearance(self, space, g, t=None):
        d = space.position(g) - self.center_at(t)
        return np.linalg.norm(d, axis=-1) - self.radius

    def __repr__(self):
        moving = f", velocity={self.velocity.tolist()}" if self.moving else ""
        return f"Sphere(center={self.center.tolist()}, radius={self.radius}, tau={self.tau}{moving})"


class ForbiddenOrientation(Obstacle):
    """A forbidden orientation Q on SO(3) (or the rotation of SE(3)):
    V = τ / (|log(Qᵀ R)|² − ρ²), the angle |log(QᵀR)| [rad] being the geodesic distance of
    the bi-invariant metric. ρ = 0 (default) forbids the single orientation Q, as in the
    paper; ρ > 0 forbids the ball of angular radius ρ around Q (an exclusion cone).

    Args:
        Q: 3x3 rotation matrix.
        tau: τ > 0.
        radius: ρ [rad], 0 ≤ ρ < π.
    """

    kind = "forbidden orientation"
    kernel_kind = "orientation"
    unit = "rad"

    def __init__(self, Q, tau: float, radius: float = 0.0):
        self.Q = check_rotation(Q, "Q")
        self.tau = _positive(tau, "tau")
        r = float(radius)
        if not np.isfinite(r) or r < 0 or r >= np.pi:
            raise ProblemError(f"radius: expected 0 <= radius < pi [rad], got {radius!r}")
        self.radius = r

    def check_space(self, space, name):
        if space.rotation_slice is None:
            raise ProblemError(
                f"{name}: ForbiddenOrientation needs a space with a 3-D rotation (SO3, SE3); "
                f"{space.name} has none"
            )

    def _phi(self, space, g):  # static: every method below ignores t
        R = space.rotation(g)
        return so3_log(np.einsum("ji,...jk->...ik", self.Q, R))

    def level(self, space, g, t=None):
        phi = self._phi(space, g)
        return np.sum(phi * phi, axis=-1) - self.radius**2

    def level_differential(self, space, g, t=None):
        # d/dε log(QᵀR exp(εω)) = Jr⁻¹(φ) ω and φᵀ Jr⁻¹(φ) = φᵀ, so df = 2 φ on the
        # rotation coordinates.
        phi = self._phi(space, g)
        out = np.zeros(phi.shape[:-1] + (space.dim,))
        out[..., space.rotation_slice] = 2 * phi
        return out

    def clearance(self, space, g, t=None):
        phi = self._phi(space, g)
        return np.linalg.norm(phi, axis=-1) - self.radius

    def __repr__(self):
        return f"ForbiddenOrientation(tau={self.tau}, radius={self.radius})"
