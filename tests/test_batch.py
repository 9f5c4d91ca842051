"""Batch solving on Dask (planner.solve_many, planner.batch, ``planner batch``).

* the embedded default (a LocalCluster of one process per core) against serial solves;
* a real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, one of them
  killed mid-run: every item still finishes once, with the serial results;
* the command line end to end: output folders, summary.csv, exit 3 with a broken file,
  skip on re-run, an incomplete folder re-solved, Ctrl-C keeps the finished results;
* pickle round trips of Problems and solved trajectories on every space.

Everything is started here and stopped in finalisers (also on failure), with bounded
timeouts; the whole file takes about a minute on 2 cores.
"""

from __future__ import annotations

import csv
import json
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import planner
from paper_data import paper_se3_problem

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"


def perturbed_se3(n: int, seed: int = 7, scale: float = 0.15) -> list[planner.Problem]:
    """The paper's SE(3) example with its interior waypoints moved at random (seeded)."""
    base = paper_se3_problem()
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        wps = [base.space.to_user_point(w) for w in base.waypoints]
        for w in wps[1:-1]:
            w.translation = w.translation + rng.normal(scale=scale, size=3)
        try:
            out.append(planner.Problem(base.space, base.times, wps, base.v0, base.vT, sigma=base.sigma,
                                       obstacles=base.obstacles))
        except planner.ProblemError:
            continue
    return out


def euclidean_problem(k: int) -> planner.Problem:
    sp = planner.Euclidean(3)
    wps = [np.zeros(3), np.array([1.0, 0.5 + 0.1 * k, 0.0]), np.array([2.0, 0.0, 0.5])]
    return planner.Problem(sp, [0.0, 1.0, 2.0], wps, np.zeros(3), np.zeros(3), sigma=0.5,
                           obstacles=[planner.Sphere([1.0, -0.8, 0.0], 0.4, 0.2)])


def assert_same(traj, ref, rate=50.0):
    """Equal to round-off: cost and the states sampled at ``rate``."""
    assert type(traj) is type(ref)
    assert traj.cost == pytest.approx(ref.cost, rel=1e-9, abs=1e-12)
    a, b = traj.sample(rate), ref.sample(rate)
    for k in b:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-8, atol=1e-9, err_msg=k)


# ------------------------------------------------------------------ (1) embedded
def test_embedded_default_equals_serial(capfd):
    items = [euclidean_problem(0), perturbed_se3(1)[0], euclidean_problem(1), paper_se3_problem()]
    unpicklable = paper_se3_problem()
    unpicklable.lock = threading.Lock()
    bad = [str(MODELS / "no_such_scenario.toml"), 42, unpicklable]
    res = planner.solve_many(items + bad, dt=0.05, progress=True)
    assert len(res) == len(items) + len(bad)
    for p, r in zip(items, res):
        assert r.ok and r.error is None and r.seconds > 0, r.error
        assert r.worker and r.worker.startswith("tcp://127.0.0.1:")
        assert_same(r.trajectory, planner.solve(p, dt=0.05))
    assert [r.name for r in res[:4]] == [f"problem-{i}" for i in range(4)]
    assert not res[4].ok and res[4].trajectory is None and "no such file" in res[4].error
    assert res[4].name == "no_such_scenario" and "ScenarioError" in res[4].error
    assert not res[5].ok and "expected a planner.Problem or a scenario file path" in res[5].error
    assert not res[6].ok and res[6].error.startswith("cannot send to the workers: TypeError")
    err = capfd.readouterr().err
    assert "7/7" in err and "failed=3" in err  # the progress bar, asked for


def test_scenario_paths_use_their_solver_table():
    """Scenario files are read on the workers; method/dt None keep the file's values."""
    from planner.batch import Settings, iter_results

    path = MODELS / "so3_forbidden.toml"
    got = {i: r for i, r, _ in iter_results([path], Settings(method=None, dt=0.05))}
    ref = planner.load_scenario(path)
    assert ref.name == "so3_forbidden" and isinstance(ref.problem, planner.Problem)
    assert got[0].ok and got[0].name == "so3_forbidden"
    assert_same(got[0].trajectory, ref.solve(dt=0.05))


# ------------------------------------------------------------- (2) real scheduler
def _start(cmd, log: Path, env=None) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=log.open("wb"), stderr=subprocess.STDOUT, env=env,
                            start_new_session=True)  # its own process group: killed as a whole


def _stop(procs: list[subprocess.Popen]) -> None:
    for sig, wait in ((signal.SIGTERM, 10), (signal.SIGKILL, 10)):
        for p in procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + wait
        for p in procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass


