"""The house: which part may import which (an allowed-list), no private module of
another wing, no import cycle, and what each part may reach of the libraries.

The import graph of ``topo_nav`` is read from the AST of every module: module-level and
function-level (lazy) imports alike, ``import a.b``, ``from a import b``, ``from . import
b`` and ``from ..a import b``, resolved against the package. A rule names packages (or
modules) and the names their modules must never reach through any chain of imports; a
failure prints that chain. Every name a rule uses must exist: a rename fails the test
instead of turning it vacuous.
"""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "topo_nav"
TOP = "topo_nav"


@dataclass(frozen=True)
class Rule:
    """Modules under ``sources`` (minus ``exempt``) reach none of ``forbidden``; with
    ``allowed`` set, they reach nothing outside ``allowed`` and the standard library (or,
    with ``stdlib`` set, those of its modules alone)."""

    name: str
    sources: tuple[str, ...]
    forbidden: tuple[str, ...] = ()
    allowed: tuple[str, ...] | None = None
    exempt: tuple[str, ...] = ()
    stdlib: tuple[str, ...] | None = None


VIEWER_AND_LOG = ("rerun", "mcap", "mcap_ros2")

# Which part of the package may import which, directly: the house in DESIGN.md's terms.
# A wing (a sub-package) or a top-level module is a key; its value names the parts its
# modules may import besides themselves and BASE. The graph is an allowed-list: a new wing,
# or a new arrow between two wings, fails test_every_arrow_is_allowed until it is written
# here on purpose.
BASE = (
    "topo_nav",
    "topo_nav.errors",
    "topo_nav.records",
    "topo_nav.progress",
    "topo_nav.signals",  # SIGINT and SIGTERM held while a file or a robot's stop finishes
    "topo_nav.version",  # the installed version, looked up on first use
    "topo_nav._exports",
)
WINGS: dict[str, tuple[str, ...]] = {
    "topo_nav": (),  # __init__ re-exports lazily, by name, through _exports
    "topo_nav.errors": (),
    "topo_nav.records": (),
    "topo_nav.progress": (),
    "topo_nav.signals": (),
    "topo_nav.version": (),
    "topo_nav._exports": (),
    "topo_nav.files": (),
    "topo_nav.core": (),
    "topo_nav.vision": ("topo_nav.core",),
    "topo_nav.mapping": ("topo_nav.core", "topo_nav.vision", "topo_nav.files"),
    "topo_nav.navigation": ("topo_nav.core", "topo_nav.vision", "topo_nav.mapping"),
    "topo_nav.ros2": ("topo_nav.files",),
    "topo_nav.runlog": ("topo_nav.mapping", "topo_nav.ros2", "topo_nav.files"),
    "topo_nav.io": (
        "topo_nav.core",
        "topo_nav.vision",
        "topo_nav.navigation",
        "topo_nav.ros2",
        "topo_nav.runlog",
        "topo_nav.files",
    ),
    "topo_nav.sim": (
        "topo_nav.core",
        "topo_nav.vision",
        "topo_nav.mapping",
        "topo_nav.navigation",
        "topo_nav.ros2",
        "topo_nav.io",
        "topo_nav.runlog",
        "topo_nav.files",
    ),
    "topo_nav.commands": (
        "topo_nav.core",
        "topo_nav.vision",
        "topo_nav.mapping",
        "topo_nav.navigation",
        "topo_nav.ros2",
        "topo_nav.io",
        "topo_nav.runlog",
        "topo_nav.sim",
        "topo_nav.files",
    ),
    "topo_nav.cli": ("topo_nav.commands", "topo_nav.runlog"),
    "topo_nav.__main__": ("topo_nav.cli",),
}

