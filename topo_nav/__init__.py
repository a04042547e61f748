"""topo_nav: vision-only topological navigation built on bearing-only visual homing.

The homing law is Liu, Pradalier, Chen and Siegwart, "A bearing-only 2D/3D-homing
method under a visual servoing framework" (the paper's equations are cited in the
docstrings as Eq. N).
"""

from __future__ import annotations

import logging
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("topo-nav")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

logging.getLogger(__name__).addHandler(logging.NullHandler())
