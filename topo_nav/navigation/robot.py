"""The ``Robot`` protocol: what route following needs from a robot, real or simulated.

A robot gives images (with a time stamp), takes a displacement command in its own
body frame, and reports its odometry. Ground truth is not part of the protocol: a
simulated robot keeps it on the side, for evaluation only, so the navigation code
cannot use it by mistake.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import TopoNavError
from ..records import PoseXYZYaw


class RobotSilent(TopoNavError):
    """The robot stopped sending images: :meth:`Robot.observe` gave up waiting.

    Raised by a robot's ``observe`` (a real one's link, e.g.
    :class:`~topo_nav.io.zenoh_messages.RobotTimeout`). Mid-route the follower ends the
    run there as one that did not arrive, with the legs it drove; before the run's
    first frame it is a setting to fix (which robot, which topic) and propagates.
    """


@dataclass(frozen=True, eq=False)
class Observation:
    """One camera frame.

    Attributes
    ----------
    image : ndarray (H, W, 3) or (H, W), uint8
        The frame as the camera gives it.
    stamp : float
        Seconds on the robot's clock (simulated time in simulation).
    """

    image: NDArray[np.uint8]
    stamp: float

    def __post_init__(self) -> None:
        if self.image.ndim not in (2, 3) or self.image.dtype != np.uint8:
            raise ValueError(
                f"image must be a uint8 array (H, W[, C]), got {self.image.dtype} "
                f"{self.image.shape}"
            )


@runtime_checkable
class Robot(Protocol):
    """A robot that route following can drive.

    ``dim`` is 2 for a ground robot (commands in the plane) and 3 for a flying one.
    """

    @property
    def dim(self) -> int:
        """2 (ground robot, commands ``(dx, dy)``) or 3 (flying, ``(dx, dy, dz)``)."""
        ...

    def observe(self) -> Observation:
        """Grab the current camera frame; :class:`RobotSilent` if none comes."""
        ...

    def command(self, step_body: NDArray[np.float64]) -> None:
        """Move by ``step_body`` (shape ``(dim,)``, world units) in the body frame.

        The robot does what it can: a differential drive turns toward the step and
        drives, a wall stops it. A zero step holds still.
        """
        ...

    def odometry(self) -> PoseXYZYaw:
        """The robot's own (drifting) estimate of its pose."""
        ...

    def stop(self) -> None:
        """Halt any motion now."""
        ...


def check_step(step_body: ArrayLike, dim: int) -> NDArray[np.float64]:
    """Validate a body-frame step command of shape ``(dim,)`` and return it as floats."""
    s = np.asarray(step_body, dtype=np.float64)
    if s.shape != (dim,):
        raise ValueError(f"step must have shape ({dim},), got {s.shape}")
    if not np.all(np.isfinite(s)):
        raise ValueError(f"step holds non-finite values: {s.tolist()}")
    return s


def drive_heading(dx: float, dy: float, reverse_within_m: float = 0.0) -> tuple[float, float]:
    """How a differential drive takes the planar body-frame step ``(dx, dy)``:
    ``(sign, error)``, +1 to drive forward once its nose has turned by ``error`` (rad),
    or -1 to back up once its back has, for a step behind it (``dx < 0``) no longer
    than ``reverse_within_m``."""
    if dx < 0.0 and dx * dx + dy * dy <= reverse_within_m * reverse_within_m:
        return -1.0, math.atan2(-dy, -dx)
    return 1.0, math.atan2(dy, dx)
