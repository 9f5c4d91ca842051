"""Cost per configuration of the robot collision queries (:mod:`planner.robot_collision`):
the per-point API in a Python loop (before) against the batched one (after).

    python -m benchmarks.bench_robot_collision [--points 1500] [--repeat 5] [--out benchmarks/results/robot_collision.md]

Robot: the Panda (fingers locked) through ``JointSpace(panda).collision(boxes)``: its 16
moving geometries x the boxes, plus its 44 SRDF self pairs, influence 0.1 m (the
solver's defaults). Scenes: 1, 10 and 100 random boxes (edges 5-20 cm, random
orientations, seeded) in [-1.2, 1.2]^2 x [0, 1.4] m outside a 30 cm column around the
base. Configurations (seeded, all collision-free):

* ``random``: uniform within the joint limits (no coherence between points);
* ``trajectory``: a smooth path through random waypoints near the reference posture,
  sampled at ``--points`` points (what the transcription and the clearance checks see).

Rows, in µs per configuration (median over ``--repeat`` runs; the loops of the old API
on ``min(--points, --loop-points)`` configurations):

* ``potential``: before, ``rc.potential(q, want=True)`` per point; after,
  ``rc.potentials(Q, want=True)`` (V, per-obstacle terms, dV, H);
* ``potential, no derivatives``: before, ``rc.distances(q)`` per point (what the
  transcription called without derivatives) and ``rc.potential(q, want=False)``;
  after, ``rc.potentials(Q, want=False)``;
* ``clearance per point``: before, ``rc.distances(q)`` and the per-obstacle minima (what
  ``JointSpace.obstacle_clearances`` / ``self_clearance`` do); after,
  ``rc.clearances(Q)``; and ``rc.min_clearances(Q)`` (the minima over all points: what
  ``traj.clearance()`` needs), ``rc.all_clear(Q)`` (the final check's yes/no).

Timings are wall-clock (``time.perf_counter``); the machine is shared (2 cores), so the
load average is written with the results.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import planner
from planner.joint_space import JointSpace
from planner.shapes import Box


def boxes(n: int, seed: int) -> list[Box]:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        c = rng.uniform([-1.2, -1.2, 0.0], [1.2, 1.2, 1.4])
        if np.hypot(c[0], c[1]) < 0.3:
            continue
        R = pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3))
        out.append(Box(pin.SE3(R, c), rng.uniform(0.05, 0.2, 3), 1e-2))
    return out


def random_configurations(rc, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = rc.model.lowerPositionLimit, rc.model.upperPositionLimit
    out = []
    while sum(len(x) for x in out) < n:
        Q = rng.uniform(lo, hi, size=(4 * n, rc.model.nq))
        out.append(Q[~rc.colliding(Q).any(axis=1)])
    return np.vstack(out)[:n]


def trajectory(rc, n: int, seed: int, knots: int = 4) -> np.ndarray:
    """A collision-free smooth path: smoothstep between random waypoints, retried."""
    rng = np.random.default_rng(seed)
    lo, hi = rc.model.lowerPositionLimit, rc.model.upperPositionLimit
    mid = 0.5 * (lo + hi)
    for scale in (0.6, 0.4, 0.25, 0.15, 0.1, 0.05):
        for _ in range(50):
            W = mid + scale * rng.uniform(-1, 1, size=(knots, rc.model.nq)) * (hi - mid)
            s = np.linspace(0, knots - 1, n)
            i = np.minimum(s.astype(int), knots - 2)
            f = (s - i)[:, None]
            f = f * f * (3 - 2 * f)
            Q = W[i] + f * (W[i + 1] - W[i])
            if rc.all_clear(Q)[0]:
                return Q
    raise RuntimeError("no collision-free trajectory found")  # pragma: no cover


def timed(fn, repeat: int) -> float:
    fn()  # warm
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t0)
    return float(np.median(runs))


def old_clearances(rc, Q):
    owner = rc.pair_obstacle()
    cols = [owner == j for j in range(len(rc.obstacles))] + [owner < 0]
    out = np.full((len(Q), len(cols)), np.inf)
    for k, q in enumerate(Q):
        d = rc.distances(q)
        for j, sel in enumerate(cols):
            if sel.any():
                out[k, j] = d[sel].min()
    return out


def measure(rc, Q, repeat: int, loop_points: int) -> dict:
    P = len(Q)
    L = Q[: min(P, loop_points)]
    us = lambda s, n: 1e6 * s / n  # noqa: E731
    r = {}
    r["potential (before)"] = us(timed(lambda: [rc.potential(q, True) for q in L], max(1, repeat // 2)), len(L))
    r["potential (after)"] = us(timed(lambda: rc.potentials(Q, True), repeat), P)
    r["no-deriv distances (before)"] = us(timed(lambda: [rc.distances(q) for q in L], max(1, repeat // 2)), len(L))
    r["no-deriv potential (before)"] = us(timed(lambda: [rc.potential(q, False) for q in L], max(1, repeat // 2)), len(L))
    r["no-deriv (after)"] = us(timed(lambda: rc.potentials(Q, False), repeat), P)
    r["clearances (before)"] = us(timed(lambda: old_clearances(rc, L), max(1, repeat // 2)), len(L))
    r["clearances (after)"] = us(timed(lambda: rc.clearances(Q), repeat), P)
    r["min_clearances"] = us(timed(lambda: rc.min_clearances(Q), repeat), P)
    r["min_clearances world"] = us(timed(lambda: rc.min_clearances(Q, "world"), repeat), P)
    r["all_clear"] = us(timed(lambda: rc.all_clear(Q), repeat), P)
    # the batched answers are the old ones
    ref = old_clearances(rc, L)
    r["max |clearances - old|"] = float(np.abs(rc.clearances(L) - ref).max())
    return r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=1500)
    ap.add_argument("--loop-points", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--boxes", type=int, nargs="+", default=[1, 10, 100])
    ap.add_argument("--out", default="benchmarks/results/robot_collision.md")
    args = ap.parse_args(argv)

    panda = planner.Robot.from_example("panda")
    space = JointSpace(panda)
    load0 = os.getloadavg()
    rows = []
    for nb in args.boxes:
        rc = space.collision(boxes(nb, seed=100 + nb))
        for kind in ("random", "trajectory"):
            Q = random_configurations(rc, args.points, 7) if kind == "random" else trajectory(rc, args.points, 11)
            r = measure(rc, Q, args.repeat, args.loop_points)
            rows.append((nb, kind, r))
            print(nb, kind, {k: round(v, 2) if "max" not in k else v for k, v in r.items()}, flush=True)
    load1 = os.getloadavg()

    def f(x):
        return f"{x:.1f}" if x >= 10 else f"{x:.2f}"

    lines = [
        "# Robot collision queries: µs per configuration",
        "",
        f"{time.strftime('%Y-%m-%d %H:%M')}, machine: {platform.machine()}, {os.cpu_count()} cores (shared); "
        f"load average {load0[0]:.2f} at the start, {load1[0]:.2f} at the end; numpy {np.__version__}, "
        f"pin {pin.__version__}",
        "",
        f"Panda (16 moving geometries, 44 self pairs, influence 0.1 m); {args.points} collision-free "
        f"configurations; median of {args.repeat} runs (the old per-point loops on {args.loop_points} "
        "configurations). `python -m benchmarks.bench_robot_collision` (see its docstring).",
        "",
        "| boxes | points | potential before | after | no-deriv before (distances / potential) | after "
        "| clearances before | after | min_clearances (all / world) | all_clear | max diff |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for nb, kind, r in rows:
        lines.append(
            f"| {nb} | {kind} | {f(r['potential (before)'])} | {f(r['potential (after)'])} | "
            f"{f(r['no-deriv distances (before)'])} / {f(r['no-deriv potential (before)'])} | {f(r['no-deriv (after)'])} | "
            f"{f(r['clearances (before)'])} | {f(r['clearances (after)'])} | "
            f"{f(r['min_clearances'])} / {f(r['min_clearances world'])} | {f(r['all_clear'])} | "
            f"{r['max |clearances - old|']:.1e} |"
        )
    lines += [
        "",
        "before: the per-point API in a Python loop (`potential(q)`, `distances(q)` and the per-obstacle",
        "minima as `JointSpace.obstacle_clearances` does); after: `potentials(Q)`, `clearances(Q)`.",
        "min_clearances: the minima over all the configurations (all columns / world only); all_clear: the",
        "yes/no final check. max diff: largest |clearances(Q) − the old per-obstacle minima| [m].",
        "",
    ]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
