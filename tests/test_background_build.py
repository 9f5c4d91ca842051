"""The first use of the compiled kernels: a background build (planner.kernels.start_build)
compiles them in detached processes while the solves use the numpy reference, then the
solves use them; the global system's numpy assembly (planner.banded) is the kernels' to
the bit; the build's lock is shared between processes and released when they end."""

import json
import os
import subprocess
import sys
import tempfile
import textwrap
import threading

import numpy as np
import pytest

from planner import banded, compiled, kernels
from planner.constraint import sqp, sqp_reference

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


def _env(cache: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PLANNER_COMPILE"}
    env["NUMBA_CACHE_DIR"] = cache
    return env


def _run(env, wait_s):
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(wait_s)], env=env, capture_output=True, text=True,
                       timeout=wait_s + 300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1]), r.stderr


def first_use_possible() -> bool:
    return compiled.enabled() and os.environ.get("NUMBA_DISABLE_JIT", "0") in ("", "0")


class FirstUse:
    """The end-to-end test's first process, in an empty cache of its own, so that its
    background build (niced) compiles beside the rest of the suite instead of before it:
    in a single process tests/conftest.py starts it once the session's tests are
    collected and runs the test last; with xdist's workers the test runs first and starts
    it itself."""

    proc = None
    cache = None

    @classmethod
    def start(cls):
        if cls.proc is None:
            cls.cache = tempfile.mkdtemp(prefix="planner-first-use-")
            cls.proc = subprocess.Popen([sys.executable, "-c", SCRIPT, "900"], env=_env(cls.cache),
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        return cls.proc


@pytest.mark.skipif(not first_use_possible(), reason="the kernels are switched off")
def test_first_use_builds_in_the_background():
    """In an empty disk cache the first solve uses the numpy reference (and says so) while
    detached processes compile the kernels; once they are done the same process uses them
    (the same J), and a new process finds them in the cache and compiles nothing."""
    proc = FirstUse.start()
    out, err = proc.communicate(timeout=1200)
    assert proc.returncode == 0, err
    runs = json.loads(out.strip().splitlines()[-1])
    assert runs[0]["building"] and "numpy reference" in runs[0]["summary"]
    assert "compiling the kernels for Rn in the background" in err
    assert not runs[-1]["building"], "the background build did not finish in 900 s"
    assert "compiled in the background in" in err
    assert not any(r["compiled"] for r in runs)  # this process never compiled them itself
    assert abs(runs[-1]["J"] - runs[0]["J"]) <= 1e-9 * abs(runs[0]["J"])
    again, err2 = _run(_env(FirstUse.cache), 60.0)
    assert len(again) == 1 and not again[0]["building"] and not again[0]["compiled"]
    assert "compiling" not in err2
    assert abs(again[0]["J"] - runs[0]["J"]) <= 1e-9 * abs(runs[0]["J"])


class _Sleeper:
    """Stands in for a build process (inherits the lock like one)."""

    def __init__(self, keys, detached=False, lock_fd=None, log=None):
        self.keys = keys
        self.proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
                                     pass_fds=() if lock_fd is None else (lock_fd,))
        self.pid = self.proc.pid

    def poll(self):
        return self.proc.poll()

    def wait(self, timeout=None):
        return self.proc.wait(timeout)

    def kill(self):
        self.proc.kill()


@pytest.fixture
def fake_build(tmp_path, monkeypatch):
    """start_build with its lock in tmp_path, every kernel missing, sleepers as builds."""
    lock = tmp_path / "planner-build-0.lock"
    started = []

    def child(keys, detached=False, lock_fd=None, log=None):
        started.append(_Sleeper(keys, detached, lock_fd, log))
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


COSTS = {"planner.kernels:evaluate": 8.0, "planner.kernels:retract": 0.8, "planner.kernels:chart_data": 3.5}


