"""Lazy re-exports for the package and its wings (PEP 562).

A wing's ``__init__`` names its public API once, by module; the names resolve on first
use, so ``import topo_nav.core.bearings`` or ``topo-nav --help`` loads no OpenCV, rerun or
simulator, while ``dir(topo_nav)`` and ``from topo_nav import RouteFollower`` still work.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(
    package: str, table: Mapping[str, tuple[str, ...]]
) -> tuple[list[str], Callable[[str], Any], Callable[[], list[str]]]:
    """``(__all__, __getattr__, __dir__)`` for ``package``, from ``{module: names}``.

    ``module`` is relative to ``package`` (``".bearings"``) or absolute. A name listed
    twice is an error, so that one name has one home.
    """
    home: dict[str, str] = {}
    for module, names in table.items():
        for name in names:
            if name in home:
                raise ValueError(f"{package}: {name!r} is exported from {home[name]} and {module}")
            home[name] = module

    def __getattr__(name: str) -> Any:
        if name not in home:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(home[name], package), name)

    def __dir__() -> list[str]:
        return sorted(home)

    return sorted(home), __getattr__, __dir__
