"""The library's import layering (``mirrorenv/__init__.py``): forms and IO at the
bottom, rendering above, fitting and commands on top. Every ``import`` in every module
(also inside functions) is read with ``ast``; a module that imports from a higher layer
fails the test, as does a module or subpackage no layer names."""

from __future__ import annotations

import ast

from conftest import REPO

LAYERS = {
    0: {"runtime", "data", "plugins"},
    1: {"io", "forms", "geometry"},
    2: {"rendering"},
    3: {"tools", "fitting", "raster", "batch", "viewer"},
    4: {"commands", "cli", "__main__", "__init__"},
}
LAYER_OF = {m: layer for layer, names in LAYERS.items() for m in names}
#: the plugin files are rendering code
PLUGIN_LAYER = 2


def _imports(path, package_parts):
    """Top-level ``mirrorenv`` names imported by ``path`` (relative and absolute)."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level > 0:
            base = list(package_parts)[:len(package_parts) - (node.level - 1)]
            if node.module:
                yield node.lineno, (base + node.module.split("."))[1]
            else:
                for alias in node.names:
                    yield node.lineno, (base + [alias.name])[1]
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "mirrorenv":
            parts = node.module.split(".")
            if len(parts) > 1:
                yield node.lineno, parts[1]
            else:
                for alias in node.names:
                    yield node.lineno, alias.name
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "mirrorenv":
                    yield node.lineno, parts[1] if len(parts) > 1 else "__init__"


def test01_modules_import_only_their_layer_or_below():
    bad, unlayered = [], []
    for path in sorted((REPO / "mirrorenv").rglob("*.py")):
        rel = path.relative_to(REPO).with_suffix("").parts        # ("mirrorenv", "forms", "cube")
        me = rel[1] if len(rel) > 1 else "__init__"
        if me not in LAYER_OF:
            unlayered.append(str(path.relative_to(REPO)))
            continue
        package = rel[:-1]                       # the package the module's relative imports start from
        for line, name in _imports(path, package):
            if name in LAYER_OF and LAYER_OF[name] > LAYER_OF[me]:
                bad.append(f"{path.relative_to(REPO)}:{line}: {me} (layer {LAYER_OF[me]}) imports "
                           f"{name} (layer {LAYER_OF[name]})")
    for path in sorted((REPO / "plugins").rglob("*.py")):
        for line, name in _imports(path, ("plugins",)):
            if name in LAYER_OF and LAYER_OF[name] > PLUGIN_LAYER:
                bad.append(f"{path.relative_to(REPO)}:{line}: a plugin imports {name} "
                           f"(layer {LAYER_OF[name]})")
    assert not unlayered, f"modules no layer names: {unlayered}"
    assert not bad, "\n".join(bad)


def test02_the_check_sees_a_violation(tmp_path):
    """The import reader finds relative, absolute and function-level imports."""
    src = tmp_path / "m.py"
    src.write_text("from .fitting import x\nimport mirrorenv.commands.render\n"
                   "def f():\n    from mirrorenv import raster\n    from ..cli import main\n")
    names = {name for _, name in _imports(src, ("mirrorenv", "forms"))}
    assert {"raster", "commands", "cli"} <= names
