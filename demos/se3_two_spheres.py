"""The paper's SE(3) example: a rigid body through two waypoints between two spheres.

Section 3 of Bloch, Camarinha & Colombo: J = M = I, σ = 0.5, τ₁ = 1.7 (unit sphere at the
origin), τ₂ = 1.1 (radius √2 at (2, 2, 2)), waypoints at 0.74 s and 1.43 s, T = 1.87 s,
as written in models/se3_two_spheres.toml. Prints J by term, the clearance to each
sphere, the optimality certificate and the solve time; writes animation.html (a
self-contained page, open it from disk), plot_*.png and trajectory.npz/.csv into --out.

    python demos/se3_two_spheres.py [--out DIR] [--fast] [--verbose] [--live] [--open]
"""

import argparse
import pathlib
import sys
import webbrowser

import planner
from planner.viz.animate import animate
from planner.viz.plots import save_figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/se3_two_spheres"))
    parser.add_argument("--fast", action="store_true", help="coarse knots ([solver] fast_dt of the scenario file)")
    parser.add_argument("--verbose", action="store_true", help="one line per solver iteration")
    parser.add_argument("--live", action="store_true", help="also serve the animation on 127.0.0.1")
    parser.add_argument("--open", action="store_true", help="open the animation in a browser")
    args = parser.parse_args(argv)

    scene = planner.bundled("se3_two_spheres")              # models/se3_two_spheres.toml
    problem = scene.problem                                  # times, waypoints, v0, vT, σ, spheres
    # planner.solve(problem, **scene.settings(fast)): the file's [solver] method, dt, tol
    traj = scene.solve(fast=args.fast, verbose=args.verbose)
    print(traj.summary())                    # J by term, clearance per sphere, errors, solve time
    print(planner.certify(problem, traj))    # residual of the necessary conditions per segment

    args.out.mkdir(parents=True, exist_ok=True)
    scene = animate(traj, title=f"The paper's SE(3) example: J = {traj.cost:.5g}")
    files = [scene.write_html(args.out / "animation.html"), traj.save_npz(args.out / "trajectory.npz"),
             traj.save_csv(args.out / "trajectory.csv"), *save_figures(traj, args.out, prefix="plot_")]
    print("wrote", ", ".join(map(str, files)))
    if args.live:                            # a meshcat server on 127.0.0.1 until Enter
        viewer = scene.show_live(open_browser=args.open)
        input(f"live viewer at {viewer.url}; press Enter to stop ")
        viewer.close()
    elif args.open:
        webbrowser.open(files[0].resolve().as_uri())
    return 0


if __name__ == "__main__":
    sys.exit(main())
