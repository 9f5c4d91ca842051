"""The user-facing parts of moving spheres and optimal waypoint times: scenario files
(``velocity``, ``[solver] optimize_times`` / ``min_duration``), the CLI on the two bundled
scenarios, the meshcat page (the moving sphere keyframed on the body's timeline, rendered
in headless Chromium), the plots and the two demos."""

from __future__ import annotations

import importlib.util
import tomllib
from pathlib import Path

import numpy as np
import pytest

import planner
from planner.cli import main
from planner.scenario import ScenarioError, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]
MOVING, TIMING = ROOT / "models" / "se3_moving_sphere.toml", ROOT / "models" / "timing.toml"


def _data(path: Path) -> dict:
    with path.open("rb") as fh:
        return tomllib.load(fh)


@pytest.fixture(scope="module")
def moving_traj():
    return load_scenario(MOVING).solve(dt=0.05)


@pytest.fixture(scope="module")
def timing_traj():
    return load_scenario(TIMING).solve(dt=0.05)


# ---------------------------------------------------------------- scenario files
def test_scenarios_read_velocity_and_optimize_times():
    sc = load_scenario(MOVING)
    (sph,) = sc.problem.obstacles
    assert sph.moving and np.allclose(sph.velocity, [0.0, 2.5, 0.0])
    np.testing.assert_allclose(sph.center_at(0.8), [2.0, 0.0, 0.0])  # on the straight path
    assert "optimize_times" not in sc.solver
    tm = load_scenario(TIMING)
    assert tm.solver["optimize_times"] is True and tm.solver["min_duration"] == 0.2
    assert not tm.problem.obstacles[0].moving and len(tm.problem.times) == 4
    # a static sphere may say velocity = [0, 0, 0]
    d = _data(MOVING)
    d["obstacles"][0]["velocity"] = [0.0, 0.0, 0.0]
    assert not parse_scenario(d, "still.toml").problem.obstacles[0].moving


def _set(d, where, key, value):
    (d[where][0] if isinstance(d[where], list) else d[where])[key] = value


@pytest.mark.parametrize("src, where, key, value, match", [
    (MOVING, "obstacles", "velocity", [0.0, 2.5], r"\[\[obstacles\]\]\[0\]\.velocity: expected a list of 3"),
    (MOVING, "obstacles", "velocity", "fast", r"\[\[obstacles\]\]\[0\]\.velocity: expected a list"),
    (MOVING, "obstacles", "velocity", [0.0, float("nan"), 0.0], r"\[\[obstacles\]\]\[0\]\.velocity"),
    (MOVING, "solver", "optimize_times", "yes", r"\[solver\]\.optimize_times: expected true or false"),
    (MOVING, "solver", "optimize_times", True, r"\[solver\]\.optimize_times: needs an interior waypoint"),
    (MOVING, "solver", "min_duration", 0.1, r"\[solver\]\.min_duration: only with optimize_times = true"),
    (TIMING, "solver", "min_duration", -1, r"\[solver\]\.min_duration: expected a positive number"),
    (TIMING, "solver", "min_duration", 1.0, r"\[solver\]\.min_duration: expected less than 3 s / 3"),
    (TIMING, "solver", "min_duration", "short", r"\[solver\]\.min_duration: expected a finite number"),
])
def test_bad_values_name_the_file_and_the_key(src, where, key, value, match):
    d = _data(src)
    _set(d, where, key, value)
    with pytest.raises(ScenarioError, match=r"^bad\.toml: " + match):
        parse_scenario(d, "bad.toml")


def test_waypoint_inside_the_moving_sphere_is_named(tmp_path):
    """The sphere reaches (2, 0, 0) at t = 0.8 s: a waypoint there then is refused with the
    file's name (the core's message names the waypoint and the obstacle)."""
    text = MOVING.read_text().replace(
        "[[waypoints]]\nt = 2.0", "[[waypoints]]\nt = 0.8\nposition = [2.0, 0.1, 0.0]\n\n[[waypoints]]\nt = 2.0")
    bad = tmp_path / "inside.toml"
    bad.write_text(text)
    with pytest.raises(ScenarioError, match=r"inside\.toml: .*waypoint.*obstacle") as exc:
        load_scenario(bad)
    assert str(bad) in str(exc.value)
    assert main(["solve", str(bad), "--out", str(tmp_path / "o")]) == 2


