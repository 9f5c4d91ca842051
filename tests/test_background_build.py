"""The first use of the compiled kernels: a background build (planner.kernels.start_build)
compiles them in detached processes while the solves use the numpy reference, then the
solves use them; the global system's numpy assembly (planner.banded) is the kernels' to
the bit; the build's lock file is shared between processes and a stale one replaced."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from planner import banded, compiled, kernels

#: an R² problem (the group that compiles fastest) solved until its kernels are ready
SCRIPT = textwrap.dedent("""
    import json, sys, time
    import numpy as np
    import planner
    problem = planner.Problem(planner.Euclidean(2), times=[0.0, 1.0, 2.0],
                              waypoints=[np.zeros(2), np.array([1.0, 0.2]), np.array([2.0, 0.0])],
                              v0=np.zeros(2), vT=np.zeros(2), sigma=0.5,
                              obstacles=[planner.Sphere([0.5, 0.1], radius=0.2, tau=0.1)])
    out = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < float(sys.argv[1]):
        traj = planner.solve(problem, dt=0.01)
        out.append({"J": traj.cost, "building": traj.info.notes.get("kernels_building", False),
                    "compiled": traj.info.notes.get("includes_compilation", False),
                    "summary": traj.summary().splitlines()[-1]})
        if not out[-1]["building"]:
            break
        time.sleep(0.5)
    print(json.dumps(out))
""")


def _run(env, wait_s):
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(wait_s)], env=env, capture_output=True, text=True,
                       timeout=wait_s + 300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1]), r.stderr


def test_first_use_builds_in_the_background(tmp_path):
    """In an empty disk cache the first solve uses the numpy reference (and says so) while
    detached processes compile the kernels; once they are done the same process uses them
    (the same J), and a new process finds them in the cache and compiles nothing."""
    env = {k: v for k, v in os.environ.items() if k != "PLANNER_COMPILE"}
    env["NUMBA_CACHE_DIR"] = str(tmp_path)
    runs, err = _run(env, 600.0)
    assert runs[0]["building"] and "numpy reference" in runs[0]["summary"]
    assert "compiling the kernels for Rn in the background" in err
    assert not runs[-1]["building"], "the background build did not finish in 600 s"
    assert "compiled in the background in" in err
    assert not any(r["compiled"] for r in runs)  # this process never compiled them itself
    assert abs(runs[-1]["J"] - runs[0]["J"]) <= 1e-9 * abs(runs[0]["J"])
    again, err2 = _run(env, 60.0)
    assert len(again) == 1 and not again[0]["building"] and not again[0]["compiled"]
    assert "compiling" not in err2
    assert abs(again[0]["J"] - runs[0]["J"]) <= 1e-9 * abs(runs[0]["J"])


class _Sleeper:
    """Stands in for a build process."""

    def __init__(self, keys, detached=False):
        self.keys = keys
        self.proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
        self.pid = self.proc.pid

    def poll(self):
        return self.proc.poll()

    def wait(self, timeout=None):
        return self.proc.wait(timeout)

    def kill(self):
        self.proc.kill()


@pytest.fixture
def fake_build(tmp_path, monkeypatch):
    """start_build with a lock file in tmp_path, every kernel missing, sleepers as builds."""
    lock = tmp_path / "planner-build-0.pids"
    started = []

    def child(keys, detached=False):
        started.append(_Sleeper(keys, detached))
        return started[-1]

    monkeypatch.setattr(kernels, "_lock_path", lambda gid: str(lock))
    monkeypatch.setattr(kernels, "_in_cache", lambda disp, sig: False)
    monkeypatch.setattr(kernels, "_is_compiled", lambda disp, sig: False)
    monkeypatch.setattr(kernels, "_start_child", child)
    monkeypatch.setattr(kernels, "_BUILDS", {})
    yield lock, started
    for s in started:
        s.kill()
        s.wait()


def test_one_build_at_a_time(fake_build, capsys):
    """A build names its processes in the lock file; while they run, another start (in this
    or another process) starts none; the costs split the kernels between two processes."""
    lock, started = fake_build
    costs = {"planner.kernels:evaluate": 8.0, "planner.kernels:retract": 0.8,
             "planner.kernels:chart_data": 3.5}
    assert kernels.start_build(costs, 0, "the test kernels") is True
    assert "compiling the test kernels in the background" in capsys.readouterr().err
    pids = sorted(int(w) for w in lock.read_text().split())
    assert pids == sorted(s.pid for s in started) and len(started) == (2 if kernels._NCPU >= 2 else 1)
    assert sorted(k for s in started for k in s.keys) == sorted(f"{q}@0" for q in costs)
    assert kernels.build_running(0)
    kernels._BUILDS.clear()  # as another process sees it: only the lock file
    assert kernels.build_running(0)
    assert kernels.start_build(costs, 0, "the test kernels") is True
    assert len(started) == len(pids)  # none started


def test_stale_lock_is_replaced(fake_build):
    """A lock whose processes have ended does not count as a build, and the next start
    replaces it."""
    lock, started = fake_build
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock.write_text(str(dead.pid))
    assert not kernels.build_running(0)
    assert kernels.start_build({"planner.kernels:retract": 0.8}, 0, "the test kernels") is True
    assert [int(w) for w in lock.read_text().split()] == [started[0].pid]


def test_no_build_without_a_disk_cache(monkeypatch):
    """Without a disk cache (or nothing missing) no build starts: the caller compiles."""
    monkeypatch.setattr(kernels, "_lock_path", lambda gid: None)
    monkeypatch.setattr(kernels, "_in_cache", lambda disp, sig: False)
    monkeypatch.setattr(kernels, "_is_compiled", lambda disp, sig: False)
    monkeypatch.setattr(kernels, "_BUILDS", {})
    assert kernels.start_build({"planner.kernels:retract": 0.8}, 0, "x") is False


def test_wait_mode_uses_the_kernels(monkeypatch):
    """PLANNER_COMPILE=wait (the suite's setting): the kernels are used from the first call."""
    monkeypatch.setenv("PLANNER_COMPILE", "wait")
    monkeypatch.setattr(compiled, "_AVAILABLE", {})
    assert compiled.kernels_available(kernels.SE3)
    assert not compiled.building(__import__("planner").SE3())


@pytest.mark.parametrize("n, M", [(1, 2), (3, 7), (6, 30)])
def test_numpy_assembly_is_the_kernels(n, M):
    """planner.banded computes the kernels' global gradient and banded matrix bit for bit
    (pinned unknowns, negative diagonal entries, damping)."""
    rng = np.random.default_rng(n * 100 + M)
    b = 3 * n
    N = (M + 1) * b
    H = rng.normal(size=(M, 2 * b, 2 * b))
    H = H + H.transpose(0, 2, 1)
    g = rng.normal(size=(M, 2 * b))
    free = rng.random(N) > 0.2
    out = [np.empty(N), np.empty(N)]
    kernels.assemble_gradient(g, free, out[0])
    banded.assemble_gradient(g, free, out[1])
    np.testing.assert_array_equal(out[0], out[1])
    assert np.all(out[1][~free] == 0.0)
    ab = [np.empty((2 * b, N), order="F") for _ in range(2)]
    s = [np.empty(N), np.empty(N)]
    kernels.assemble_banded(H, free, 0.3, ab[0], s[0])
    banded.assemble_banded(H, free, 0.3, ab[1], s[1])
    np.testing.assert_array_equal(ab[0], ab[1])
    np.testing.assert_array_equal(s[0], s[1])
