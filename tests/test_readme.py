"""The README's Python example runs as written and walks: the documentation cannot drift from the API."""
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
    # the last line prints the ZMP of a q̈ on the path: inside the sole
    zmp = float(capsys.readouterr().out.strip().splitlines()[-1])
    assert -0.06 <= zmp <= 0.20
