"""Scenario files: the bundled ones are the paper's examples; malformed ones name the key."""

from __future__ import annotations

import numpy as np
import pytest

import planner
from planner.scenario import ScenarioError, bundled_scenarios, load_scenario, parse_scenario

MINIMAL = """
[space]
type = "SE3"
[problem]
sigma = 0.5
[[waypoints]]
t = 0.0
position = [0, 0, 0]
[[waypoints]]
t = 1.0
position = [3, 0, 0]
[[obstacles]]
center = [1.5, 1.0, 0]
radius = 0.5
tau = 1.0
[[obstacles]]
center = [1.5, -1.0, 0]
radius = {radius}
tau = 1.0
"""


def _same_problem(a, b):
    assert type(a.space) is type(b.space)
    np.testing.assert_allclose(a.space.metric.inertia, b.space.metric.inertia, atol=1e-12)
    np.testing.assert_allclose(a.times, b.times)
    np.testing.assert_allclose(a.waypoints, b.waypoints, atol=1e-12)
    np.testing.assert_allclose(a.v0, b.v0)
    np.testing.assert_allclose(a.vT, b.vT)
    assert a.sigma == b.sigma
    assert len(a.obstacles) == len(b.obstacles)
    for p, q in zip(a.obstacles, b.obstacles):
        assert type(p) is type(q) and p.tau == pytest.approx(q.tau)
        assert p.radius == pytest.approx(q.radius, abs=1e-12)
        if hasattr(p, "center"):
            np.testing.assert_allclose(p.center, q.center)
        else:
            np.testing.assert_allclose(p.Q, q.Q, atol=1e-12)


def test_bundled_scenarios_are_the_papers_examples():
    """The bundled files hold the paper's printed data (and the documented fixes)."""
    import paper_data as eu

    from planner.groups import so3_exp

    b = bundled_scenarios()
    assert {"se3_two_spheres", "se3_hector", "so3_forbidden", "unicycle", "planar_body"} <= set(b)
    se3 = load_scenario(b["se3_two_spheres"]).problem
    s3 = np.sqrt(3.0)
    R1 = np.array([[s3 / 2, 0, -0.5], [0, 1, 0], [0.5, 0, s3 / 2]])      # as printed
    R2 = np.array([[-0.5, 0, -s3 / 2], [0, 1, 0], [s3 / 2, 0, -0.5]])
    np.testing.assert_allclose(se3.waypoints[1][:3, :3], R1, atol=1e-15)
    np.testing.assert_allclose(se3.waypoints[2][:3, :3], R2, atol=1e-15)
    np.testing.assert_allclose(se3.waypoints[3][:3, 3], [-2.5, 4.75, 1.5])
    np.testing.assert_allclose(se3.vT, [5, -4, -2, -1, -1, 4])
    assert [(o.tau, o.radius) for o in se3.obstacles] == [(1.7, 1.0), (1.1, np.sqrt(2))]
    hector = load_scenario(b["se3_hector"]).problem
    _same_problem(hector, eu.paper_se3_problem(eu.hector_inertia()))
    so3 = load_scenario(b["so3_forbidden"]).problem
    Q = so3_exp(np.array([0.861831524355, 0.17216653149, 0.106936743419])) @ so3_exp(np.array([0, 0, 0.12]))
    np.testing.assert_allclose(so3.obstacles[0].Q, Q, atol=1e-12)
    d = eu.paper_unicycle_printed()
    for name in ("unicycle", "planar_body"):
        pr = load_scenario(b[name]).problem
        np.testing.assert_allclose(pr.times, d["times"])
        wps = np.array(d["waypoints"])
        wps[1, :2] = (0.9, 0.9)                       # moved out of disk 2
        np.testing.assert_allclose(pr.space.to_user_points(pr.waypoints), wps, atol=1e-15)
        np.testing.assert_allclose(pr.v0, [1, 0, 1])  # vy of the printed velocities set to 0
        np.testing.assert_allclose(pr.vT, [1, 0, -1])
        assert [(tuple(o.center), o.radius, o.tau) for o in pr.obstacles] == d["obstacles"]
    assert type(load_scenario(b["unicycle"]).problem.space) is planner.Unicycle
    for path in b.values():  # every bundled file loads, with a description
        assert load_scenario(path).description


def test_bundled_by_name():
    sc = planner.bundled("se3_two_spheres")
    assert isinstance(sc, planner.Scenario) and sc.name == "se3_two_spheres"
    assert len(sc.problem.times) == 4
    with pytest.raises(ScenarioError, match="bundled scenarios: .*se3_two_spheres"):
        planner.bundled("nope")


