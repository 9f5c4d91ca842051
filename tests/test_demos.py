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
