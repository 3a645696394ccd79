"""The package's import layering (docs: the standards' target layering), read from the source.

Every ``import`` in every touchloc module — at module level and inside functions — is parsed
with ``ast``. An import may only go down the list of layers (lowest first)::

    touchloc (the root: __version__), touchloc.meshes, touchloc.localize, touchloc.envs,
    touchloc.training, touchloc.bench / touchloc.demo, touchloc.cli, touchloc.__main__

``touchloc.meshes.generate`` (the mesh generator) is a tool: only the bench and CLI layers
import it. There is no cycle among touchloc modules. The core (meshes, localize, envs) never
imports torch, stable-baselines3 or Ray, and ``touchloc.localize`` imports neither PyBullet nor
gymnasium.
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import pytest

# (package, rank): an import from rank a to rank b needs b <= a
LAYERS = {
    "touchloc": 0,
    "touchloc.meshes": 1,
    "touchloc.localize": 2,
    "touchloc.envs": 3,
    "touchloc.training": 4,
    "touchloc.bench": 5,
    "touchloc.demo": 5,
    "touchloc.cli": 6,
    "touchloc.__main__": 7,
}
TOOLS = {"touchloc.meshes.generate": 5}  # a tool: importable from this rank up only
CORE = ("touchloc.meshes", "touchloc.localize", "touchloc.envs")
HEAVY = ("torch", "stable_baselines3", "ray")
LOCALIZE_FORBIDDEN = ("pybullet", "pybullet_data", "gymnasium")


def _package_dir(name: str) -> Path:
    spec = importlib.util.find_spec(name)
    assert spec is not None and spec.submodule_search_locations, name
    return Path(next(iter(spec.submodule_search_locations)))


def modules() -> dict[str, Path]:
    """Every touchloc module name -> its source file."""
    out: dict[str, Path] = {}
    roots = [p for p in LAYERS if p != "touchloc.__main__" and p != "touchloc.demo"]
    for pkg in roots:
        root = _package_dir(pkg)
        files = root.glob("*.py") if pkg == "touchloc" else root.rglob("*.py")
        for f in files:
            parts = f.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join((pkg, *parts))] = f
    return out


def imports_of(source: str, module: str, is_package: bool, known: set[str]) -> set[str]:
    """What ``source`` (the text of ``module``) imports anywhere in it: touchloc modules among
    ``known`` (``from pkg import name`` is ``pkg.name`` if that is a module, else ``pkg``) and
    the top-level names of external packages."""
    found: set[str] = set()

    def add(name: str) -> None:
        if name.split(".")[0] != "touchloc":
            found.add(name.split(".")[0])
            return
        while name not in known and "." in name:  # an attribute, not a module
            name = name.rpartition(".")[0]
        found.add(name)

    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for a in node.names:
                add(a.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base[: len(base) - node.level + (1 if is_package else 0)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            for a in node.names:
                sub = f"{prefix}.{a.name}"
                add(sub if sub in known else prefix)
    return found - {module}


def graph(mods: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the modules (touchloc ones, or top-level external packages) it imports."""
    known = set(mods)
    return {name: imports_of(path.read_text(), name, path.name == "__init__.py", known)
            for name, path in mods.items()}


def rank(module: str) -> int:
    if module in TOOLS:
        return TOOLS[module]
    best = max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return LAYERS[best]


def violations(g: dict[str, set[str]]) -> list[str]:
    bad = []
    for src, targets in sorted(g.items()):
        for dst in sorted(targets):
            if dst.startswith("touchloc"):
                if dst in TOOLS and src != dst and rank(src) < TOOLS[dst]:
                    bad.append(f"{src} imports the tool {dst}")
                elif dst not in TOOLS and rank(dst) > rank(src):
                    bad.append(f"{src} imports {dst}, a higher layer")
            elif src.startswith(CORE) and dst in HEAVY:
                bad.append(f"{src} (core) imports {dst}")
            elif src.startswith("touchloc.localize") and dst in LOCALIZE_FORBIDDEN:
                bad.append(f"{src} imports {dst}: localize is pure math")
    return bad


def cycles(g: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[frozenset[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
            if w not in g:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(frozenset(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


@pytest.fixture(scope="module")
def import_graph() -> dict[str, set[str]]:
    return graph(modules())


def test_every_layer_has_modules(import_graph):
    for pkg in ("touchloc.meshes", "touchloc.localize", "touchloc.envs", "touchloc.training",
                "touchloc.bench", "touchloc.demo", "touchloc.cli"):
        assert pkg in import_graph, pkg
    assert "touchloc.meshes.generate" in import_graph


def test_no_import_goes_up(import_graph):
    assert violations(import_graph) == []


def test_no_import_cycle(import_graph):
    assert [sorted(c) for c in cycles(import_graph)] == []


def test_the_checker_sees_a_planted_violation_and_cycle(import_graph):
    """The checks themselves: an env importing training inside a function, and a cycle."""
    known = set(import_graph)
    src = "def f():\n    import touchloc.training.baselines\n"
    planted = imports_of(src, "touchloc.envs.recovery", False, known)
    g = {**import_graph,
         "touchloc.envs.recovery": import_graph["touchloc.envs.recovery"] | planted}
    assert "touchloc.envs.recovery imports touchloc.training.baselines, a higher layer" \
        in violations(g)
    assert imports_of("from . import sim\n", "touchloc.envs.arm", False, known) \
        == {"touchloc.envs.sim"}
    assert imports_of("from touchloc.localize import Localizer\n", "touchloc.envs.x", False,
                      known) == {"touchloc.localize"}
    g = {"touchloc.a": {"touchloc.b"}, "touchloc.b": {"touchloc.a"}}
    assert cycles(g) == [frozenset(g)]
