"""Shared fixtures: the shipped hands, built once per session (URDF parsing is the slow part)."""

from __future__ import annotations

import numpy as np
import pytest

from handctl.model.hand import allegro_hand, shadow_hand


@pytest.fixture(scope="session")
def shadow():
    return shadow_hand()


@pytest.fixture(scope="session")
def allegro():
    return allegro_hand()


@pytest.fixture(scope="session", params=["shadow", "allegro"])
def hand(request):
    return request.getfixturevalue(request.param)


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
