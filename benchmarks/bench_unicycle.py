"""Unicycle benchmark: planner's direct method against CasADi + IPOPT on the same transcription.

    python benchmarks/bench_unicycle.py [--seeds 20] [--dt 0.05] [--out benchmarks/results]

Problems: the paper's unicycle (admissible data, ``models/unicycle.toml``) at dt = 0.05 and
0.02, and the seeded random admissible problems of ``tests/twins/unicycle_problems.py``
(seeds 0 … n−1) at ``--dt``. Per problem: planner's solve time (``planner.solve``, everything
from the problem to the returned trajectory, median of 15 runs), IPOPT's solve time (build
excluded, median of 3 runs) started from the same nodal data planner's SQP starts from (the
relaxed planar body's solution on the same mesh), both J, and their ratio. Writes
``unicycle.md`` into ``--out``.

The peer:

The same discrete problem as :mod:`planner.constraint.transcription` with the knife edge
eliminated (v = (u, 0, ω)): per knot the pose (x, y, θ) and the quintic Hermite data
(u, u', u'', ω, ω', ω'') — the second derivatives doubled at interior waypoints —; per knot
interval the defect x_{k+1} − x_k − (∫ u e(θ), ∫ω) with θ exact and p by the 8-point Gauss
rule; J by the same rule (positions at the nodes by the Gauss integration matrix). Waypoint
poses and end speeds are fixed (bounds), and |p − c|² − ρ² ≥ 10⁻⁹ at every Gauss node
keeps the barriers defined. So IPOPT and planner minimise the same function under the same
constraints: same J up to the tolerances.

The per-interval cost, defects and levels are one ``casadi.Function`` (SX) mapped over
the intervals; :func:`build` returns the solver and its arguments, :func:`solve` runs IPOPT.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import platform
import sys
import time

import casadi as ca
import numpy as np

import planner
from planner.constraint.solve import nodal_from_guess, relaxed_starts
from planner.constraint.transcription import GAUSS_NODES, GTAU, GW, gauss_integration_matrix
from planner.direct import internal_waypoints
from planner.discretisation import Mesh
from planner.interpolation import _hermite_derivative_coeffs, _hermite_monomial_coeffs

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _basis_rows():
    """τ-polynomial parts of B0, B1, IB at the Gauss nodes and of IB at τ = 1 (the h
    factors are applied symbolically)."""
    P = GTAU[:, None] ** np.arange(6)
    B0 = P @ _hermite_derivative_coeffs(0)
    B1 = P @ _hermite_derivative_coeffs(1)
    C = _hermite_monomial_coeffs()
    PI = np.stack([GTAU ** (k + 1) / (k + 1) for k in range(6)], axis=-1)
    IB = PI @ C
    IB1 = (np.ones(6) / (np.arange(6) + 1)) @ C
    return B0, B1, IB, IB1


def _interval_function(problem):
    sp = problem.space
    m, J, sig = sp.mass, sp.inertia_scalar, problem.sigma
    obst = [(np.asarray(o.center, float), o.radius**2, o.tau) for o in problem.obstacles]
    B0n, B1n, IBn, IB1n = _basis_rows()
    A = gauss_integration_matrix()
    L = ca.SX.sym("L", 18)  # pose0, u data0 (3), ω data0 (3) | pose1, u data1, ω data1
    h = ca.SX.sym("h")
    sc = ca.vertcat(1, h, h**2, 1, h, h**2)
    Du = ca.vertcat(L[3], L[4], L[5], L[12], L[13], L[14])
    Dr = ca.vertcat(L[6], L[7], L[8], L[15], L[16], L[17])
    cost = 0
    qx, qy = [], []
    levels = []
    us, u1s, rs, r1s = [], [], [], []
    for g in range(GAUSS_NODES):
        b0 = ca.DM(B0n[g]) * sc
        b1 = ca.DM(B1n[g]) * sc / h
        ib = ca.DM(IBn[g]) * sc * h
        u, u1 = ca.dot(b0, Du), ca.dot(b1, Du)
        r, r1 = ca.dot(b0, Dr), ca.dot(b1, Dr)
        th = L[2] + ca.dot(ib, Dr)
        qx.append(u * ca.cos(th))
        qy.append(u * ca.sin(th))
        us.append(u), u1s.append(u1), rs.append(r), r1s.append(r1)
    for g in range(GAUSS_NODES):
        w = h * GW[g]
        u, u1, r, r1 = us[g], u1s[g], rs[g], r1s[g]
        cost += 0.5 * w * (m * u1**2 + m * (r * u) ** 2 + J * r1**2) + 0.5 * sig * w * (m * u**2 + J * r**2)
        px = L[0] + h * sum(A[g, k] * qx[k] for k in range(GAUSS_NODES))
        py = L[1] + h * sum(A[g, k] * qy[k] for k in range(GAUSS_NODES))
        for c, r2, tau in obst:
            f = (px - c[0]) ** 2 + (py - c[1]) ** 2 - r2
            cost += 0.5 * w * tau / f
            levels.append(f)
    ib1 = ca.DM(IB1n) * sc * h
    defect = ca.vertcat(
        L[9] - L[0] - h * sum(GW[g] * qx[g] for g in range(GAUSS_NODES)),
        L[10] - L[1] - h * sum(GW[g] * qy[g] for g in range(GAUSS_NODES)),
        L[11] - L[2] - ca.dot(ib1, Dr),
    )
    lev = ca.vertcat(*levels) if levels else ca.SX.zeros(0)
    return ca.Function("interval", [L, h], [cost, defect, lev])


def build(problem, mesh, z0=None, tol: float = 1e-10, print_level: int = 0):
    """IPOPT on the transcription. ``z0``: the start as planner nodal data (X, V, A, S_left,
    S_right) (K, 3) each; its lateral components are dropped. Returns (solver, args, unpack)."""
    K = mesh.knots.size
    M = mesh.num_intervals
    wk = mesh.waypoint_knots
    inner = wk[1:-1]
    nz = 9 * K + 2 * inner.size
    # per knot: pose (3), u, u', u'' (left), ω, ω', ω'' (left); then right limits u'', ω''
    base = 9 * np.arange(K)
    u2r = base + 5
    r2r = base + 8
    u2r = u2r.copy()
    r2r = r2r.copy()
    u2r[inner] = 9 * K + 2 * np.arange(inner.size)
    r2r[inner] = u2r[inner] + 1
    ks = np.arange(M)
    idx = np.stack([base[ks], base[ks] + 1, base[ks] + 2, base[ks] + 3, base[ks] + 4, u2r[ks],
                    base[ks] + 6, base[ks] + 7, r2r[ks],
                    base[ks + 1], base[ks + 1] + 1, base[ks + 1] + 2, base[ks + 1] + 3, base[ks + 1] + 4,
                    base[ks + 1] + 5, base[ks + 1] + 6, base[ks + 1] + 7, base[ks + 1] + 8], axis=1)
    F = _interval_function(problem).map(M)
    z = ca.SX.sym("z", nz)
    Lm = ca.horzcat(*[ca.vertcat(*[z[int(i)] for i in row]) for row in idx])
    cost, defect, lev = F(Lm, ca.DM(mesh.h).T)
    g = ca.vertcat(ca.vec(defect), ca.vec(lev))
    nlp = {"x": z, "f": ca.sum2(cost), "g": g}
    opts = {"ipopt.tol": tol, "ipopt.print_level": print_level, "print_time": False,
            "ipopt.max_iter": 500, "ipopt.linear_solver": "mumps", "ipopt.bound_push": 1e-12,
            "ipopt.bound_frac": 1e-12}
    solver = ca.nlpsol("unicycle", "ipopt", nlp, opts)
    lbx = -np.inf * np.ones(nz)
    ubx = np.inf * np.ones(nz)
    W = problem.waypoints
    x0 = np.zeros(nz)
    if z0 is not None:
        X, V, A, Sl, Sr = z0
        x0[base[:, None] + np.arange(3)] = X
        x0[base + 3], x0[base + 4], x0[base + 5] = V[:, 0], A[:, 0], Sl[:, 0]
        x0[base + 6], x0[base + 7], x0[base + 8] = V[:, 2], A[:, 2], Sl[:, 2]
        x0[u2r[inner]], x0[r2r[inner]] = Sr[inner, 0], Sr[inner, 2]
    for i, k in enumerate(wk):
        th = x0[base[k] + 2] if z0 is not None else W[i, 2]
        th = W[i, 2] + 2 * np.pi * np.round((th - W[i, 2]) / (2 * np.pi))
        for j, val in enumerate((W[i, 0], W[i, 1], th)):
            lbx[base[k] + j] = ubx[base[k] + j] = x0[base[k] + j] = val
    for k, v in ((0, problem.v0), (K - 1, problem.vT)):
        lbx[base[k] + 3] = ubx[base[k] + 3] = x0[base[k] + 3] = v[0]
        lbx[base[k] + 6] = ubx[base[k] + 6] = x0[base[k] + 6] = v[2]
    ng = 3 * M + int(lev.numel())
    lbg = np.concatenate([np.zeros(3 * M), 1e-9 * np.ones(ng - 3 * M)])
    ubg = np.concatenate([np.zeros(3 * M), np.inf * np.ones(ng - 3 * M)])
    args = dict(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)

    def unpack(x):
        x = np.asarray(x).reshape(-1)
        return {"poses": x[base[:, None] + np.arange(3)], "u": x[base + 3], "omega": x[base + 6]}

    return solver, args, unpack


def solve(solver, args):
    """Run IPOPT. Returns (J, x, iterations, seconds, status)."""
    t0 = time.perf_counter()
    sol = solver(**args)
    el = time.perf_counter() - t0
    st = solver.stats()
    return float(sol["f"]), np.asarray(sol["x"]).reshape(-1), int(st.get("iter_count", -1)), el, st.get("return_status", "")


# ---- the harness ---------------------------------------------------------------------------
def _times(fn, runs: int):
    out, ts = None, []
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return out, float(np.median(ts)), float(np.min(ts))


def run_case(name: str, problem, dt: float, runs: int = 15, ipopt_runs: int = 3) -> dict:
    """One problem: planner (``runs`` solves) and IPOPT (``ipopt_runs`` solves, build
    excluded) on the same mesh, IPOPT started from planner's SQP start; median and best."""
    row = {"case": name, "dt": dt}
    planner.solve(problem, dt=dt)  # warm (kernels loaded)
    try:
        traj, t_pl, b_pl = _times(lambda: planner.solve(problem, dt=dt), runs)
        row.update(planner_s=t_pl, planner_best=b_pl, planner_J=traj.cost, planner_its=traj.info.iterations,
                   intervals=traj.mesh.num_intervals,
                   clearance=float(np.min(traj.clearance(16))) if problem.obstacles else None)
    except planner.SolverError as exc:
        row.update(planner_s=None, planner_J=None, planner_error=str(exc)[:200])
    mesh = Mesh.build(problem.times, dt)
    W = internal_waypoints(problem)
    z0 = nodal_from_guess(problem, mesh, next(relaxed_starts(problem, mesh, W, None, None, 100, None)), W)
    t0 = time.perf_counter()
    solver, args, _ = build(problem, mesh, z0)
    row["ipopt_build_s"] = time.perf_counter() - t0
    res = [solve(solver, args) for _ in range(ipopt_runs)]
    J, _, its, _, status = res[-1]
    ts = [r[3] for r in res]
    row.update(ipopt_s=float(np.median(ts)), ipopt_best=float(np.min(ts)), ipopt_J=J, ipopt_its=its,
               ipopt_status=status)
    if row.get("planner_J") is not None and status == "Solve_Succeeded":
        row["rel_J"] = abs(row["planner_J"] - J) / abs(J)
        row["ratio"] = row["ipopt_s"] / row["planner_s"]
        row["ratio_best"] = row["ipopt_best"] / row["planner_best"]
    return row