# What each part may reach among the libraries the project depends on, through any chain.
RULES = (
    Rule(
        "core-is-numpy-only",
        ("topo_nav.core",),
        allowed=("numpy", "topo_nav.core", "topo_nav.errors", "topo_nav._exports"),
    ),
    Rule(
        "navigation-and-mapping-reach-no-sim-or-log",
        ("topo_nav.navigation", "topo_nav.mapping"),
        forbidden=("topo_nav.sim", "topo_nav.runlog", "topo_nav.commands", *VIEWER_AND_LOG),
    ),
    Rule(
        "vision-reaches-no-upper-layer",
        ("topo_nav.vision",),
        forbidden=(
            "topo_nav.mapping",
            "topo_nav.navigation",
            "topo_nav.sim",
            "topo_nav.runlog",
            "topo_nav.io.sources",
            *VIEWER_AND_LOG,
        ),
    ),
    Rule(  # a command's --help lists these choices without loading what they name
        "cli-choice-names-import-nothing",
        (
            "topo_nav.vision.methods",
            "topo_nav.sim.condition_names",
            "topo_nav.mapping.holistic_names",
        ),
        allowed=(),
        stdlib=("__future__",),
    ),
    Rule(
        "ros2-is-the-wire-format-alone",
        ("topo_nav.ros2",),
        allowed=(
            *("numpy", "cv2", "xxhash", "topo_nav.ros2", "topo_nav.errors", "topo_nav._exports"),
            "topo_nav.files",  # the one image decoder and its size limit
        ),
    ),
)

# What breaks the house today while the redesign is under way: (test, module) -> why.
# Strict, so an entry fails as soon as it is mended: then delete the entry.
KNOWN_VIOLATIONS: dict[tuple[str, str], str] = {}


def part(name: str) -> str | None:
    """The key of :data:`WINGS` that ``name`` (a ``topo_nav`` module) belongs to: its
    wing, or the top-level module itself; None for a part WINGS does not name."""
    wing = ".".join(name.split(".")[:2])
    if wing in WINGS:
        return wing
    return name if name in WINGS else None


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def modules() -> dict[str, Path]:
    """Every module of the package by dotted name (a package is its ``__init__``)."""
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def is_package(name: str) -> bool:
    return modules()[name].name == "__init__.py"


def from_module(importer: str, node: ast.ImportFrom) -> str:
    """The dotted name of the module a ``from ... import`` statement reads from."""
    if not node.level:
        return node.module or ""
    base = importer.split(".")
    base = base if is_package(importer) else base[:-1]
    base = base[: len(base) - node.level + 1]
    return ".".join([*base, node.module] if node.module else base)


def resolve(importer: str, node: ast.Import | ast.ImportFrom) -> Iterator[str]:
    """Dotted names one import statement brings in: a ``topo_nav`` module, or the
    top-level name of anything else."""
    if isinstance(node, ast.Import):
        targets = [alias.name for alias in node.names]
    else:
        module = from_module(importer, node)
        targets = []
        for alias in node.names:
            sub = f"{module}.{alias.name}"
            targets.append(sub if sub in modules() else module)
    for target in targets:
        if target == TOP or target.startswith(TOP + "."):
            while target not in modules():  # ``import topo_nav.a.b`` of a name, not a file
                target = target.rpartition(".")[0]
            yield target
        else:
            yield target.split(".")[0]


@cache
def graph() -> dict[str, frozenset[str]]:
    """``module -> names it imports``, every import statement anywhere in the module."""
    out = {}
    for name, path in modules().items():
        tree = ast.parse(path.read_text(), filename=str(path))
        found = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                found.update(resolve(name, node))
        found.discard(name)
        out[name] = frozenset(found)
    return out


