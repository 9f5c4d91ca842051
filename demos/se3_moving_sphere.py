"""A rigid body passes behind a sphere that crosses its path.

The body (m = 1.5 kg, rotational inertia diag(0.05, 0.08, 0.1) kg m²) goes from the origin
to (4, 0, 0) m, turning 90° about z, in T = 2 s, at rest at both ends. A sphere of radius
0.6 m starts at (2, −2, 0) and moves at 2.5 m/s along +y: it is on the straight path at
t = 0.8 s, just before the body gets there. ``Sphere(..., velocity=...)`` makes the
potential, its derivatives and every clearance check use the centre c + ċ (t − T_0), so
the body passes behind the sphere. Planned as if the sphere stood still, the body would
hit it: the script prints that plan's clearance to the moving sphere. Same problem as
models/se3_moving_sphere.toml. Writes animation.html (the sphere moves on the body's
timeline; open it from disk), plot_*.png and trajectory.npz into --out.

    python demos/se3_moving_sphere.py [--out DIR] [--fast] [--open]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import webbrowser

import numpy as np

import planner
from planner.viz.animate import animate
from planner.viz.plots import plot_clearance, save_figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/se3_moving_sphere"))
    parser.add_argument("--fast", action="store_true", help="coarse knots ([solver] fast_dt of the scenario file)")
    parser.add_argument("--open", action="store_true", help="open the animation in a browser")
    args = parser.parse_args(argv)

    scene = planner.bundled("se3_moving_sphere")    # models/se3_moving_sphere.toml
    problem = scene.problem                         # SE3(pin.Inertia(1.5, 0, diag(0.05, 0.08, 0.1)))
    space, sphere = problem.space, problem.obstacles[0]   # Sphere(c, ρ, τ, velocity=ċ)
    still = planner.Sphere(sphere.center, sphere.radius, sphere.tau)        # the same, not moving
    frozen = planner.Problem(space, problem.times, [space.to_user_point(w) for w in problem.waypoints],
                             problem.v0, problem.vT, sigma=problem.sigma, obstacles=[still])
    traj = scene.solve(fast=args.fast)                                      # [solver]: dt, fast_dt
    static = planner.solve(frozen, **scene.settings(fast=args.fast))
    print(traj.summary())
    t = np.linspace(problem.times[0], problem.times[-1], 2001)               # 1 kHz
    clear = sphere.clearance(space, traj.points(t), t - problem.times[0])  # against c + ċ t
    naive = sphere.clearance(space, static.points(t), t - problem.times[0])
    k, j = np.argmin(clear), np.argmin(naive)
    y_body, y_sphere = traj(t[k]).translation[1], sphere.center_at(t[k])[1]
    print(f"moving sphere: closest approach {clear[k]:.3f} m at t = {t[k]:.3f} s (the body at "
          f"y = {y_body:+.3f} m, the sphere at y = {y_sphere:+.3f} m: "
          f"{'behind' if y_body < y_sphere else 'in front of'} it)")
    print(f"planned as if the sphere stood still: J = {static.cost:.4g}, min clearance to the "
          f"moving sphere {naive[j]:.3f} m at t = {t[j]:.3f} s ({'collides' if naive[j] < 0 else 'clear'})")

    args.out.mkdir(parents=True, exist_ok=True)
    page = animate(traj, title=f"behind a moving sphere: J = {traj.cost:.4g}").write_html(
        args.out / "animation.html")
    files = [page, *save_figures(traj, args.out, prefix="plot_"), traj.save_npz(args.out / "trajectory.npz")]
    plot_clearance(traj, compare={"planned as if it stood still": static}).savefig(
        args.out / "plot_clearance.png", dpi=110)                          # both plans
    print("wrote", ", ".join(map(str, files)))
    if args.open:
        webbrowser.open(page.as_uri())
    return 0


if __name__ == "__main__":
    sys.exit(main())
