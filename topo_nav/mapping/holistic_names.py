"""The holistic descriptor presets' names, apart from the presets.

:data:`topo_nav.mapping.holistic.PRESETS` holds a configuration for each name; the names
are here, in a module that imports nothing, so that ``map build --help`` lists them
without loading OpenCV (argparse reads an option's choices whenever it formats its help).
"""

from __future__ import annotations

#: Every preset of :data:`topo_nav.mapping.holistic.PRESETS`, in its order.
PRESET_NAMES = ("plain", "skyline", "nordland", "nordland-xfeat", "nordland-thumbnail")
