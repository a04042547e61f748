"""Seeded randomness: every random draw of the package takes a ``numpy.random.Generator``
passed in by its caller, so that a run is reproducible from its seed."""

from __future__ import annotations

import numpy as np


def check_generator(rng: object, name: str = "rng") -> None:
    """``TypeError`` unless ``rng`` is a ``numpy.random.Generator``, named at the entry
    (a seed or None would fail deep inside, at the first draw)."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"{name} must be a numpy.random.Generator (numpy.random.default_rng(seed)), "
            f"got {type(rng).__name__}"
        )
