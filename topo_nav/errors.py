"""The package's error root."""

from __future__ import annotations


class TopoNavError(Exception):
    """Root of every error topo_nav raises on purpose.

    The CLI turns these (and ``ValueError``) into one-line messages with exit code 2.
    """


class InputError(TopoNavError, ValueError):
    """Bad input from a user: a file, a flag or an array that is not what was expected."""
