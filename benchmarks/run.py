"""One command for the whole benchmark (one process, one table):

    python -m benchmarks.run                # full: scenarios, peers, accuracy race, scaling
    python -m benchmarks.run --skip-scaling # the table only
    python -m benchmarks.run --smoke        # tiny, planner methods only (the smoke test)

Methods: planner ``direct``, planner ``shooting``, the paper's method (``paper``: single
shooting, symplectic Euler), Crocoddyl 3.2.1 FDDP and CasADi + IPOPT (MUMPS, exact
Hessian, Hermite–Simpson) — the peers only where installed (see benchmarks/README.md)
and only on the identity-inertia SE(3) scenarios (their transcriptions are free-flyer /
quaternion models with 𝕀 = I); every skip is written with its reason.

Columns: median wall time of ``--repeat`` runs, build and solve separately (planner: no
separate build, its setup is inside solve); iterations; J by one common evaluator; max
waypoint error (metric distance); end-velocity error; minimum clearance; path error.

Common evaluator (the unicycle's sub-Riemannian trajectories: their own J, on their own
discretisation): planner's J (5-point Gauss quadrature of ½(|D²x|² + σ|v|² + ΣV) on the
C² quintic-Hermite curve of nodal data (x_k, v_k, v'_k) at the result's knots). Planner
results and IPOPT (whose states are x, v and whose control is a = v') give their own
nodal data; the first-order methods' states (Crocoddyl's Euler, the paper's symplectic
Euler) are not a consistent (x, v, v') triple, so their knot points are used with v, v'
from second-order central differences of the points (the end values from their states). Clearance: on that curve, 16 samples per interval.
Path error: maximum over a 1 kHz sampling of the distance to the reference solution
(position [m] on SE(3) and the unicycle, rotation angle [rad] on SO(3)); the reference
is planner's multiple shooting (RKMK4, 4 substeps) at a fine step (``--ref-dt``).

Results: ``benchmarks/results/benchmark.{md,json}`` and ``scaling.png``.
"""

from __future__ import annotations

import argparse
import gc
import json
import platform
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

import planner
from planner.direct import _clear, _initial_data, geodesic_guess, internal_waypoints
from planner.discretisation import Mesh, nodal_from_points

from . import scenarios as sc

RESULTS = Path(__file__).resolve().parent / "results"
# runs faster than FAST_S seconds are repeated at least FAST_REPEAT times (the median of
# 5 runs of a 10 ms solve moves by ±15 % on a shared 2-core machine)
FAST_S, FAST_REPEAT = 0.2, 15
IDENTITY_SE3 = ("paper_se3", "se3_blocked")


# ---- common evaluator ---------------------------------------------------------------------
def path_error(problem, traj, ref, rate=1000.0) -> float:
    t = ref.t0 + np.arange(int(np.floor((ref.tf - ref.t0) * rate + 1e-9)) + 1) / rate
    if problem.space.name == "SO3":
        R1, R2 = traj.points(t), ref.points(t)
        c = (np.einsum("kij,kij->k", R1, R2) - 1) / 2
        return float(np.max(np.arccos(np.clip(c, -1, 1))))
    return float(np.max(np.linalg.norm(traj.positions(t) - ref.positions(t), axis=-1)))


def metrics(problem, traj, ref) -> dict:
    e0, e1 = traj.end_velocity_errors()
    if not problem.obstacles:
        clr = np.array([np.nan])
    else:
        # planner Trajectories: 16 samples per interval; the unicycle's: its own 2 kHz grid
        clr = traj.clearance(16) if hasattr(traj, "mesh") else traj.clearance()
    return {
        "J": float(traj.cost),
        "waypoint_err": float(np.max(traj.waypoint_errors())),
        "end_vel_err": float(max(e0, e1)),
        "clearance": float(np.min(clr)),
        "path_err": path_error(problem, traj, ref) if ref is not None else float("nan"),
    }


def _median(xs):
    return float(np.median(xs)) if xs else float("nan")


# ---- methods --------------------------------------------------------------------------------
def points_curve(problem, mesh, X, V, A):
    """The C² Hermite curve through knot points X with v, v' from second-order central
    differences of the points (end velocities and accelerations as given): the common
    evaluator's view of first-order methods, whose (x, v, v') are not a consistent triple."""
    Vf, Af = nodal_from_points(problem.space, mesh.knots, X)
    Vf[0], Vf[-1] = V[0], V[-1]
    Af[0], Af[-1] = A[0], A[-1]
    return planner.Trajectory(problem, mesh, X, Vf, Af)


