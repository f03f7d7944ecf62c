"""Bundled data and scenes by name (mirrorenv.data, `mirrorenv data`), scene files that
find the bundled HDRIs from any folder, and the package (wheel) carrying all of it."""

import fnmatch
import os
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

import mirrorenv
from mirrorenv import data
from mirrorenv.runtime.errors import MirrorenvError
from conftest import REPO, SCENES

HDRIS = ["city", "courtyard", "forest", "interior", "night", "studio", "sunrise", "sunset"]


def test01_hdri_and_scene_by_name():
    assert data.hdris() == HDRIS
    p = data.hdri("courtyard")
    assert p.is_file() and p == data.hdri("courtyard.exr") and p.parent == data.HDRI_DIR
    assert mirrorenv.read_image(p).shape == (512, 1024, 3)
    assert {"teapot", "quiz", "cubemap", "demo", "refraction"} <= set(data.scenes())
    assert data.scene("teapot") == data.scene("teapot.xml") == SCENES.resolve() / "teapot.xml"
    with pytest.raises(MirrorenvError, match=r"hdri 'nope': no bundled HDRI .*courtyard"):
        data.hdri("nope")
    with pytest.raises(MirrorenvError, match=r"scene 'nope': no bundled scene .*teapot"):
        data.scene("nope")
    with pytest.raises(MirrorenvError):
        data.hdri("../hdri/courtyard")          # names, not paths


def test02_find_scene_prefers_files_then_names(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert data.find_scene("teapot") == data.scene("teapot")
    (tmp_path / "teapot").write_text("<scene version='3.0.0'/>")    # a user's own file wins
    assert data.find_scene("teapot") == Path("teapot")
    with pytest.raises(MirrorenvError, match="file not found .*bundled scenes, by name: .*quiz"):
        data.find_scene("sub/teapot.xml")


def _bundled_references():
    """(scene, value) for every file a bundled scene names by default."""
    for xml in sorted(SCENES.glob("*.xml")):
        for value in re.findall(r'value="([^"$]+\.(?:exr|ply|hdr|png|obj))"', xml.read_text()):
            yield xml.name, value


@pytest.mark.parametrize("scene, value", list(_bundled_references()))
def test03_every_file_a_scene_names_is_bundled(scene, value):
    # Resolved as Mitsuba does: the scene's folder, then the package data folder.
    assert (SCENES / value).is_file() or (data.DATA_DIR / value).is_file(), (scene, value)
    assert not value.startswith(".."), f"{scene}: '{value}' leaves the package when installed"


def test04_a_scene_anywhere_finds_bundled_hdris(tmp_path):
    # A scene in an unrelated folder, loaded from a third folder: stock envmap through
    # mirrorenv.load_scene and through plain mi.load_file after `import mirrorenv`.
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "cwd").mkdir()
    scene = tmp_path / "elsewhere" / "s.xml"
    scene.write_text("""<scene version="3.0.0">
        <integrator type="mirror"/>
        <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="8"/>
            <integer name="height" value="8"/></film></sensor>
        <emitter type="envmap"><string name="filename" value="hdri/courtyard.exr"/></emitter>
    </scene>""")
    code = (f"import mirrorenv, mitsuba as mi, numpy as np\n"
            f"a = mirrorenv.render({str(scene)!r}, spp=4, numpy=True, progress=False)\n"
            f"b = np.array(mi.render(mi.load_file({str(scene)!r}), spp=4))\n"
            # mirrorenv.render sums the film in a fixed order (mirrorenv/rendering/determinism.py),
            # mi.render with atomic adds: float32 rounding of the ~100 weighted terms of
            # a pixel, well under 1e-4 relative; a missing HDRI would differ by far more.
            f"assert a.mean() > 0 and np.allclose(a, b, rtol=1e-4, atol=1e-5)\n"
            f"print('ok', a.mean())")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path / "cwd", capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0 and r.stdout.startswith("ok"), r.stderr
    # The HDRI seen through the scene is the bundled file's: the camera sees the sky
    # directly, so the image's mean is the HDRI's mean over the view (positive, finite).
    assert np.isfinite(float(r.stdout.split()[1]))


