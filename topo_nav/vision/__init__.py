"""Vision: camera models, features, view matching, home-direction estimators (OpenCV)."""

from .._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        ".camera": ("BODY_FROM_OPTICAL", "Equirectangular", "Fisheye", "Pinhole", "fisheye150"),
        ".features": (
            "FeatureConfig",
            "Features",
            "extract_features",
            "match_features",
            "root_sift",
        ),
        ".matching": (
            "VerifyConfig",
            "ViewMatch",
            "VisionConfig",
            "match_snapshots",
            "snapshot_from_image",
            "thumbnail",
            "vision_config_for",
        ),
        ".camera_direction": ("CameraDirection",),
        ".direction": (
            "METHODS",
            "Confidence",
            "ConfidenceGate",
            "DirectionConfig",
            "FlagChecks",
            "HomeDirection",
            "NoDirection",
            "best_method_for",
            "estimate_home_direction",
            "flags_for",
            "gate_for",
        ),
        ".tiles": ("TileConfig", "tiled_features"),
    },
)