def _versions() -> dict:
    import numba

    return {"planner": planner.__version__, "numpy": np.__version__, "python": platform.python_version(),
            "casadi": ca.__version__, "numba": f"{numba.__version__} ({numba.config.NUMBA_NUM_THREADS} threads)"}


def _markdown(rows, seeds: int, dt: float) -> str:
    lines = [f"# Unicycle benchmark ({time.strftime('%Y-%m-%d %H:%M')})", "",
             f"machine: {platform.machine()}, {os.cpu_count()} cores (shared; load average "
             f"{os.getloadavg()[0]:.1f} at the end); versions: {_versions()}", "",
             "planner: `planner.solve(problem, dt)` wall time (relaxed start, continuation, SQP, ladder, "
             "result guard), median and best of 15 runs, one thread. IPOPT: CasADi + IPOPT (MUMPS, exact "
             "Hessian) on the same transcription and mesh (benchmarks/bench_unicycle.py), solve time without "
             "the build, median and best of 3 runs, started from planner's SQP start (the relaxed planar "
             "body's solution). ratio = IPOPT / planner (medians; in brackets: bests).", "",
             "| case | dt | intervals | planner [ms] | its | IPOPT [ms] | its | build [s] | planner J | IPOPT J | "
             "rel. J diff | ratio |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r.get("planner_J") is None:
            lines.append(f"| {r['case']} | {r['dt']} | - | failed | - | {r['ipopt_s'] * 1e3:.0f} | {r['ipopt_its']} | "
                         f"{r['ipopt_build_s']:.2f} | - | {r['ipopt_J']:.10g} | - | - |")
            continue
        lines.append(
            f"| {r['case']} | {r['dt']} | {r['intervals']} | {r['planner_s'] * 1e3:.1f} ({r['planner_best'] * 1e3:.1f}) "
            f"| {r['planner_its']} | {r['ipopt_s'] * 1e3:.0f} ({r['ipopt_best'] * 1e3:.0f}) | {r['ipopt_its']} | "
            f"{r['ipopt_build_s']:.2f} | {r['planner_J']:.10g} | {r['ipopt_J']:.10g} | "
            f"{r.get('rel_J', float('nan')):.1e} | {r.get('ratio', float('nan')):.1f}x "
            f"({r.get('ratio_best', float('nan')):.1f}x) |")
    rnd = [r for r in rows if r["case"].startswith("random")]
    ok = [r for r in rnd if "ratio" in r]
    if rnd:
        ratios = np.array([r["ratio"] for r in ok])
        best = np.array([r["ratio_best"] for r in ok])
        rel = np.array([r["rel_J"] for r in ok])
        lines += ["", f"Random set ({seeds} seeds, dt = {dt}): planner solved {sum(r.get('planner_J') is not None for r in rnd)}"
                  f"/{len(rnd)}, IPOPT {sum(r['ipopt_status'] == 'Solve_Succeeded' for r in rnd)}/{len(rnd)}; "
                  f"ratio median {np.median(ratios):.1f}x, min {np.min(ratios):.1f}x, max {np.max(ratios):.1f}x "
                  f"(of the bests: median {np.median(best):.1f}x, min {np.min(best):.1f}x); "
                  f"planner median {np.median([r['planner_s'] for r in ok]) * 1e3:.1f} ms, IPOPT median "
                  f"{np.median([r['ipopt_s'] for r in ok]) * 1e3:.0f} ms; max relative J difference {np.max(rel):.1e}."]
    lines += ["", BEFORE]
    return "\n".join(lines) + "\n"


#: the former planner/unicycle/ stack (c63946f), measured on the same machine under similar load
BEFORE = ("Before (the former `planner/unicycle/` stack at c63946f, same machine): the paper's unicycle in "
          "127 ms (dt = 0.05), 309 ms (0.02), 227 ms (0.01), median of 5, same J; on the random set "
          "(seeds 0-49, dt = 0.02) 14 of 50 solved, 36 stopped with \"could not build a collision-free initial "
          "guess\". After: 50 of 50 in tests/test_unicycle_random.py, 300 of 300 (seeds 0-299, dt = 0.05) and "
          "100 of 100 (seeds 300-399, dt = 0.02) in the development sweeps.")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="random problems (seeds 0 … n−1)")
    ap.add_argument("--dt", type=float, default=0.05, help="knot spacing of the random set [s]")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT / "tests"))
    from twins.unicycle_problems import random_problem

    paper = planner.load_scenario(ROOT / "models" / "unicycle.toml").problem
    rows = []
    for dt in (0.05, 0.02):
        rows.append(run_case("paper (models/unicycle.toml)", paper, dt))
        print(rows[-1], flush=True)
    for s in range(args.seeds):
        rows.append(run_case(f"random {s}", random_problem(s), args.dt))
        print(rows[-1], flush=True)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "unicycle.md").write_text(_markdown(rows, args.seeds, args.dt))
    print(_markdown(rows, args.seeds, args.dt))
    return 0


if __name__ == "__main__":
    sys.exit(main())
