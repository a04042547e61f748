"""Which conditions a repeat sees: their names and the seed each is drawn from."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import textures
from ..condition_names import NAMES as NAMES


@dataclass(frozen=True)
class Conditions:
    """Which changes a repeat sees (any of :data:`NAMES`), and the seed they are drawn from."""

    names: tuple[str, ...] = ()
    seed: int = 0

    def __post_init__(self) -> None:
        names = (self.names,) if isinstance(self.names, str) else tuple(self.names)
        for n in names:
            if n not in NAMES:
                raise ValueError(f"unknown condition {n!r}; conditions are {', '.join(NAMES)}")
        if len(set(names)) != len(names):
            raise ValueError(f"condition named twice in {list(names)}")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool):
            raise ValueError(f"condition seed must be an integer, got {self.seed!r}")
        object.__setattr__(self, "names", names)

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def __bool__(self) -> bool:
        return bool(self.names)

    def rng(self, name: str) -> np.random.Generator:
        """The generator of condition ``name`` (independent of the others present)."""
        return np.random.default_rng(textures.stable_seed(self.seed, "condition", name))
