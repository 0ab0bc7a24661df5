"""The rooms of the code base and what each may import (README, "Layout"), checked on the source.

``gridnav_env`` <- ``agents`` <- ``attacks`` <- ``gridnav`` (the application layer): a package imports only
from itself and the rooms to its left; ``gridnav_env`` never imports torch or Stable-Baselines3, and only
``gridnav_env.plotting`` imports matplotlib. Imports stand at the top of a module, and there are no cycles.

Inside ``gridnav`` the same holds for its rooms (docs/architecture.md): ``gridnav.run`` <- ``gridnav.studies`` <-
``gridnav.explore`` <- ``gridnav.cli``, with ``gridnav.cli.settings`` (the torch-free settings every room reads) the
one module of the command line below them all.
"""

from __future__ import annotations

import ast
import fnmatch
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("gridnav_env", "agents", "attacks", "gridnav")
ALLOWED = {room: set(ROOMS[: i + 1]) for i, room in enumerate(ROOMS)}

#: The rooms of the application (``gridnav``), each importing only from itself and those to its left, and the
#: module every one of them may read (the settings' fields and defaults, without torch).
APP_ROOMS = ("gridnav.run", "gridnav.studies", "gridnav.explore", "gridnav.cli")
APP_SHARED = "gridnav.cli.settings"


def _modules() -> dict[str, Path]:
    out = {}
    for room in ROOMS:
        for path in sorted((ROOT / room).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, ast.AST]]:
    """Absolute names of everything ``name`` imports, with the import nodes."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            found.append((module, node))
            # ``from . import x`` and ``from pkg import submodule`` import modules too.
            found += [(f"{module}.{alias.name}", node) for alias in node.names if f"{module}.{alias.name}" in MODULES]
    return found


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_go_one_way(name):
    room = name.split(".")[0]
    for imported, _ in _imports(name, MODULES[name]):
        top = imported.split(".")[0]
        if top in ROOMS:
            assert top in ALLOWED[room], f"{name} imports {imported}: {room} may import only {sorted(ALLOWED[room])}"
        if room == "gridnav_env":
            assert top not in ("torch", "stable_baselines3"), f"{name} imports {imported}"
            if top == "matplotlib":
                assert name == "gridnav_env.plotting", f"{name} imports matplotlib (only gridnav_env.plotting may)"


def _app_room(name: str) -> str | None:
    """The room of ``gridnav`` that module ``name`` belongs to (None: the package's face, or outside it)."""
    return next((room for room in APP_ROOMS if name == room or name.startswith(room + ".")), None)


def test_every_module_of_the_application_is_in_a_room():
    loose = [name for name in MODULES if name.split(".")[0] == "gridnav" and _app_room(name) is None
             and name not in ("gridnav", "gridnav.__main__")]
    assert loose == [], f"modules of gridnav outside its rooms {APP_ROOMS}: {loose}"


@pytest.mark.parametrize("name", sorted(n for n in MODULES if _app_room(n)))
def test_the_application_rooms_import_one_way(name):
    room = _app_room(name)
    allowed = APP_ROOMS[: APP_ROOMS.index(room) + 1]
    for imported, _ in _imports(name, MODULES[name]):
        if imported == "gridnav" or (imported.startswith("gridnav.") and _app_room(imported) is None):
            pytest.fail(f"{name} imports {imported}, the application's face: import the module itself")
        target = _app_room(imported)
        if target is None or imported == APP_SHARED or imported.startswith(APP_SHARED + "."):
            continue
        assert target in allowed, f"{name} imports {imported}: {room} may import only {list(allowed)}"
    if name == APP_SHARED:
        assert {m.split(".")[0] for m, _ in _imports(name, MODULES[name])} <= {"gridnav_env", "agents", "attacks",
                                                                                "__future__", "json", "re",
                                                                                "dataclasses", "typing"}


def test_the_application_faces_name_every_module():
    for face in ("gridnav", *APP_ROOMS):
        doc = ast.get_docstring(ast.parse(MODULES[face].read_text())) or ""
        for name in MODULES:
            if _app_room(name) and name.startswith(face + ".") and name.count(".") == face.count(".") + 1:
                assert name.rpartition(".")[2] in doc, f"{face}'s docstring does not name {name}"
    doc = (ROOT / "docs" / "architecture.md").read_text()
    for name in MODULES:
        if _app_room(name) and name not in APP_ROOMS:
            assert name in doc, f"docs/architecture.md does not name {name}"


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_stand_at_the_top_of_the_module(name):
    """Except where a comment ``# deferred: why`` says why (a heavy import only one rarely used path needs).

    An import in a module-level ``try`` (an optional or platform module with a fallback) is at the top too.
    """
    source = MODULES[name].read_text()
    lines = source.splitlines()
    tree = ast.parse(source)
    top_level = {id(node) for node in tree.body}
    for node in tree.body:
        if isinstance(node, ast.Try):
            top_level |= {id(inner) for inner in node.body}
    inner = [node.lineno for node in ast.walk(tree)
             if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in top_level
             and "# deferred: " not in lines[node.lineno - 1]]
    assert inner == [], f"{name}: imports inside functions or blocks at lines {inner}"


def test_the_deferred_imports_are_the_human_window_and_the_commands():
    """The human window's matplotlib, and the commands the ``gridnav`` parser runs (torch, SB3: not for --help)."""
    deferred = [(name, line.strip()) for name, path in MODULES.items()
                for line in path.read_text().splitlines() if "# deferred: " in line]
    assert sorted((name, line.split("#")[0].strip()) for name, line in deferred) == [
        ("gridnav.cli.parser", "from . import commands"), ("gridnav_env.env", "from .plotting import MapViewer")]


def test_no_import_cycles():
    graph = {name: {m for m, _ in _imports(name, path) if m in MODULES and m != name}
             for name, path in MODULES.items()}
    # A package's __init__ importing its own submodules is how packages are built, not a cycle.
    for name in graph:
        graph[name] = {m for m in graph[name] if not m.startswith(name + ".")}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt):] + [nxt]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name)


