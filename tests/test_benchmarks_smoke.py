"""Smoke test of the benchmark harness: a tiny case with planner's methods only (the
peers, Crocoddyl and CasADi + IPOPT, are optional: their availability check must answer
without raising, and a missing one is reported as a skip with its reason)."""

import json

import pytest

run = pytest.importorskip("benchmarks.run")


def test_harness_runs_tiny_case(tmp_path):
    assert run.main(["--smoke", "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "benchmark.json").read_text())
    methods = {r["method"] for r in res["rows"]}
    assert {"direct", "shooting", "paper"} <= methods
    for r in res["rows"]:
        assert r["solve_s"] > 0 and r["path_err"] >= 0
        if r["method"] == "direct":
            assert r["path_err"] < 1e-4 and r["waypoint_err"] < 1e-9
    assert (tmp_path / "benchmark.md").read_text().startswith("# planner benchmark")
    assert (tmp_path / "scaling.png").stat().st_size > 1000
    assert {q["peer"] for q in res["ratios"]} == {"paper"}


def test_peer_check_reports_reasons():
    peers = run.peers_available()
    assert set(peers) == {"crocoddyl", "ipopt"}
    for name, why in peers.items():
        if why:
            pytest.skip(f"{name}: {why}")


def test_stress_robot_checks_one_seeded_problem():
    """benchmarks/stress_robot.py on one UR5 problem whose straight joint path crosses a box
    (the OMPL seed is needed): solved, and valid on its own 1 kHz checks."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import stress_robot

    row = stress_robot.check("ur5", 9, 0.02)
    assert row["straight_clearance"] < 0
    assert row["outcome"] == "valid", row.get("error")
    assert row["min_clearance"] > 0 and row["waypoint_error"] < 1e-6
