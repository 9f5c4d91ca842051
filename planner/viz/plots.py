"""Matplotlib figures of a solved trajectory (the paper's figures and diagnostics).

Every function returns a ``matplotlib.figure.Figure``. Figures are built with the
object-oriented API (``Figure`` + the Agg canvas), so nothing needs a display and
``pyplot`` is imported only when ``show=True`` is asked for.

* :func:`plot_path_3d` — SE(3)/R³: the path among the spheres (wireframes), body axes
  along the path, waypoints marked (the paper's SE(3) figure).
* :func:`plot_planar` — SE(2)/Unicycle/R²: the path among the disks with headings and
  waypoints, and θ(t).
* :func:`plot_attitude` — SO(3): the trace of the body x axis R(t)·e_x on the unit
  sphere, the forbidden directions Q·e_x with their cones, and the angle to each
  forbidden orientation over time.
* :func:`plot_clearance` — clearance to each obstacle over time [m or rad] (moving spheres
  against their centre at each time; optionally other trajectories against the same
  obstacles, e.g. a plan that ignored their motion).
* :func:`plot_timing` — after ``solve(..., optimize_times=True)``: J against the waypoint
  times, along the line from the given times to the optimised ones and over each interior
  time alone (:func:`timing_sweep`, a few warm-started solves), both marked.
* :func:`plot_profiles` — speed and covariant-acceleration norm over time.
* :func:`plot_convergence` — the solver's cost history (``traj.info.cost_history``) and
  its notes.
* :func:`plot_joints` — a robot's joint positions and velocities against their limits.
* :func:`plot_robot_clearance` — a robot's distance to each obstacle and its
  self-collision distance over time [m].
Moving spheres are drawn in the path figures at their closest approach to the body
(with the body's position then), faintly at the start and the end, and the track of
their centre.

* :func:`save_figures` — all figures that apply, as PNG files (a robot: joints,
  clearance, convergence).
"""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np

from planner.viz.animate import space_kind

_OBST = "#cc3333"
_PATH = "#1f4e99"


def _figure(show: bool, **kw):
    if show:
        import matplotlib.pyplot as plt

        return plt.figure(**kw)
    from matplotlib.figure import Figure

    return Figure(**kw)


def _times(traj, n: int = 600) -> np.ndarray:
    return np.linspace(traj.t0, traj.tf, n)


def _mark_waypoints(ax, traj) -> None:
    for T in traj.problem.times[1:-1]:
        ax.axvline(T, color="0.6", lw=0.8, ls="--")


def _set_equal_3d(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo))
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    try:
        ax.set_box_aspect((1, 1, 1))
    except AttributeError:  # pragma: no cover - old matplotlib
        pass


def _sphere_mesh(center, radius, n: int = 24):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2))
    return (center[0] + radius * np.cos(u) * np.sin(v), center[1] + radius * np.sin(u) * np.sin(v),
            center[2] + radius * np.cos(v))


def _speed_text(ob) -> str:
    return f"ċ = ({', '.join(f'{v:.3g}' for v in ob.velocity)}) m/s"


def _moving_sphere_marks(traj, j: int, t: np.ndarray):
    """A moving sphere j against the body at times t: ((index of the closest approach, the
    centre then), the centres at the first and last time (2, n): its straight track)."""
    ob = traj.problem.obstacles[j]
    C = traj.clearance_profile(t)[j]
    k = int(np.argmin(C))
    t_rel = t - traj.problem.times[0]
    ends = ob.center_at(np.array([t_rel[0], t_rel[-1]]))
    return (k, ob.center_at(t_rel[k])), ends


