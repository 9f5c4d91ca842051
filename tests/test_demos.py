"""Every paper demo runs headless with --fast into a temporary folder, prints its report
and writes its outputs."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

DEMOS = Path(__file__).resolve().parents[1] / "demos"
NAMES = ["se3_two_spheres", "se3_hector", "so3_forbidden_orientation", "unicycle", "planar_body"]


def load(name):
    spec = importlib.util.spec_from_file_location(f"demo_{name}", DEMOS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", NAMES)
def test_demo_fast(name, tmp_path, capsys):
    assert load(name).main(["--fast", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "J = " in out and "clearance to obstacle 0" in out and "solve time" in out
    assert "certificate" in out and "wrote " in out
    for f in ("animation.html", "trajectory.npz", "plot_clearance.png", "plot_profiles.png",
              "plot_convergence.png"):
        assert (tmp_path / f).stat().st_size > 0, f
    assert (tmp_path / ("plot_attitude.png" if name.startswith("so3") else "plot_path.png")).exists()
    assert len(DEMOS.joinpath(f"{name}.py").read_text().splitlines()) <= 60  # a short script


def test_demo_help(capsys):
    with pytest.raises(SystemExit) as exc:
        load("se3_two_spheres").main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--out" in out and "--live" in out and "--fast" in out and "--open" in out


# ---- the solver settings come from the scenario files --------------------------------------
ALL = sorted(p.stem for p in DEMOS.glob("*.py"))


class _Stop(Exception):
    pass


def _record_solves(monkeypatch):
    """Patch planner.solve and the scenario loader: every loaded Scenario is kept, every
    solve call recorded; a solve of a loaded scenario's own problem stops the demo (_Stop),
    the others (seeds, variants) return a stand-in."""
    import sys

    import planner
    import planner.scenario as scenario_mod

    loaded, calls = [], []
    real_load = scenario_mod.load_scenario

    def load(path):
        sc = real_load(path)
        loaded.append(sc)
        return sc

    def solve(problem, **kw):
        own = next((sc for sc in loaded if sc.problem is problem), None)
        calls.append((own, problem, kw))
        if own is not None:
            raise _Stop
        return object()

    for mod, name, fn in ((planner, "load_scenario", load), (scenario_mod, "load_scenario", load),
                          (planner, "solve", solve), (sys.modules["planner.solve"], "solve", solve)):
        monkeypatch.setattr(mod, name, fn)
    return loaded, calls


def _expected(sc, fast):
    """dt and the other [solver] keys of a scenario file, read from the TOML itself."""
    import tomllib

    table = tomllib.loads(sc.path.read_text())["solver"]
    dt = table.get("fast_dt", max(table.get("dt", 0.01), 0.05)) if fast else table.get("dt", 0.01)
    return dt, {k: v for k, v in table.items() if k not in ("dt", "fast_dt", "optimize_times", "min_duration")}


@pytest.mark.parametrize("fast", [False, True])
@pytest.mark.parametrize("name", ALL)
def test_demo_solves_with_its_scenario_settings(name, fast, monkeypatch, tmp_path):
    """Each demo's first solve of its scenario's problem gets the file's [solver] dt (with
    --fast its fast_dt), method and tol; its other solves (seeds, variants) a dt of the
    same file."""
    loaded, calls = _record_solves(monkeypatch)
    with pytest.raises(_Stop):
        load(name).main((["--fast"] if fast else []) + ["--out", str(tmp_path)])
    sc, _, kw = calls[-1]
    dt, table = _expected(sc, fast)
    assert kw.get("dt") == dt, (name, kw)
    for k, v in table.items():
        assert kw.get(k, "direct" if k == "method" else None) == v, (name, k, kw)
    files = {s.path for s in loaded}
    for _, _, kw in calls[:-1]:  # e.g. the UR5's via-point seed: the file's fast_dt
        assert any(kw.get("dt") in {_expected(s, f)[0] for f in (False, True)} for s in loaded), (name, kw)
    assert files