def run_planner(problem, method, dt, repeat, min_repeat=FAST_REPEAT):
    """Median wall time of planner.solve; ``direct-1t``: the direct method with the
    compiled kernels on one thread (numba.set_num_threads(1)), for a single-core figure.
    Runs under FAST_S seconds are repeated at least ``min_repeat`` times."""
    import numba

    threads = numba.get_num_threads()
    if method == "direct-1t":
        numba.set_num_threads(1)
    times, traj = [], None
    try:
        for i in range(max(repeat, min_repeat)):
            if sum(times) > 10.0:  # slow methods: fewer repeats
                break
            if i >= repeat and _median(times) > FAST_S:  # fast methods: at least min_repeat
                break
            gc.collect()
            t0 = time.perf_counter()
            traj = planner.solve(problem, method="direct" if method == "direct-1t" else method, dt=dt)
            times.append(time.perf_counter() - t0)
    finally:
        numba.set_num_threads(threads)
    out = {"build_s": 0.0, "solve_s": _median(times), "iterations": int(traj.info.iterations)}
    if method == "paper":
        out["own_cost"] = float(traj.cost)
        traj = points_curve(problem, traj.mesh, traj.X, traj.V, traj.A)
    return out, traj


def peer_guess(problem, mesh):
    """The same starting point for every peer: planner's geodesic / repaired nodal data."""
    return _initial_data(problem, mesh, internal_waypoints(problem), None, 100)


def run_crocoddyl(problem, dt, repeat):
    from . import peer_crocoddyl as pc

    mesh = Mesh.build(problem.times, dt)
    guess = peer_guess(problem, mesh)
    # zero-control rollout (FDDP's natural start) unless the geodesic crosses an obstacle:
    # then the planner's repaired collision-free guess (else FDDP takes a far detour)
    X, V, A = geodesic_guess(problem, mesh, internal_waypoints(problem))
    init = "rollout" if _clear(problem, mesh, X, V, A) else "guess"
    tb, ts = [], []
    for i in range(max(repeat, FAST_REPEAT)):
        if i >= repeat and _median(ts) > FAST_S:
            break
        t0 = time.perf_counter()
        shooting, xs, us, model = pc.build(problem, mesh, guess, init=init)
        tb.append(time.perf_counter() - t0)
        solver, t = pc.solve(shooting, xs, us)
        ts.append(t)
    traj = points_curve(problem, mesh, *pc.nodal_data(problem, mesh, solver, model))
    return {"build_s": _median(tb), "solve_s": _median(ts), "iterations": int(solver.iter),
            "own_cost": float(solver.cost), "init": init, "threads": int(shooting.nthreads)}, traj


def run_ipopt(problem, dt, repeat):
    from . import peer_casadi as pk

    mesh = Mesh.build(problem.times, dt)
    guess = peer_guess(problem, mesh)
    tb, ts = [], []
    t0 = time.perf_counter()
    solver, args = pk.build(problem, mesh, guess)
    tb.append(time.perf_counter() - t0)
    for _ in range(repeat):
        sol, t, stats = pk.solve(solver, args)
        ts.append(t)
    X, V, A = pk.nodal_data(problem, mesh, sol)
    traj = planner.Trajectory(problem, mesh, X, V, A)
    return {"build_s": _median(tb), "solve_s": _median(ts), "iterations": int(stats["iter_count"]),
            "own_cost": float(sol["f"]), "status": stats["return_status"]}, traj


def peers_available() -> dict:
    """peer -> '' if usable, else the reason."""
    out = {}
    try:
        from . import peer_crocoddyl as pc

        out["crocoddyl"] = pc.sanity_check()
    except Exception as exc:
        out["crocoddyl"] = f"not installed ({type(exc).__name__}: {exc})"
    try:
        import casadi  # noqa: F401

        from . import peer_casadi  # noqa: F401

        out["ipopt"] = ""
    except Exception as exc:
        out["ipopt"] = f"not installed ({type(exc).__name__}: {exc})"
    return out


def reference(problem, ref_dt):
    """Planner's shooting at a fine step (guess: direct at the same step)."""
    t0 = time.perf_counter()
    try:
        ref = planner.solve(problem, method="shooting", dt=ref_dt)
        kind = f"shooting dt={ref_dt}"
    except Exception as exc:  # fall back to a fine direct solution, and say so
        ref = planner.solve(problem, method="direct", dt=ref_dt)
        kind = f"direct dt={ref_dt} (shooting failed: {str(exc).splitlines()[0][:60]})"
    return ref, kind, time.perf_counter() - t0