@pytest.fixture
def dask_cluster(tmp_path):
    """A ``dask scheduler`` and two ``dask worker`` processes (1 thread, 1 process each,
    NUMBA_NUM_THREADS=1) on 127.0.0.1; yields (client, worker Popen objects)."""
    from distributed import Client

    sched_file = tmp_path / "scheduler.json"
    procs: list[subprocess.Popen] = []
    client = None
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "PLANNER_THREADS": "1"}
    try:
        procs.append(_start([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1",
                             "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)],
                            tmp_path / "scheduler.log"))
        workers = []
        for k in range(2):
            workers.append(_start([sys.executable, "-m", "dask", "worker", "--scheduler-file",
                                   str(sched_file), "--host", "127.0.0.1", "--nthreads", "1",
                                   "--nworkers", "1", "--no-dashboard", "--name", f"w{k}",
                                   "--death-timeout", "60", "--local-directory", str(tmp_path / f"w{k}")],
                                  tmp_path / f"worker{k}.log", env=env))
        procs += workers
        deadline = time.monotonic() + 60
        while not sched_file.exists():
            assert time.monotonic() < deadline, (tmp_path / "scheduler.log").read_text()
            assert procs[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.1)
        client = Client(scheduler_file=str(sched_file), timeout=30, set_as_default=False)
        client.wait_for_workers(2, timeout=90)
        yield client, workers
    finally:
        if client is not None:
            client.close(timeout=10)
        _stop(procs)


def test_scheduler_worker_killed_mid_run(dask_cluster, monkeypatch):
    from planner import batch
    from planner.batch import Settings, iter_results

    monkeypatch.setattr(batch, "CHUNK_SECONDS", 0.0)  # one item per task: each result is one task
    client, workers = dask_cluster
    problems = perturbed_se3(10)
    dt = 0.002  # ~0.2 s per solve on one thread: the kill lands mid-task
    seen: list[int] = []
    results: dict[int, planner.BatchResult] = {}
    killed = None
    t0 = time.monotonic()
    for i, res, _ in iter_results(problems, Settings(dt=dt), client=client):
        assert time.monotonic() - t0 < 120
        seen.append(i)
        results[i] = res
        if killed is None:
            killed = res.worker
            busy = client.processing(workers=[killed])[killed]
            assert busy, "the worker to kill has no task in flight"
            pid = client.run(os.getpid, workers=[killed])[killed]
            pgid = os.getpgid(pid)
            assert pgid in {w.pid for w in workers}  # one of the processes this test started
            os.killpg(pgid, signal.SIGKILL)
            n_before = len(seen)
    assert sorted(seen) == list(range(len(problems)))  # every item once
    assert len(set(seen)) == len(seen)
    assert all(r.ok for r in results.values()), [r.error for r in results.values()]
    after = [results[i] for i in seen[n_before:]]
    assert after and all(r.worker != killed for r in after)  # re-run on the survivor
    deadline = time.monotonic() + 30
    while killed in client.scheduler_info()["workers"]:
        assert time.monotonic() < deadline
        time.sleep(0.2)
    for i, p in enumerate(problems):
        assert_same(results[i].trajectory, planner.solve(p, dt=dt))


# ------------------------------------------------------------------ (3) the CLI
def run_cli(*args, timeout=240, **kw):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "planner", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, env=env, **kw)


def read_summary(out: Path) -> list[dict]:
    with (out / "summary.csv").open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_cli_batch_end_to_end(tmp_path):
    out = tmp_path / "out"
    bad = tmp_path / "broken.toml"
    bad.write_text('name = "broken"\n[space\ntype = "SE3"\n')
    args = ["batch", "models/se3_two_spheres.toml", "so3_forbidden", str(bad), "--out", str(out), "--fast"]
    r = run_cli(*args)
    assert r.returncode == 3, r.stderr
    rows = {row["name"]: row for row in read_summary(out)}
    assert set(rows) == {"se3_two_spheres", "so3_forbidden", "broken"}
    assert rows["broken"]["status"] == "failed" and "TOML syntax error" in rows["broken"]["error"]
    assert rows["se3_two_spheres"]["status"] == "ok"
    assert float(rows["se3_two_spheres"]["J"]) == pytest.approx(682.32, rel=1e-4)
    for name in ("se3_two_spheres", "so3_forbidden"):
        d = out / name
        for f in ("trajectory.npz", "trajectory.csv", "animation.html", "plot_clearance.png",
                  "plot_convergence.png", "report.txt", "done.json"):
            assert (d / f).stat().st_size > 0, (name, f)
        marker = json.loads((d / "done.json").read_text())
        assert marker["status"] == "ok" and marker["J"] == pytest.approx(float(rows[name]["J"]))
        assert "certificate" in (d / "report.txt").read_text()
    assert not (out / "broken").exists() and not list(out.glob(".tmp-*"))
    assert "failed  broken" in r.stdout and "ok      so3_forbidden" in r.stdout
    # the same as `planner solve` writes
    data = np.load(out / "se3_two_spheres" / "trajectory.npz")
    assert data["q"].shape[1] == 7 and data["t"][-1] == pytest.approx(1.87)

    # re-run: the complete folders are skipped, the broken file fails again
    stamp = (out / "se3_two_spheres" / "done.json").stat().st_mtime_ns
    (out / "so3_forbidden" / "done.json").unlink()  # an incomplete folder is not complete
    r = run_cli(*args)
    assert r.returncode == 3, r.stderr
    assert "1 already done, 2 to solve" in r.stderr
    assert (out / "se3_two_spheres" / "done.json").stat().st_mtime_ns == stamp
    assert (out / "so3_forbidden" / "done.json").exists()
    assert [row["name"] for row in read_summary(out)] == ["se3_two_spheres", "so3_forbidden", "broken"]

    # nothing left to solve: exit 0 without starting a cluster
    r = run_cli(*args[:3], "--out", str(out), "--fast", timeout=60)
    assert r.returncode == 0, r.stderr
    assert "2 already done, 0 to solve" in r.stderr
    assert [row["status"] for row in read_summary(out)] == ["ok", "ok"]


