"""The pure core: bearings, the homing law, epipolar geometry, rotations, the snapshot.

numpy only, no I/O, no clock, no global random state (a test checks the imports).
"""

from .._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        ".bearings": (
            "MIN_LANDMARKS",
            "check_bearings",
            "check_pair_bearings",
            "pair_indices",
            "planar_pair",
            "separation_angles",
        ),
        ".homing": (
            "ALVController",
            "HomingConfig",
            "HomingController",
            "HomingStep",
            "alv_vector",
            "angle_errors",
            "homing_vector",
            "rms_angle_error",
        ),
        ".epipolar": ("reject_outliers", "relative_pose", "estimate_essential"),
        ".camera_fixed": ("fixed_to_camera", "still_matches"),
        ".planar": ("PlanarEstimate", "estimate_planar"),
        ".unlevel": ("unlevel_refinement",),
        ".refinement": ("refined_pose", "derotated_parallax_rad"),
        ".rotations": (
            "quaternion_xyzw_from_rpy",
            "rotation_2d",
            "rotation_from_quaternion_xyzw",
            "rotation_from_rpy",
            "yaw_from_quaternion_xyzw",
        ),
        ".snapshot": ("Snapshot",),
    },
)
