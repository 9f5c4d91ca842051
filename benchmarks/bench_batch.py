"""Throughput of batch solving (:func:`planner.solve_many` on Dask) against a serial loop.

    python -m benchmarks.bench_batch [--n 200] [--dt 0.01] [--repeat 3] [--out benchmarks/results/batch.md]

Workloads (``--n`` problems each, seeded):

* ``paper_se3``: the paper's SE(3) example with its two interior waypoints moved by
  N(0, 0.15 m) per coordinate (about 10 ms per solve on one thread at dt = 0.01: the
  per-task overhead shows);
* ``mix``: the five benchmark scenarios of :mod:`benchmarks.scenarios` (paper SE(3),
  hector inertia, SO(3) forbidden orientation, unicycle, se3_blocked) in turn.

Configurations: serial ``planner.solve`` in a loop (the kernels' automatic threads: the
idle cores for large calls, and one thread), the machine's ceiling (as many plain processes as cores, each solving
its share on one thread, no Dask: what any batch engine could reach), the embedded
LocalCluster (``client=None``: one worker process per
core, one thread each; its start-up and warm-up timed apart, and once end to end), and
a real ``dask scheduler`` with two ``dask worker --nthreads 1`` processes on 127.0.0.1.
Throughput = plans / wall time (best of ``--repeat``).

Overhead per task: the round trip of a no-op task (submit -> result, one at a time), the
cost per no-op task in bulk (1000 submitted at once), and, in the real batches, the
time outside the solve per task = (wall x workers - sum of the workers' time in the
task) / plans, which counts scheduling, transfer (pickled Problem out, Trajectory back)
and idle workers. The machine's load average is written with the results.
"""

from __future__ import annotations

import argparse
import os
import pickle
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import planner


def perturbed_paper_se3(n: int, seed: int = 2024, scale: float = 0.15) -> list[planner.Problem]:
    base = planner.bundled("se3_two_spheres").problem
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        wps = [base.space.to_user_point(w) for w in base.waypoints]
        for w in wps[1:-1]:
            w.translation = w.translation + rng.normal(scale=scale, size=3)
        try:
            out.append(planner.Problem(base.space, base.times, wps, base.v0, base.vT, sigma=base.sigma,
                                       obstacles=base.obstacles))
        except planner.ProblemError:  # a waypoint moved into an obstacle
            continue
    return out


def mix(n: int) -> list[planner.Problem]:
    from benchmarks.scenarios import main_scenarios

    base = [p for p, _ in main_scenarios().values() if p is not None]
    return [base[i % len(base)] for i in range(n)]


def noop(x):
    return x


# ------------------------------------------------------------------ measurements
def serial(problems, dt: float, threads: int | None) -> dict:
    """A plain loop; ``threads`` None: the kernels' automatic thread count."""
    from planner import kernels

    with kernels.use_threads(threads):
        planner.solve(problems[0], dt=dt)  # warm
        t0 = time.perf_counter()
        costs = [planner.solve(p, dt=dt).cost for p in problems]
        wall = time.perf_counter() - t0
    return {"wall": wall, "costs": costs}


def _solve_part(args) -> float:
    """One plain process's share of the ceiling measurement (one thread)."""
    problems, dt = args
    from planner import kernels

    with kernels.use_threads(1):
        planner.solve(problems[0], dt=dt)  # warm
        t0 = time.perf_counter()
        for p in problems:
            planner.solve(p, dt=dt)
        return time.perf_counter() - t0


def _spin(n: int) -> float:
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t0


def machine_scaling(pool, cores: int, n: int = 10_000_000) -> float:
    """How much faster ``cores`` processes of a pure-Python loop get through the same work
    as one (the VM's own limit for any parallel work; 2.0 on two idle cores)."""
    pool.map(_spin, [1000] * cores)
    one = list(pool.map(_spin, [n]))[0]
    many = max(pool.map(_spin, [n] * cores))
    return cores * one / many


def _cpu() -> float:
    return time.process_time()


