"""The package's error root."""

from __future__ import annotations

import signal

#: Exit code of a command that ran and found no answer: ``homing-vector`` finds no home
#: direction, ``localise`` places no image in the map, ``follow`` or ``demo`` does not
#: arrive. Told apart from 1 (an internal error, a bug) and 2 (bad input).
EXIT_NO_ANSWER = 3


class TopoNavError(Exception):
    """Root of every error topo_nav raises on purpose.

    The CLI turns these (and ``ValueError``) into one-line messages with exit code 2.
    """


class InputError(TopoNavError, ValueError):
    """Bad input from a user: a file, a flag or an array that is not what was expected."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so ``with`` blocks (run logs, a robot's stop)
    close first; the CLI exits 143 on it, and 130 on a plain ``KeyboardInterrupt``."""

    def __init__(self, signum: int = signal.SIGTERM) -> None:
        super().__init__(f"terminated by signal {signum}")
        self.signum = signum
