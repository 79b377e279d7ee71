"""Shared fixtures: one Pinocchio model of the package's biped per test session, the shipped gait and
its analytic orbit."""
from __future__ import annotations

import numpy as np
import pytest

from zmp_pathfollow.analysis import OrbitAnalysis, analyse
from zmp_pathfollow.gait import DEFAULT_GAIT, Gait, load_gait
from zmp_pathfollow.model import Biped


@pytest.fixture(scope="session")
def biped() -> Biped:
    return Biped()


@pytest.fixture(scope="session")
def gait() -> Gait:
    """The shipped gait (a module may define its own `gait`)."""
    return load_gait(DEFAULT_GAIT)


@pytest.fixture(scope="session")
def orbit(gait) -> OrbitAnalysis:
    """The shipped gait's analytic periodic orbit."""
    return analyse(Biped(), gait)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
