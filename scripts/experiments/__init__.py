"""Experiment scripts: thin drivers of the package that reproduce measured findings in docs/."""
from __future__ import annotations

import sys
from collections.abc import Callable

from zmp_pathfollow.errors import ZmpPathfollowError

#: Exit statuses [-]: done, bad input (as the package's commands).
EXIT_OK, EXIT_BAD_INPUT = 0, 2


def guarded(body: Callable[[], None]) -> int:
    """Run an experiment's `body`: a refusal of the package (an option it cannot take) is one line
    `error: ...` on stderr and exit status 2, as from the package's commands."""
    try:
        body()
    except ZmpPathfollowError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return EXIT_OK
