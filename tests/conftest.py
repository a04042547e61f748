"""Fixtures the test files share: free loopback ports."""

from __future__ import annotations

import socket
from collections.abc import Callable

import pytest


def _free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (the kernel's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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
