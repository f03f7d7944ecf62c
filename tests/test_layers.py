"""The library's layers, keyed by folder (``mirrorenv/__init__.py``): runtime and data at
the bottom, then io/forms/geometry, rendering (with ``plugins/``), the tools, fitting,
raster and batch, and the commands on top.

Every ``import`` of every module (also inside functions) is read with ``ast`` and
resolved to the module it loads (``from ..forms import get`` loads ``mirrorenv.forms``,
``from . import mapping`` loads ``mirrorenv.forms.mapping``). A module that imports from
a higher layer fails, as does a folder no layer names, and so does any cycle in the
graph of modules, within a layer too (a function-level import closing a cycle is still
a cycle: it only hides it until the function runs)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from conftest import REPO

LAYERS = {
    0: {"runtime", "data"},
    1: {"io", "forms", "geometry"},
    2: {"rendering", "plugins"},
    3: {"tools", "fitting", "raster", "batch", "viewer"},
    4: {"commands", "cli", "__main__", "__init__"},
}
LAYER_OF = {m: layer for layer, names in LAYERS.items() for m in names}


def module_files(root: Path = REPO) -> dict[str, Path]:
    """``{"mirrorenv.forms.cube": path, "mirrorenv.forms": .../__init__.py,
    "plugins.emitters.cubemap": path, ...}``"""
    out = {}
    for top in ("mirrorenv", "plugins"):
        for path in sorted((root / top).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def imports(name: str, path: Path, modules) -> list[tuple[int, str]]:
    """``(line, module)`` for every import of the project's own modules in ``path``
    (module ``name``), function-level ones included, each resolved to the module it
    loads: a submodule when the imported name is one, else the package."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + (node.module.split(".") if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.append((node.lineno, sub if sub in modules else target))
        elif isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
    # Loading a.b.c runs a/__init__ and a/b/__init__ first: an import from outside a
    # package depends on the package's __init__ too (where cycles often close).
    # (Not the top package's: ``mirrorenv/__init__`` is the public face, loaded first
    # by whatever imports any of it.)
    loaded = []
    for line, m in found:
        loaded.append((line, m))
        parts = m.split(".")
        for k in range(2, len(parts)):
            anc = ".".join(parts[:k])
            if not name.startswith(anc + "."):
                loaded.append((line, anc))
    return [(line, m) for line, m in loaded if m in modules and m != name]


def layer_of(name: str) -> int | None:
    """The layer of module ``name`` (its folder under ``mirrorenv/``, or ``plugins``)."""
    parts = name.split(".")
    if parts[0] == "plugins":
        return LAYER_OF["plugins"]
    key = parts[1] if len(parts) > 1 else "__init__"
    return LAYER_OF.get(key)


def graph(root: Path = REPO) -> dict[str, dict[str, int]]:
    """``{module: {imported module: line}}``."""
    modules = module_files(root)
    return {name: {m: line for line, m in reversed(imports(name, path, modules))}
            for name, path in modules.items()}


