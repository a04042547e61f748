"""Files: the one write policy (:mod:`.atomic`), the checks every input file passes
before it is read (:mod:`.inputs`), and the one image decoder (:mod:`.images`), which
checks ``TOPO_NAV_MAX_PIXELS`` before a pixel is decoded. A leaf wing: every other part
that writes or reads a file uses it, and it imports none of them."""

from .._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        ".atomic": ("OutputKind", "atomic_file", "check_output", "place"),
        ".inputs": ("check_input", "read_input"),
        ".images": ("decode_image", "read_image"),
    },
)
