"""A camera's way from a match to the direction home, in one place.

:class:`CameraDirection` holds what a camera's two views need to give a direction: the
estimator (:func:`~topo_nav.vision.direction.best_method_for`), its settings (the "at
home" test, :func:`~topo_nav.vision.direction.direction_config_for`), the gate that
refuses an answer and the flags that doubt one
(:func:`~topo_nav.vision.confidence.gate_for`, :func:`~topo_nav.vision.confidence.flags_for`).
:meth:`CameraDirection.for_camera` makes a camera's; ``homing-vector`` (:func:`camera_answer`),
the route follower and the map's checks of a place or a loop closure (:func:`home_along`,
:func:`homes`) all ask one.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .camera import Camera
from .confidence import (
    DEFAULT_FLAGS,
    DEFAULT_GATE,
    ConfidenceGate,
    FlagChecks,
    NoDirection,
    flags_for,
    gate_for,
)
from .direction import (
    DirectionConfig,
    HomeDirection,
    best_method_for,
    direction_config_for,
    estimate_home_direction,
)
from .matching import ViewMatch, VisionConfig


@dataclass(frozen=True)
class CameraDirection:
    """How a camera's matches give a direction home.

    Attributes
    ----------
    method : str
        The estimator (:data:`~topo_nav.vision.methods.METHODS`).
    config : DirectionConfig
        Its settings, the "at home" test among them.
    gate : ConfidenceGate or None
        Refuses an answer below its thresholds; None accepts every answer.
    flags : FlagChecks or None
        The reasons to doubt an answer given; None checks none.
    """

    method: str
    config: DirectionConfig = field(default_factory=DirectionConfig)
    gate: ConfidenceGate | None = DEFAULT_GATE
    flags: FlagChecks | None = DEFAULT_FLAGS

    @classmethod
    def for_camera(
        cls,
        camera: Camera,
        vision: VisionConfig | None = None,
        planar: bool = True,
        method: str | None = None,
    ) -> CameraDirection:
        """``camera``'s: its measured gate and flags, and ``method`` (None: the estimator
        measured best for the camera and the motion, ``planar`` for a ground robot's,
        :func:`~topo_nav.vision.direction.best_method_for`).

        ``vision``: the settings the views were described with, whose features' pixel
        sets the "at home" test (:func:`~topo_nav.vision.direction.direction_config_for`),
        as ``homing-vector`` asks it. None keeps the default 0.1 deg, as the follower and
        the map's checks take it (the follower's arrival is the homing law's to call;
        ``tools/bench_camera_fixed.py`` measures both tests)."""
        return cls(
            best_method_for(camera, planar) if method is None else method,
            DirectionConfig() if vision is None else direction_config_for(camera, vision),
            gate_for(camera),
            flags_for(camera),
        )

    def estimate(self, match: ViewMatch, rng: np.random.Generator) -> HomeDirection:
        """The direction home from ``match``, gated and flagged
        (:func:`~topo_nav.vision.direction.estimate_home_direction`); raises
        :class:`~topo_nav.vision.confidence.NoDirection` where there is none or the
        gate refuses it."""
        return estimate_home_direction(match, self.method, rng, self.config, self.gate, self.flags)


def camera_answer(
    match: ViewMatch,
    camera: Camera,
    vision: VisionConfig,
    rng: np.random.Generator,
    method: str | None = None,
) -> HomeDirection:
    """``homing-vector``'s direction of ``match`` between two views ``vision`` described on
    ``camera``: ``method`` (None: the camera's default for a level camera), gated and
    flagged as the camera's are (:meth:`CameraDirection.for_camera`). Raises
    :class:`~topo_nav.vision.confidence.NoDirection` where there is none or the gate
    refuses it."""
    return CameraDirection.for_camera(camera, vision, method=method).estimate(match, rng)


def home_along(
    match: ViewMatch, camera: Camera, seed: int = 0, flagged: bool = True
) -> HomeDirection | None:
    """The direction a robot would home on from ``match``: the camera's estimator for the
    match's motion gated by its gate and, with ``flagged``, checked by its flags (the way
    home may be reversed, the pose may be wrong). None where the gate refuses it or a flag
    doubts it. Two views of one place give an ``at_home`` answer."""
    policy = CameraDirection.for_camera(camera, planar=match.planar)
    if not flagged:
        policy = replace(policy, flags=None)
    try:
        home = policy.estimate(match, np.random.default_rng(seed))
    except NoDirection:
        return None
    return None if home.confidence.flags else home


def homes(match: ViewMatch, camera: Camera, seed: int = 0) -> bool:
    """Whether a robot could home on ``match``: :func:`home_along` gives a direction, its
    flags unasked, or the views were taken from one place
    (``LocaliserConfig.verify_direction``)."""
    return home_along(match, camera, seed, flagged=False) is not None
