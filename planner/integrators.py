"""The necessary conditions as a first-order system, and Lie-group integrators for it.

State (x, z) with x ∈ G and z = (v, w₂, w₃) ∈ 𝔤³ in body coordinates: v the body
velocity, w₂ = D²x/dt² (covariant acceleration), w₃ = D³x/dt³. With DW/dt = x·(w' + ∇_v w)
for W = x·w, the condition D⁴x + R(D²x, ẋ)ẋ − σ D²x + ½ Σ grad V_r = 0 reads

    x'  = x·v
    v'  = w₂ − ∇_v v
    w₂' = w₃ − ∇_v w₂
    w₃' = −∇_v w₃ − R(w₂, v) v + σ w₂ − ½ Σ_r 𝕀⁻¹ dV_r(x)

(on Rⁿ: x'''' − σ x'' + ½ ∇V = 0). Arrays are batched over leading axes: x has shape
(B, *point_shape), z has shape (B, 3, n), so many shooting nodes (and their finite-
difference perturbations) are integrated at once.

:func:`rkmk4_step` is the Runge–Kutta–Munthe-Kaas method built on classical RK4: the point
moves as x = x₀·Exp(Θ) with Θ' = dexp⁻¹_{−Θ}(v) = v + ½[Θ, v] + (1/12)[Θ, [Θ, v]] + O(Θ⁴)
(the truncation is beyond the method's order 4), the algebra part z is plain RK4.
:func:`symplectic_euler_step` is the paper's first-order scheme (a baseline).
"""

from __future__ import annotations

import numpy as np

from .obstacles import potential_gradient_at
from .problem import Problem


def split_state(z: np.ndarray):
    """(v, w₂, w₃) views of z, shape (..., 3, n)."""
    return z[..., 0, :], z[..., 1, :], z[..., 2, :]


def vector_field(problem: Problem, x: np.ndarray, z: np.ndarray, t=None) -> np.ndarray:
    """z' = (v', w₂', w₃') of the necessary conditions at (x, z), shape (..., 3, n); ``t``:
    the states' times since T_0 (moving spheres' centres there; None = as given) — the
    Euler–Lagrange equation of ∫ ½(‖D²x‖² + σ‖ẋ‖² + Σ V_r(x, t)) dt is the static one
    with ∇V evaluated at t."""
    m = problem.space.metric
    v, w2, w3 = split_state(z)
    Gv = m.connection_matrix(v)  # z ↦ ∇_v z
    dv = w2 - (Gv @ v[..., None])[..., 0]
    dw2 = w3 - (Gv @ w2[..., None])[..., 0]
    curv = (m.curvature_matrix_first(v) @ w2[..., None])[..., 0]  # R(w₂, v) v
    dw3 = -(Gv @ w3[..., None])[..., 0] - curv + problem.sigma * w2
    if problem.obstacles:
        dw3 = dw3 - 0.5 * potential_gradient_at(problem.space, problem.obstacles, x, t)
    return np.stack([dv, dw2, dw3], axis=-2)


def body_acceleration(problem: Problem, z: np.ndarray) -> np.ndarray:
    """v' = w₂ − ∇_v v from a state z, batched."""
    v, w2, _ = split_state(z)
    return w2 - problem.space.metric.connection(v, v)


def _dexpinv(space, theta: np.ndarray, u: np.ndarray) -> np.ndarray:
    """dexp⁻¹_{−Θ}(u) truncated after the second bracket: u + ½[Θ,u] + (1/12)[Θ,[Θ,u]]."""
    br = space.metric.bracket
    b1 = br(theta, u)
    return u + 0.5 * b1 + (1.0 / 12.0) * br(theta, b1)


def rkmk4_step(problem: Problem, x: np.ndarray, z: np.ndarray, h, t=None):
    """One RKMK4 step of size h (scalar or shape (B,)) from (x, z), starting at time t
    (since T_0, scalar or (B,); the stages at t, t + h/2, t + h/2, t + h; None: static
    obstacles). Returns (x, z)."""
    space = problem.space
    h = np.asarray(h, dtype=float)
    ts = (None,) * 3 if t is None else (t, t + 0.5 * h, t + h)
    hv = h[..., None] if h.ndim else h  # for (B, n) algebra vectors
    hz = h[..., None, None] if h.ndim else h  # for (B, 3, n) states

    def stage(theta, zs, tk):
        xs = x if theta is None else space.compose(x, space.exp(theta))
        vs = zs[..., 0, :]
        K = vs if theta is None else _dexpinv(space, theta, vs)
        return K, vector_field(problem, xs, zs, tk)

    K1, L1 = stage(None, z, ts[0])
    K2, L2 = stage(0.5 * hv * K1, z + 0.5 * hz * L1, ts[1])
    K3, L3 = stage(0.5 * hv * K2, z + 0.5 * hz * L2, ts[1])
    K4, L4 = stage(hv * K3, z + hz * L3, ts[2])
    theta = hv / 6.0 * (K1 + 2 * K2 + 2 * K3 + K4)
    x_new = space.compose(x, space.exp(theta))
    z_new = z + hz / 6.0 * (L1 + 2 * L2 + 2 * L3 + L4)
    return x_new, z_new


def flow(problem: Problem, x: np.ndarray, z: np.ndarray, duration, steps: int, start=None):
    """Integrate over ``duration`` (scalar or (B,)) with ``steps`` equal RKMK4 steps from
    the times ``start`` [s since T_0] (scalar or (B,): where moving spheres are; None: at
    their centres as given).

    Compiled (:func:`planner.flow_kernels.compiled_flow`) when
    :func:`planner.flow_kernels.supports` the problem (the kernels' obstacles, static or
    spheres moving as c + ċ t), else :func:`flow_reference`."""
    from . import flow_kernels

    if flow_kernels.supports(problem):
        return flow_kernels.compiled_flow(problem, x, z, duration, steps, start)
    return flow_reference(problem, x, z, duration, steps, start)


def flow_reference(problem: Problem, x: np.ndarray, z: np.ndarray, duration, steps: int, start=None):
    """:func:`flow` by batched numpy operations (:func:`rkmk4_step`): the reference the
    compiled kernels are tested against, and the flow of problems they do not take (e.g.
    obstacles moving otherwise than c + ċ t), from the times ``start`` [s since T_0]
    (scalar or (B,))."""
    h = np.asarray(duration, dtype=float) / steps
    for i in range(steps):
        x, z = rkmk4_step(problem, x, z, h, None if start is None else start + i * h)
    return x, z


def symplectic_euler_step(problem: Problem, x: np.ndarray, z: np.ndarray, h: float, t=None):
    """The paper's first-order scheme: update the highest derivative first and feed each new
    value into the next equation (w₃ → w₂ → v → x, a symplectic-Euler-type ordering),
    x_{k+1} = x_k·Exp(h v_{k+1}); ∇V at the step's start time t (since T_0; None: static
    obstacles). Returns (x, z)."""
    space = problem.space
    m = space.metric
    v, w2, w3 = split_state(z)
    f = vector_field(problem, x, z, t)
    w3n = w3 + h * f[..., 2, :]
    w2n = w2 + h * (w3n - m.connection(v, w2))
    vn = v + h * (w2n - m.connection(v, v))
    xn = space.compose(x, space.exp(h * vn))
    return xn, np.stack([vn, w2n, w3n], axis=-2)
