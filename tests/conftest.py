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


def pytest_collection_finish(session):
    """The background-build test (tests/test_background_build.py) runs last, its first
    process started now: its build compiles beside the other tests."""
    e2e = [it for it in session.items if it.name == "test_first_use_builds_in_the_background"]
    if e2e and e2e[0].module.first_use_possible():
        session.items[:] = [it for it in session.items if it not in e2e] + e2e
        e2e[0].module.FirstUse.start()


def pytest_unconfigure(config):
    import sys

    mod = sys.modules.get("test_background_build")
    proc = getattr(getattr(mod, "FirstUse", None), "proc", None)
    if proc is not None and proc.poll() is None:  # the session stopped before the test
        proc.kill()
        proc.wait()
