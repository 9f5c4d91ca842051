"""Optimal waypoint times: J before and after letting the planner choose them.

models/timing.toml flies the hector quadrotor through four gates 1.2 m, 4.3 m and 1.5 m
apart in T = 3 s, with the gates timed evenly (1 s each) by hand. ``planner.solve(problem,
optimize_times=True)`` keeps the first and last times and the order, and minimises J over
the interior ones (a finite-difference gradient of the solved J, warm-started inner
solves, SLSQP); ``traj.waypoint_times`` holds them. The script prints J and the times
before and after, and writes animation.html, plot_*.png (plot_timing.png: J against the
times, a few more solves) and trajectory.npz into --out. Any scenario file with at least
three waypoints works, e.g. the paper's SE(3) example:

    python demos/timing.py [--scenario models/se3_two_spheres.toml] [--out DIR] [--fast] [--open]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time
import webbrowser

import planner
from planner.viz.animate import animate
from planner.viz.plots import save_figures

MODELS = pathlib.Path(__file__).resolve().parents[1] / "models"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=pathlib.Path, default=MODELS / "timing.toml")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/timing"))
    parser.add_argument("--fast", action="store_true", help="coarse knots ([solver] fast_dt of the scenario file)")
    parser.add_argument("--open", action="store_true", help="open the animation in a browser")
    args = parser.parse_args(argv)

    scene = planner.load_scenario(args.scenario)
    problem = scene.problem                                  # times as written in the file
    t0 = time.perf_counter()
    given = scene.solve(fast=args.fast, optimize_times=False)   # [solver] dt (fast_dt), tol
    t1 = time.perf_counter()
    best = scene.solve(fast=args.fast, optimize_times=True)     # and min_duration
    t2 = time.perf_counter()
    notes = best.info.notes["timing"]                        # solves, iterations, converged, ...
    fmt = lambda ts: "[" + ", ".join(f"{t:.4f}" for t in ts) + "] s"
    print(f"{scene.name}: {len(problem.times)} waypoints, T = {problem.times[-1] - problem.times[0]:g} s")
    print(f"  given times     {fmt(given.waypoint_times)}: J = {given.cost:.6g}  ({t1 - t0:.2f} s)")
    print(f"  optimised times {fmt(best.waypoint_times)}: J = {best.cost:.6g}  ({t2 - t1:.2f} s, "
          f"{notes['solves']} solves, {notes['iterations']} SLSQP iterations)")
    print(f"  J {100 * (best.cost - given.cost) / given.cost:+.1f} %; clearance "
          + ", ".join(f"{c:.3g}" for c in best.clearance()))

    args.out.mkdir(parents=True, exist_ok=True)
    page = animate(best, body=scene.view.get("body", "auto"),
                   title=f"{scene.name}, optimised times: J = {best.cost:.4g}").write_html(args.out / "animation.html")
    files = [page, *save_figures(best, args.out, prefix="plot_"), best.save_npz(args.out / "trajectory.npz")]
    print("wrote", ", ".join(map(str, files)))
    if args.open:
        webbrowser.open(page.as_uri())
    return 0


if __name__ == "__main__":
    sys.exit(main())
