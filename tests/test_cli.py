"""The command line end to end: help, list, solve a scenario file, broken files."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planner.cli import main

ROOT = Path(__file__).resolve().parents[1]


def run(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "planner", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=120, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})


@pytest.mark.parametrize("argv", [["--help"], ["demo", "--help"], ["solve", "--help"], ["list", "--help"]])
def test_help(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "usage: planner" in out
    if argv[0] != "list":
        assert "examples:" in out and "--out" in out


def test_list(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("se3_two_spheres", "se3_hector", "so3_forbidden_orientation", "unicycle", "planar_body",
                 "so3_forbidden.toml"):
        assert name in out


def test_solve_scenario_end_to_end(tmp_path):
    out = tmp_path / "out"
    r = run("solve", "models/se3_two_spheres.toml", "--out", str(out), "--fast")
    assert r.returncode == 0, r.stderr
    assert "[direct] it" in r.stdout  # progress on the terminal
    assert "clearance to obstacle 1" in r.stdout and "certificate" in r.stdout
    for f in ("trajectory.npz", "trajectory.csv", "animation.html", "plot_path.png", "plot_clearance.png",
              "plot_profiles.png", "plot_convergence.png", "report.txt"):
        assert (out / f).stat().st_size > 0, f
    data = np.load(out / "trajectory.npz")
    assert data["t"][-1] == pytest.approx(1.87) and data["q"].shape[1] == 7
    assert float(data["cost"]) == pytest.approx(682.32, rel=1e-4)


def test_broken_scenario_exit_code_and_message(tmp_path):
    bad = tmp_path / "bad.toml"
    text = (ROOT / "models" / "se3_two_spheres.toml").read_text()
    bad.write_text(text.replace("radius = 1.4142135623730951", "radius = -1"))
    r = run("solve", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert f"{bad}: [[obstacles]][1].radius: expected a positive number, got -1" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "o").exists()


def test_problem_and_solver_errors_exit_nonzero(tmp_path, capsys):
    bad = tmp_path / "inside.toml"
    text = (ROOT / "models" / "se3_two_spheres.toml").read_text()
    bad.write_text(text.replace("position = [-1.0, 2.0, 1.0]", "position = [0.1, 0.0, 0.0]"))
    assert main(["solve", str(bad), "--out", str(tmp_path / "o"), "-q"]) == 2
    assert "waypoints[1]: inside obstacle 0" in capsys.readouterr().err
    assert main(["solve", "models/se3_two_spheres.toml", "--out", str(tmp_path / "o"), "--max-iter", "1",
                 "-q", "--no-html", "--no-plots"]) == 3
    assert "solver failed" in capsys.readouterr().err
    assert main(["demo", "nope"]) == 2
    assert main(["solve", "no_such_scenario"]) == 2


def test_demo_default_is_the_paper_se3(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--fast", "-q", "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "== se3_two_spheres ==" in out and (tmp_path / "animation.html").exists()


@pytest.mark.parametrize("fast", [False, True])
def test_demos_run_with_their_scenario_settings(fast, monkeypatch, tmp_path):
    """``planner demo NAME [--fast]`` passes the scenario file's [solver] dt (--fast: its
    fast_dt), method and tol to the solve (no demo entry sets its own); the UR5's via-point
    seed is solved on the file's fast_dt."""
    import tomllib

    import planner
    from planner import cli

    got, seeds = {}, []
    monkeypatch.setattr(cli, "run_case", lambda problem, out, name, **kw: got.__setitem__(name, kw))
    monkeypatch.setattr(planner, "solve", lambda problem, **kw: seeds.append(kw) or object())
    for name, demo in cli.DEMOS.items():
        assert main(["demo", name, "--out", str(tmp_path / name), "-q"] + (["--fast"] if fast else [])) == 0
        table = tomllib.loads((ROOT / "models" / f"{demo.scenario}.toml").read_text())["solver"]
        kw = got[name]
        assert kw["dt"] == (table["fast_dt"] if fast else table["dt"]), name
        assert kw["method"] == table.get("method", "direct"), name
        assert kw["options"].get("tol") == table.get("tol"), name
        assert kw["options"].get("optimize_times", False) == table.get("optimize_times", False), name
    ur5 = tomllib.loads((ROOT / "models" / "ur5_table.toml").read_text())["solver"]
    assert [s["dt"] for s in seeds] == [ur5["fast_dt"]]
    assert main(["demo", "unicycle", "--dt", "0.07", "--out", str(tmp_path / "u"), "-q"]) == 0
    assert got["unicycle"]["dt"] == 0.07  # --dt over the file's
