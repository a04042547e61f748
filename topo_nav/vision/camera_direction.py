"""The direction home a camera's two views give, as the project's commands ask for it.

:func:`camera_answer` is ``topo-nav homing-vector``'s answer: the camera's estimator
(:func:`~topo_nav.vision.direction.best_method_for`), its "at home" test
(:func:`~topo_nav.vision.direction.direction_config_for`), gate and flags
(:func:`~topo_nav.vision.confidence.gate_for`, :func:`~topo_nav.vision.confidence.flags_for`);
a flagged answer is given with its reasons. :func:`home_along` is the direction a robot
would home on, which no flag doubts, and :func:`homes` whether there is one.
"""

from __future__ import annotations

import numpy as np

from .camera import Camera
from .confidence import NoDirection, flags_for, gate_for
from .direction import HomeDirection, best_method_for, direction_config_for, estimate_home_direction
from .matching import ViewMatch, VisionConfig


def camera_answer(
    match: ViewMatch,
    camera: Camera,
    vision: VisionConfig,
    rng: np.random.Generator,
    method: str | None = None,
) -> HomeDirection:
    """``homing-vector``'s direction of ``match`` between two views ``vision`` described on
    ``camera``: ``method`` (None: the camera's default for a level camera,
    :func:`~topo_nav.vision.direction.best_method_for`), gated and flagged as the camera's
    are. Raises :class:`~topo_nav.vision.confidence.NoDirection` where there is
    none or the gate refuses it."""
    method = best_method_for(camera) if method is None else method
    direction = direction_config_for(camera, vision)
    return estimate_home_direction(
        match, method, rng, direction, gate=gate_for(camera), flag=flags_for(camera)
    )


def home_along(
    match: ViewMatch, camera: Camera, seed: int = 0, flagged: bool = True
) -> HomeDirection | None:
    """The direction a robot would home on from ``match``: the camera's estimator gated by
    its gate and, with ``flagged``, checked by its flags (the way home may be reversed,
    the pose may be wrong). None where the gate refuses it or a flag doubts it. Two
    views of one place give an ``at_home`` answer."""
    method, rng = best_method_for(camera, match.planar), np.random.default_rng(seed)
    flag = flags_for(camera) if flagged else None
    try:
        home = estimate_home_direction(match, method, rng, gate=gate_for(camera), flag=flag)
    except NoDirection:
        return None
    return None if home.confidence.flags else home


def homes(match: ViewMatch, camera: Camera, seed: int = 0) -> bool:
    """Whether a robot could home on ``match``: :func:`home_along` gives a direction, its
    flags unasked, or the views were taken from one place
    (``LocaliserConfig.verify_direction``)."""
    return home_along(match, camera, seed, flagged=False) is not None
