"""Threads of the compiled kernels: the paper's SE(3) example at dt = 0.01 (187 intervals)
and the large cases dt = 0.001, 0.0001 (1,870 and 18,700 intervals), on a quiet machine
and loaded by a second process spinning on one core (started by this script), with one
thread, two threads and the automatic choice (:func:`planner.kernels.thread_count`: one
thread below the crossover size, else the idle cores). Also the crossover itself: the
time of one energy + gradient (+ Gauss–Newton matrix) evaluation against the number of
intervals, one thread against two.

    python benchmarks/bench_threads.py [--repeat 7] [--dts 0.01 0.001 0.0001] [--out FILE] [--blas1]

``--blas1`` repeats the solve table in a process with ``OPENBLAS_NUM_THREADS=1``: the
banded LAPACK calls of the direct method run on OpenBLAS's own threads, which keep
spinning on the second core for a while after each call, where the kernels' helper
thread would run.

Each figure is the better of two medians of ``--repeat`` solves, the three thread modes
interleaved solve by solve. The machine's load average is recorded with the results: on a shared
machine "quiet" means only what else was running.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import planner
from planner import compiled, kernels
from planner.discretisation import GAUSS_TAU, GAUSS_WEIGHTS, Mesh

MODES = (("1 thread", 1), ("2 threads", 2), ("auto", None))
SPIN = "while True:\n    pass\n"


def _median_ms(fn, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e3 * float(np.median(ts))


def solve_times(dt: float, repeat: int) -> dict:
    """{mode: ms}: each round times one solve per mode in turn, ``repeat`` rounds (so the
    modes see the same background load); the better of two medians per mode."""
    problem = planner.bundled("se3_two_spheres").problem
    planner.solve(problem, method="direct", dt=dt)  # warm-up (kernels, work arrays)
    best = {name: np.inf for name, _ in MODES}
    for _ in range(2):
        ts = {name: [] for name, _ in MODES}
        for _ in range(repeat):
            for name, n in MODES:
                with kernels.use_threads(n):
                    t = time.perf_counter()
                    planner.solve(problem, method="direct", dt=dt)
                    ts[name].append(time.perf_counter() - t)
        for name in best:
            best[name] = min(best[name], 1e3 * float(np.median(ts[name])))
    return best


def crossover(repeat: int) -> list:
    """Per-call time of the Gauss–Newton evaluation (energy, gradient, matrix) and of the
    gradient-only one on the converged curve at several sizes: (M, t1, t2) rows [µs]."""
    problem = planner.bundled("se3_two_spheres").problem
    rows = []
    for dt in (0.04, 0.02, 0.01, 0.007, 0.005, 0.003, 0.002, 0.001):
        traj = planner.solve(problem, method="direct", dt=dt)
        mesh = Mesh.build(problem.times, dt)
        X, V, A = traj.X, traj.V, traj.A
        row = [mesh.num_intervals]
        for hess in (True, False):
            res = {}
            for _ in range(2):
                for n in (1, 2):
                    with kernels.use_threads(n):
                        f = lambda: compiled.evaluate(problem, mesh, X, V, A, True, hess, GAUSS_TAU, GAUSS_WEIGHTS)
                        f()
                        reps = max(5, min(400, int(repeat * 4000 / mesh.num_intervals)))
                        res[n] = min(res.get(n, np.inf), 1e3 * _median_ms(f, reps))
            row += [res[1], res[2]]
        rows.append(tuple(row))
    return rows


class Spinner:
    """A second process spinning on one core while the block runs."""

    def __enter__(self):
        self.proc = subprocess.Popen([sys.executable, "-c", SPIN])
        time.sleep(0.5)
        return self

    def __exit__(self, *exc):
        self.proc.kill()
        self.proc.wait()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--dts", type=float, nargs="+", default=[0.01, 0.001, 0.0001])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "threads.md")
    ap.add_argument("--no-crossover", action="store_true")
    ap.add_argument("--blas1", action="store_true", help="also the solve table with OPENBLAS_NUM_THREADS=1")
    args = ap.parse_args(argv)

    planner.solve(planner.bundled("se3_two_spheres").problem, dt=0.05)  # compile / load the kernels
    load0 = os.getloadavg()
    lines = []
    if not args.no_crossover:
        print("crossover: one evaluation, 1 thread vs 2 threads (quiet)")
        cross = crossover(args.repeat)
        print(f"{'intervals':>9} {'GN 1 [us]':>10} {'GN 2 [us]':>10} {'ratio':>6} {'grad 1':>9} {'grad 2':>9} {'ratio':>6}")
        for M, h1, h2, g1, g2 in cross:
            print(f"{M:>9d} {h1:>10.0f} {h2:>10.0f} {h2 / h1:>6.2f} {g1:>9.0f} {g2:>9.0f} {g2 / g1:>6.2f}")
        lines += ["## Crossover (quiet)", "",
                  "One call of `compiled.evaluate` on the converged curve of the paper's SE(3) example "
                  "(energy, gradient and Gauss–Newton matrix; gradient only), best of two medians:", "",
                  "| intervals | GN, 1 thread [µs] | GN, 2 threads [µs] | 2/1 | gradient, 1 thread [µs] | "
                  "gradient, 2 threads [µs] | 2/1 |", "|---:|---:|---:|---:|---:|---:|---:|"]
        lines += [f"| {M} | {h1:.0f} | {h2:.0f} | {h2 / h1:.2f} | {g1:.0f} | {g2:.0f} | {g2 / g1:.2f} |"
                  for M, h1, h2, g1, g2 in cross]
        lines += ["", f"The automatic choice runs a call on one thread when its estimated one-thread time is "
                      f"below {kernels.PARALLEL_MIN_US:.0f} µs (`planner.kernels.PARALLEL_MIN_US`; "
                      f"about {kernels.PARALLEL_MIN_US / kernels.COST_US['hessian']:.0f} intervals of a "
                      f"Gauss–Newton evaluation, {kernels.PARALLEL_MIN_US / kernels.COST_US['gradient']:.0f} "
                      "of a gradient-only one), and on the idle cores otherwise.", ""]

    results = {}
    for cond in ("quiet", "loaded"):
        for dt in args.dts:
            rep = args.repeat if dt >= 0.001 else max(2, args.repeat // 3)
            if cond == "loaded":
                with Spinner():
                    r = solve_times(dt, rep)
            else:
                r = solve_times(dt, rep)
            results[cond, dt] = r
            M = Mesh.build(planner.bundled("se3_two_spheres").problem.times, dt).num_intervals
            print(f"{cond:>6} dt={dt:<7g} ({M:>5d} intervals): " +
                  "  ".join(f"{name} {ms:9.2f} ms" for name, ms in r.items()) +
                  f"  auto/1 {r['auto'] / r['1 thread']:.2f}", flush=True)
    load1 = os.getloadavg()

    lines = ["# Threads of the compiled kernels", "",
             f"`python benchmarks/bench_threads.py --repeat {args.repeat}` on {os.cpu_count()} cores "
             f"({platform.processor() or platform.machine()}), Python {platform.python_version()}, "
             f"numba {__import__('numba').__version__}. Load average (1 min) {load0[0]:.1f} before, "
             f"{load1[0]:.1f} after (other work shares this machine). Loaded: a second process "
             "spinning on one core, started by the script. Solve time of the paper's SE(3) example by "
             "the direct method, better of two medians.", "",
             "| case | intervals | 1 thread [ms] | 2 threads [ms] | auto [ms] | auto / 1 thread |",
             "|---|---:|---:|---:|---:|---:|"] + [
        f"| {cond}, dt = {dt:g} | {Mesh.build(planner.bundled('se3_two_spheres').problem.times, dt).num_intervals} | "
        f"{r['1 thread']:.2f} | {r['2 threads']:.2f} | {r['auto']:.2f} | {r['auto'] / r['1 thread']:.2f} |"
        for (cond, dt), r in results.items()] + [""] + lines
    if args.blas1:
        tmp = args.out.with_suffix(".blas1.md")
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
        cmd = [sys.executable, __file__, "--repeat", str(args.repeat), "--no-crossover", "--out", str(tmp),
               "--dts", *map(str, args.dts)]
        subprocess.run(cmd, env=env, check=True)
        rows = [l for l in tmp.read_text().splitlines() if l.startswith("|")]
        tmp.unlink()
        lines += ["## With OPENBLAS_NUM_THREADS=1", "",
                  "The same solves in a process whose BLAS runs on one thread (the direct method's banded "
                  "LAPACK factorisations do not gain from BLAS threads, and OpenBLAS's threads keep spinning "
                  "on the second core after each call, where the kernels' helper thread would run):", ""]
        lines += rows + [""]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
