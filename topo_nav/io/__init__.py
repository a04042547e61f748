"""I/O adapters: calibration files, frame sources (folders, ROS bags), TUM, Zenoh."""

from .._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        ".calibration": ("load_camera", "read_calibration", "write_calibration_json"),
        ".bags": ("BagSource", "bag_camera"),
        ".sources": ("ImageFolderSource", "read_poses_csv", "write_image_bag"),
        ".tum": ("load_tum", "true_direction"),
        ".zenoh_robot": ("ZenohRobot",),
        ".zenoh_messages": ("ZenohRobotConfig",),
    },
)
