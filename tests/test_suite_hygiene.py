"""The test suite itself: it runs from any checkout, on any machine."""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parent
MACHINE_ROOTS = tuple(f"/{d}/" for d in ("work", "home", "root", "opt", "Users"))


def test_no_test_names_an_absolute_path_of_one_machine() -> None:
    """Data is found through ``shared_data`` (beside the checkout, or ``TOPO_NAV_DATA``)."""
    found = []
    for path in sorted(TESTS.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                if node.value.startswith(MACHINE_ROOTS):
                    found.append(f"{path.name}:{node.lineno}: {node.value}")
    assert not found, f"absolute paths of one machine: {found}"