def test_solver_and_view_options():
    sc = load_scenario(bundled_scenarios()["se3_hector"])
    assert sc.solver == {"method": "direct", "dt": 0.01, "tol": 1e-8}  # fast_dt is not a solve keyword
    assert sc.fast_dt == 0.05
    assert sc.settings() == {"method": "direct", "dt": 0.01, "tol": 1e-8}
    assert sc.settings(fast=True) == {"method": "direct", "dt": 0.05, "tol": 1e-8}
    assert sc.settings(fast=True, dt=0.02, tol=None, max_iter=3) == {"method": "direct", "dt": 0.02,
                                                                       "tol": 1e-8, "max_iter": 3}
    assert sc.view["body"] == "hector"
    rb = load_scenario(bundled_scenarios()["se3_rigid_body"])
    assert rb.problem.space.metric.inertia[0, 0] == pytest.approx(2.0)  # the URDF's mass


def test_rotation_forms_agree():
    base = {"space": {"type": "SO3"}, "waypoints": [{"t": 0.0, "rotation_vector": [0, 0, 0]}]}
    forms = [{"rpy": [0.0, 0.0, 0.7]}, {"axis_angle": {"axis": [0, 0, 2.0], "angle": 0.7}},
             {"rotation_vector": [0, 0, 0.7]},
             {"rotation": np.array([[np.cos(.7), -np.sin(.7), 0], [np.sin(.7), np.cos(.7), 0], [0, 0, 1]]).tolist()}]
    Rs = []
    for f in forms:
        data = {**base, "waypoints": base["waypoints"] + [{"t": 1.0, **f}]}
        Rs.append(parse_scenario(data, "x.toml").problem.waypoints[1])
    for R in Rs[1:]:
        np.testing.assert_allclose(R, Rs[0], atol=1e-12)
    # rpy = R_z(yaw) R_y(pitch) R_x(roll)
    data = {**base, "waypoints": base["waypoints"] + [{"t": 1.0, "rpy": [0.3, 0.2, 0.1]}]}
    import pinocchio as pin

    np.testing.assert_allclose(parse_scenario(data, "x.toml").problem.waypoints[1], pin.rpy.rpyToMatrix(0.3, 0.2, 0.1), atol=1e-12)


@pytest.mark.parametrize("text, key", [
    (MINIMAL.format(radius=-1), "[[obstacles]][1].radius: expected a positive number, got -1"),
    (MINIMAL.format(radius='"big"'), "[[obstacles]][1].radius: expected a finite number, got 'big'"),
    (MINIMAL.format(radius=0.5).replace('type = "SE3"', 'type = "SE4"'), "[space].type: expected one of"),
    (MINIMAL.format(radius=0.5).replace("t = 1.0", "t = -1.0"), "[[waypoints]][1].t: expected times in increasing order"),
    (MINIMAL.format(radius=0.5).replace("position = [3, 0, 0]", "position = [3, 0]"), "[[waypoints]][1].position: expected a list of 3 numbers"),
    (MINIMAL.format(radius=0.5).replace("sigma = 0.5", "sigma = 0.5\nsigmaa = 1"), "[problem].sigmaa: unknown key"),
    (MINIMAL.format(radius=0.5).replace("position = [3, 0, 0]", "position = [3, 0, 0]\nrotation = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]"),
     "[[waypoints]][1].rotation: rotation has determinant"),
    (MINIMAL.format(radius=0.5).replace("center = [1.5, 1.0, 0]", "center = [0.0, 0.0, 0]"), "waypoints[0]: inside obstacle 0"),
    (MINIMAL.format(radius=0.5) + "\n[solver]\nmethod = \"magic\"\n", "[solver].method: expected one of"),
    (MINIMAL.format(radius=0.5) + "\n[solver]\nfast_dt = 0\n", "[solver].fast_dt: expected a positive number"),
    ("[space\ntype = 1", "TOML syntax error"),
    ("[problem]\nsigma = 1\n", "[space]: missing"),
])
def test_malformed_files_name_file_and_key(tmp_path, text, key):
    path = tmp_path / "x.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: "), msg
    assert key in msg, msg
    assert isinstance(exc.value, planner.ProblemError)


def test_missing_file():
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario("/nonexistent/planner/x.toml")


def test_settings_defaults_and_timing_options():
    """Without [solver]: direct, dt 0.01, --fast max(dt, 0.05); min_duration only with
    optimize_times; every bundled file gives its fast_dt."""
    sc = parse_scenario(__import__("tomllib").loads(MINIMAL.format(radius=0.5)), "x.toml")
    assert sc.solver == {} and sc.fast_dt is None
    assert sc.settings() == {"method": "direct", "dt": 0.01}
    assert sc.settings(fast=True) == {"method": "direct", "dt": 0.05}
    tm = planner.bundled("timing")
    assert tm.settings(fast=True) == {"method": "direct", "dt": tm.fast_dt, "optimize_times": True,
                                      "min_duration": 0.2}
    assert tm.settings(optimize_times=False) == {"method": "direct", "dt": 0.01, "optimize_times": False}
    for path in bundled_scenarios().values():
        s = load_scenario(path)
        assert s.fast_dt is not None and s.fast_dt >= s.settings()["dt"], path
