"""The documentation site (docs/): its generated references read the code correctly, and
the whole site builds with warnings as errors, as ``bash setup.sh docs`` builds it."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
sys.path.insert(0, str(DOCS / "_ext"))

import mirrorenv_docs as ext  # noqa: E402

PLUGIN_FILES = sorted(p for p in (REPO / "plugins").glob("*/*.py") if not p.name.startswith("_"))


def test01_every_plugin_docstring_has_a_parameter_table():
    assert ext.plugin_folder().resolve() == (REPO / "plugins").resolve()
    for path in PLUGIN_FILES:
        plugin = ext.read_plugin(path)
        assert f"`{plugin.name}`" in plugin.title, (path, plugin.title)
        assert plugin.parameters, f"{path}: no .. pluginparameters:: rows"
        for p in plugin.parameters:
            assert p.name and p.type and p.description, (path, p)
            assert "|" not in p.type, f"{path}: unknown substitution in {p.type!r}"


def test02_defaults_and_flags_as_the_docstrings_state_them():
    by_name = {p.name: p for p in ext.read_plugin(REPO / "plugins/bsdfs/blinnphong.py").parameters}
    assert {k: (v.default, v.differentiable) for k, v in by_name.items()} == {
        "kd": ("0.5", True), "ks": ("0.2", True), "shininess": ("32", True)}
    mirror = {p.name: p for p in ext.read_plugin(REPO / "plugins/integrators/mirror.py").parameters}
    assert mirror["max_depth"].default == "16" and not mirror["max_depth"].differentiable
    assert mirror["hide_emitters"].default == "``false``"
    cube = {p.name: p for p in ext.read_plugin(REPO / "plugins/emitters/cubemap.py").parameters}
    assert cube["data"].differentiable and cube["data"].exposed and cube["data"].default == ""
    assert cube["layout"].default == "``auto``" and cube["to_world"].default == "identity"
    assert cube["scale"].default == "1" and not cube["scale"].differentiable
    glass = {p.name: p for p in ext.read_plugin(REPO / "plugins/bsdfs/glass.py").parameters}
    assert glass["eta"].default == "1.5" and glass["eta"].discontinuous


def test03_find_default_forms():
    assert ext.find_default("Diffuse reflectance. (Default: 0.5)") == "0.5"
    assert ext.find_default("a factor (default 1) and a rotation (default identity)") == "1; identity"
    assert ext.find_default("``opengl`` (default), ``skylibs``") == "``opengl``"
    assert ext.find_default("(Default: 2, measured ~1.7x)") == "2"
    assert ext.find_default("Exclusive with ``data``.") == ""


def test04_parameter_rows_keep_their_cells():
    rows = ext.parse_parameters([
        " * - a, b", "   - float", "   - First line", "     - not a cell: a list item",
        "     second line. (Default: 3)", "   - exposed, differentiable",
        " * - c", "   - string", "   - Only a description."])
    assert [(r.name, r.type, r.flags) for r in rows] == [
        ("a, b", "float", "exposed, differentiable"), ("c", "string", "")]
    assert rows[0].default == "3" and rows[0].description[1] == "- not a cell: a list item"


@pytest.mark.slow
def test05_site_builds_with_warnings_as_errors(tmp_path):
    # The build as `bash setup.sh docs` runs it, into a temporary folder: every page,
    # the generated references, the notebooks from their stored outputs (not executed).
    out = tmp_path / "html"
    r = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                        "-d", str(tmp_path / "doctrees"), str(DOCS), str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-4000:]
    plugins = (out / "plugins.html").read_text()
    for path in PLUGIN_FILES:                   # every plugin file, with a parameter table
        assert f'id="plugin-{path.stem}"' in plugins, path.stem
    assert plugins.count('class="plugin-parameters') >= len(PLUGIN_FILES)
    assert re.search(r"<code[^>]*><span class=\"pre\">shininess</span></code>", plugins)
    from mirrorenv.cli import build_parser
    commands = next(a for a in build_parser()._actions if hasattr(a, "choices") and a.choices).choices
    cli = (out / "cli.html").read_text()
    for name in commands:
        assert f'id="cli-{name}"' in cli, name
    # The notebooks are shown with their stored figures.
    page = (out / "notebooks" / "01_raytracing_vs_envmapping.html").read_text()
    assert page.count("<img") >= 1 and "Ray tracing versus environment mapping" in page
    api = (out / "api.html").read_text()
    assert 'id="mirrorenv.render"' in api and 'id="mirrorenv.forms.mapping.cube_face_uv"' in api
