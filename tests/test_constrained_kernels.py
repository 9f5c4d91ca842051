"""The unicycle's compiled kernels (planner.constraint) and their numpy twins: a whole solve
on either path gives the same trajectory, the solves call exactly the one signature each
kernel declares (what a background build compiles), and the dispatch follows a build."""

import numpy as np
import pytest

import planner
from planner import compiled, kernels
from planner.constraint import shooting, sqp, transcription


@pytest.fixture(scope="module")
def unicycle():
    return planner.bundled("unicycle").problem


def _solves(problem):
    direct = planner.solve(problem, dt=0.08)
    shot = planner.solve(problem, method="shooting", guess=direct)
    return direct, shot


def test_numpy_twins_solve_the_same(unicycle, monkeypatch):
    """The direct SQP and the shooting method with the compiled kernels and with their numpy
    twins (PLANNER_KERNELS=numpy): the same iterations, J and curve to rounding."""
    d1, s1 = _solves(unicycle)
    monkeypatch.setenv("PLANNER_KERNELS", "numpy")
    d2, s2 = _solves(unicycle)
    assert not compiled.constrained_available()
    # both stop at their rounding level (the SQP's defects, the flows' defects ~1e-11
    # relative): on paths that differ by rounding one more iteration or one fewer may pass it
    assert abs(d2.info.iterations - d1.info.iterations) <= 1
    assert abs(s2.info.iterations - s1.info.iterations) <= 1
    assert d2.cost == pytest.approx(d1.cost, rel=1e-10)
    assert s2.cost == pytest.approx(s1.cost, rel=1e-10)
    t = np.linspace(unicycle.times[0], unicycle.times[-1], 301)
    for a, b in ((d1, d2), (s1, s2)):
        assert np.max(np.abs(a.points(t) - b.points(t))) < 1e-8
        va, vb = a.derivatives(t)[0], b.derivatives(t)[0]
        assert np.max(np.abs(va - vb)) < 1e-7 * (1 + np.max(np.abs(va)))


@pytest.mark.skipif(not compiled.enabled() or kernels.compile_mode() != "wait",
                    reason="the kernels are off, or built in the background")
def test_solves_call_the_declared_signatures(unicycle):
    """Every constrained kernel has been called with exactly the one signature its module
    declares (SIGNATURES): the kernels a background build compiles are those used. (Of
    this process: the solves here and whatever earlier tests called; a test calling a
    kernel with other types fails it too, as it should.)"""
    _solves(unicycle)
    mods = {"transcription": transcription, "sqp": sqp, "shooting": shooting}
    assert {k.rpartition(".")[2] for k in compiled.CONSTRAINED_KERNELS} == {
        f"{m}:{n}" for m, mod in mods.items() for n in mod.SIGNATURES}
    for key in compiled.CONSTRAINED_KERNELS:
        mod, name = key.rpartition(".")[2].split(":")
        disp = getattr(mods[mod], name)
        declared = tuple(mods[mod].SIGNATURES[name])
        assert [tuple(s) for s in disp.signatures] == [declared], key


def test_with_the_jit_disabled_the_twins_run():
    """NUMBA_DISABLE_JIT=1 (plain-Python kernels): the dispatch does not look for builds,
    the group kernels run as Python and the constrained solves take the numpy twins."""
    import subprocess
    import sys

    code = ("from planner import compiled, kernels\n"
            "print(compiled.constrained_available(), compiled.constrained_building(),"
            " compiled.kernels_available(kernels.SE3),"
            " kernels.cached_state([next(iter(compiled.CONSTRAINED_KERNELS)) + '@constrained']))\n")
    env = {**__import__("os").environ, "NUMBA_DISABLE_JIT": "1", "PLANNER_COMPILE": "background"}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["False", "False", "True", "None"], r.stdout  # twins, not "building"