def batch(problems, dt: float, client, separate_scheduler: bool) -> dict:
    """solve_many through ``client``; CPU time [s] of this process (the client, and the
    embedded cluster's scheduler), of a separate scheduler process, and of the workers."""
    w0 = client.run(_cpu)
    s0 = client.run_on_scheduler(_cpu) if separate_scheduler else 0.0
    c0 = time.process_time()
    t0 = time.perf_counter()
    res = planner.solve_many(problems, dt=dt, client=client)
    wall = time.perf_counter() - t0
    c1 = time.process_time()
    s1 = client.run_on_scheduler(_cpu) if separate_scheduler else 0.0
    w1 = client.run(_cpu)
    bad = [r.error for r in res if not r.ok]
    if bad:
        raise RuntimeError(f"{len(bad)} failed: {bad[:3]}")
    return {"wall": wall, "task_s": float(sum(r.seconds for r in res)),
            "client_cpu": c1 - c0, "scheduler_cpu": s1 - s0,
            "worker_cpu": float(sum(w1[k] - w0[k] for k in w0 if k in w1)),
            "costs": [r.trajectory.cost for r in res], "results": res}


def noop_overhead(client, n_seq: int = 200, n_bulk: int = 1000) -> dict:
    for _ in range(10):
        client.submit(noop, 0, pure=False).result()
    lat = []
    for i in range(n_seq):
        t0 = time.perf_counter()
        client.submit(noop, i, pure=False).result()
        lat.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    futs = [client.submit(noop, i, pure=False) for i in range(n_bulk)]
    client.gather(futs)
    bulk = (time.perf_counter() - t0) / n_bulk
    del futs
    return {"roundtrip_ms": 1e3 * float(np.median(lat)), "bulk_ms": 1e3 * bulk}


# ------------------------------------------------------------------ a real scheduler
def start_scheduler(tmp: Path, workers: int = 2):
    from distributed import Client

    sched = tmp / "scheduler.json"
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "PLANNER_THREADS": "1"}
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sched)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)]
    for k in range(workers):
        procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", "--scheduler-file", str(sched),
                                       "--host", "127.0.0.1", "--nthreads", "1", "--nworkers", "1",
                                       "--no-dashboard", "--local-directory", str(tmp / f"w{k}")],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                                      start_new_session=True))
    deadline = time.monotonic() + 60
    while not sched.exists():
        if time.monotonic() > deadline:
            stop(procs)
            raise RuntimeError("dask scheduler did not start")
        time.sleep(0.1)
    client = Client(scheduler_file=str(sched), timeout=30, set_as_default=False)
    client.wait_for_workers(workers, timeout=120)
    return client, procs


def stop(procs) -> None:
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for p in procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                pass


# ------------------------------------------------------------------ the CLI's writer
def writer_costs(dt: float) -> dict:
    """Rendering one scenario's outputs (what the workers do) vs writing the rendered bytes
    (what the client does)."""
    import shutil

    from planner.batch import BatchResult, _render
    from planner.cli import _batch_commit, _BatchEntry

    sc = planner.load_scenario(Path(__file__).resolve().parents[1] / "models" / "se3_two_spheres.toml")
    traj = sc.solve(dt=dt)
    _render(sc.problem, traj, sc.name, 0.0, sc.view, {})  # imports
    t0 = time.perf_counter()
    files = _render(sc.problem, traj, sc.name, 0.0, sc.view, {})
    render = time.perf_counter() - t0
    tmp = Path(tempfile.mkdtemp())
    try:
        res = BatchResult(True, traj, None, 0.0, sc.name)
        t0 = time.perf_counter()
        for k in range(5):
            _batch_commit(tmp, _BatchEntry(f"x{k}", Path("x.toml"), "d"), res, files)
        commit = (time.perf_counter() - t0) / 5
    finally:
        shutil.rmtree(tmp)
    return {"render_s": render, "commit_ms": 1e3 * commit, "MB": sum(map(len, files.values())) / 1e6}


