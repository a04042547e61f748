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


# The extras make installs and locks (the Makefile's EXTRAS); ``export`` (torch, to
# regenerate the shipped model) lives in a venv of its own and is not locked.
LOCKED_EXTRAS = ("dev", "robot", "sweep")


def declared_floors(extras_named: tuple[str, ...] | None = None) -> dict[str, str]:
    """``name -> floor`` of the dependencies and of ``extras_named`` (None: every extra)."""
    project = PYPROJECT["project"]
    optional = project["optional-dependencies"]
    names = optional if extras_named is None else extras_named
    extras = [optional[n] for n in names]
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


def locked() -> dict[str, set[str]]:
    """``requirements.lock``: package -> the versions pinned (one per Python fork)."""
    pins: dict[str, set[str]] = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9_.-]+)==([^ ;\\]+)", line)
        if m:
            pins.setdefault(canonical(m[1]), set()).add(m[2])
    return pins


def test_the_lock_pins_every_dependency_exactly_with_hashes() -> None:
    pins = locked()
    makefile = (ROOT / "Makefile").read_text()
    assert f"EXTRAS := {','.join(LOCKED_EXTRAS)}" in makefile
    missing = set(declared_floors(LOCKED_EXTRAS)) - set(pins)
    assert not missing, f"requirements.lock lacks {sorted(missing)}: run make lock"
    text = (ROOT / "requirements.lock").read_text()
    entries = re.split(r"\n(?=[A-Za-z0-9])", text.split("\n", 2)[2])
    assert all("--hash=sha256:" in e for e in entries if "==" in e)
    for name, floor in declared_floors(LOCKED_EXTRAS).items():
        for version in pins[name]:
            have = tuple(int(x) for x in re.findall(r"\d+", version)[:3])
            want = tuple(int(x) for x in floor.split("."))
            assert have >= want, f"{name}: the lock pins {version}, under the floor {floor}"