def under(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def chains(start: str, bad: Callable[[str], bool]) -> list[list[str]]:
    """The shortest import chain from ``start`` to each name for which ``bad`` holds
    (a bad name is not followed further)."""
    parent: dict[str, str | None] = {start: None}
    queue = deque([start])
    found = []
    while queue:
        here = queue.popleft()
        for nxt in sorted(graph().get(here, ())):
            if nxt in parent:
                continue
            parent[nxt] = here
            if bad(nxt):
                chain = [nxt]
                while (prev := parent[chain[-1]]) is not None:
                    chain.append(prev)
                found.append(chain[::-1])
            else:
                queue.append(nxt)
    return found


def breaks(rule: Rule) -> Callable[[str], bool]:
    """The predicate of the names a module must not reach under ``rule``."""
    if rule.allowed is None:
        return lambda name: under(name, rule.forbidden)
    stdlib = sys.stdlib_module_names if rule.stdlib is None else frozenset(rule.stdlib)
    return lambda name: not (under(name, rule.allowed) or name in stdlib)


def cases() -> Iterator[pytest.param]:
    for rule in RULES:
        for module in modules():
            if under(module, rule.sources) and not under(module, rule.exempt):
                marks = ()
                if (rule.name, module) in KNOWN_VIOLATIONS:
                    reason = KNOWN_VIOLATIONS[rule.name, module]
                    marks = (pytest.mark.xfail(strict=True, reason=reason),)
                yield pytest.param(rule, module, marks=marks, id=f"{rule.name}:{module}")


@pytest.mark.parametrize(("rule", "module"), list(cases()))
def test_layering_rule(rule: Rule, module: str) -> None:
    found = chains(module, breaks(rule))
    assert not found, f"{rule.name}: " + "; ".join(" -> ".join(c) for c in found)


def _marked(test: str, module: str) -> pytest.param:
    marks = ()
    if (test, module) in KNOWN_VIOLATIONS:
        marks = (pytest.mark.xfail(strict=True, reason=KNOWN_VIOLATIONS[test, module]),)
    return pytest.param(module, marks=marks, id=module)


def _is_private(name: str) -> bool:
    return any(p.startswith("_") and not p.startswith("__") for p in name.split(".")[1:])


def test_every_module_has_a_part() -> None:
    """A new wing or top-level module fails here until :data:`WINGS` names it."""
    missing = sorted(m for m in modules() if part(m) is None)
    assert not missing, f"modules in no part of WINGS (add the part on purpose): {missing}"
    unknown = sorted({a for allowed in WINGS.values() for a in allowed} - set(WINGS))
    assert not unknown, f"WINGS allows arrows to parts that are not keys: {unknown}"


@pytest.mark.parametrize("module", sorted(modules()))
def test_every_arrow_is_allowed(module: str) -> None:
    here = part(module)
    allowed = {here, *WINGS.get(here, ()), *BASE}
    bad = sorted(
        f"{module} -> {name}"
        for name in graph()[module]
        if name.startswith(TOP) and part(name) not in allowed and name not in allowed
    )
    assert not bad, f"arrows WINGS does not allow ({here} may import {sorted(allowed)}): {bad}"


@pytest.mark.parametrize("module", [_marked("private", m) for m in sorted(modules())])
def test_no_import_of_another_wings_private_module(module: str) -> None:
    here = part(module)
    bad = sorted(
        name
        for name in graph()[module]
        if name.startswith(TOP) and name not in BASE and part(name) != here and _is_private(name)
    )
    assert not bad, f"{module} imports private modules of other wings: {bad}"


def test_no_module_imports_another_modules_private_names() -> None:
    """``from .x import _name`` of a function, class or constant: a name one module
    shares with another is public (a private module, ``from . import _x``, may be)."""
    bad = []
    for name, path in modules().items():
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if not isinstance(node, ast.ImportFrom):
                continue
            source = from_module(name, node)
            bad += [
                f"{name}: {alias.name} of {source}"
                for alias in node.names
                if alias.name.startswith("_")
                and not alias.name.startswith("__")
                and f"{source}.{alias.name}" not in modules()
            ]
    assert not bad, f"private names imported from another module: {bad}"


def _cycles() -> list[list[str]]:
    import networkx as nx

    g = nx.DiGraph((m, n) for m, names in graph().items() for n in names if n in modules())
    return sorted(sorted(c) for c in nx.strongly_connected_components(g) if len(c) > 1)


def test_no_import_cycle() -> None:
    """Each cycle is named by its first module; a known one must still be there (strict)."""
    found = {c[0]: c for c in _cycles()}
    known = {m for test, m in KNOWN_VIOLATIONS if test == "cycle"}
    new = {m: c for m, c in found.items() if m not in known}
    assert not new, "import cycles: " + "; ".join(" <-> ".join(c) for c in new.values())
    mended = sorted(known - set(found))
    assert not mended, f"cycles listed in KNOWN_VIOLATIONS are gone, delete them: {mended}"


def test_every_name_in_a_rule_exists() -> None:
    names = set()
    for rule in RULES:
        names.update(rule.sources, rule.forbidden, rule.allowed or (), rule.exempt)
    missing = []
    for name in sorted(names):
        if name == TOP or name.startswith(TOP + "."):
            if not any(under(m, (name,)) for m in modules()):
                missing.append(name)
        elif importlib.util.find_spec(name) is None:
            missing.append(name)
    assert not missing, f"rules name modules that do not exist: {missing}"


def test_every_known_violation_names_a_rule_and_a_module() -> None:
    rules = {r.name: r for r in RULES}
    for test, module in KNOWN_VIOLATIONS:
        assert module in modules(), f"unknown module {module!r}"
        if test in ("private", "cycle"):
            continue
        assert test in rules, f"unknown rule {test!r}"
        assert under(module, rules[test].sources), f"{module} is not under {test}"


def test_the_graph_sees_every_import_form() -> None:
    """The reader itself, on statements of each form, and on a real lazy import."""
    cases = {
        "import numpy.linalg": {"numpy"},
        "import topo_nav.core.homing as h": {"topo_nav.core.homing"},
        "from topo_nav.core import homing": {"topo_nav.core.homing"},
        "from topo_nav.core.homing import homing_vector": {"topo_nav.core.homing"},
        "from . import bearings": {"topo_nav.core.bearings"},
        "from .bearings import check_bearings": {"topo_nav.core.bearings"},
        "from .. import errors": {"topo_nav.errors"},
        "from ..errors import InputError": {"topo_nav.errors"},
        "from ..vision import camera, features": {
            "topo_nav.vision.camera",
            "topo_nav.vision.features",
        },
        "from .. import core": {"topo_nav.core"},
    }
    for code, want in cases.items():
        (node,) = ast.parse(code).body
        assert set(resolve("topo_nav.core.homing", node)) == want, code
    assert "topo_nav.cli" in graph()["topo_nav.__main__"]
    assert "topo_nav.commands" in graph()["topo_nav.cli"]  # inside a function


def test_a_chain_through_a_lazy_import_is_found(monkeypatch: pytest.MonkeyPatch) -> None:
    fake = {"a": frozenset({"b"}), "b": frozenset({"c", "numpy"}), "c": frozenset({"mcap"})}
    monkeypatch.setattr(sys.modules[__name__], "graph", lambda: fake)
    assert chains("a", lambda n: n == "mcap") == [["a", "b", "c", "mcap"]]
    assert chains("a", lambda n: n in ("c", "numpy")) == [["a", "b", "c"], ["a", "b", "numpy"]]
    assert chains("a", lambda n: n == "rerun") == []


HELP_PROBE = """
import sys
import topo_nav.cli
topo_nav.cli.build_parser().format_help()
bad = sorted(m for m in sys.modules if m in ("cv2", "rerun") or m.startswith("topo_nav.sim"))
print(",".join(bad))
"""


def test_help_imports_no_opencv_viewer_or_simulator() -> None:
    """``topo-nav --help`` builds every subparser; that must stay cheap."""
    out = subprocess.run(
        [sys.executable, "-c", HELP_PROBE], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip() == "", f"building the parser imports {out.stdout.strip()}"


def test_a_new_arrow_fails_until_it_is_allowed(monkeypatch: pytest.MonkeyPatch) -> None:
    """The allowed-list is read as such: core importing mapping is refused."""
    real = graph()
    fake = {**real, "topo_nav.core.homing": real["topo_nav.core.homing"] | {"topo_nav.mapping"}}
    monkeypatch.setattr(sys.modules[__name__], "graph", lambda: fake)
    with pytest.raises(AssertionError, match=r"topo_nav\.core\.homing -> topo_nav\.mapping"):
        test_every_arrow_is_allowed("topo_nav.core.homing")
    monkeypatch.setitem(WINGS, "topo_nav.core", ("topo_nav.mapping",))
    test_every_arrow_is_allowed("topo_nav.core.homing")


MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 100
# Modules still over MAX_MODULE_LINES: module -> why. Strict: delete an entry once mended.
LONG_TODAY: dict[str, str] = {}


@pytest.mark.parametrize(
    "module",
    [
        pytest.param(m, marks=[pytest.mark.xfail(strict=True, reason=LONG_TODAY[m])], id=m)
        if m in LONG_TODAY
        else pytest.param(m, id=m)
        for m in sorted(modules())
    ],
)
def test_a_module_reads_in_one_sitting(module: str) -> None:
    """At most MAX_MODULE_LINES lines a module, MAX_FUNCTION_LINES a function."""
    text = modules()[module].read_text()
    lines = text.count("\n")
    assert lines <= MAX_MODULE_LINES, f"{module} has {lines} lines"
    long = [
        f"{n.name} ({n.end_lineno - n.lineno + 1} lines)"
        for n in ast.walk(ast.parse(text))
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
        and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES
    ]
    assert not long, f"{module}: functions over {MAX_FUNCTION_LINES} lines: {long}"
