import os

# the suite compiles the kernels before their first use (as before background builds), so
# that every test of the compiled path runs it: tests/test_background_build.py tests the
# default, a background build, in processes of its own
os.environ.setdefault("PLANNER_COMPILE", "wait")

import numpy as np
import pinocchio as pin
import pytest

import planner


def make_spaces():
    """One instance of every space, with non-trivial inertias."""
    I6 = pin.Inertia(1.3, np.array([0.1, -0.05, 0.2]), np.array([[0.5, 0.05, 0.0], [0.05, 0.8, 0.1], [0.0, 0.1, 1.1]]))
    return {
        "R3": planner.Euclidean(3),
        "SO3": planner.SO3(np.diag([1.0, 2.0, 3.0]) + 0.1),
        "SO3-bi": planner.SO3(),
        "SE2": planner.SE2(mass=2.0, inertia=0.7),
        "SE3": planner.SE3(I6),
        "SE3-id": planner.SE3(),
    }


SPACES = make_spaces()


@pytest.fixture(params=list(SPACES), ids=list(SPACES))
def space(request):
    return SPACES[request.param]


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def _e2e(items):
    return [it for it in items if it.name == "test_first_use_builds_in_the_background"]


def _xdist_worker() -> bool:
    """Whether this process is one of two or more pytest-xdist workers (the README's test
    command runs two: ``-n 2`` in pyproject.toml); a lone worker runs like one process."""
    return int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1


def pytest_collection_finish(session):
    """In a single process, the background-build test (tests/test_background_build.py)
    runs last (:func:`pytest_collection_modifyitems`) and its first process starts now:
    its build compiles beside the other tests. With xdist's workers it runs first and
    starts that process itself, blocking one worker while the other runs the kernel-free
    tests (a process started here would belong to one worker, and the test may run on the
    other). The builds of this session's kernels start now too (:func:`_build_all`, in a
    thread of its own; with two workers, the second finds them running)."""
    e2e = _e2e(session.items)
    if e2e and not _xdist_worker() and e2e[0].module.first_use_possible():
        e2e[0].module.FirstUse.start()
    import threading

    import numba

    from planner import compiled

    if compiled.enabled() and not numba.config.DISABLE_JIT:
        _BUILDER.append(threading.Thread(target=_build_all, daemon=True, name="suite-builds"))
        _BUILDER[0].start()


#: the thread of :func:`_build_all` (once started)
_BUILDER: list = []


def pytest_runtest_setup(item):
    """The background-build tests patch planner.kernels' build functions: the suite's
    builds are done before they run (not the end-to-end one: its processes have a cache
    of their own)."""
    if item.module.__name__ == "test_background_build" and _BUILDER and not _e2e([item]):
        _BUILDER[0].join()


def pytest_unconfigure(config):
    import shutil
    import sys

    mod = sys.modules.get("test_background_build")
    first = getattr(mod, "FirstUse", None)
    proc = getattr(first, "proc", None)
    if proc is not None and proc.poll() is None:  # the session stopped before the test
        proc.kill()
        proc.wait()
    if getattr(first, "cache", None):  # the first-use test's own numba cache
        shutil.rmtree(first.cache, ignore_errors=True)


#: test modules that call no group's compiled kernels (robots use the shared assembly
#: kernels only; measured with a plugin recording each module's dispatch calls): they run
#: first, while the background builds started at collection (:func:`_build_all`) compile
#: the groups' kernels on the other core
KERNEL_FREE = frozenset({
    "test_bench_clutter_smoke", "test_groups", "test_mbm_scenes", "test_metric",
    "test_robot_collision", "test_robot_scenario", "test_robot_viz", "test_robots",
    "test_scenario", "test_seeding", "test_viz_html",
})


def pytest_collection_modifyitems(session, config, items):
    """The kernel-free modules first (in their collected order), then the rest; the
    background-build test last in a single process, first with xdist's workers (see
    :func:`pytest_collection_finish`)."""
    e2e = _e2e(items)
    rest = [it for it in items if it not in e2e]
    ordered = ([it for it in rest if it.module.__name__ in KERNEL_FREE]
               + [it for it in rest if it.module.__name__ not in KERNEL_FREE])
    items[:] = e2e + ordered if _xdist_worker() else ordered + e2e


def _build_all():
    """Background builds of every group's kernels and the unicycle's, all at once (niced;
    each split over two processes by cost): the evaluation kernels, which cannot be split,
    compile side by side instead of one group after another, and beside the kernel-free
    tests. A test needing a group's kernels waits for its build in kernels.prepare and loads
    them from the cache. Nothing starts where the cache holds them already. Returns when
    every build has ended."""
    import time

    from planner import compiled, kernels

    builds = compiled.background_builds()
    for gid, costs, what in builds:
        try:
            kernels.start_build(costs, gid, what)
        except Exception:  # a build that cannot start: the tests compile in process
            pass
    while any(kernels.build_running(gid) for gid, _, _ in builds):
        time.sleep(0.5)
