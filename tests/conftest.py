"""Shared fixtures: one Pinocchio model of the package's biped per test session."""
from __future__ import annotations

import numpy as np
import pytest

from zmp_pathfollow.model import Biped


@pytest.fixture(scope="session")
def biped() -> Biped:
    return Biped()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
