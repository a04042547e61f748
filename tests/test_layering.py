"""The pure core imports no I/O or viewer library; navigation modules import no runlog."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "topo_nav"
CORE = ["bearings", "homing", "camera", "snapshot", "planner", "records", "errors", "epipolar"]
NAVIGATION = ["mapping", "localise", "follow", "planner", "homing", "features", "vision"]
FORBIDDEN_IN_CORE = {"cv2", "mcap", "mcap_ros2", "rerun"}


def imported_roots(path: Path) -> set[str]:
    """Top-level names a module imports (absolute), plus ``topo_nav.x`` submodules."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
            elif node.level == 1 and node.module:
                names.add("topo_nav." + node.module.split(".")[0])
    return names


def existing(names: list[str]) -> list[Path]:
    return [PACKAGE / f"{n}.py" for n in names if (PACKAGE / f"{n}.py").exists()]


@pytest.mark.parametrize("path", existing(CORE), ids=lambda p: p.stem)
def test_core_module_imports_no_io_library(path: Path) -> None:
    assert imported_roots(path).isdisjoint(FORBIDDEN_IN_CORE)


@pytest.mark.parametrize("path", existing(NAVIGATION), ids=lambda p: p.stem)
def test_navigation_module_does_not_import_runlog_or_sim(path: Path) -> None:
    roots = imported_roots(path)
    assert "topo_nav.runlog" not in roots
    assert roots.isdisjoint({"rerun", "mcap", "mcap_ros2"})
    if path.stem == "follow":
        assert "topo_nav.sim" not in roots


def test_importing_the_package_does_not_import_rerun() -> None:
    import subprocess
    import sys

    code = "import sys, topo_nav.cli; topo_nav.cli.build_parser(); print('rerun' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