# ---- the table --------------------------------------------------------------------------------
def table(args, methods, peers):
    rows = []
    skipped = []
    for name, (problem, why) in sc.main_scenarios().items():
        if args.scenarios and name not in args.scenarios:
            continue
        if problem is None:
            skipped.append({"scenario": name, "method": "*", "reason": why})
            continue
        ref, ref_kind, ref_t = reference(problem, args.ref_dt)
        print(f"[{name}] reference: {ref_kind} ({ref_t:.1f} s, J = {ref.cost:.9g})", flush=True)
        for m in methods:
            try:
                if m in ("direct", "direct-1t", "shooting", "paper"):
                    r, traj = run_planner(problem, m, args.dt, args.repeat, args.min_repeat)
                else:
                    if peers.get(m):
                        skipped.append({"scenario": name, "method": m, "reason": peers[m]})
                        continue
                    if name not in IDENTITY_SE3:
                        skipped.append({"scenario": name, "method": m, "reason":
                                        "peer transcription covers SE(3) with identity inertia only"})
                        continue
                    runner = run_crocoddyl if m == "crocoddyl" else run_ipopt
                    r, traj = runner(problem, args.dt, args.repeat if m == "crocoddyl" else max(1, args.repeat // 2))
            except Exception as exc:
                skipped.append({"scenario": name, "method": m, "reason": f"failed: {str(exc).splitlines()[0][:100]}"})
                print(f"  {m}: FAILED {exc}", flush=True)
                continue
            r.update(metrics(problem, traj, ref))
            r.update({"scenario": name, "method": m, "dt": args.dt, "knots": int(len(traj.times)),
                      "reference": ref_kind})
            rows.append(r)
            print(f"  {m:9s} build {r['build_s']:.4f} s  solve {r['solve_s']:.4f} s  it {r['iterations']:3d}  "
                  f"J {r['J']:.8g}  path {r['path_err']:.2e}", flush=True)
    return rows, skipped


def ratios(rows):
    out = []
    by = {(r["scenario"], r["method"]): r for r in rows}
    for (scn, m), r in by.items():
        if m not in ("direct", "direct-1t", "shooting"):
            continue
        for peer in ("paper", "crocoddyl", "ipopt"):
            p = by.get((scn, peer))
            if p is None:
                continue
            out.append({"scenario": scn, "planner": m, "peer": peer,
                        "solve_time_ratio": r["solve_s"] / p["solve_s"],
                        "total_time_ratio": (r["solve_s"] + r["build_s"]) / (p["solve_s"] + p["build_s"]),
                        "path_err_ratio": r["path_err"] / p["path_err"] if p["path_err"] > 0 else float("nan"),
                        "speedup": p["solve_s"] / r["solve_s"]})
    return out


# ---- accuracy per unit time ---------------------------------------------------------------------
def accuracy_race(args, peers, target=1e-6):
    problem = sc.main_scenarios()["paper_se3"][0]
    ref, kind, _ = reference(problem, args.ref_dt)
    out = {"target_path_err": target, "reference": kind, "runs": []}
    for dt in args.race_dts:
        r, traj = run_planner(problem, "direct", dt, args.repeat, args.min_repeat)
        out["runs"].append({"method": "direct", "dt": dt, "solve_s": r["solve_s"], "path_err": path_error(problem, traj, ref)})
        print(f"  race direct dt={dt}: {r['solve_s']:.4f} s, path {out['runs'][-1]['path_err']:.2e}", flush=True)
    if not peers.get("ipopt"):
        for dt in args.race_dts[:2]:
            r, traj = run_ipopt(problem, dt, 1)
            out["runs"].append({"method": "ipopt", "dt": dt, "solve_s": r["solve_s"], "build_s": r["build_s"],
                                "path_err": path_error(problem, traj, ref)})
            print(f"  race ipopt dt={dt}: solve {r['solve_s']:.3f} s build {r['build_s']:.1f} s, path {out['runs'][-1]['path_err']:.2e}", flush=True)
    for m in ("direct", "ipopt"):
        ok = [x for x in out["runs"] if x["method"] == m and x["path_err"] <= target]
        out[f"{m}_time_to_target"] = min((x["solve_s"] for x in ok), default=None)
    return out


# ---- scaling ----------------------------------------------------------------------------------------
def measure_scaling(problem, dt, repeat, method="direct", min_repeat=FAST_REPEAT):
    r, traj = run_planner(problem, method, dt, repeat, min_repeat)
    gc.collect()
    planner.compiled._SCRATCH.clear()  # count the reused work arrays too
    tracemalloc.start()
    planner.solve(problem, method=method, dt=dt)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    knots = traj.mesh.num_intervals + 1
    return {"method": method, "dt": dt, "knots": knots, "solve_s": r["solve_s"], "iterations": r["iterations"],
            "us_per_knot": r["solve_s"] / knots * 1e6, "peak_MiB": peak / 2**20, "kiB_per_knot": peak / 1024 / knots}


def scaling(args):
    out = {"steps": [], "waypoints": [], "obstacles": []}
    base = sc.main_scenarios()["paper_se3"][0]
    for dt in args.scaling_dts:
        rep = args.repeat if dt >= 0.001 else max(1, args.repeat // 3)
        out["steps"].append(measure_scaling(base, dt, rep, min_repeat=args.min_repeat))
        print("  steps", out["steps"][-1], flush=True)
    for n in args.scaling_waypoints:
        row = measure_scaling(sc.waypoint_chain(n), 0.01, max(1, args.repeat // 2), min_repeat=args.min_repeat)
        row["waypoints"] = n
        out["waypoints"].append(row)
        print("  waypoints", row, flush=True)
    for k in args.scaling_obstacles:
        row = measure_scaling(sc.obstacle_field(k), 0.01, max(1, args.repeat // 2), min_repeat=args.min_repeat)
        row["obstacles"] = k
        out["obstacles"].append(row)
        print("  obstacles", row, flush=True)
    return out


def plot_scaling(sca, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for key, label in (("steps", "paper SE(3), step 0.01 → 0.0001"), ("waypoints", "3 → 300 waypoints"),
                       ("obstacles", "2 → 200 obstacles")):
        rows = sca.get(key) or []
        if rows:
            ax.loglog([r["knots"] for r in rows], [r["solve_s"] for r in rows], "o-", label=label)
    k = np.array([100, 30000])
    rows = sca.get("steps") or []
    if rows:
        c = rows[0]["solve_s"] / rows[0]["knots"]
        ax.loglog(k, c * k, "k:", label="linear in knots")
    ax.set_xlabel("knots")
    ax.set_ylabel("planner direct solve time [s]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---- output -------------------------------------------------------------------------------------
def fmt(x, f="{:.3g}"):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "—"
    return f.format(x)


def markdown(res) -> str:
    L = [f"# planner benchmark ({res['when']})", "", f"machine: {res['machine']}; versions: {res['versions']}", "",
         f"dt = {res['args']['dt']}, median of {res['args']['repeat']} runs, of {res['args'].get('min_repeat', FAST_REPEAT)} for runs under {FAST_S} s "
         f"(IPOPT: of {max(1, res['args']['repeat'] // 2)}). "
         "J: common evaluator (see benchmarks/run.py); path error vs the reference at 1 kHz.", "",
         "| scenario | method | build [s] | solve [s] | its | J | max waypoint err | end-vel err | min clearance | path err |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        L.append(f"| {r['scenario']} | {r['method']} | {fmt(r['build_s'], '{:.4f}')} | {fmt(r['solve_s'], '{:.4f}')} | "
                 f"{r['iterations']} | {fmt(r['J'], '{:.9g}')} | {fmt(r['waypoint_err'], '{:.1e}')} | {fmt(r['end_vel_err'], '{:.1e}')} | "
                 f"{fmt(r['clearance'], '{:.4g}')} | {fmt(r['path_err'], '{:.2e}')} |")
    L += ["", "References: " + "; ".join(sorted({f"{r['scenario']}: {r['reference']}" for r in res["rows"]})), ""]
    if res["skipped"]:
        L += ["Skipped:", ""] + [f"- {s['scenario']} / {s['method']}: {s['reason']}" for s in res["skipped"]] + [""]
    if res["ratios"]:
        L += ["## Ratios planner ÷ peer (same process)", "", "| scenario | planner | peer | solve-time ratio | speed-up | (build+solve) ratio | path-error ratio |",
              "|---|---|---|---|---|---|---|"]
        for q in res["ratios"]:
            L.append(f"| {q['scenario']} | {q['planner']} | {q['peer']} | {q['solve_time_ratio']:.3g} | {q['speedup']:.3g}× | "
                     f"{q['total_time_ratio']:.3g} | {fmt(q['path_err_ratio'], '{:.2e}')} |")
        L.append("")
    race = res.get("race")
    if race:
        L += ["## Accuracy per unit time (paper SE(3), path error ≤ %g)" % race["target_path_err"], "",
              "| method | dt | solve [s] | path err |", "|---|---|---|---|"]
        L += [f"| {x['method']} | {x['dt']} | {x['solve_s']:.4f} | {x['path_err']:.2e} |" for x in race["runs"]]
        L += ["", f"time to reach the target: direct {fmt(race['direct_time_to_target'], '{:.4f}')} s, "
              f"IPOPT {fmt(race['ipopt_time_to_target'], '{:.4f}')} s (solve only; — = not reached)", ""]
    sca = res.get("scaling")
    if sca:
        L += ["## Scaling (planner direct)", "", "| family | value | knots | solve [s] | its | µs/knot | peak [MiB] | KiB/knot |",
              "|---|---|---|---|---|---|---|---|"]
        for key, col in (("steps", "dt"), ("waypoints", "waypoints"), ("obstacles", "obstacles")):
            for r in sca[key]:
                L.append(f"| {key} | {r[col]} | {r['knots']} | {r['solve_s']:.4f} | {r['iterations']} | {r['us_per_knot']:.1f} | "
                         f"{r['peak_MiB']:.1f} | {r['kiB_per_knot']:.2f} |")
        st = sca["steps"]
        if len(st) > 1:
            L += ["", f"time per knot at {st[-1]['knots']} knots ÷ at {st[0]['knots']}: {st[-1]['us_per_knot'] / st[0]['us_per_knot']:.2f}; "
                  f"memory per knot: {st[-1]['kiB_per_knot'] / st[0]['kiB_per_knot']:.2f}", ""]
    return "\n".join(L) + "\n"


def versions():
    v = {"planner": planner.__version__ if hasattr(planner, "__version__") else "?", "numpy": np.__version__, "python": platform.python_version()}
    import pinocchio

    v["pin"] = pinocchio.__version__
    import numba

    v["numba"] = f"{numba.__version__} ({numba.get_num_threads()} threads)"
    for mod in ("crocoddyl", "casadi"):
        try:
            v[mod] = __import__(mod).__version__
        except Exception:
            pass
    return v


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--ref-dt", type=float, default=0.0025)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--methods", nargs="+", default=["direct", "direct-1t", "shooting", "paper", "crocoddyl", "ipopt"])
    ap.add_argument("--scenarios", nargs="*", default=None)
    ap.add_argument("--race-dts", type=float, nargs="+", default=[0.01, 0.005, 0.0025])
    ap.add_argument("--scaling-dts", type=float, nargs="+", default=[0.01, 0.001, 0.0001])
    ap.add_argument("--scaling-waypoints", type=int, nargs="+", default=[3, 30, 300])
    ap.add_argument("--scaling-obstacles", type=int, nargs="+", default=[2, 20, 200])
    ap.add_argument("--skip-scaling", action="store_true")
    ap.add_argument("--skip-race", action="store_true")
    ap.add_argument("--smoke", action="store_true", help="tiny run: paper SE(3), dt 0.05, planner methods only")
    ap.add_argument("--min-repeat", type=int, default=FAST_REPEAT,
                    help=f"runs under {FAST_S} s are repeated at least this many times")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    if args.smoke:
        # the harness end to end, one run each (15 runs of each fast solve, each after a full
        # garbage collection, were a third of the smoke run's time)
        args.dt, args.ref_dt, args.repeat, args.min_repeat = 0.05, 0.025, 1, 1
        args.methods = [m for m in args.methods if m in ("direct", "direct-1t", "shooting", "paper")]
        args.scenarios = args.scenarios or ["paper_se3"]
        args.skip_race = True
        args.scaling_dts, args.scaling_waypoints, args.scaling_obstacles = [0.05, 0.025], [3], [2]
    args.out.mkdir(parents=True, exist_ok=True)
    planner.solve(sc.main_scenarios()["paper_se3"][0], dt=0.05)  # warm-up (imports, caches)
    peers = peers_available() if any(m in ("crocoddyl", "ipopt") for m in args.methods) else {}
    for p, why in peers.items():
        print(f"peer {p}: {'ok' if not why else 'SKIPPED: ' + why}", flush=True)
    rows, skipped = table(args, args.methods, peers)
    res = {"when": time.strftime("%Y-%m-%d %H:%M"), "machine": f"{platform.machine()}, {__import__('os').cpu_count()} cores",
           "versions": versions(), "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
           "rows": rows, "skipped": skipped, "ratios": ratios(rows)}
    if not args.skip_race:
        res["race"] = accuracy_race(args, peers)
    if not args.skip_scaling:
        res["scaling"] = scaling(args)
        plot_scaling(res["scaling"], args.out / "scaling.png")
    md = markdown(res)
    (args.out / "benchmark.md").write_text(md)
    (args.out / "benchmark.json").write_text(json.dumps(res, indent=2, default=float))
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
