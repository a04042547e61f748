"""``topo-nav``: parse the command line, run one command, turn errors into one line.

Each subcommand lives in a module ``topo_nav.commands.<name>`` that exposes
``register(subparsers)``: it adds its parser and sets ``func`` to a
``run(args) -> int`` function. Modules are found by name, so adding a command
touches no file but its own.

The error contract (exit codes):

- 0 success; 1 an internal error (a bug: one line asking for a report);
- 2 bad input: a flag, a file or its content (one line ``topo-nav: error: ...``),
  including input too large for memory;
- 3 no answer: the command ran and found none (``homing-vector`` no home direction,
  ``localise`` no node for any image, ``follow`` and ``demo`` did not arrive);
- 130 interrupted (SIGINT, Ctrl-C), 143 terminated (SIGTERM): run logs are closed
  (complete and renamed into place) before the process exits.

``-v/--verbose`` (before or after the subcommand) logs debug messages and prints the
traceback of any error.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
import traceback
import warnings
from collections.abc import Iterator, Sequence

from .errors import EXIT_NO_ANSWER, Terminated, TopoNavError
from .signals import (
    command_done,
    forget_caught_interrupts,
    owning_process,
    terminate_as_interrupt,
)

EXIT_INPUT = 2
EXIT_INTERNAL = 1
__all__ = ["EXIT_NO_ANSWER", "main"]
#: Every parser's ``--help`` ends with this.
EXIT_CODES = (
    "Exit codes: 0 ok, 1 internal error (a bug), 2 bad input, 3 no answer (no home "
    "direction, no node, goal not reached), 130 interrupted, 143 terminated."
)
EXIT_SIGINT = 130
EXIT_SIGTERM = 143

log = logging.getLogger("topo_nav")


__all__ = ["EXIT_SIGINT", "EXIT_SIGTERM", "Terminated", "build_parser", "main"]


def command_modules() -> list[str]:
    """Names of the subcommand modules under ``topo_nav.commands``, sorted."""
    from . import commands

    names = (m.name for m in pkgutil.iter_modules(commands.__path__))
    return sorted(n for n in names if not n.startswith("_"))


def _subparsers(parser: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    """Every parser below ``parser`` (subcommands and their subcommands), once each."""
    seen: set[int] = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                if id(child) not in seen:
                    seen.add(id(child))
                    yield child
                    yield from _subparsers(child)


class _Version(argparse.Action):
    """``--version``: the installed version, looked up only when asked for."""

    def __init__(self, option_strings: list[str], dest: str, help: str | None = None) -> None:
        super().__init__(
            option_strings, argparse.SUPPRESS, nargs=0, default=argparse.SUPPRESS, help=help
        )

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        from .version import package_version

        print(f"topo-nav {package_version()}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """The whole ``topo-nav`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="topo-nav",
        description="Vision-only topological navigation by bearing-only homing.",
        epilog=(
            f"{EXIT_CODES} Images larger than TOPO_NAV_MAX_PIXELS "
            "pixels (environment variable, default 50000000) are refused before decoding."
        ),
    )
    parser.add_argument("--version", action=_Version, help="show the version and exit")
    verbose_help = "log debug messages and print the traceback of errors"
    parser.add_argument("-v", "--verbose", action="store_true", help=verbose_help)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in command_modules():
        importlib.import_module(f"topo_nav.commands.{name}").register(sub)
    for child in _subparsers(parser):  # -v also after the subcommand
        # SUPPRESS: a subcommand without -v must not reset a -v given before it.
        child.add_argument(
            "-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help=verbose_help
        )
        child.epilog = f"{child.epilog}\n\n{EXIT_CODES}" if child.epilog else EXIT_CODES
    return parser


def _cv2_error_type() -> type[BaseException] | None:
    """``cv2.error`` if OpenCV is already imported (it is never imported just for this)."""
    cv2 = sys.modules.get("cv2")
    return getattr(cv2, "error", None)


def _cv2_text(exc: BaseException) -> str:
    """The useful part of a ``cv2.error``: ``could not find a writer ... (imwrite_)``."""
    err = getattr(exc, "err", None) or str(exc)
    func = getattr(exc, "func", None)
    text = " ".join(str(err).split())
    return f"{text} ({func})" if func else text


def _is_input_cv2_error(exc: BaseException) -> bool:
    """A ``cv2.error`` raised by image reading or writing (imgcodecs): the file's fault."""
    where = f"{getattr(exc, 'file', '')} {exc}"
    return "imgcodecs" in where


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def report(exc: BaseException, verbose: bool) -> int:
    """Print one line about ``exc`` (and its traceback when ``verbose``); the exit code."""
    cv2_error = _cv2_error_type()
    if verbose:
        traceback.print_exception(exc, file=sys.stderr)
    if isinstance(exc, MemoryError):
        detail = _one_line(exc) if str(exc) else "out of memory"
        print(
            f"topo-nav: error: the input is too large for this machine's memory ({detail}); "
            "use smaller size flags (--image-size, --trials, a larger --step) or a lower "
            "TOPO_NAV_MAX_PIXELS for images",
            file=sys.stderr,
        )
        return EXIT_INPUT
    if isinstance(exc, RecursionError):
        print(f"topo-nav: error: the input is nested too deeply to read ({exc})", file=sys.stderr)
        return EXIT_INPUT
    if isinstance(exc, (TopoNavError, ValueError, OSError)):
        print(f"topo-nav: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT
    if cv2_error is not None and isinstance(exc, cv2_error) and _is_input_cv2_error(exc):
        print(f"topo-nav: error: OpenCV: {_cv2_text(exc)}", file=sys.stderr)
        return EXIT_INPUT
    name = type(exc).__name__
    if cv2_error is not None and isinstance(exc, cv2_error):
        message = f"cv2.error: {_cv2_text(exc)}"
    else:
        message = f"{name}: {_one_line(exc)}"
    hint = "" if verbose else "; run with --verbose for the traceback"
    print(
        f"topo-nav: internal error: {message} "
        f"(this is a bug; please report it with the command line{hint})",
        file=sys.stderr,
    )
    return EXIT_INTERNAL


def _silence_stdout() -> None:
    import os

    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``topo-nav`` console script; returns the exit code.

    A SIGINT ends the command as 130 from the moment :func:`_exit_code` runs (before the
    parser is built: it imports every command), never as an uncaught ``KeyboardInterrupt``; a
    SIGTERM as 143 once its handler is in place. As the process's own command (``argv``
    None, the console script's and ``python -m topo_nav``'s call), once the command has
    ended, its work done or its error said (:func:`~topo_nav.signals.command_done`),
    later signals are ignored: a Ctrl-C then (a second one, or one during the
    interpreter's exit after a completed write) neither cuts its last line short nor
    changes its exit code. Called from code (``argv`` given), the caller's handlers stay.
    """
    try:
        with owning_process(argv is None):
            return _exit_code(argv)
    finally:  # the interrupt was handled: never let ``python -m`` end by SIGINT after it
        forget_caught_interrupts()


def _exit_code(argv: Sequence[str] | None) -> int:
    """:func:`_run` with SIGINT and SIGTERM turned into 130 and 143."""
    try:
        with terminate_as_interrupt():
            try:
                return _run(argv)
            finally:  # within the handlers: a signal until it is done is 130 or 143
                command_done()
    except KeyboardInterrupt as stop:  # Terminated is one too: SIGTERM
        command_done()  # again: the signal may have landed in the finally, before it ran
        terminated = isinstance(stop, Terminated)
        print(f"topo-nav: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
        return EXIT_SIGTERM if terminated else EXIT_SIGINT


def _run(argv: Sequence[str] | None) -> int:
    """Parse ``argv`` and run its command; its exit code (:func:`_exit_code` turns
    signals into codes)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    verbose = bool(getattr(args, "verbose", False))
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.WARNING,
        format="topo-nav: %(levelname)s: %(message)s",
    )
    # numpy's RuntimeWarnings (overflow, invalid value) are the arithmetic's, never a
    # line for the user: the checks name what was wrong; -v logs them as debug lines
    warnings.simplefilter("ignore", RuntimeWarning)
    if verbose:
        logging.captureWarnings(True)
        warnings.simplefilter("default", RuntimeWarning)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # stdout closed early (``| head``): not an error of ours
        _silence_stdout()
        return EXIT_INTERNAL
    except Exception as exc:
        command_done()  # the error is said whole, whatever signal comes
        return report(exc, verbose)


if __name__ == "__main__":
    sys.exit(main())