def test_one_build_at_a_time(fake_build, capsys):
    """The build's processes hold its lock; while they run, another start (in this or
    another process) starts none, and a prepare() would wait; the costs split the
    kernels between two processes; the lock is free again once they end."""
    lock, started = fake_build
    assert kernels.start_build(COSTS, 0, "the test kernels") is True
    assert "compiling the test kernels in the background" in capsys.readouterr().err
    assert len(started) == (2 if kernels._NCPU >= 2 else 1)
    assert sorted(k for s in started for k in s.keys) == sorted(f"{q}@0" for q in COSTS)
    assert kernels.build_running(0) and kernels.lock_held(str(lock))
    kernels._BUILDS.clear()  # as another process sees it: only the lock
    assert kernels.build_running(0)
    assert kernels.start_build(COSTS, 0, "the test kernels") is True
    assert len(started) == (2 if kernels._NCPU >= 2 else 1)  # none started
    started[0].kill()
    started[0].wait()
    assert kernels.build_running(0) == (len(started) == 2)  # the other one still holds it
    for s in started:
        s.kill()
        s.wait()
    assert not kernels.build_running(0) and not kernels.lock_held(str(lock))


def test_a_lock_nobody_holds_is_no_build(fake_build):
    """A lock file left by a build that ended (or was killed) does not count: the next
    start takes it."""
    lock, started = fake_build
    lock.write_text("")
    assert not kernels.build_running(0)
    assert kernels.start_build({"planner.kernels:retract": 0.8}, 0, "the test kernels") is True
    assert len(started) == 1 and kernels.lock_held(str(lock))


def test_no_build_without_a_disk_cache(monkeypatch):
    """Without a disk cache (or nothing missing) no build starts: the caller compiles."""
    monkeypatch.setattr(kernels, "_lock_path", lambda gid: None)
    monkeypatch.setattr(kernels, "_in_cache", lambda disp, sig: False)
    monkeypatch.setattr(kernels, "_is_compiled", lambda disp, sig: False)
    monkeypatch.setattr(kernels, "_BUILDS", {})
    assert kernels.start_build({"planner.kernels:retract": 0.8}, 0, "x") is False


@pytest.fixture
def dispatch(monkeypatch):
    """compiled's dispatch state emptied, in background mode, with the cache and the
    builds as the test sets them."""
    monkeypatch.setenv("PLANNER_COMPILE", "background")
    monkeypatch.setattr(compiled, "_AVAILABLE", {})
    monkeypatch.setattr(compiled, "_LOOKED", {})
    monkeypatch.setattr(compiled, "_READY", set())
    monkeypatch.setattr(kernels, "_BUILDS", {})
    world = {"cached": False, "running": False, "started": []}
    monkeypatch.setattr(kernels, "cached_state", lambda keys: world["cached"])
    monkeypatch.setattr(kernels, "build_running", lambda gid: world["running"])
    monkeypatch.setattr(kernels, "build_finished", lambda gid: None)

    def start(costs, gid, what):
        world["started"].append((gid, sorted(costs)))
        world["running"] = True
        kernels._BUILDS[gid] = {}
        return True

    monkeypatch.setattr(kernels, "start_build", start)
    monkeypatch.setattr(kernels, "BUILD_POLL_S", 0.0)
    return world


def test_dispatch_follows_the_build(dispatch):
    """A first use starts one build (of the direct and the shooting kernels) and takes the
    numpy path; it looks again between solves; within one (fixed_dispatch) the first
    answer stands, even when the build ends meanwhile or another thread sees it end; once
    the cache holds them it uses them and stays there."""
    w = dispatch
    gid = kernels.SE3
    assert not compiled.kernels_available(gid) and not compiled.kernels_available(gid, "flow")
    assert len(w["started"]) == 1 and w["started"][0][0] == gid
    assert set(w["started"][0][1]) == set(kernels.DIRECT_KERNELS) | set(kernels.FLOW_KERNELS)
    with compiled.fixed_dispatch():
        assert not compiled.kernels_available(gid)
        w["cached"], w["running"] = True, False
        other = []
        t = threading.Thread(target=lambda: other.append(compiled.kernels_available(gid)))
        t.start()
        t.join()
        assert other == [True]  # another thread, not in this solve: the kernels
        with compiled.fixed_dispatch():  # nested: the outer block's answers
            assert not compiled.kernels_available(gid)
        assert not compiled.kernels_available(gid)  # not within this solve
    assert compiled.kernels_available(gid)
    w["cached"] = False
    assert compiled.kernels_available(gid)  # never back


