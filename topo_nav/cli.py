"""``topo-nav``: parse the command line, run one command, turn errors into one line.

Each subcommand lives in a module ``topo_nav.commands.<name>`` that exposes
``register(subparsers)``: it adds its parser and sets ``func`` to a
``run(args) -> int`` function. Modules are found by name, so adding a command
touches no file but its own.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
from collections.abc import Sequence

from .errors import TopoNavError


def command_modules() -> list[str]:
    """Names of the subcommand modules under ``topo_nav.commands``, sorted."""
    from . import commands

    names = (m.name for m in pkgutil.iter_modules(commands.__path__))
    return sorted(n for n in names if not n.startswith("_"))


log = logging.getLogger("topo_nav")


def build_parser() -> argparse.ArgumentParser:
    """The whole ``topo-nav`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="topo-nav", description="Vision-only topological navigation by bearing-only homing."
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in command_modules():
        importlib.import_module(f"topo_nav.commands.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``topo-nav`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="topo-nav: %(levelname)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except (TopoNavError, ValueError, OSError) as exc:
        print(f"topo-nav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("topo-nav: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
