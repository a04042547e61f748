"""Write one tool's section of ``BENCHMARKS.md`` in place, leaving the others alone."""

from __future__ import annotations

import os
import re
import shlex
import sys
import tempfile
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parent.parent / "BENCHMARKS.md"
HEADER = (
    "# Benchmarks\n\n"
    "Each section is written by the tool it names, with the command that produced it.\n"
    "Figures are medians unless said otherwise; ratios are against a baseline measured\n"
    "in the same run.\n"
)


def write_section(name: str, body: str, path: Path = BENCHMARKS) -> None:
    """Replace (or append) the section ``name`` of ``path`` with ``body``, atomically."""
    command = "python " + " ".join(shlex.quote(a) for a in [_rel(sys.argv[0]), *sys.argv[1:]])
    block = (
        f"<!-- begin {name} -->\n{body.rstrip()}\n\nProduced by `{command}`.\n<!-- end {name} -->\n"
    )
    text = path.read_text() if path.exists() else HEADER
    pattern = re.compile(
        rf"<!-- begin {re.escape(name)} -->.*?<!-- end {re.escape(name)} -->\n", re.S
    )
    text = pattern.sub(lambda _: block, text) if pattern.search(text) else text + "\n" + block
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".BENCHMARKS.")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def _rel(p: str) -> str:
    try:
        return str(Path(p).resolve().relative_to(BENCHMARKS.parent))
    except ValueError:
        return p
