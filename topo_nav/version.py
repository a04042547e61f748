"""The installed package's version, looked up on first use.

``importlib.metadata`` takes about 50 ms to import (it brings ``email``, ``zipfile`` and
``csv``), most of ``import topo_nav``'s time, and only ``topo_nav.__version__``,
``--version`` and a run log's header need it.
"""

from __future__ import annotations

import functools


@functools.cache
def package_version() -> str:
    """The version of the installed ``topo-nav``; ``0.0.0+unknown`` from a source tree
    that is not installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("topo-nav")
    except PackageNotFoundError:
        return "0.0.0+unknown"