def test_constrained_dispatch_follows_the_build(dispatch, monkeypatch):
    """The unicycle's kernels: a first use starts one build of them alone (their own build
    id) and the solves take the numpy twins until the cache holds them; off with
    PLANNER_KERNELS=numpy."""
    w = dispatch
    assert not compiled.constrained_available()
    assert w["started"] == [(compiled.CONSTRAINED_BUILD, sorted(compiled.CONSTRAINED_KERNELS))]
    assert sqp.kernels_now() is sqp_reference and compiled.constrained_building()
    w["cached"], w["running"] = True, False
    assert compiled.constrained_available() and sqp.kernels_now() is sqp
    monkeypatch.setenv("PLANNER_KERNELS", "numpy")
    assert not compiled.constrained_available() and not compiled.constrained_building()


def test_unicycle_solves_note_their_path(dispatch, monkeypatch):
    """A unicycle solve while the builds run: the numpy twins, noted "kernels_building";
    once cached: the kernels (the same J), no note; compiling in this process (wait mode):
    noted "includes_compilation" once."""
    import planner

    w = dispatch
    problem = planner.bundled("unicycle").problem
    first = planner.solve(problem, dt=0.08)
    assert first.info.notes.get("kernels_building") and "includes_compilation" not in first.info.notes
    assert compiled.CONSTRAINED_BUILD in {g for g, _ in w["started"]}
    w["cached"], w["running"] = True, False
    later = planner.solve(problem, dt=0.08)
    assert "kernels_building" not in later.info.notes
    assert later.cost == pytest.approx(first.cost, rel=1e-10)
    monkeypatch.setenv("PLANNER_COMPILE", "wait")
    monkeypatch.setattr(compiled, "_AVAILABLE", {})
    monkeypatch.setattr(compiled, "COMPILED_CONSTRAINED", False)
    monkeypatch.setattr(compiled, "COMPILING", compiled.COMPILING)
    monkeypatch.setattr(kernels, "prepare", lambda costs, gid, what: gid == compiled.CONSTRAINED_BUILD)
    compiling = planner.solve(problem, dt=0.08)
    assert compiling.info.notes.get("includes_compilation") and compiled.COMPILED_CONSTRAINED
    assert "includes_compilation" not in planner.solve(problem, dt=0.08).info.notes


def test_a_failed_build_compiles_here(dispatch):
    """A build this process started that ended without the kernels: compile in process."""
    w = dispatch
    assert not compiled.kernels_available(kernels.SO3)
    w["running"] = False  # ended, cache still empty
    assert compiled.kernels_available(kernels.SO3)
    assert len(w["started"]) == 1


def test_shared_kernels_build_alone(dispatch):
    """The assembly kernels (a robot's solve needs no group kernels): numpy while a build
    of any group runs, a build of them alone if none does."""
    w = dispatch
    w["running"] = True
    assert not compiled._shared_available() and not w["started"]
    w["running"] = False
    compiled._AVAILABLE.clear()
    assert not compiled._shared_available()
    assert w["started"] and w["started"][0][0] == compiled._SHARED_BUILD
    w["cached"] = True
    assert compiled._shared_available()


def test_wait_mode_uses_the_kernels(dispatch, monkeypatch):
    """PLANNER_COMPILE=wait (the suite's setting): the kernels from the first call, no build."""
    monkeypatch.setenv("PLANNER_COMPILE", "wait")
    assert compiled.kernels_available(kernels.SE3) and compiled._shared_available()
    assert not compiled.building(__import__("planner").SE3()) and not dispatch["started"]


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


def test_a_build_process_compiles_a_constrained_kernel(tmp_path):
    """A build process (the package imported without its __init__, as start_build runs it)
    imports planner.constraint and compiles one of its kernels into an empty cache for
    its declared signature, which the solving process then finds there."""
    key = f"{compiled.__name__.rpartition('.')[0]}.constraint.sqp:local_forms@{compiled.CONSTRAINED_BUILD}"
    code = textwrap.dedent(f"""
        from planner import kernels
        log = {str(tmp_path / 'build.log')!r}
        child = kernels._start_child([{key!r}], log=log)
        code = child.wait(timeout=600)
        print(code, kernels.cached_state([{key!r}]))
    """)
    env = _env(str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["0", "True"], (r.stdout, (tmp_path / "build.log").read_text())
