"""A free rigid body on SE(2) on the unicycle's data, beside the unicycle.

models/planar_body.toml: SE2(mass = 1, inertia = 2) through the waypoints, end velocities
and disks of models/unicycle.toml, without the knife-edge constraint. Solving both shows
what the constraint costs: the free body slides sideways (vy ≠ 0) and reaches a lower J.
Prints J by term, clearances and the certificate of the free body, both J and the
largest lateral velocity of each; writes animation.html, plot_*.png and trajectory.npz
into --out.

    python demos/planar_body.py [--out DIR] [--fast] [--open]
"""

import argparse
import pathlib
import sys
import webbrowser

import numpy as np

import planner
from planner.viz.results import write_results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/planar_body"))
    parser.add_argument("--fast", action="store_true", help="coarse knots ([solver] fast_dt of the scenario file)")
    parser.add_argument("--open", action="store_true", help="open the animation in a browser")
    args = parser.parse_args(argv)
    scene = planner.bundled("planar_body")
    body = scene.problem                                 # space: planner.SE2(1, 2)
    traj = scene.solve(fast=args.fast)                   # each with its file's [solver] table
    print(traj.summary())
    print(planner.certify(body, traj))
    wheel = planner.bundled("unicycle").solve(fast=args.fast)
    for name, tr in (("free body", traj), ("unicycle", wheel)):
        vy = tr.sample(1000.0)["v"][:, 1]                # body twist (vx, vy, ω)
        print(f"{name:>9s}: J = {tr.cost:.6g}, largest lateral velocity |vy| = {np.abs(vy).max():.3g} m/s")

    # animation.html (meshcat, self-contained), trajectory.npz (100 Hz samples), plot_*.png
    files = write_results(traj, args.out, title=f"A free planar body: J = {traj.cost:.5g}")
    print("wrote", ", ".join(map(str, files)))
    if args.open:
        webbrowser.open(files[0].resolve().as_uri())
    return 0


if __name__ == "__main__":
    sys.exit(main())