# ------------------------------------------------------------------------- paths
def plot_path_3d(traj, show: bool = False, frames: int = 12):
    """SE(3) or R³: the path in 3-D among the spheres, with body axes at ``frames`` instants."""
    from planner.obstacles import Sphere

    space = traj.space
    if space.position_dim != 3:
        raise ValueError(f"plot_path_3d: needs a 3-D position (SE3, R³), not {space.name}")
    fig = _figure(show, figsize=(7.5, 6.5))
    ax = fig.add_subplot(projection="3d")
    t = _times(traj)
    x = traj.points(t)
    p = space.position(x)
    ax.plot(p[:, 0], p[:, 1], p[:, 2], color=_PATH, lw=2, label="path x(t)")
    pts = [p]
    for j, ob in enumerate(traj.problem.obstacles):
        if isinstance(ob, Sphere):
            label = f"obstacle {j}: ρ = {ob.radius:.3g} m, τ = {ob.tau:.3g}"
            if not ob.moving:
                X, Y, Z = _sphere_mesh(ob.center, ob.radius)
                ax.plot_wireframe(X, Y, Z, color=_OBST, lw=0.5, alpha=0.6, label=label)
                pts.append(np.array([ob.center - ob.radius, ob.center + ob.radius]))
                continue
            (k, c), track = _moving_sphere_marks(traj, j, t)
            X, Y, Z = _sphere_mesh(c, ob.radius)
            ax.plot_wireframe(X, Y, Z, color=_OBST, lw=0.5, alpha=0.6,
                              label=f"{label}, moving: at t = {t[k]:.3g} s (closest)")
            for ce in track:
                X, Y, Z = _sphere_mesh(ce, ob.radius, 16)
                ax.plot_wireframe(X, Y, Z, color=_OBST, lw=0.3, alpha=0.15)
            ax.plot(track[:, 0], track[:, 1], track[:, 2], color=_OBST, ls="--", lw=1,
                    label=f"its centre, {_speed_text(ob)}")
            ax.scatter(*p[k], color=_PATH, s=30, depthshade=False, label=f"body at t = {t[k]:.3g} s")
            ax.plot(*np.array([p[k], c]).T, color=_OBST, lw=0.8, ls=":")
            pts += [np.array([ce - ob.radius, ce + ob.radius]) for ce in track]
    wp = space.position(traj.problem.waypoints)
    ax.scatter(wp[:, 0], wp[:, 1], wp[:, 2], color="k", s=40, depthshade=False, label="waypoints")
    for i, (q, T) in enumerate(zip(wp, traj.problem.times)):
        ax.text(q[0], q[1], q[2], f"  t={T:.3g} s", fontsize=8)
    if space_kind(space) == "SE3" and frames:
        L = 0.08 * float(np.max(np.ptp(np.concatenate(pts), axis=0)))
        tf = np.linspace(traj.t0, traj.tf, frames)
        g = traj.points(tf)
        for k, col in enumerate(("#e02020", "#20b020", "#2040e0")):
            d = g[:, :3, k] * L
            ax.quiver(g[:, 0, 3], g[:, 1, 3], g[:, 2, 3], d[:, 0], d[:, 1], d[:, 2], color=col,
                      lw=1, label="body x, y, z axes" if k == 0 else None)
    _set_equal_3d(ax, np.concatenate(pts))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"{space.name} path, J = {traj.cost:.5g}")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return fig


