"""The module graph of ``pipeline`` and ``blender_addon`` (DEVELOPERS.md, issue 13), and
the length of their functions (issue 20: none over :data:`MAX_FUNCTION_LINES`).

Imports are read from the source with :mod:`ast` (module-level and function-level
imports alike; nothing is imported), so these tests are fast and see lazy imports too.
"""
from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("pipeline", "blender_addon")
BPY_MODULES = ("bpy", "mathutils", "bmesh")


@dataclass(frozen=True)
class Import:
    """One imported name: ``importer`` imports ``name`` from module ``source`` (``name``
    ``None`` for ``import source``); ``relative``: written with leading dots."""

    importer: str
    source: str
    name: str | None
    relative: bool
    line: int


def module_files(root: Path, packages=PACKAGES) -> dict[str, Path]:
    """Dotted module name → file, for every ``.py`` under ``root/<package>``."""
    mods = {}
    for pkg in packages:
        for p in sorted((root / pkg).rglob("*.py")):
            if "__pycache__" in p.parts:
                continue
            parts = list(p.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = p
    return mods


def read_imports(mods: dict[str, Path]) -> list[Import]:
    """Every import statement of every module (relative ones resolved)."""
    out = []
    for mod, path in mods.items():
        is_pkg = path.name == "__init__.py"
        package = mod.split(".") if is_pkg else mod.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package[:len(package) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                for alias in node.names:
                    out.append(Import(mod, source, alias.name, bool(node.level), node.lineno))
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    out.append(Import(mod, alias.name, None, False, node.lineno))
    return out


def target_module(imp: Import, mods: dict[str, Path]) -> str | None:
    """The project module an import loads (``from pkg import submodule`` → the
    submodule), or ``None`` for third-party modules."""
    if imp.name is not None and f"{imp.source}.{imp.name}" in mods:
        return f"{imp.source}.{imp.name}"
    return imp.source if imp.source in mods else None


def module_graph(mods, imports) -> nx.DiGraph:
    g = nx.DiGraph()
    g.add_nodes_from(mods)
    for imp in imports:
        t = target_module(imp, mods)
        if t is not None and t != imp.importer:
            g.add_edge(imp.importer, t)
    return g


def private_imports(mods, imports) -> list[Import]:
    """Imports of a ``_private`` name (or module) of another project module."""
    out = []
    for imp in imports:
        t = target_module(imp, mods)
        if t is None or t == imp.importer:
            continue
        names = [imp.name] if imp.name is not None else []
        names += t.split(".")[len(imp.source.split(".")) if imp.name is not None else 0:]
        if any(n.startswith("_") and not n.startswith("__") for n in names if n != "*"):
            out.append(imp)
    return out


def subpackage(mod: str) -> str:
    """``pipeline.annotation.gt`` → ``pipeline.annotation``; top-level modules
    (``pipeline.cli``) are their own node."""
    parts = mod.split(".")
    return ".".join(parts[:2])


def subpackage_graph(graph: nx.DiGraph) -> nx.DiGraph:
    g = nx.DiGraph()
    for a, b in graph.edges:
        sa, sb = subpackage(a), subpackage(b)
        # a package's own __init__ importing its parts (or a part importing the
        # package root, pipeline/__init__) is not a dependency between subpackages
        if sa != sb and a != "pipeline" and b != "pipeline":
            g.add_edge(sa, sb)
    return g


def describe_cycles(g: nx.DiGraph, limit: int = 10) -> list[str]:
    return [" -> ".join(c + [c[0]]) for c in sorted(nx.simple_cycles(g), key=len)[:limit]]


@pytest.fixture(scope="module")
def project():
    mods = module_files(REPO)
    imports = read_imports(mods)
    return mods, imports, module_graph(mods, imports)


# --- the checker itself, on a tree made to break every rule -------------------------------
def test_checker_finds_cycles_private_names_and_subpackage_cycles(tmp_path):
    files = {
        "pipeline/__init__.py": "",
        "pipeline/a/__init__.py": "",
        "pipeline/a/x.py": "def f():\n    from ..b.y import _hidden\n",   # function-level
        "pipeline/b/__init__.py": "",
        "pipeline/b/y.py": "from pipeline.a import x\n_hidden = 1\n",
        "pipeline/b/z.py": "from . import y\nimport numpy\n",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    mods = module_files(tmp_path, ("pipeline",))
    imports = read_imports(mods)
    g = module_graph(mods, imports)
    assert set(g.edges) == {("pipeline.a.x", "pipeline.b.y"), ("pipeline.b.y", "pipeline.a.x"),
                            ("pipeline.b.z", "pipeline.b.y")}
    assert describe_cycles(g) in (["pipeline.a.x -> pipeline.b.y -> pipeline.a.x"],
                                  ["pipeline.b.y -> pipeline.a.x -> pipeline.b.y"])
    assert [(i.importer, i.source, i.name) for i in private_imports(mods, imports)] == \
        [("pipeline.a.x", "pipeline.b.y", "_hidden")]
    assert set(subpackage_graph(g).edges) == {("pipeline.a", "pipeline.b"), ("pipeline.b", "pipeline.a")}


# --- the project ---------------------------------------------------------------------------
def test_graph_covers_the_project(project):
    mods, imports, g = project
    assert {"pipeline.core.frames", "pipeline.jobs.runner", "blender_addon.executor", "blender_addon.ir"} <= set(mods)
    assert g.has_edge("pipeline.jobs.runner", "pipeline.jobs.backends")
    assert g.has_edge("blender_addon.executor", "blender_addon.ir")   # the lazy import is counted
    assert g.number_of_edges() > 200


def test_pipeline_never_imports_bpy(project):
    mods, imports, _ = project
    bad = [f"{mods[i.importer].relative_to(REPO)}:{i.line} imports {i.source}" for i in imports
           if i.importer.split(".")[0] == "pipeline" and i.source.split(".")[0] in BPY_MODULES]
    assert not bad, bad


def test_blender_addon_imports_itself_relatively(project):
    mods, imports, _ = project
    bad = [f"{mods[i.importer].relative_to(REPO)}:{i.line} imports {i.source}" for i in imports
           if i.importer.split(".")[0] == "blender_addon" and not i.relative
           and i.source.split(".")[0] == "blender_addon"]
    assert not bad, bad


def test_no_import_cycle_between_modules(project):
    _, _, g = project
    assert nx.is_directed_acyclic_graph(g), describe_cycles(g)


#: Private imports in areas other engineers are changing now (issue 13's planning slice,
#: issue 9's evaluation): each marked test flips to a failure once its area is clean,
#: and then the mark is removed.
KNOWN_PRIVATE: dict = {}


def _areas():
    names = sorted({subpackage(m) for m in module_files(REPO)})
    return [pytest.param(a, marks=pytest.mark.xfail(strict=True, reason=KNOWN_PRIVATE[a])) if a in KNOWN_PRIVATE
            else a for a in names]


@pytest.mark.parametrize("area", _areas())
def test_no_private_name_imported_across_modules(project, area):
    mods, imports, _ = project
    bad = [f"{mods[i.importer].relative_to(REPO)}:{i.line} imports {i.name or i.source} from {i.source}"
           for i in private_imports(mods, imports) if subpackage(i.importer) == area]
    assert not bad, bad


def test_no_import_cycle_between_pipeline_subpackages(project):
    _, _, g = project
    sub = subpackage_graph(g.subgraph([m for m in g if m.startswith("pipeline")]))
    assert nx.is_directed_acyclic_graph(sub), describe_cycles(sub)


#: The floors of ``pipeline`` (README "Architecture"): each may import only the floors
#: listed before it, and every other pipeline package stands on them.
FLOORS = ("pipeline.core", "pipeline.scene", "pipeline.geometry")


def test_floor_packages_import_only_lower_floors(project):
    _, _, g = project
    sub = subpackage_graph(g.subgraph([m for m in g if m.startswith("pipeline")]))
    assert set(FLOORS) <= set(sub), sorted(sub)
    bad = [f"{a} imports {b}" for i, a in enumerate(FLOORS) for b in sub.successors(a)
           if b != a and b not in FLOORS[:i]]
    assert not bad, bad


# --- function length ----------------------------------------------------------------------
#: Longest function (``def`` line to last line, docstring included) in pipeline/ and
#: blender_addon/: a longer one runs several stages that should be functions.
MAX_FUNCTION_LINES = 120


def long_functions(mods: dict[str, Path], limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """``"path:line name (n lines)"`` of every function or method (nested ones too) longer
    than ``limit`` lines, longest first."""
    found = []
    for path in mods.values():
        where = path.relative_to(REPO) if path.is_relative_to(REPO) else path
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    found.append((n, f"{where}:{node.lineno} {node.name} ({n} lines)"))
    return [text for _, text in sorted(found, key=lambda f: -f[0])]


def test_length_checker_counts_every_line_of_nested_functions(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(8))
    (tmp_path / "pipeline").mkdir()
    (tmp_path / "pipeline" / "m.py").write_text(
        f"def short():\n{body}\n\n\nclass C:\n    def method(self):\n        def inner():\n"
        + "\n".join(f"            y{i} = {i}" for i in range(10)) + "\n        return inner\n")
    mods = module_files(tmp_path, ("pipeline",))
    assert long_functions(mods, limit=9) == [f"{tmp_path / 'pipeline' / 'm.py'}:13 method (13 lines)",
                                             f"{tmp_path / 'pipeline' / 'm.py'}:14 inner (11 lines)"]
    assert long_functions(mods, limit=13) == []


def test_no_function_is_over_the_length_limit(project):
    mods, _, _ = project
    offenders = long_functions(mods)
    assert not offenders, f"functions over {MAX_FUNCTION_LINES} lines: {offenders}"
