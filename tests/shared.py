"""What the test files share: where the real data sets are (``../shared/data`` beside the
checkout), the committed map, and free loopback ports.

``TOPO_NAV_DATA`` points elsewhere. The project never copies these files in; a test that
needs one is skipped with :func:`needs` where the folder is absent.
"""

from __future__ import annotations

import os
import socket
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
DATA = Path(os.environ.get("TOPO_NAV_DATA", REPO.parent / "shared" / "data"))
TUM = DATA / "tum-fr3-long-office"
NORDLAND = DATA / "nordland-64x32"
APARTMENT_MAP = REPO / "maps" / "apartment"


def needs(path: Path) -> pytest.MarkDecorator:
    """Skip the test where ``path`` (one of the data sets above) is not present."""
    return pytest.mark.skipif(not path.exists(), reason=f"needs the shared data set {path}")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (the kernel's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def stop_server(server: subprocess.Popen, timeout: float = 30) -> tuple[str, str]:
    """Terminate ``server`` and return its output; killed if it does not end within
    ``timeout`` s (a test never leaves it behind)."""
    server.terminate()
    try:
        return server.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        server.kill()
        return server.communicate()
