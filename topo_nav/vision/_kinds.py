"""Feature kinds: what a view's descriptors are, and which kinds compare with each other.

Re-exported by :mod:`topo_nav.vision.features`.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

DESCRIPTOR_SIZE = {"orb": 32, "sift": 128, "rootsift": 128, "xfeat": 64}
DESCRIPTOR_DTYPE = {
    "orb": np.uint8,
    "sift": np.float32,
    "rootsift": np.float32,
    "xfeat": np.float32,
}
DETECTORS = "'orb', 'sift', 'rootsift' or 'xfeat'"
# Descriptors of one family compare with each other (SIFT and RootSIFT share a space).
_FAMILY = {"orb": "orb", "sift": "sift", "rootsift": "sift", "xfeat": "xfeat"}


class Described(Protocol):
    """Anything holding descriptor rows: :class:`Features` or a
    :class:`~topo_nav.core.snapshot.Snapshot`."""

    @property
    def descriptors(self) -> NDArray[np.generic]: ...


def descriptor_kind(view: Described) -> str:
    """``"orb"``, ``"sift"``, ``"rootsift"`` or ``"xfeat"``: the view's detector, else told
    by the descriptors (``"orb"`` for uint8, ``"xfeat"`` for 64 floats a row, ``"sift"``
    for other floats)."""
    detector = getattr(view, "detector", None)
    if detector is not None:
        return str(detector)
    d = view.descriptors
    if d.dtype == np.uint8:
        return "orb"
    return "xfeat" if d.ndim == 2 and d.shape[1] == DESCRIPTOR_SIZE["xfeat"] else "sift"


def same_family(ka: str, kb: str) -> bool:
    """Whether descriptors of kinds ``ka`` and ``kb`` compare with each other (ORB,
    SIFT/RootSIFT and XFeat are three families)."""
    return _FAMILY.get(ka, ka) == _FAMILY.get(kb, kb)


def kind_of_descriptors(descriptors: NDArray[np.generic]) -> str | None:
    """The feature kind whose descriptor rows look like these (dtype and width), or
    None; SIFT stands for RootSIFT too."""
    d = np.asarray(descriptors)
    if d.ndim != 2:
        return None
    for kind in ("orb", "sift", "xfeat"):
        if d.shape[1] == DESCRIPTOR_SIZE[kind] and (d.dtype == np.uint8) == (kind == "orb"):
            return kind
    return None


def check_map_kind(built: str, used: str, doing: str) -> None:
    """``ValueError`` unless features of kind ``used`` can be ``doing`` (e.g.
    ``"followed"``) against a map built with ``built`` features."""
    if not same_family(built, used):
        raise ValueError(
            f"the map was built with {built} features and cannot be {doing} with {used} "
            f"features: build the map again with {used}, or use the map's own settings"
        )


def check_same_kind(a: Described, b: Described, what: str = "match") -> None:
    """``ValueError`` unless the two views' descriptors can be compared (one family:
    ORB, SIFT/RootSIFT or XFeat)."""
    ka, kb = descriptor_kind(a), descriptor_kind(b)
    if not same_family(ka, kb):
        raise ValueError(f"cannot {what} {ka} features against {kb} features")
