"""The README's API examples run as written."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_api_examples_run():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) >= 2
    ns: dict = {}
    exec(compile(blocks[0], "README-api", "exec"), ns)
    traj = ns["traj"]
    assert traj.info.converged and min(traj.clearance()) > 0
    direct_cost = traj.cost
    # the second block reuses the first one's problem
    exec(compile(blocks[1], "README-methods", "exec"), ns)
    assert ns["best"].cost <= direct_cost * (1 + 1e-9)
    assert ns["traj"].info.method == "paper"


def test_readme_moving_timing_and_robot_examples_run():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) >= 4
    ns: dict = {}
    exec(compile(blocks[0], "README-api", "exec"), ns)
    exec(compile(blocks[2], "README-moving", "exec"), ns)
    timed = ns["timed"]
    assert timed.cost < timed.info.notes["timing"]["initial_cost"]
    import numpy as np

    t = np.linspace(timed.t0, timed.tf, 1001)
    assert np.min(timed.clearance_profile(t)) > 0
    exec(compile(blocks[3], "README-robots", "exec"), {})


def test_readme_bundled_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    (block,) = [b for b in blocks if "planner.bundled(" in b]
    ns: dict = {}
    exec(compile(block, "README-bundled", "exec"), ns)
    assert ns["scene"].name == "so3_forbidden" and min(ns["traj"].clearance()) > 0
