"""The public API: every re-exported name resolves, to the object its wing defines."""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys

import pytest

import topo_nav

WINGS = (
    "topo_nav.core",
    "topo_nav.vision",
    "topo_nav.mapping",
    "topo_nav.navigation",
    "topo_nav.io",
    "topo_nav.ros2",
)
MAIN_API = (
    "homing_vector",
    "HomingController",
    "Equirectangular",
    "Fisheye",
    "Pinhole",
    "MapBuilder",
    "Localiser",
    "RouteFollower",
    "Robot",
    "load_map",
    "save_map",
)


@pytest.mark.parametrize("name", ["topo_nav", *WINGS])
def test_every_exported_name_resolves_and_shows_in_dir(name: str) -> None:
    package = importlib.import_module(name)
    exported = [n for n in package.__all__ if n != "__version__"]
    assert exported and set(exported) <= set(dir(package))
    for attr in exported:
        obj = getattr(package, attr)
        home = getattr(obj, "__module__", None)
        if home is not None and callable(obj):
            assert home.startswith("topo_nav."), (attr, home)


@pytest.mark.parametrize("name", ["topo_nav", *WINGS])
def test_no_exported_name_is_also_a_submodule(name: str) -> None:
    # Importing a submodule sets it as the package's attribute, which then shadows the
    # lazily exported name: the name would mean the module or the function by import order
    import pkgutil

    package = importlib.import_module(name)
    submodules = {m.name for m in pkgutil.iter_modules(package.__path__)}
    assert not set(package.__all__) & submodules
    for sub in submodules - {"__main__"}:  # the one module that runs when imported
        importlib.import_module(f"{name}.{sub}")
    for attr in package.__all__:
        assert not inspect.ismodule(getattr(package, attr)), attr


def test_the_main_api_is_at_the_top() -> None:
    assert set(MAIN_API) <= set(dir(topo_nav))
    from topo_nav.navigation.follow import RouteFollower

    assert topo_nav.RouteFollower is RouteFollower


def test_an_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = topo_nav.nope


def test_importing_the_package_or_the_core_loads_no_opencv() -> None:
    code = (
        "import sys, topo_nav, topo_nav.core, topo_nav.core.homing; "
        "print(sorted(m for m in ('cv2', 'rerun', 'mcap', 'networkx') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_dir_of_the_package_is_its_public_api_and_wings() -> None:
    import topo_nav.core  # a loaded wing is an attribute; it stays in dir as a wing

    public = set(topo_nav.__all__) | set(topo_nav._WINGS)
    assert set(dir(topo_nav)) == public
    assert not {n for n in dir(topo_nav) if n.startswith("_") and n != "__version__"}
    assert {"annotations", "logging", "PackageNotFoundError", "lazy_exports"}.isdisjoint(
        dir(topo_nav)
    )
    assert topo_nav.core.homing_vector is topo_nav.homing_vector
