"""`mirrorenv mitsuba`: Mitsuba's own command line with mirrorenv's plugins, as a
subprocess, on real plugin scenes; compared with Mitsuba's C++ `mitsuba` executable
where the two can both render a scene."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mirrorenv
from mirrorenv.io.images import read_image
from conftest import SCENES

# A scene of two sensors (8x6 and 5x4) with a mirrorenv plugin (the `mirror`
# integrator) and a stock envmap naming a bundled HDRI by its resolver name.
TWO_SENSORS = """<scene version="3.0.0">
    <default name="spp" value="2"/>
    <default name="integrator" value="mirror"/>
    <integrator type="$integrator"/>
    <sensor type="perspective">
        <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="6"/></film>
    </sensor>
    <sensor type="perspective">
        <transform name="to_world"><lookat origin="4, 0, 0" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="5"/><integer name="height" value="4"/></film>
    </sensor>
    <emitter type="envmap"><string name="filename" value="hdri/courtyard.exr"/></emitter>
    <shape type="ply"><string name="filename" value="extra_mesh.ply"/>
        <bsdf type="conductor"><string name="material" value="none"/></bsdf></shape>
</scene>
"""


def mitsuba_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "mirrorenv", "mitsuba", *map(str, args)],
                          cwd=cwd, capture_output=True, text=True, timeout=600)


@pytest.fixture
def two_sensors(tmp_path):
    """The two-sensor scene in tmp/scene/, its mesh in tmp/meshes/ (found only via -a)."""
    (tmp_path / "scene").mkdir()
    (tmp_path / "meshes").mkdir()
    shutil.copy(SCENES / "meshes" / "teapot.ply", tmp_path / "meshes" / "extra_mesh.ply")
    path = tmp_path / "scene" / "two.xml"
    path.write_text(TWO_SENSORS)
    return path


def test01_teapot_with_mitsubas_flags_matches_mirrorenv_render(tmp_path):
    # -o out.png writes out.exr, as `mitsuba` does (the film's format decides).
    r = mitsuba_cli(SCENES / "teapot.xml", "-D", "res=24", "-D", "height=18", "-D", "spp=4",
                    "-t", "2", "-o", "out.png", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.exr"]
    assert "Developing" in r.stdout + r.stderr and 'Wrote "out.exr"' in r.stdout + r.stderr  # Info log
    img = read_image(tmp_path / "out.exr")
    # The same scene, sampler and seed 0 through the Python API: the same estimator and
    # samples. hdrfilm stores half floats (11-bit mantissa: relative rounding <= 2^-11
    # = 4.9e-4), so equal to within 1e-3 relative.
    # The CLI's variant is the default one; name it, as earlier tests may have left another.
    ref = mirrorenv.render(SCENES / "teapot.xml", defines={"res": 24, "height": 18, "spp": 4},
                           variant=mirrorenv.DEFAULT_VARIANT,
                           numpy=True, progress=False)
    assert img.shape == ref.shape == (18, 24, 3)
    assert np.allclose(img, ref, rtol=1e-3, atol=1e-6)
    assert not np.allclose(img, 0)


def test02_default_name_sensor_and_search_path(two_sensors, tmp_path):
    folder = two_sensors.parent
    # Without -a the mesh is not found: the error is one line, exit 1, no file.
    r = mitsuba_cli(two_sensors, cwd=tmp_path)
    assert r.returncode == 1 and "extra_mesh.ply" in r.stderr
    assert r.stderr.strip().count("\n") == 0 and r.stderr.startswith("mirrorenv mitsuba: error:")
    # Default output: the scene file's name with .exr, beside it; -s 1 the second sensor.
    r = mitsuba_cli(two_sensors, "-a", tmp_path / "meshes", "-s", "1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = folder / "two.exr"
    assert read_image(out).shape == (4, 5, 3)
    # -D reaches the scene ($integrator), -v raises the log level to Debug.
    r = mitsuba_cli(two_sensors, "-a", f"{tmp_path / 'meshes'};{tmp_path}", "-D", "integrator=path",
                    "-o", tmp_path / "p", "-v", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert read_image(tmp_path / "p.exr").shape == (6, 8, 3)
    assert "DEBUG" in r.stdout + r.stderr


def test03_bundled_scenes_by_name_write_to_the_working_folder(tmp_path):
    # Several scenes in one call render one after the other, as with `mitsuba`, each
    # with the same -D values (both scenes declare res and spp).
    r = mitsuba_cli("quiz", "demo", "-D", "res=16", "-D", "spp=1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.exr", "quiz.exr"]
    assert read_image(tmp_path / "quiz.exr").shape == read_image(tmp_path / "demo.exr").shape == (16, 16, 3)


@pytest.mark.parametrize("args, says", [
    (["-D", "nonsense=1"], "unused parameters"),
    (["-D", "novalue"], "expected NAME=VALUE"),
    (["-s", "7"], "sensor index 7 is out of bounds"),
    (["-m", "no_such_variant"], "unknown Mitsuba variant"),
    (["-o", "missing_folder/x.exr"], "does not exist"),
])
def test04_bad_input_is_one_line(tmp_path, args, says):
    r = mitsuba_cli("quiz", "-D", "res=8", "-D", "spp=1", *args, cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert says in r.stderr and r.stderr.strip().count("\n") == 0, r.stderr
    assert not list(tmp_path.glob("*.exr"))


def _mitsuba_executable():
    exe = Path(shutil.which("mitsuba", path=str(Path(sys.executable).parent)) or "")
    return exe if exe.is_file() else None


def test05_plain_mitsuba_cannot_see_python_plugins_mirrorenv_mitsuba_can(tmp_path):
    exe = _mitsuba_executable()
    if exe is None:
        pytest.skip("Mitsuba's `mitsuba` command is not installed beside this Python")
    env = dict(os.environ)   # mirrorenv's import chose a usable LLVM for the executable too
    r = subprocess.run([str(exe), str(SCENES / "cubemap.xml"), "-m", "llvm_ad_rgb", "-D", "res=8",
                        "-D", "spp=1", "-o", str(tmp_path / "plain")], capture_output=True,
                       text=True, env=env, timeout=600)
    assert r.returncode != 0 and not (tmp_path / "plain.exr").exists()
    assert 'not found' in r.stdout + r.stderr
    # A stock-only scene renders with both, to the same image (same sampler, seed 0).
    demo = ["-D", "res=12", "-D", "spp=2", "-m", "llvm_ad_rgb", "-a", mirrorenv.data.DATA_DIR]
    r1 = subprocess.run([str(exe), str(SCENES / "demo.xml"), *map(str, demo), "-o",
                         str(tmp_path / "cpp")], capture_output=True, text=True, env=env, timeout=600)
    assert r1.returncode == 0, r1.stdout + r1.stderr
    r2 = mitsuba_cli(SCENES / "demo.xml", *demo, "-o", tmp_path / "py", cwd=tmp_path)
    assert r2.returncode == 0, r2.stderr
    a, b = read_image(tmp_path / "cpp.exr"), read_image(tmp_path / "py.exr")
    # Same sampler, seed and half-float film: equal up to the atomic splats' rounding.
    assert a.shape == b.shape == (12, 12, 3)
    assert np.allclose(a, b, rtol=1e-3, atol=1e-6)


def test06_the_films_format_picks_the_extension(tmp_path):
    # hdrfilm file_format="pfm": `-o x.png` writes x.pfm (Mitsuba's own PFM writer), which
    # mirrorenv's PFM reader reads back as the image the API renders.
    xml = (SCENES / "demo.xml").read_text().replace(
        '<film type="hdrfilm">', '<film type="hdrfilm"><string name="file_format" value="pfm"/>'
                                 '<string name="component_format" value="float32"/>')
    (tmp_path / "demo_pfm.xml").write_text(xml)
    r = mitsuba_cli(tmp_path / "demo_pfm.xml", "-D", "res=12", "-D", "spp=2", "-o", "x.png", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo_pfm.xml", "x.pfm"]
    ref = mirrorenv.render(tmp_path / "demo_pfm.xml", defines={"res": 12, "spp": 2}, numpy=True,
                           variant=mirrorenv.DEFAULT_VARIANT,
                           progress=False)
    # float32 film: equal up to the film's atomic splats (float rounding).
    # ref by mirrorenv.render (film summed in a fixed order), x.pfm by mi.render (atomic
    # adds): float32 rounding of a pixel's ~100 weighted terms, well under 1e-4 relative.
    assert np.allclose(read_image(tmp_path / "x.pfm"), ref, rtol=1e-4, atol=1e-5)
