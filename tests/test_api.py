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


def test_arguments_of_the_wrong_kind_are_named_at_the_entry() -> None:
    """What a developer gets for an argument of the wrong kind: one ``TypeError`` (or
    ``ValueError``) that says what was expected, not an attribute error deep inside."""
    import numpy as np

    from topo_nav import Equirectangular, HomingConfig, Localiser, build_map
    from topo_nav.core.planar import estimate_planar
    from topo_nav.vision.matching import match_snapshots, snapshot_from_image

    cam = Equirectangular(64, 32)
    image = np.zeros((32, 64, 3), np.uint8)
    view = snapshot_from_image(image, cam)
    rays = np.eye(3)
    cases = [
        (lambda: match_snapshots(view, view, None), TypeError, r"^rng must be a numpy\.random"),
        (lambda: estimate_planar(rays, rays, 7), TypeError, r"rng must be .* got int$"),
        (lambda: Localiser("maps/apartment"), TypeError, r"needs a TopoMap \(load_map\(path\)\)"),
        (lambda: snapshot_from_image(image, None), TypeError, r"^camera must be a camera model"),
        (lambda: snapshot_from_image(None, cam), TypeError, r"got NoneType \(cv2\.imread gives"),
        (lambda: snapshot_from_image("a.png", cam), TypeError, r"numpy array, got str$"),
        (lambda: match_snapshots(image, view, np.random.default_rng(0)), TypeError,
         r"^current must be a Snapshot \(snapshot_from_image\), got ndarray$"),
        (lambda: build_map([image, image], cam), TypeError, r"takes Frame records .* ndarray$"),
        (lambda: HomingConfig(gain="x"), ValueError, r"^gain must be a positive number, got 'x'"),
        (lambda: HomingConfig(max_step=True), ValueError, r"^max_step must be a positive"),
    ]  # fmt: skip
    for call, kind, message in cases:
        with pytest.raises(kind, match=message):
            call()


def test_the_version_is_looked_up_on_first_use() -> None:
    """``import topo_nav`` imports no ``importlib.metadata`` (about 50 ms); the version is
    the installed distribution's, looked up when asked for."""
    import subprocess
    import sys

    probe = (
        "import sys, topo_nav; before = 'importlib.metadata' in sys.modules; "
        "v = topo_nav.__version__; print(before, v, 'importlib.metadata' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    before, version, after = out.stdout.split()
    assert (before, after) == ("False", "True")
    from importlib.metadata import version as installed

    assert version == topo_nav.__version__ == installed("topo-nav")
