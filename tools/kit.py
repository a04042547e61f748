"""What every benchmark in ``tools/`` shares, so that each file is its experiment alone.

- :class:`Benchmark`: a tool's command line (``--no-write`` is always one of its
  flags) and its output, the tool's own section of ``BENCHMARKS.md``: named after the
  file (``tools/bench_render.py`` writes ``render``), ending with the command that
  produced it, replaced in place and atomically, the other sections left alone.
- :func:`table`: a markdown table from a header and rows.
- :func:`timing`: the median (and range) of repeated calls, in CPU or wall time.
- :data:`SHARED_DATA`: the real data sets the benchmarks read (never copied in).

A tool starts with ``sys.path.insert(0, ROOT)`` (it runs as a script from anywhere)
and then ``from tools.kit import Benchmark, table, timing``.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from topo_nav.files.atomic import atomic_file

ROOT = Path(__file__).resolve().parent.parent
BENCHMARKS = ROOT / "BENCHMARKS.md"
#: ``shared/data`` beside the checkout or beside a folder above it (a worktree may sit
#: deeper than the main checkout); ``TOPO_NAV_DATA`` names another, as for the tests.
SHARED_DATA = Path(
    os.environ.get(
        "TOPO_NAV_DATA",
        next(
            (p / "shared" / "data" for p in ROOT.parents if (p / "shared" / "data").is_dir()),
            ROOT.parent / "shared" / "data",
        ),
    )
)
HEADER = (
    "# Benchmarks\n\n"
    "Each section is written by the tool it names, with the command that produced it.\n"
    "Figures are medians unless said otherwise; ratios are against a baseline measured\n"
    "in the same run.\n"
)


def table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A markdown table: ``header`` and one line per row, each cell ``str()``-ed."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        cells = [str(c) for c in row]
        if len(cells) != len(header):
            raise ValueError(f"row {cells} has {len(cells)} cells, the header {len(header)}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


@dataclass(frozen=True)
class Timing:
    """Seconds per call over ``samples`` samples: median, fastest and slowest."""

    median: float
    low: float
    high: float
    samples: int

    @property
    def ms(self) -> float:
        return 1e3 * self.median

    @property
    def us(self) -> float:
        return 1e6 * self.median


def timing(
    fn: Callable[[], Any],
    samples: int = 7,
    *,
    batch: int = 1,
    warmup: int = 1,
    cpu: bool = False,
) -> Timing:
    """Time ``fn()``: ``samples`` samples of ``batch`` calls each, after ``warmup`` calls.

    ``cpu`` measures this process's CPU time instead of the wall clock: steadier where
    other jobs share the machine, blind to waiting (I/O, other threads' sleep).
    """
    clock = time.process_time if cpu else time.perf_counter
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(samples):
        t0 = clock()
        for _ in range(batch):
            fn()
        out.append((clock() - t0) / batch)
    a = np.asarray(out)
    return Timing(float(np.median(a)), float(a.min()), float(a.max()), len(out))


class Benchmark:
    """One tool's command line and output.

    ``Benchmark(__doc__, __file__)`` makes the parser (add the tool's own flags to
    ``bench.parser``); :meth:`parse` reads them; :meth:`publish` prints a section and,
    unless ``--no-write``, writes it into ``BENCHMARKS.md``.
    """

    def __init__(self, doc: str | None, file: str) -> None:
        self.script = Path(file).resolve()
        self.name = self.script.stem.removeprefix("bench_")
        self.parser = argparse.ArgumentParser(
            prog=f"python tools/{self.script.name}",
            description=doc,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        self.parser.add_argument(
            "--no-write", action="store_true", help="print the section; leave BENCHMARKS.md"
        )
        self.args: argparse.Namespace | None = None
        self.path = BENCHMARKS  # where the sections go

    def parse(self, argv: Sequence[str] | None = None) -> argparse.Namespace:
        self.args = self.parser.parse_args(argv)
        self._argv = list(sys.argv[1:] if argv is None else argv)
        return self.args

    def section(self, part: str = "") -> str:
        """The section's name: the tool's, or ``NAME-PART`` for a tool with several."""
        return f"{self.name}-{part}" if part else self.name

    def publish(self, body: str | Sequence[str], part: str = "", write: bool = True) -> None:
        """Print ``body`` (a string or its lines) and write it as the tool's section
        (``part`` for a second one); ``write=False`` or ``--no-write`` only prints."""
        text = body if isinstance(body, str) else "\n".join(body)
        print(text)
        no_write = self.args is not None and self.args.no_write
        if write and not no_write:
            write_section(self.section(part), text, self.path, command=self.command())

    def command(self) -> str:
        """The command line that produced this run, as a reader would type it."""
        argv = getattr(self, "_argv", sys.argv[1:])
        rel = self.script.relative_to(ROOT) if self.script.is_relative_to(ROOT) else self.script
        return "python " + " ".join(shlex.quote(a) for a in [str(rel), *argv])


def write_section(
    name: str, body: str, path: Path = BENCHMARKS, command: str | None = None
) -> None:
    """Replace (or append) the section ``name`` of ``path`` with ``body``, atomically."""
    if command is None:
        argv = [_rel(sys.argv[0]), *sys.argv[1:]]
        command = "python " + " ".join(shlex.quote(a) for a in argv)
    block = (
        f"<!-- begin {name} -->\n{body.rstrip()}\n\nProduced by `{command}`.\n<!-- end {name} -->\n"
    )
    text = path.read_text() if path.exists() else HEADER
    pattern = re.compile(
        rf"<!-- begin {re.escape(name)} -->.*?<!-- end {re.escape(name)} -->\n", re.S
    )
    text = pattern.sub(lambda _: block, text) if pattern.search(text) else text + "\n" + block
    with atomic_file(path, "w") as f:  # the package's one write: a whole file or none
        f.write(text)


def _rel(p: str) -> str:
    try:
        return str(Path(p).resolve().relative_to(ROOT))
    except ValueError:
        return p
