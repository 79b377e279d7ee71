"""The command lines' contract for bad input, checked one way for every command and every test."""
from __future__ import annotations


def assert_refused(status: int, err: str, *words: str) -> str:
    """A refused command: exit status 2 and, on stderr, one line `error: ...` (no traceback) holding
    every one of `words`. Returns that line."""
    lines = err.strip().splitlines()
    assert status == 2, err
    assert "Traceback" not in err, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for word in words:
        assert word in lines[0], f"{word!r} not in {lines[0]!r}"
    return lines[0]
