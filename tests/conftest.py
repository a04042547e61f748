"""Fixtures the test files share; plain helpers (data paths, ports) are in ``shared``."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from shared import free_port as _free_port


@pytest.fixture
def free_port() -> Callable[[], int]:
    """Call it for each port a test needs; no two calls in one test return the same."""
    given: set[int] = set()

    def pick() -> int:
        while (port := _free_port()) in given:
            pass
        given.add(port)
        return port

    return pick