def test05_mirrorenv_data_lists_with_licences_and_prints_paths(cli, tmp_path):
    r = cli("data", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for name in HDRIS + data.scenes():
        assert re.search(rf"^\s+{name}\s", r.stdout, re.M), name
    assert "CC0" in r.stdout and "BSD-3-Clause" in r.stdout and "polyhaven.com" in r.stdout
    r = cli("data", "courtyard", cwd=tmp_path)
    assert r.returncode == 0 and Path(r.stdout.strip()) == data.hdri("courtyard")
    r = cli("data", "teapot", cwd=tmp_path)
    assert r.returncode == 0 and Path(r.stdout.strip()) == data.scene("teapot")
    r = cli("data", "--folder", cwd=tmp_path)
    assert r.stdout.strip().split(";") == [str(p) for p in data.search_paths()]
    r = cli("data", "nope", cwd=tmp_path)
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "courtyard" in r.stderr


def test06_render_compare_convert_take_names_from_any_folder(cli, tmp_path):
    r = cli("render", "quiz", "-o", tmp_path / "q.exr", "-D", "res=16", "-D", "spp=1", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert mirrorenv.read_image(tmp_path / "q.exr").shape == (16, 16, 3)
    r = cli("convert", "courtyard", "-o", tmp_path / "c.exr", "--to", "cube", "--size", "8", "-q",
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = cli("render", "no_such_scene", "-o", tmp_path / "x.exr", cwd=tmp_path)
    assert r.returncode == 1 and "bundled scenes, by name" in r.stderr


def _package_data_globs():
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    return cfg["package-dir"], cfg["package-data"]


def test07_package_data_covers_every_scene_file():
    # The wheel holds what package-data matches; every file the scenes use must match.
    dirs, globs = _package_data_globs()
    assert dirs.get("mirrorenv.scenes") == "scenes"
    pats = globs["mirrorenv.scenes"]
    needed = [p.relative_to(SCENES).as_posix() for p in SCENES.rglob("*")
              if p.is_file() and p.suffix in (".xml", ".ply", ".exr", ".md")]
    missing = [n for n in needed if not any(fnmatch.fnmatch(n, g) for g in pats)]
    assert not missing, missing
    assert any(fnmatch.fnmatch("courtyard.exr", g) for g in globs["mirrorenv.data.hdri"])


def test08_wheel_carries_scenes_and_data(tmp_path):
    # Building needs the declared build backend (setuptools >= 77, fetched by pip into
    # an isolated environment): skipped where pip cannot get it (offline).
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps", "-q",
                        "-w", str(tmp_path)], capture_output=True, text=True, timeout=600)
    wheels = list(tmp_path.glob("mirrorenv-*.whl"))
    if r.returncode != 0 or not wheels:
        pytest.skip(f"could not build a wheel here: {r.stderr.strip().splitlines()[-1:]} ")
    names = set(zipfile.ZipFile(wheels[0]).namelist())
    for xml in SCENES.glob("*.xml"):
        assert f"mirrorenv/scenes/{xml.name}" in names
    for _, value in _bundled_references():
        assert f"mirrorenv/scenes/{value}" in names or f"mirrorenv/data/{value}" in names, value
    assert {f"mirrorenv/data/hdri/{h}.exr" for h in HDRIS} <= names
    assert "mirrorenv/data/hdri/license.txt" in names
    # Installed from the wheel alone (not the repository), bundled scenes render by name
    # from an empty folder: the XML, meshes, cube and sphere maps and HDRIs all came along.
    target, fresh = tmp_path / "site", tmp_path / "fresh"
    fresh.mkdir()
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                        str(target), str(wheels[0])], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    code = ("import mirrorenv, pathlib\n"
            f"assert pathlib.Path(mirrorenv.__file__).is_relative_to({str(target)!r})\n"
            "for name in ('cubemap', 'capture_relight', 'refraction', 'teapot'):\n"
            "    img = mirrorenv.render(name, defines={'res': 8, 'spp': 1}, numpy=True, progress=False)\n"
            "    assert img.mean() > 0, name\n"
            "print('ok')")
    env = {**os.environ, "PYTHONPATH": str(target)}
    r = subprocess.run([sys.executable, "-c", code], cwd=fresh, env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test09_a_scene_anywhere_finds_the_bundled_meshes_and_envmaps(tmp_path, variant_llvm_ad_rgb):
    # The bundled scenes' files resolve too: a mesh and a cube map by their scene-relative
    # names, with mirrorenv's cubemap emitter.
    scene = tmp_path / "mine.xml"
    scene.write_text("""<scene version="3.0.0">
        <integrator type="mirror"/>
        <sensor type="perspective"><transform name="to_world">
            <lookat origin="0, 1, 8" target="0, 1, 0" up="0, 1, 0"/></transform>
            <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/></film></sensor>
        <emitter type="cubemap"><string name="filename" value="envmaps/courtyard_cross.exr"/></emitter>
        <shape type="ply"><string name="filename" value="meshes/teapot.ply"/></shape>
    </scene>""")
    s = mirrorenv.load_scene(scene)
    assert len(s.shapes()) == 1 and s.environment() is not None
    assert mirrorenv.render(s, spp=2, numpy=True, progress=False).mean() > 0