def _default_sigint():
    """In the child before exec: SIGINT to its default, as at a terminal (a suite started
    in the background by a non-interactive shell ignores SIGINT, and a child inherits
    that: the Ctrl-C would then never reach the batch)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_cli_batch_ctrl_c_keeps_finished_results(tmp_path):
    out = tmp_path / "out"
    scen = [str(MODELS / f"{n}.toml") for n in ("se3_two_spheres", "so3_forbidden", "planar_body",
                                                "se3_rigid_body", "unicycle", "se3_hector")]
    scen = scen + [str(tmp_path / f"copy{k}.toml") for k in range(6)]
    for k in range(6):
        Path(scen[6 + k]).write_text((MODELS / "se3_two_spheres.toml").read_text())
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-m", "planner", "batch", *scen, "--out", str(out), "--fast",
                          "--workers", "2"], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env, start_new_session=True,
                         preexec_fn=_default_sigint)
    try:
        deadline = time.monotonic() + 120
        while not ((out / "summary.csv").exists() and read_summary(out)):
            assert p.poll() is None and time.monotonic() < deadline, p.communicate()
            time.sleep(0.05)
        os.killpg(p.pid, signal.SIGINT)  # Ctrl-C: the whole foreground group
        _, err = p.communicate(timeout=60)
    finally:
        _stop([p])
    assert p.returncode == 130, err
    assert "interrupted" in err
    rows = read_summary(out)
    assert 1 <= len(rows) < len(scen)
    complete = {d.name for d in out.iterdir() if (d / "done.json").exists()}
    assert {r["name"] for r in rows if r["status"] == "ok"} <= complete
    assert all(not d.name.startswith(".tmp-") for d in out.iterdir() if (d / "done.json").exists())


# --------------------------------------------------------------- (4) pickling
def _space_problems() -> dict[str, tuple[planner.Problem, float]]:
    from paper_data import paper_planar_body_problem, paper_unicycle_problem
    from paper_data import so3_forbidden_problem

    return {"Euclidean": (euclidean_problem(0), 0.05), "SO3": (so3_forbidden_problem(), 0.05),
            "SE2": (paper_planar_body_problem(), 0.05), "SE3": (paper_se3_problem(), 0.05),
            "Unicycle": (paper_unicycle_problem(), 0.08)}


@pytest.mark.parametrize("kind", ["Euclidean", "SO3", "SE2", "SE3", "Unicycle"])
def test_pickle_round_trip(kind):
    problem, dt = _space_problems()[kind]
    p2 = pickle.loads(pickle.dumps(problem))
    assert type(p2.space) is type(problem.space) and repr(p2.space) == repr(problem.space)
    np.testing.assert_array_equal(p2.times, problem.times)
    np.testing.assert_array_equal(p2.waypoints, problem.waypoints)
    np.testing.assert_array_equal(p2.v0, problem.v0)
    assert p2.sigma == problem.sigma and repr(p2.obstacles) == repr(problem.obstacles)
    traj = planner.solve(problem, dt=dt)
    t2 = pickle.loads(pickle.dumps(traj))
    assert_same(t2, traj)
    np.testing.assert_allclose(t2.clearance(), traj.clearance(), rtol=1e-12)
    assert_same(planner.solve(p2, dt=dt), traj)  # the unpickled problem solves the same
    # and after a solve (its caches filled) the problem still travels
    assert_same(planner.solve(pickle.loads(pickle.dumps(problem)), dt=dt), traj)


def test_pickle_in_a_fresh_process(tmp_path):
    """Trajectories of every space unpickled and evaluated by another interpreter."""
    sent = {}
    for kind, (problem, dt) in _space_problems().items():
        traj = planner.solve(problem, dt=dt)
        sent[kind] = (traj, traj.cost, traj.sample(40.0)["x"])
    f = tmp_path / "trajs.pkl"
    f.write_bytes(pickle.dumps(sent))
    code = ("import pickle, sys, numpy as np\n"
            "d = pickle.load(open(sys.argv[1], 'rb'))\n"
            "for k, (t, c, x) in d.items():\n"
            "    assert t.cost == c, k\n"
            "    np.testing.assert_allclose(t.sample(40.0)['x'], x, rtol=1e-12, atol=1e-12)\n"
            "print('ok', sorted(d))\n")
    r = subprocess.run([sys.executable, "-c", code, str(f)], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    assert "ok" in r.stdout