def plot_planar(traj, show: bool = False, headings: int = 16):
    """SE(2)/Unicycle/R²: the path among the disks (headings as arrows) and θ(t)."""
    from planner.obstacles import Sphere

    space = traj.space
    if space.position_dim != 2:
        raise ValueError(f"plot_planar: needs a planar position (SE2, R²), not {space.name}")
    se2 = space_kind(space) == "SE2"
    fig = _figure(show, figsize=(11, 4.8) if se2 else (6, 5))
    ax = fig.add_subplot(1, 2 if se2 else 1, 1)
    t = _times(traj)
    x = traj.points(t)
    ax.plot(x[:, 0], x[:, 1], color=_PATH, lw=2, label="path (x, y)")
    for j, ob in enumerate(traj.problem.obstacles):
        if isinstance(ob, Sphere):
            from matplotlib.patches import Circle

            label = f"obstacle {j}: ρ = {ob.radius:.3g} m, τ = {ob.tau:.3g}"
            if not ob.moving:
                ax.add_patch(Circle(ob.center, ob.radius, color=_OBST, alpha=0.3, label=label))
                continue
            (k, c), track = _moving_sphere_marks(traj, j, t)
            ax.add_patch(Circle(c, ob.radius, color=_OBST, alpha=0.3,
                                label=f"{label}, moving: at t = {t[k]:.3g} s (closest)"))
            for ce in track:
                ax.add_patch(Circle(ce, ob.radius, fill=False, color=_OBST, alpha=0.35, ls=":"))
            ax.plot(track[:, 0], track[:, 1], color=_OBST, ls="--", lw=1,
                    label=f"its centre, {_speed_text(ob)}")
            ax.plot(*x[k, :2], "o", color=_PATH, ms=6, label=f"body at t = {t[k]:.3g} s")
            ax.plot(*np.array([x[k, :2], c]).T, color=_OBST, lw=0.8, ls=":")
            ax.update_datalim(np.concatenate([track - ob.radius, track + ob.radius]))
    W = traj.problem.waypoints
    ax.plot(W[:, 0], W[:, 1], "ko", label="waypoints")
    for i, T in enumerate(traj.problem.times):
        ax.annotate(f"t={T:.3g} s", W[i, :2], textcoords="offset points", xytext=(5, 5), fontsize=8)
    if se2:
        th = np.linspace(traj.t0, traj.tf, headings)
        g = traj.points(th)
        span = float(np.max(np.ptp(x[:, :2], axis=0))) or 1.0
        ax.quiver(g[:, 0], g[:, 1], np.cos(g[:, 2]), np.sin(g[:, 2]), color="#e0a020", width=0.004,
                  scale=1 / (0.06 * span), scale_units="xy", angles="xy", label="heading")
        ax.quiver(W[:, 0], W[:, 1], np.cos(W[:, 2]), np.sin(W[:, 2]), color="k", width=0.004,
                  scale=1 / (0.06 * span), scale_units="xy", angles="xy")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{type(space).__name__} path, J = {traj.cost:.5g}")
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    if se2:
        ax2 = fig.add_subplot(1, 2, 2)
        ax2.plot(t, x[:, 2], color=_PATH, lw=2, label="θ(t)")
        ax2.plot(traj.problem.times, W[:, 2], "ko", label="waypoint θ (mod 2π)")
        _mark_waypoints(ax2, traj)
        ax2.set_xlabel("t [s]")
        ax2.set_ylabel("θ [rad]")
        ax2.set_title("heading")
        ax2.legend(fontsize=8)
        ax2.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_attitude(traj, show: bool = False):
    """SO(3): the body x axis R(t)·e_x on the unit sphere (waypoints marked), the forbidden
    directions Q·e_x with cones of half-angle ρ, and the angle |log(QᵀR(t))| [rad]."""
    from planner.groups import so3_log
    from planner.obstacles import ForbiddenOrientation

    space = traj.space
    if space.rotation_slice is None:
        raise ValueError(f"plot_attitude: needs a rotation (SO3, SE3), not {space.name}")
    fig = _figure(show, figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    t = _times(traj)
    R = space.rotation(traj.points(t))
    X, Y, Z = _sphere_mesh(np.zeros(3), 1.0, 30)
    ax.plot_wireframe(X, Y, Z, color="0.8", lw=0.3)
    for k, (col, lab) in enumerate(zip(("#e02020", "#20b020", "#2040e0"), "xyz")):
        d = R[:, :, k]
        ax.plot(d[:, 0], d[:, 1], d[:, 2], color=col, lw=2 if k == 0 else 0.8,
                alpha=1 if k == 0 else 0.5, label=f"R(t)·e_{lab}")
    Rw = space.rotation(traj.problem.waypoints)
    ax.scatter(Rw[:, 0, 0], Rw[:, 1, 0], Rw[:, 2, 0], color="k", s=30, depthshade=False,
               label="waypoints (x axis)")
    forb = [(j, ob) for j, ob in enumerate(traj.problem.obstacles) if isinstance(ob, ForbiddenOrientation)]
    for j, ob in forb:
        d = ob.Q[:, 0]
        ax.quiver(0, 0, 0, *(1.15 * d), color=_OBST, lw=2, label=f"obstacle {j}: Q·e_x")
        if ob.radius > 0:
            # the circle of directions at angle ρ from Q e_x
            a = np.linspace(0, 2 * np.pi, 60)
            u = ob.Q[:, 1][:, None] * np.cos(a) + ob.Q[:, 2][:, None] * np.sin(a)
            c = np.cos(ob.radius) * d[:, None] + np.sin(ob.radius) * u
            ax.plot(c[0], c[1], c[2], color=_OBST, lw=1.2, label=f"cone ρ = {ob.radius:.3g} rad")
    _set_equal_3d(ax, np.array([[-1.0, -1, -1], [1, 1, 1]]))
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.set_title("body axes on the unit sphere")
    ax.legend(fontsize=7, loc="upper left")
    ax2 = fig.add_subplot(1, 2, 2)
    if forb:
        for j, ob in forb:
            ang = np.linalg.norm(so3_log(np.einsum("ji,...jk->...ik", ob.Q, R)), axis=-1)
            ax2.plot(t, ang, lw=2, label=f"|log(QᵀR)|, obstacle {j}")
            if ob.radius > 0:
                ax2.axhline(ob.radius, color=_OBST, ls=":", label=f"ρ = {ob.radius:.3g} rad")
        ax2.set_ylabel("angle to the forbidden orientation [rad]")
        ax2.set_title("distance to forbidden orientations")
    else:
        phi = so3_log(R)
        for k in range(3):
            ax2.plot(t, phi[:, k], label=f"log(R)_{'xyz'[k]}")
        ax2.set_ylabel("rotation vector [rad]")
        ax2.set_title("attitude")
    _mark_waypoints(ax2, traj)
    ax2.set_xlabel("t [s]")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------- diagnostics
def plot_clearance(traj, show: bool = False, compare: dict | None = None):
    """Signed clearance to each obstacle over time (minimum marked); a moving sphere's
    against its centre at each time (``traj.clearance_profile``).

    Args:
        compare: optional {label: trajectory}: other trajectories over the same times
            (e.g. one planned as if the spheres stood still), drawn dashed against
            ``traj``'s obstacles, moving as they move here.
    """
    fig = _figure(show, figsize=(7, 4))
    ax = fig.add_subplot()
    t = _times(traj, 1500)
    obs = traj.problem.obstacles
    if obs:
        C = traj.clearance_profile(t)
        for j, ob in enumerate(obs):
            k = int(np.argmin(C[j]))
            what = f"moving {ob.kind}, {_speed_text(ob)}" if ob.moving else ob.kind
            (line,) = ax.plot(t, C[j], lw=2, label=f"obstacle {j} ({what}), min {C[j][k]:.3g} {ob.unit}")
            ax.plot(t[k], C[j][k], "o", color=line.get_color())
            for label, other in (compare or {}).items():
                tc = np.clip(t, other.t0, other.tf)
                Co = traj.space.obstacle_clearances([ob], other.points(tc), tc - traj.problem.times[0])[0]
                ko = int(np.argmin(Co))
                ax.plot(t, Co, lw=1.3, ls="--", color=line.get_color(),
                        label=f"{label}: obstacle {j}, min {Co[ko]:.3g} {ob.unit}")
                ax.plot(t[ko], Co[ko], "x", color=line.get_color())
        ax.axhline(0.0, color="k", lw=0.8)
        units = sorted({ob.unit for ob in obs})
        ax.set_ylabel(f"clearance [{', '.join(units)}]")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no obstacles", ha="center", va="center", transform=ax.transAxes)
    _mark_waypoints(ax, traj)
    ax.set_xlabel("t [s]")
    ax.set_title("clearance to the obstacles")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _metric_norm(space, v: np.ndarray) -> np.ndarray:
    return np.sqrt(np.maximum(space.metric.inner(v, v), 0.0))


def plot_profiles(traj, show: bool = False):
    """Speed (metric norm ‖v‖ and, where they exist, linear [m/s] and angular [rad/s]
    speeds) and the norm of the covariant acceleration ‖D²x/dt²‖ over time."""
    space = traj.space
    t = _times(traj, 1000)
    _, v, _, w2 = traj.state(t)
    fig = _figure(show, figsize=(7, 6))
    ax1 = fig.add_subplot(2, 1, 1)
    ax1.plot(t, _metric_norm(space, v), lw=2, color="k", label="‖v‖ (inertia metric)")
    if space_kind(space) == "SE3":
        ax1.plot(t, np.linalg.norm(v[:, :3], axis=1), label="|linear| [m/s]")
        ax1.plot(t, np.linalg.norm(v[:, 3:], axis=1), label="|angular| [rad/s]")
    elif space_kind(space) == "SE2":
        ax1.plot(t, np.linalg.norm(v[:, :2], axis=1), label="|(vx, vy)| [m/s]")
        ax1.plot(t, np.abs(v[:, 2]), label="|ω| [rad/s]")
    elif space_kind(space) == "SO3":
        ax1.plot(t, np.linalg.norm(v, axis=1), label="|ω| [rad/s]")
    ax1.set_ylabel("speed")
    ax1.set_title("speed and covariant acceleration")
    ax2 = fig.add_subplot(2, 1, 2, sharex=ax1)
    ax2.plot(t, _metric_norm(space, w2), lw=2, color="k", label="‖D²x/dt²‖ (inertia metric)")
    if space_kind(space) == "SE3":
        ax2.plot(t, np.linalg.norm(w2[:, :3], axis=1), label="|linear part| [m/s²]")
        ax2.plot(t, np.linalg.norm(w2[:, 3:], axis=1), label="|angular part| [rad/s²]")
    ax2.set_ylabel("covariant acceleration")
    ax2.set_xlabel("t [s]")
    for ax in (ax1, ax2):
        _mark_waypoints(ax, traj)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_convergence(traj, show: bool = False):
    """The solver's cost history J_k (and J_k − J_final on a log scale), with its notes."""
    info = traj.info
    hist = np.asarray(info.cost_history or [], dtype=float)
    fig = _figure(show, figsize=(7, 4))
    ax = fig.add_subplot()
    if hist.size:
        it = np.arange(hist.size)
        ax.plot(it, hist, "o-", color="k", label="J")
        ax.set_ylabel("J")
        if hist.size > 1:
            ax2 = ax.twinx()
            gap = hist - hist[-1]
            ok = gap > 0
            if np.any(ok):
                ax2.semilogy(it[ok], gap[ok], "s--", color="#e02020", label="J − J_final")
                ax2.set_ylabel("J − J_final", color="#e02020")
                ax2.legend(loc="center right", fontsize=8)
        ax.legend(loc="upper right", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no cost history", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("iteration")
    ax.set_title(f"convergence: {info.method}, {info.iterations} iterations, residual {info.residual:.2e}")
    notes = info.notes or {}
    if notes:
        txt = "\n".join(f"{k}: {_short(v)}" for k, v in list(notes.items())[:8])
        ax.text(0.02, 0.02, txt, transform=ax.transAxes, fontsize=7, va="bottom",
                family="monospace", bbox=dict(fc="white", alpha=0.8, ec="0.7"))
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def timing_sweep(traj, line=(-0.25, 0.0, 0.25, 0.5, 0.75, 1.0, 1.25), points: int = 5,
                 window: float = 0.4, tol: float = 1e-10) -> dict[str, Any]:
    """J at waypoint times around those of a trajectory solved with ``optimize_times=True``.

    * along the line T(s) = T⁰ + s (T* − T⁰) from the given times T⁰ (s = 0) to the
      optimised ones T* (s = 1), at the ``line`` values of s;
    * over each interior time T_i alone (the others at T*), at ``points`` times within
      ± ``window`` × the shorter of its two segments around T*_i.

    Each J is a direct solve with ``traj``'s number of knot intervals per segment (as the
    optimiser counts them), warm-started from the nearest solution retimed
    (:func:`planner.timing.retimed_guess`); times whose solve fails, or that leave a
    segment shorter than a quarter of its shortest given/optimised duration, give NaN.
    Cost: len(line) + (N − 1) · points solves.

    Returns:
        {"initial_times", "times" (T*), "initial_cost", "cost", "line": (s, J),
        "per_time": [(T_i values, J), ...] for i = 1 … N−1, "solves"}.
    """
    from planner.direct import solve_direct
    from planner.errors import ProblemError, SolverError
    from planner.timing import retimed_guess

    notes = (traj.info.notes or {}).get("timing")
    if not notes:
        raise ValueError("timing_sweep: the trajectory was not solved with optimize_times=True")
    T0 = np.asarray(notes["initial_times"], dtype=float)
    T1 = np.asarray(traj.waypoint_times, dtype=float)
    steps = np.diff(traj.mesh.waypoint_knots)
    shortest = 0.25 * min(np.diff(T0).min(), np.diff(T1).min())
    solved = [traj]
    count = [0]

    def J(times: np.ndarray) -> float:
        if np.any(np.diff(times) < shortest):
            return float("nan")
        try:
            pb = traj.problem.with_times(times)
            near = min(solved, key=lambda tr: float(np.sum((tr.problem.times - times) ** 2)))
            out = solve_direct(pb, steps=steps, guess=retimed_guess(near, pb, steps), tol=tol)
        except (SolverError, ProblemError):
            return float("nan")
        count[0] += 1
        solved.append(out)
        return float(out.cost)

    def outward(values, centre, make):  # solve from the centre outwards (close warm starts)
        values = np.asarray(values, dtype=float)
        out = np.full(values.size, np.nan)
        for i in np.argsort(np.abs(values - centre), kind="stable"):
            times = make(values[i])
            out[i] = traj.cost if times is None else J(times)
        return out

    s = np.asarray(line, dtype=float)
    Js = outward(s, 1.0, lambda v: None if v == 1.0 else T0 + v * (T1 - T0))
    per_time = []
    for i in range(1, T1.size - 1):
        half = window * min(T1[i] - T1[i - 1], T1[i + 1] - T1[i])
        Ti = np.linspace(T1[i] - half, T1[i] + half, points)
        if points % 2 == 0:
            Ti = np.sort(np.append(Ti, T1[i]))

        def make(v, i=i):
            if v == T1[i]:
                return None
            T = T1.copy()
            T[i] = v
            return T
        per_time.append((Ti, outward(Ti, T1[i], make)))
    return {"initial_times": T0, "times": T1, "initial_cost": float(notes["initial_cost"]),
            "cost": float(traj.cost), "line": (s, Js), "per_time": per_time, "solves": count[0]}


def plot_timing(traj, show: bool = False, sweep: dict | None = None, **kw):
    """J against the waypoint times after ``solve(..., optimize_times=True)``: left, J along
    the line from the given times (s = 0) to the optimised ones (s = 1); right, J over each
    interior time T_i alone around its optimum (given T⁰_i dotted, optimum T*_i marked).

    Args:
        sweep: the result of :func:`timing_sweep` (default: computed here, ``**kw`` passed).
    """
    sw = sweep if sweep is not None else timing_sweep(traj, **kw)
    fig = _figure(show, figsize=(11, 4.3))
    ax = fig.add_subplot(1, 2, 1)
    s, Js = sw["line"]
    ax.plot(s, Js, "-", color=_PATH, lw=1.8, marker=".", label="J(T⁰ + s (T* − T⁰))")
    ax.plot([0.0], [sw["initial_cost"]], "o", color=_OBST, ms=8,
            label=f"given times: J = {sw['initial_cost']:.5g}")
    ax.plot([1.0], [sw["cost"]], "*", color="k", ms=13, label=f"optimised: J = {sw['cost']:.5g}")
    ax.set_xlabel("s  (T(s) = T⁰ + s (T* − T⁰))")
    ax.set_ylabel("J")
    ax.set_title("J from the given to the optimised times")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax2 = fig.add_subplot(1, 2, 2)
    T0, T1 = sw["initial_times"], sw["times"]
    for i, (Ti, Ji) in enumerate(sw["per_time"], start=1):
        (ln,) = ax2.plot(Ti, Ji, "-", marker=".", lw=1.8, label=f"T_{i} alone (others at T*)")
        ax2.plot([T1[i]], [sw["cost"]], "*", color=ln.get_color(), ms=12,
                 label=f"T*_{i} = {T1[i]:.4g} s (given {T0[i]:.4g} s)")
        ax2.axvline(T0[i], color=ln.get_color(), ls=":", lw=1)
    for T in (T1[0], T1[-1]):
        ax2.axvline(T, color="0.5", lw=0.8)
    ax2.set_xlabel("waypoint time [s] (given times dotted; first and last fixed)")
    ax2.set_ylabel("J")
    ax2.set_title("J over each interior time around the optimum")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.suptitle(f"waypoint times: J {sw['initial_cost']:.5g} -> {sw['cost']:.5g} "
                 f"({sw['solves']} solves for these curves)", fontsize=10)
    fig.tight_layout()
    return fig


def _short(v: Any) -> str:
    s = f"{v:.4g}" if isinstance(v, float) else str(v)
    return s if len(s) < 60 else s[:57] + "..."


# ------------------------------------------------------------------------ robots
def _joint_rows(model) -> list[tuple[str, int, int, int, int]]:
    """(name, idx_q, nq, idx_v, nv) of each joint of a pin.Model but the universe."""
    return [(model.names[j], model.joints[j].idx_q, model.joints[j].nq, model.joints[j].idx_v,
             model.joints[j].nv) for j in range(1, model.njoints)]


def plot_joints(traj, show: bool = False):
    """A robot's joints over time, one row per joint: position against its limits (left;
    a continuous joint's angle atan2(sin, cos), a multi-coordinate joint's first three
    coordinates) and velocity against the URDF's velocity limit (right), limits dashed red.
    Units: rad, rad/s for revolute joints; m, m/s for prismatic ones."""
    robot = traj.space.robot
    rows = _joint_rows(robot.model)
    t = _times(traj, 600)
    _, v, _, _ = traj.state(t)
    q = traj.configurations(t)
    lo, hi, vlim = robot.lower, robot.upper, robot.velocity_limit
    fig = _figure(show, figsize=(10, 0.6 + 1.35 * len(rows)))
    axes = fig.subplots(len(rows), 2, sharex=True, squeeze=False)
    for r, (name, iq, nq, iv, nv) in enumerate(rows):
        axq, axv = axes[r]
        if nq == 1:
            axq.plot(t, q[:, iq], color=_PATH, lw=1.8)
            for lim in (lo[iq], hi[iq]):
                if np.isfinite(lim):
                    axq.axhline(lim, color=_OBST, ls="--", lw=1)
            axq.plot(traj.problem.times, traj.problem.waypoints[:, iq], "ko", ms=4)
        elif nq == 2 and nv == 1:  # continuous: unit complex (cos, sin)
            axq.plot(t, np.unwrap(np.arctan2(q[:, iq + 1], q[:, iq])), color=_PATH, lw=1.8)
        else:
            for c in range(min(nq, 3)):
                axq.plot(t, q[:, iq + c], lw=1.5, label=f"q[{iq + c}]")
            axq.legend(fontsize=7, loc="best")
        axq.set_ylabel(name, fontsize=8)
        for c in range(nv):
            axv.plot(t, v[:, iv + c], lw=1.5, color=_PATH if nv == 1 else None)
            lim = vlim[iv + c]
            if np.isfinite(lim):
                axv.axhline(lim, color=_OBST, ls="--", lw=1)
                axv.axhline(-lim, color=_OBST, ls="--", lw=1)
        peak = float(np.max(np.abs(v[:, iv:iv + nv])))
        frac = [peak / vlim[iv + c] for c in range(nv) if np.isfinite(vlim[iv + c]) and vlim[iv + c] > 0]
        axv.text(0.99, 0.95, f"peak |v| {peak:.3g}" + (f" ({100 * max(frac):.0f} % of limit)" if frac else ""),
                 transform=axv.transAxes, ha="right", va="top", fontsize=7)
        for ax in (axq, axv):
            _mark_waypoints(ax, traj)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
    axes[0, 0].set_title("joint position (limits dashed) [rad or m]", fontsize=9)
    axes[0, 1].set_title("joint velocity (limits dashed) [rad/s or m/s]", fontsize=9)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.suptitle(f"{robot.name}: joints, J = {traj.cost:.5g}", fontsize=10)
    fig.tight_layout()
    return fig


def plot_robot_clearance(traj, show: bool = False, samples: int = 300):
    """A robot's clearance over time: the smallest signed distance [m] between its
    collision geometry and each obstacle, and over its enabled self-collision pairs
    (dashed; on ``samples`` instants)."""
    space = traj.space
    t = _times(traj, samples)
    obs = traj.problem.obstacles
    fig = _figure(show, figsize=(9.5, 4.6))
    ax = fig.add_subplot()
    lows = []
    if obs:
        C = traj.clearance_profile(t)
        from matplotlib import colormaps

        colours = colormaps["tab20"].colors
        for j, ob in enumerate(obs):
            k = int(np.argmin(C[j]))
            (line,) = ax.plot(t, C[j], lw=1.4, color=colours[(2 * j + j // 10) % 20],
                              ls=("-", "-.", ":")[j // 20 % 3],
                              label=f"obstacle {j} ({ob.kind}), min {C[j][k]:.3g} m")
            ax.plot(t[k], C[j][k], "o", ms=3, color=line.get_color())
            lows.append(C[j][k])
    if space.self_collision and space.robot.self_collision_pairs:
        S = space.self_clearance(traj.points(t))
        ax.plot(t, S, "k--", lw=1.6, label=f"self-collision, min {S.min():.3g} m")
        lows.append(S.min())
    if not lows:
        ax.text(0.5, 0.5, "no obstacles, no self-collision pairs", ha="center", va="center",
                transform=ax.transAxes)
    ax.axhline(0.0, color="k", lw=0.8)
    if lows:  # the interesting range: from 0 to a few times the closest approach
        top = max(0.25, 3 * min(lows))
        ax.set_ylim(min(0.0, min(lows)) - 0.02 * top, top)
    _mark_waypoints(ax, traj)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("signed distance [m]")
    ax.set_title(f"{space.robot.name}: clearance of the collision geometry")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _robot_figures(traj, show: bool) -> dict[str, Any]:
    return {"joints": plot_joints(traj, show), "clearance": plot_robot_clearance(traj, show),
            "convergence": plot_convergence(traj, show)}


def _figure_sets() -> dict[type, Any]:
    """Space class -> its own figures(traj, show) (others: the rigid-body figures)."""
    from planner.joint_space import JointSpace

    return {JointSpace: _robot_figures}


# ------------------------------------------------------------------------ saving
def figures(traj, show: bool = False) -> dict[str, Any]:
    """All figures that apply to ``traj``'s space: name -> Figure (with optimised waypoint
    times also "timing", :func:`plot_timing`, which solves the problem a few more times)."""
    space = traj.space
    sets = _figure_sets()
    own = next((sets[c] for c in type(space).__mro__ if c in sets), None)
    if own is not None:
        return own(traj, show)
    out: dict[str, Any] = {}
    if space.position_dim == 3:
        out["path"] = plot_path_3d(traj, show)
    elif space.position_dim == 2:
        out["path"] = plot_planar(traj, show)
    if space_kind(space) == "SO3":
        out["attitude"] = plot_attitude(traj, show)
    out["clearance"] = plot_clearance(traj, show)
    out["profiles"] = plot_profiles(traj, show)
    out["convergence"] = plot_convergence(traj, show)
    if (traj.info.notes or {}).get("timing"):
        out["timing"] = plot_timing(traj, show)
    return out


def save_figures(traj, out_dir: str | pathlib.Path, prefix: str = "", dpi: int = 110,
                 show: bool = False) -> list[pathlib.Path]:
    """Save every figure of :func:`figures` as ``out_dir/<prefix><name>.png``; with
    ``show=True`` also open them on screen (blocks until the windows are closed)."""
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figures(traj, show).items():
        path = out_dir / f"{prefix}{name}.png"
        fig.savefig(path, dpi=dpi)
        paths.append(path)
    if show:
        import matplotlib.pyplot as plt

        plt.show()
    return paths


__all__ = ["plot_path_3d", "plot_planar", "plot_attitude", "plot_clearance", "plot_profiles",
           "plot_convergence", "plot_joints", "plot_robot_clearance", "plot_timing", "timing_sweep",
           "figures", "save_figures"]
