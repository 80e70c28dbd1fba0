"""The package's shape: no import cycles among the modules of `models/fish2mesh` (imports
inside functions included), and the modules the torch-free peers use stay torch-free."""
from __future__ import annotations

import ast
import os
import subprocess
import sys

PKG = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
ROOT = os.path.abspath(os.path.join(PKG, "..", ".."))


def package_modules() -> dict[str, str]:
    """Dotted name -> path of every module of the package (packages as their `__init__`)."""
    mods = {}
    for dp, dn, fn in os.walk(PKG):
        dn[:] = sorted(d for d in dn if os.path.isfile(os.path.join(dp, d, "__init__.py")))
        for f in fn:
            if f.endswith(".py"):
                p = os.path.join(dp, f)
                name = os.path.relpath(p, ROOT)[:-3].replace(os.sep, ".")
                mods[name.removesuffix(".__init__")] = p
    return mods


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports, at the top or inside any function."""
    mods = package_modules()
    graph = {}
    for name, path in mods.items():
        here = name.split(".") if path.endswith("__init__.py") else name.split(".")[:-1]
        deps = set()
        for node in ast.walk(ast.parse(open(path).read(), path)):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = here[:len(here) - node.level + 1] if node.level else []
                mod = ".".join(base + ([node.module] if node.module else []))
                targets = [mod] + [f"{mod}.{a.name}" for a in node.names]  # `from . import x`: a module
            else:
                continue
            # a package's `__init__` runs no code of its submodules: not an edge
            deps |= {t for t in targets if t in mods and t != name and not mods[t].endswith("__init__.py")}
        graph[name] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph[v]:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_package_has_no_import_cycles():
    g = import_graph()
    assert "models.fish2mesh.train" in g and "models.fish2mesh.official.port" in g
    assert "models.fish2mesh.lens" in g["models.fish2mesh.remap_table"]  # the graph sees imports
    assert cycles(g) == []


def test_the_cycle_check_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_modules_of_the_torch_free_peers_import_no_torch():
    # tests/peers/replay/check_replay.py (numpy, onnx, onnxruntime) imports these
    code = ("import sys; import models.fish2mesh.remap_table, models.fish2mesh.f2mrec, models.fish2mesh.lens, "
            "models.fish2mesh.contract; sys.exit(1 if 'torch' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0
