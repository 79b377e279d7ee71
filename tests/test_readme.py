"""The README's Python example runs as written and walks (plain, pushed, the baseline, regulated, the
batch, the rotation gait): the documentation cannot drift from the API."""
from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_readme_python_example_runs_and_both_of_its_walks_walk(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) == 1, "the README has one Python example"
    scope: dict = {}
    exec(compile(blocks[0], str(README), "exec"), scope)
    assert scope["run"].status == "walking" and len(scope["run"].steps) == 10
    assert scope["sampled"].status == "walking" and scope["sampled"].control_rate == 200.0
    # the ZMP of a q̈ on the path lies inside the sole (the one line that is a bare number)
    numbers = [line for line in capsys.readouterr().out.strip().splitlines() if re.fullmatch(r"-?[\d.e+-]+", line)]
    assert len(numbers) == 1 and -0.06 <= float(numbers[0]) <= 0.20
    # the disturbances, the baseline and the regulator's example walk too, the regulated one on target
    assert scope["pushed"].status == scope["baseline"].status == scope["regulated"].status == "walking"
    assert [r.kind for r in scope["pushed"].disturbances] == ["force", "push"]
    speeds = [st.length / st.duration for st in scope["regulated"].steps]
    assert abs(speeds[-1] - 0.6) < 1e-3 and abs(speeds[1] - 0.42) < 1e-3
    # the batch on threads, and the rotation gait with its heel rising to θ_d(1) = 0.1 rad at each landing
    assert [r.status for r in scope["batch"]] == ["walking"] * 3
    assert scope["turned"].status == "walking"
    assert all(abs(st.max_foot_rotation - 0.1) < 1e-3 for st in scope["turned"].steps)