# --------------------------------------------------------------------------- CLI
def test_cli_solves_the_moving_sphere(tmp_path, capsys):
    out = tmp_path / "moving"
    assert main(["solve", "se3_moving_sphere", "--fast", "-q", "--no-html", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "obstacle 0 moves at (0, 2.5, 0) m/s: closest approach" in text
    clearance = float(text.split("closest approach ")[1].split()[0])
    assert clearance > 0
    for f in ("plot_path.png", "plot_clearance.png", "trajectory.npz", "report.txt"):
        assert (out / f).stat().st_size > 0, f
    assert "closest approach" in (out / "report.txt").read_text()


def test_cli_optimizes_the_times(tmp_path, capsys):
    out = tmp_path / "timing"
    assert main(["solve", "timing", "--fast", "-q", "--no-html", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    line = next(ln for ln in text.splitlines() if "J at the given times" in ln)
    before, after = (float(line.split(w)[1].split()[0]) for w in ("given times ", "optimised times "))
    assert after < 0.8 * before
    assert "waypoint times optimised: [0, " in text and "(given: [0, 1, 2, 3] s)" in text
    assert float(np.load(out / "trajectory.npz")["cost"]) == pytest.approx(after, rel=1e-5)
    assert (out / "plot_timing.png").stat().st_size > 0
    # --no-optimize-times overrides the file (and drops its min_duration)
    assert main(["solve", "timing", "--fast", "-q", "--no-html", "--no-plots", "--no-optimize-times",
                 "--out", str(tmp_path / "given")]) == 0
    text = capsys.readouterr().out
    assert "waypoint times optimised" not in text and f"J = {before:.6g}" in text


def test_cli_demos_are_registered(capsys):
    from planner.cli import DEMOS

    assert {"se3_moving_sphere", "timing"} <= set(DEMOS)
    assert planner.bundled(DEMOS["timing"].scenario).solver["optimize_times"] is True
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    helptext = capsys.readouterr().out
    assert "se3_moving_sphere" in helptext and "timing" in helptext


# ----------------------------------------------------------------------- meshcat
def test_moving_sphere_keyframes(moving_traj):
    from planner.viz.animate import animate

    scene = animate(moving_traj, fps=30)
    tb, _, _ = scene._clips["/meshcat/body"]
    ts, Ts, _ = scene._clips["/meshcat/obstacles/0"]
    np.testing.assert_array_equal(ts, tb)  # one timeline
    sph = moving_traj.problem.obstacles[0]
    np.testing.assert_allclose(Ts[:, :3, 3], sph.center_at(ts), atol=1e-12)
    anim = next(c for c in scene.commands() if c["type"] == "set_animation")
    clip = next(a["clip"] for a in anim["animations"] if a["path"] == "/meshcat/obstacles/0")
    keys = clip["tracks"][0]["keys"]
    assert len(keys) == ts.size and keys[-1]["value"] == pytest.approx(list(sph.center_at(2.0)))
    assert any(c.get("path") == "/meshcat/obstacles/0_track" for c in scene.commands())
    # a static sphere is not animated
    static = planner.solve(planner.load_scenario(ROOT / "models" / "se3_two_spheres.toml").problem, dt=0.1)
    assert list(animate(static)._clips) == ["/meshcat/body"]


def test_moving_disk_on_se2_is_keyframed_and_plotted(tmp_path):
    from planner.viz.animate import DISK_HEIGHT, animate
    from planner.viz.plots import save_figures

    disk = planner.Sphere([2.0, -2.0], 0.5, tau=0.1, velocity=[0.0, 2.0])
    pb = planner.Problem(planner.SE2(1.0, 0.5), [0.0, 2.0], [np.zeros(3), np.array([4.0, 0.0, 0.0])],
                         np.zeros(3), np.zeros(3), obstacles=[disk])
    traj = planner.solve(pb, dt=0.05)
    ts, Ts, _ = animate(traj)._clips["/meshcat/obstacles/0"]
    np.testing.assert_allclose(Ts[:, :2, 3], disk.center_at(ts), atol=1e-12)
    np.testing.assert_allclose(Ts[:, 2, 3], DISK_HEIGHT / 2)
    files = save_figures(traj, tmp_path)
    assert {f.name for f in files} >= {"path.png", "clearance.png"}


needs_chromium = pytest.mark.skipif(
    importlib.util.find_spec("test_viz_html") is None, reason="tests/test_viz_html.py not importable")


@needs_chromium
def test_moving_sphere_page_renders(tmp_path, moving_traj):
    from test_viz_html import CHROMIUM, Chromium, colour_stats  # the DevTools client

    from planner.viz.animate import animate

    if CHROMIUM is None:
        pytest.skip("Chromium not installed (apt-get install -y chromium)")
    scene = animate(moving_traj)
    page = scene.write_html(tmp_path / "moving.html")
    sph = moving_traj.problem.obstacles[0]
    browser = Chromium()
    try:
        browser.open(page.as_uri())
        status = browser.wait_for("window.plannerViz && window.plannerViz.ready && window.plannerViz")
        assert status["errors"] == [] and status["applied"] == len(scene.commands())
        assert status["duration"] == pytest.approx(2.0, abs=1e-6)
        seek = """(() => {{ viewer.animator.pause(); viewer.animator.seek({t});
          const f = n => viewer.scene_tree.find(["meshcat", n]).object.position.toArray();
          return {{body: f("body"), sphere: viewer.scene_tree.find(["meshcat", "obstacles", "0"])
                   .object.position.toArray()}}; }})()"""
        for t in (0.2, 0.9):
            state = browser.evaluate(seek.format(t=t))
            np.testing.assert_allclose(state["sphere"], sph.center_at(t), atol=1e-5)
            np.testing.assert_allclose(state["body"], moving_traj(t).translation, atol=5e-3)
        shot = lambda: np.asarray(browser.screenshot(), dtype=int)
        changed = lambda a, b: np.count_nonzero(np.abs(a - b).sum(axis=2) > 30)
        with_sphere = shot()  # at t = 0.9
        assert colour_stats(with_sphere)[0] > 300, "image looks blank"
        browser.evaluate("viewer.set_property(['meshcat','obstacles','0'], 'visible', false)")
        assert changed(shot(), with_sphere) > 1000, "the sphere is not visible"
        browser.evaluate("viewer.set_property(['meshcat','obstacles','0'], 'visible', true)")
        browser.evaluate("viewer.set_property(['meshcat','body'], 'visible', false)")
        at_09 = shot()
        browser.evaluate(seek.format(t=0.2))
        assert changed(shot(), at_09) > 1000, "the sphere did not move on screen"
        assert browser.errors() == []
    finally:
        browser.close()


# ------------------------------------------------------------------------- plots
def test_plots_of_moving_clearance_and_timing(tmp_path, moving_traj, timing_traj):
    from planner.viz.plots import plot_clearance, plot_timing, save_figures, timing_sweep

    names = {p.name for p in save_figures(moving_traj, tmp_path / "m")}
    assert names == {"path.png", "clearance.png", "profiles.png", "convergence.png"}
    still = planner.solve(planner.Problem(moving_traj.space, moving_traj.problem.times,
                                          moving_traj.space.to_user_points(moving_traj.problem.waypoints),
                                          np.zeros(6), np.zeros(6), sigma=0.1), dt=0.05)
    fig = plot_clearance(moving_traj, compare={"obstacle-free plan": still})
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert any("moving sphere" in s for s in labels) and any("obstacle-free plan" in s for s in labels)
    dashed = next(ln for ln in fig.axes[0].get_lines() if ln.get_label().startswith("obstacle-free"))
    assert np.min(dashed.get_ydata()) < 0  # the plan that ignores the sphere hits it

    sw = timing_sweep(timing_traj, line=(0.0, 0.5, 1.0), points=3)
    s, J = sw["line"]
    assert J[0] == pytest.approx(sw["initial_cost"], rel=1e-6) and J[-1] == sw["cost"]
    for Ti, Ji in sw["per_time"]:  # the optimum is the lowest J on each sweep
        assert np.all(Ji[np.isfinite(Ji)] >= sw["cost"] * (1 - 1e-6)) and np.isfinite(Ji).sum() == 3
    assert 4 <= sw["solves"] <= 3 + 2 * 3  # at most len(line) + (N − 1)·points; cached ones free
    plot_timing(timing_traj, sweep=sw).savefig(tmp_path / "timing.png")
    assert (tmp_path / "timing.png").stat().st_size > 0
    with pytest.raises(ValueError, match="optimize_times"):
        timing_sweep(moving_traj)


# ------------------------------------------------------------------------- demos
def _demo(name):
    spec = importlib.util.spec_from_file_location(f"demo_{name}", ROOT / "demos" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_demo_moving_sphere(tmp_path, capsys):
    assert _demo("se3_moving_sphere").main(["--fast", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("moving sphere: closest approach"))
    assert float(line.split("approach ")[1].split()[0]) > 0 and "behind it" in line
    naive = next(ln for ln in out.splitlines() if ln.startswith("planned as if the sphere stood still"))
    assert float(naive.split("moving sphere ")[1].split()[0]) < 0 and "collides" in naive
    for f in ("animation.html", "plot_path.png", "plot_clearance.png", "trajectory.npz"):
        assert (tmp_path / f).stat().st_size > 0, f


def test_demo_timing(tmp_path, capsys):
    assert _demo("timing").main(["--fast", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    given = next(ln for ln in out.splitlines() if "given times" in ln)
    best = next(ln for ln in out.splitlines() if "optimised times" in ln)
    assert "[0.0000, 1.0000, 2.0000, 3.0000] s" in given
    j0, j1 = (float(ln.split("J = ")[1].split()[0]) for ln in (given, best))
    assert j1 < 0.8 * j0
    for f in ("animation.html", "plot_timing.png", "plot_path.png", "trajectory.npz"):
        assert (tmp_path / f).stat().st_size > 0, f
