"""The module graph of regsym/ has no circle (issue 16, item 1).

Every import is counted: those at the top of a module and those inside functions (or under
``if TYPE_CHECKING``), relative ones resolved against the importing module's package, and
``importlib.import_module("...")`` with a literal name. ``from P import x`` counts as an import of
the module ``P.x`` where there is one, else of ``P``. Importing ``P.Q.m`` also imports the
packages ``P`` and ``P.Q`` (their ``__init__``), which count unless they contain the importing
module (a package is imported before any of its own modules).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "regsym"


def modules(root: Path) -> dict[str, tuple[Path, bool]]:
    """{dotted name: (file, is a package)} of every module under ``root`` (a package folder)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (path, is_pkg)
    return out


def import_graph(root: Path) -> dict[str, set[str]]:
    """{module: the modules of ``root``'s package it imports}."""
    mods = modules(root)
    top = root.name

    def known(name: str) -> str | None:  # the module itself, else the longest prefix that is one
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for name, (path, is_pkg) in mods.items():
        package = name if is_pkg else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = package.split(".")
                    base = ".".join(parts[: len(parts) - (node.level - 1)] + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                for a in node.names:
                    targets.add(f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base)
            elif (
                isinstance(node, ast.Call)
                and node.args
                and isinstance(node.args[0], ast.Constant)
                and isinstance(node.args[0].value, str)
                and (
                    getattr(node.func, "attr", None) == "import_module"
                    or getattr(node.func, "id", None) in ("import_module", "__import__")
                )
            ):
                targets.add(node.args[0].value)
        deps = set()
        for t in targets:
            if t.split(".")[0] != top or (m := known(t)) is None:
                continue
            parts = m.split(".")
            for k in range(1, len(parts) + 1):  # the module and the packages above it
                dep = ".".join(parts[:k])
                if k == len(parts) or not (name == dep or name.startswith(dep + ".")):
                    deps.add(dep)
        deps.discard(name)
        graph[name] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (each holds a cycle), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def shortest_cycle(graph: dict[str, set[str]], comp: list[str]) -> list[str]:
    """A shortest cycle through the first module of a component: [m, ..., m]."""
    start, inside = comp[0], set(comp)
    paths, seen = [[start]], {start}
    while paths:
        nxt = []
        for path in paths:
            for w in sorted(graph[path[-1]] & inside):
                if w == start:
                    return path + [start]
                if w not in seen:
                    seen.add(w)
                    nxt.append(path + [w])
        paths = nxt
    return comp


def describe(graph: dict[str, set[str]], comps: list[list[str]]) -> str:
    return "\n".join(f"{len(c)} modules in a circle, e.g. {' -> '.join(shortest_cycle(graph, c))}" for c in comps)


def test_regsym_has_no_import_cycle():
    graph = import_graph(ROOT)
    assert len(graph) > 40 and "regsym.solution.loader" in graph["regsym.cli.solvers"], sorted(graph)
    comps = cycles(graph)
    assert not comps, "import cycles in regsym/:\n" + describe(graph, comps)


def test_a_cycle_through_an_import_inside_a_function_is_found(tmp_path):
    """The check finds a real cycle: one module importing another at its top, the other importing
    it back inside a function through ``from .. import``; without the import back, none."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .sub.b import f\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    return 1\n")
    assert cycles(import_graph(pkg)) == []
    (pkg / "sub" / "b.py").write_text("def f():\n    from .. import a\n    return a\n")
    graph = import_graph(pkg)
    assert graph["pkg.sub.b"] == {"pkg.a"} and "pkg.sub" in graph["pkg.a"]
    assert cycles(graph) == [["pkg.a", "pkg.sub.b"]]


def test_each_lazily_imported_public_name_resolves():
    """``regsym.__all__`` is the lazily imported names, and each is found in the module that
    ``_PUBLIC`` names for it."""
    import importlib

    import regsym

    assert sorted(regsym.__all__) == sorted(regsym._PUBLIC)
    for name, module in regsym._PUBLIC.items():
        assert hasattr(importlib.import_module(module), name), (name, module)


# the layers of the package, in the order data flows through them: each imports only from those before it
LAYERS = ["root", "symbolic", "solution", "closed_loop", "export", "sweep", "cli"]
FACES = {"regsym.__main__", "regsym.model"}  # the entry point, and what a model file imports: they hand names on


def layer_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) >= 2 and parts[1] in LAYERS else "root"


def test_each_layer_imports_only_the_layers_before_it():
    """symbolic never imports a Solution, the solvers never the closed loop, nothing but the CLI
    the command line (in every import, at the top of a module or inside a function)."""
    graph = import_graph(ROOT)
    assert {layer_of(m) for m in graph} == set(LAYERS)
    upward = sorted(
        f"{a} -> {d}"
        for a, deps in graph.items()
        if a not in FACES
        for d in deps
        if LAYERS.index(layer_of(d)) > LAYERS.index(layer_of(a))
    )
    assert upward == []
