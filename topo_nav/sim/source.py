"""The simulator as a frame source: a teach run rendered along a path in a world.

:class:`SimSource` yields :class:`~topo_nav.records.Frame` values like the image-folder
and bag sources of :mod:`topo_nav.io.sources`, so the map builder cannot tell a
rendered teach run from a recorded one. :func:`render_view` is one such frame on its
own (a query view for the localiser).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..records import Frame, WorldRecord
from ..records import PoseXYZYaw as Pose
from ..vision.camera import Camera
from .floorplan import World, densify_route
from .render import render

#: Camera height above the floor of the simulated ground robot, metres.
CAMERA_HEIGHT_M = 1.0


class SimSource:
    """A teach run in a rendered world: the robot drives a path, the camera renders.

    By default the path is the world's teach route, a pose every ``step`` metres at
    camera height ``height``, heading along the direction of travel. ``poses``
    ``(M, 4)`` of ``(x, y, z, yaw)`` replace it with any path (a flight that changes
    height, say). Each frame is rendered with Gaussian pixel noise (``noise_std`` grey
    levels, drawn from a generator seeded with ``seed``), so no two frames are
    pixel-identical. Odometry is the driven pose (exact in simulation); the ground
    truth is the same pose.
    """

    def __init__(
        self,
        world: World,
        camera: Camera,
        step: float = 0.1,
        height: float = CAMERA_HEIGHT_M,
        noise_std: float = 2.0,
        seed: int = 0,
        route: Sequence[tuple[float, float, float]] | None = None,
        frame_rate: float = 10.0,
        poses: ArrayLike | None = None,
    ) -> None:
        if not step > 0:
            raise ValueError(f"step must be positive, got {step}")
        if not frame_rate > 0:
            raise ValueError(f"frame_rate must be positive, got {frame_rate}")
        self.world = world
        self.camera = camera
        self.noise_std = float(noise_std)
        self.seed = seed
        self.frame_rate = float(frame_rate)
        if poses is None:
            xy_yaw = densify_route(route if route is not None else world.teach_route, step)
            z = np.full((len(xy_yaw), 1), float(height))
            self.poses = np.column_stack([xy_yaw[:, :2], z, xy_yaw[:, 2:]])
        else:
            p = np.asarray(poses, dtype=np.float64)
            if p.ndim != 2 or p.shape[1] != 4 or len(p) < 1 or not np.isfinite(p).all():
                raise ValueError(f"poses must be finite with shape (M >= 1, 4), got {p.shape}")
            self.poses = p

    @property
    def planar(self) -> bool:
        """Whether the path keeps one camera height (a ground robot)."""
        return bool(np.ptp(self.poses[:, 2]) == 0.0)

    def __len__(self) -> int:
        return len(self.poses)

    def pose(self, i: int) -> Pose:
        """The ground-truth pose ``(x, y, z, yaw)`` of frame ``i``."""
        x, y, z, yaw = (float(v) for v in self.poses[i])
        return (x, y, z, yaw)

    def scene(self) -> WorldRecord:
        """The world's walls, for the run log."""
        w = self.world
        return WorldRecord(w.name, 2 if self.planar else 3, w.walls_xy, w.wall_height)

    def __iter__(self) -> Iterator[Frame]:
        rng = np.random.default_rng(self.seed)
        for i in range(len(self.poses)):
            pose = self.pose(i)
            bgr = render(self.world, pose, self.camera, noise_std=self.noise_std, rng=rng)
            yield Frame(i, i / self.frame_rate, bgr, pose, pose, f"{self.world.name}#{i}")


def render_view(
    world: World, camera: Camera, pose: Pose, noise_std: float = 2.0, seed: int = 0
) -> NDArray[np.uint8]:
    """One BGR view of ``world`` from ``pose`` ``(x, y, z, yaw)``, noisy as a frame is."""
    return render(world, pose, camera, noise_std=noise_std, rng=np.random.default_rng(seed))
