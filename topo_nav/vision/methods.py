"""The home-direction estimators' names, apart from the estimators.

:mod:`topo_nav.vision.direction` runs them (``ESTIMATORS``, one a name); the names are
here, in a module that imports nothing, so that a command's ``--help`` lists them
without loading OpenCV (argparse reads an option's choices whenever it formats its help).
"""

from __future__ import annotations

#: Every estimator of :func:`topo_nav.vision.direction.estimate_home_direction`.
METHODS = (
    "bisector",
    "bisector-all",
    "epipolar",
    "epipolar-refined",
    "five-point",
    "planar-2pt",
    "planar-2pt-refined",
)
#: The methods whose answer is an upright pose (a flag may look for its reversed rival).
UPRIGHT_METHODS = ("planar-2pt", "planar-2pt-refined")
