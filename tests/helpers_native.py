"""Where the optional C++ extension decides what a test can run."""
from __future__ import annotations

import pytest

from zmp_pathfollow import native

#: Tests of the native route run where the C++ extension is built and are skipped where it is not.
needs_native = pytest.mark.skipif(not native.AVAILABLE, reason="the C++ extension zmp_pathfollow._stepper is not built")
#: The routes a test can take on this installation.
ROUTES = [pytest.param("native", marks=needs_native), "reference"]
