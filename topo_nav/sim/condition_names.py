"""The simulator's condition names, apart from the conditions.

:mod:`topo_nav.sim.conditions` draws and renders them (``Conditions`` accepts these
names and no others); the names are here, in a module that imports nothing, so that
``follow --help`` and ``localise --help`` list them without loading OpenCV (argparse
reads an option's choices whenever it formats its help).
"""

from __future__ import annotations

#: Every condition a repeat may see, in the order the conditions' docstring describes them.
NAMES = (
    "night",
    "dim",
    "warm-light",
    "moving-light",
    "moved-furniture",
    "people",
    "blur",
    "camera-height",
)
