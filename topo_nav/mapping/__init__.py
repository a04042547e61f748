"""Mapping: the topological map and its file format, the map builder, place recognition."""

from .._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        ".topomap": ("TopoMap", "map_record"),
        ".store": ("FORMAT_VERSION", "load_map", "save_map"),
        ".builder": ("MapBuilder", "MapBuilderConfig", "build_map"),
        ".merge": ("MergeConfig", "MergeResult", "merge_maps"),
        ".appearance": ("build_appearance_map",),
        ".localise": ("Localisation", "Localiser", "LocaliserConfig", "PlaceIndex", "RoutePlace"),
        ".holistic": ("HolisticConfig", "holistic_descriptors"),
        ".sequence": ("SequenceConfig", "localise_sequence"),
    },
)