def test_only_the_four_rooms_are_installed():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = config["tool"]["setuptools"]["packages"]["find"]["include"]
    for package in ("gridnav_env", "agents", "attacks", "gridnav", *APP_ROOMS):
        assert any(fnmatch.fnmatch(package, p) for p in patterns), package
    for package in ("benchmarks", "tests", "examples"):
        assert not any(fnmatch.fnmatch(package, p) for p in patterns), package
    assert config["project"]["scripts"]["gridnav"] == "gridnav.cli:main"


def test_libraries_hold_no_argument_parsing():
    for name, path in MODULES.items():
        if name.split(".")[0] != "gridnav":
            assert "argparse" not in {m for m, _ in _imports(name, path)}, f"{name} parses arguments"


def _private_names_of_other_rooms(name: str, path: Path) -> list[str]:
    """``module._name`` for every private name (a leading underscore) of another room that ``name`` imports
    (``from pkg.mod import _name``) or reads (``pkg.mod._name``, the module imported as ``pkg.mod``)."""
    room = name.split(".")[0]
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and not node.level and node.module:
            top = node.module.split(".")[0]
            if top in ROOMS and top != room:
                found += [f"{node.module}.{a.name}" for a in node.names if a.name.startswith("_")]
        elif isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            parts, value = [node.attr], node.value
            while isinstance(value, ast.Attribute):
                parts.append(value.attr)
                value = value.value
            if isinstance(value, ast.Name) and value.id in ROOMS and value.id != room:
                found.append(".".join([value.id, *reversed(parts)]))
    return found


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_room_uses_another_rooms_private_names(name):
    """A room reaches another only through its public names (no leading underscore): what a module keeps
    private may change without breaking the rooms above it."""
    assert _private_names_of_other_rooms(name, MODULES[name]) == [], f"{name} uses private names of another room"


def test_the_private_name_check_sees_both_spellings(tmp_path):
    path = tmp_path / "probe.py"
    path.write_text("import agents.vi_kernel\nfrom agents.vi_kernel import LANES, _POOL\n"
                    "from .vin import _private_of_its_own_room\nx = agents.vi_kernel._block_arrays\n")
    assert _private_names_of_other_rooms("attacks.probe", path) == [
        "agents.vi_kernel._POOL", "agents.vi_kernel._block_arrays"]
    assert _private_names_of_other_rooms("agents.probe", path) == []
