"""The package's import structure, read from the source (ast) without importing it:
jilc's internal imports (lazy ones inside functions included) name modules that
exist and form no circle, only
jilc/app (and the entry points) sees Hydra, OmegaConf or jilc.app, and no module
imports another module's private names."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "jilc"
CONFIG_LIBRARIES = ("hydra", "omegaconf")
# Entry points besides the ``__main__.py`` files, which may start the app.
ENTRY_POINTS = {"jilc.report"}
# The bench's UR5 row runs the +experiment=ur5_sines preset, composed as the app
# composes it (jilc/bench is tooling at the top: nothing in jilc imports it).
APP_USERS = {"jilc.bench.throughput"}


def _modules() -> dict:
    """{dotted name: path} of every module of jilc (a package by its __init__.py)."""
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str) -> list:
    """(imported module, imported names) of every import statement of module ``name``,
    anywhere in it (functions' bodies too); relative imports resolved."""
    path = MODULES[name]
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, ()) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            target = ".".join(base + ([node.module] if node.module else []))
            out.append((target, tuple(a.name for a in node.names)))
    return out


def _internal_edges(name: str) -> set:
    """The jilc modules that module ``name`` imports (``from pkg import sub``: the submodule)."""
    edges = set()
    for target, names in _imports(name):
        subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES]
        edges |= set(subs) or ({target} if target in MODULES else set())
        if subs and len(subs) < len(names) and target in MODULES:
            edges.add(target)  # names of the package itself besides its submodules
    return edges - {name}


def _cycle(graph: dict) -> list | None:
    """One circle of ``graph`` (a list of nodes), or None."""
    state, stack = {}, []

    def visit(v):
        state[v] = "open"
        stack.append(v)
        for w in sorted(graph[v]):
            if state.get(w) == "open":
                return stack[stack.index(w):] + [w]
            if w not in state:
                found = visit(w)
                if found:
                    return found
        state[v] = "done"
        stack.pop()
        return None

    for v in sorted(graph):
        if v not in state:
            found = visit(v)
            if found:
                return found
    return None


def test_the_parser_sees_lazy_and_relative_imports():
    edges = _internal_edges("jilc.engine.loop")
    assert {"jilc.engine.planner", "jilc.engine.batch", "jilc.engine.executors"} <= edges
    assert "jilc.app.experiment" in _internal_edges("jilc.bench.throughput")  # inside a function
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_every_internal_import_names_a_module():
    """A relative import resolves to a jilc module (or to modules of a folder without
    an __init__.py): a module moved to another package keeps no import of a sibling
    it no longer has."""
    missing = []
    for name in MODULES:
        for target, names in _imports(name):
            if target.split(".")[0] != "jilc" or target in MODULES:
                continue
            folder = ROOT.joinpath(*target.split("."))
            if not (folder.is_dir() and names and all(f"{target}.{n}" in MODULES for n in names)):
                missing.append(f"{name}: {target} {names}")
    assert missing == []


def test_the_internal_imports_form_no_circle():
    graph = {name: _internal_edges(name) for name in MODULES}
    assert sum(map(len, graph.values())) > 200
    assert _cycle(graph) is None


def test_only_the_app_and_the_entry_points_see_hydra_and_the_app():
    offenders = []
    for name in MODULES:
        if name.startswith("jilc.app") or name.endswith("__main__") or name in ENTRY_POINTS | APP_USERS:
            continue
        for target, _ in _imports(name):
            if target.split(".")[0] in CONFIG_LIBRARIES or target == "jilc.app" or target.startswith("jilc.app."):
                offenders.append(f"{name} imports {target}")
    assert offenders == []


def test_no_module_imports_a_private_name_of_another():
    """``from m import _x`` is refused across modules; a package's private modules
    (``_linalg``, ``_common``) and their members serve that package's modules."""
    offenders = []
    for name in MODULES:
        for target, names in _imports(name):
            if not target.startswith("jilc"):
                continue
            private_module = target.rsplit(".", 1)[-1].startswith("_")
            same_package = target.rsplit(".", 1)[0] == name.rsplit(".", 1)[0] or target.rsplit(".", 1)[0] == name
            for n in names:
                if not n.startswith("_") or f"{target}.{n}" in MODULES:
                    continue  # a public name, or a (private) submodule
                if private_module and same_package:
                    continue
                offenders.append(f"{name}: from {target} import {n}")
    assert offenders == []
