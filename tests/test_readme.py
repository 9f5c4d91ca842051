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
