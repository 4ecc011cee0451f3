"""Fixtures of the agent tests."""
from __future__ import annotations

import pytest


@pytest.fixture
def tiny_run(tiny_policy):
    return tiny_policy