def cycles(g: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan 1972), each
    with one cycle through it spelled out: ``[a, b, ..., a]``."""
    index, low, stack, on, comps = {}, {}, [], set(), []

    def visit(v):                           # iterative-enough: the graph is ~120 nodes
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g[v]:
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
                comps.append(comp)

    for v in sorted(g):
        if v not in index:
            visit(v)
    out = []
    for comp in comps:                      # one cycle: walk inside the component
        start = min(comp)
        path, seen, v = [start], {start}, start
        while True:
            v = min(w for w in g[v] if w in comp)
            path.append(v)
            if v in seen:
                break
            seen.add(v)
        out.append(path[path.index(v):])
    return out


def test01_modules_import_only_their_layer_or_below():
    g, modules = graph(), module_files()
    unlayered = sorted(str(p.relative_to(REPO)) for n, p in modules.items() if layer_of(n) is None)
    bad = [f"{modules[a].relative_to(REPO)}:{line}: {a} (layer {layer_of(a)}) imports {b} "
           f"(layer {layer_of(b)})"
           for a, targets in sorted(g.items()) for b, line in sorted(targets.items())
           if None not in (layer_of(a), layer_of(b)) and layer_of(b) > layer_of(a)]
    assert not unlayered, f"modules no layer names: {unlayered}"
    assert not bad, "\n".join(bad)


def test02_no_import_cycle():
    """Across and within layers: the module graph is acyclic."""
    g, modules = graph(), module_files()
    found = cycles(g)
    lines = [" -> ".join(c) + "\n    " + ", ".join(
                 f"{modules[a].relative_to(REPO)}:{g[a][b]}" for a, b in zip(c, c[1:]))
             for c in found]
    assert not found, "import cycles:\n" + "\n".join(lines)


def test03_the_reader_sees_every_kind_of_import(tmp_path):
    """Relative, absolute and function-level imports, resolved to submodules or
    packages; and the cycle finder finds a cycle a function-level import closes."""
    pkg = tmp_path / "mirrorenv"
    (pkg / "forms").mkdir(parents=True)
    (pkg / "fitting").mkdir()
    for f in ("__init__.py", "cli.py", "forms/__init__.py", "forms/mapping.py",
              "fitting/__init__.py"):
        (pkg / f).write_text("")
    (pkg / "forms" / "cube.py").write_text(
        "from . import mapping\nfrom ..fitting import x\nimport mirrorenv.cli\n"
        "def f():\n    from mirrorenv.forms import get\n")
    (pkg / "forms" / "mapping.py").write_text("def g():\n    from .cube import h\n")
    (tmp_path / "plugins").mkdir()
    g = graph(tmp_path)
    assert set(g["mirrorenv.forms.cube"]) == {"mirrorenv.forms.mapping", "mirrorenv.fitting",
                                              "mirrorenv.cli", "mirrorenv.forms"}
    # a module outside a package depends on its __init__ as well
    (pkg / "cli.py").write_text("from .forms.mapping import g\n")
    assert set(graph(tmp_path)["mirrorenv.cli"]) == {"mirrorenv.forms", "mirrorenv.forms.mapping"}
    assert cycles(g) == [["mirrorenv.forms.cube", "mirrorenv.forms.mapping",
                          "mirrorenv.forms.cube"]]
    assert layer_of("mirrorenv.forms.cube") == 1 and layer_of("mirrorenv.fitting") == 3


#: What a function may import: the variant-dependent modules, and optional or slow
#: dependencies (everything else is imported at the top of the module).
LAZY = {"mitsuba", "drjit", "moderngl", "dask", "distributed", "PIL", "matplotlib", "tomllib",
        "tomli", "resource", "IPython", "jupytext", "websockets", "py360convert", "aiohttp",
        "anywidget"}


def test04_project_imports_are_at_the_top():
    """Function-level imports only for mitsuba/drjit and optional or slow dependencies
    (``LAZY``; the installed scenes folder ``mirrorenv.scenes`` is package data)."""
    bad = []
    for path in sorted((REPO / "mirrorenv").rglob("*.py")) + sorted((REPO / "plugins").rglob("*.py")):
        tree = ast.parse(path.read_text())
        for func in ast.walk(tree):
            if not isinstance(func, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(func):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    names = ["." * node.level + (node.module or "")]
                else:
                    continue
                for name in names:
                    if name.split(".")[0] not in LAZY and name != "mirrorenv.scenes":
                        bad.append(f"{path.relative_to(REPO)}:{node.lineno}: {name}")
    assert not bad, "imports inside functions (move them to the top of the module):\n" + \
        "\n".join(sorted(set(bad)))


def test05_import_mirrorenv_loads_no_optional_dependency():
    """``import mirrorenv`` (every command's start) loads none of the optional extras:
    each costs start-up (aiohttp and anywidget with IPython were 0.8 s of a 1.7 s
    command) and must not be needed by a command that does not use it."""
    optional = ("aiohttp", "anywidget", "ipywidgets", "IPython", "moderngl", "dask",
                "distributed", "matplotlib", "jupytext")
    code = ("import sys, mirrorenv, mirrorenv.cli; "
            f"print(' '.join(m for m in {optional!r} if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "", f"import mirrorenv loaded: {r.stdout.strip()}"