# ------------------------------------------------------------------ main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--workloads", nargs="+", default=["paper_se3", "mix"])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "batch.md")
    args = ap.parse_args(argv)
    from planner.batch import WarmUp, kernel_groups, local_cluster
    from distributed import Client

    cores = os.cpu_count() or 1
    load0 = os.getloadavg()
    work = {"paper_se3": perturbed_paper_se3(args.n), "mix": mix(args.n)}
    sizes = {k: (np.mean([len(pickle.dumps(p)) for p in v[:5]]),
                 np.mean([len(pickle.dumps(planner.solve(p, dt=args.dt))) for p in v[:5]]))
             for k, v in work.items()}
    rows, over, cpu = [], {}, {}
    tmp = Path(tempfile.mkdtemp(prefix="bench-batch-"))

    # both clusters started once (the embedded one timed) and kept for the timed runs; the
    # configurations take turns in every round, so that a shared machine's changing load
    # hits them alike; best of the rounds
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    t0 = time.perf_counter()
    cluster = local_cluster(cores)
    client = Client(cluster, set_as_default=False)
    t_start = time.perf_counter() - t0
    t0 = time.perf_counter()
    plugin = WarmUp(kernel_groups([p for v in work.values() for p in v]))
    client.register_plugin(plugin, name=plugin.name)
    t_warm = time.perf_counter() - t0
    sched_client, procs = start_scheduler(tmp)
    pool = ProcessPoolExecutor(cores, mp_context=multiprocessing.get_context("spawn"))
    names = [w for w in args.workloads if w in work]
    runs: dict = {(w, c): [] for w in names for c in ("auto", "one", "ceiling", "embedded", "scheduler")}
    loads, scaling = [], []
    try:
        sched_client.register_plugin(plugin, name=plugin.name)
        list(pool.map(_solve_part, [(work[names[0]][:1], args.dt)] * cores))  # start the processes
        over["embedded"] = noop_overhead(client)
        over["scheduler"] = noop_overhead(sched_client)
        for rnd in range(args.repeat):
            for w in names:
                probs = work[w]
                runs[w, "auto"].append(serial(probs, args.dt, None))
                runs[w, "one"].append(serial(probs, args.dt, 1))
                parts = [(probs[k::cores], args.dt) for k in range(cores)]
                runs[w, "ceiling"].append({"wall": max(pool.map(_solve_part, parts))})
                runs[w, "embedded"].append(batch(probs, args.dt, client, False))
                runs[w, "scheduler"].append(batch(probs, args.dt, sched_client, True))
            scaling.append(machine_scaling(pool, cores))
            loads.append(os.getloadavg()[0])
            print(f"round {rnd + 1}/{args.repeat} done, load {loads[-1]:.2f}", flush=True)
    finally:
        pool.shutdown()
        sched_client.close()
        stop(procs)
        client.close()
        cluster.close()
    bst = {k: min(v, key=lambda r: r["wall"]) for k, v in runs.items()}

    for w in names:
        probs = work[w]
        t0 = time.perf_counter()
        e2e = planner.solve_many(probs, dt=args.dt)  # embedded, start-up included
        t_e2e = time.perf_counter() - t0
        assert all(r.ok for r in e2e)
        for c in ("embedded", "scheduler"):
            dj = max(abs(a - b) / abs(b) for a, b in zip(bst[w, c]["costs"], bst[w, "auto"]["costs"]))
            assert dj < 1e-9, (w, c, dj)
        n = len(probs)
        rows.append((w, "serial (automatic threads, up to %d)" % cores, bst[w, "auto"]["wall"], None, None))
        rows.append((w, "serial (1 thread)", bst[w, "one"]["wall"], None, None))
        rows.append((w, f"ceiling: {cores} plain processes, no Dask (reference)", bst[w, "ceiling"]["wall"],
                     None, None))
        for lab, r, wk in (("embedded LocalCluster, %d workers" % cores, bst[w, "embedded"], cores),
                           ("dask scheduler + 2 dask workers", bst[w, "scheduler"], 2)):
            outside = (r["wall"] * wk - r["task_s"]) / n
            rows.append((w, lab, r["wall"], outside, r["task_s"] / n))
            cpu[w, lab] = (r["client_cpu"] / n, r["scheduler_cpu"] / n, r["worker_cpu"] / n)
        rows.append((w, "embedded, end to end (start-up included)", t_e2e, None, None))
        print(f"{w}: " + ", ".join(f"{r[1]} {n / r[2]:.1f}/s" for r in rows if r[0] == w), flush=True)
    emb = names

    wr = writer_costs(0.05)
    load1 = os.getloadavg()
    lines = ["# Batch throughput (planner.solve_many on Dask)", "",
             f"`python -m benchmarks.bench_batch --n {args.n} --dt {args.dt} --repeat {args.repeat}`, "
             f"{time.strftime('%Y-%m-%d %H:%M')}, {platform.machine()} VM, {cores} cores, Python "
             f"{platform.python_version()}, dask {__import__('dask').__version__}, numba "
             f"{__import__('numba').__version__}.",
             f"Load average (1, 5, 15 min) before: {load0[0]:.2f}, {load0[1]:.2f}, {load0[2]:.2f}; "
             f"after: {load1[0]:.2f}, {load1[1]:.2f}, {load1[2]:.2f}; 1-min load after each round: "
             + ", ".join(f"{x:.2f}" for x in loads) + " (the machine is shared).", "",
             f"{args.n} problems per workload, dt = {args.dt}; wall time best of {args.repeat} rounds, "
             "the configurations taking turns in each round; the clusters and the plain processes "
             "were started and warmed before the timed runs except in the end-to-end row.",
             "", "| workload | configuration | wall [s] | plans/s | × serial | × serial 1 thread "
             "| worker time per plan [ms] | outside the solve per plan [ms] |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    ref = {w: next(r[2] for r in rows if r[0] == w and r[1].startswith("serial (automatic"))
           for w in emb}
    ref1 = {w: next(r[2] for r in rows if r[0] == w and r[1] == "serial (1 thread)") for w in emb}
    for w, lab, wall, outside, per in rows:
        lines.append(f"| {w} | {lab} | {wall:.2f} | {args.n / wall:.1f} | {ref[w] / wall:.2f} | "
                     f"{ref1[w] / wall:.2f} | {'' if per is None else f'{1e3 * per:.1f}'} | "
                     f"{'' if outside is None else f'{1e3 * outside:.2f}'} |")
    for w in emb:
        sp = {lab: ref[w] / wall for ww, lab, wall, _, _ in rows if ww == w}
        e = next(v for k, v in sp.items() if k.startswith("embedded Local"))
        s2 = next(v for k, v in sp.items() if k.startswith("dask scheduler"))
        lines.append("")
        lines.append(f"Target >= 1.8x serial on {cores} cores, {w}: embedded {e:.2f}x, scheduler "
                     f"{s2:.2f}x ({'met' if min(e, s2) >= 1.8 else 'not met'}; against the "
                     f"one-thread serial loop {ref1[w] / ref[w] * e:.2f}x and {ref1[w] / ref[w] * s2:.2f}x).")
    lines += ["", f"The VM itself: {cores} processes of a pure-Python loop do {max(scaling):.2f}x the work "
              f"of one in the same time (best of the rounds: " + ", ".join(f"{x:.2f}" for x in scaling)
              + f"; {cores}.00 on idle cores), the ceiling for any parallel batch here."]
    lines += ["", "CPU time per plan in the best runs (process_time of each process) [ms]; serial one "
              "thread: " + ", ".join(f"{w} {1e3 * ref1[w] / args.n:.1f}" for w in emb) + " (wall = CPU):", "",
              "| workload | configuration | client (+ embedded scheduler) | scheduler process | workers |",
              "|---|---|---:|---:|---:|"]
    for (w, lab), (c, sc, wk) in cpu.items():
        lines.append(f"| {w} | {lab} | {1e3 * c:.2f} | {'' if not sc else f'{1e3 * sc:.2f}'} | {1e3 * wk:.2f} |")
    lines += ["", "Per-task overhead of Dask itself (no-op task):", "",
              "| cluster | round trip, one at a time [ms] | per task, 1000 in bulk [ms] |", "|---|---:|---:|"]
    for k, v in over.items():
        lines.append(f"| {k} | {v['roundtrip_ms']:.2f} | {v['bulk_ms']:.2f} |")
    lines += ["", f"Embedded cluster start-up: {t_start:.2f} s to start {cores} worker processes, "
              f"{t_warm:.2f} s to warm them (import planner, load the compiled kernels from numba's "
              "cache, one tiny solve).",
              "Transfer per task (pickled): " + "; ".join(
                  f"{w}: Problem {a / 1e3:.1f} kB out, Trajectory {b / 1e3:.1f} kB back (means)"
                  for w, (a, b) in sizes.items() if w in emb) + ".",
              "", "`planner batch` output folders (se3_two_spheres, dt = 0.05): rendering the "
              f"report, trajectory files, HTML animation and plots takes {wr['render_s']:.2f} s "
              f"(done on the worker), the client writes the {wr['MB']:.1f} MB of bytes it gets "
              f"back in {wr['commit_ms']:.1f} ms (temporary folder, marker, rename), so the "
              "client stays free to receive results while the workers render.", ""]
    text = "\n".join(lines) + "\n"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
