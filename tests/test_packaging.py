"""The packaging facts that nothing else checks: floors and the files the wheel ships."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
FLOOR = re.compile(r"^([A-Za-z0-9_.-]+)\s*>=\s*([0-9][0-9.]*)$")


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def declared_floors() -> dict[str, str]:
    project = PYPROJECT["project"]
    extras = project["optional-dependencies"].values()
    specs = [*project["dependencies"], *(spec for extra in extras for spec in extra)]
    floors = {}
    for spec in specs:
        m = FLOOR.match(spec)
        assert m, f"pyproject.toml: {spec!r} is not 'name>=version'"
        floors[canonical(m[1])] = m[2]
    return floors


def pinned_minimums() -> dict[str, str]:
    pins = {}
    for line in (ROOT / ".ci" / "minimum.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f".ci/minimum.txt: {line!r} is not 'name==version'"
            pins[canonical(name)] = version.strip()
    return pins


def test_the_minimum_constraints_pin_every_declared_floor() -> None:
    floors, pins = declared_floors(), pinned_minimums()
    assert set(pins) == set(floors)
    for name, floor in floors.items():
        release = pins[name].split(".")
        assert release[: len(floor.split("."))] == floor.split("."), (
            f"{name}: .ci/minimum.txt pins {pins[name]}, pyproject's floor is {floor}"
        )


def test_package_data_exists() -> None:
    patterns = PYPROJECT["tool"]["setuptools"]["package-data"]["topo_nav"]
    assert "py.typed" in patterns
    for pattern in patterns:
        assert list((ROOT / "topo_nav").glob(pattern)), f"package-data {pattern!r} matches no file"
