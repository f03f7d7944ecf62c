"""`mirrorenv render` as a subprocess: outputs by extension, and bad input."""

import drjit as dr
import numpy as np
import pytest

from conftest import SCENES

DEMO = SCENES / "demo.xml"


@pytest.mark.parametrize("ext", [".exr", ".png", ".npy"])
def test01_render_writes_each_format(cli, tmp_path, ext):
    out = tmp_path / f"demo{ext}"
    res = cli("render", DEMO, "-o", out, "-D", "res=24", "--spp", "2", "-t", "2")
    assert res.returncode == 0, res.stderr
    assert out.is_file()
    assert "rendered 24x24 at 2 spp in" in res.stdout
    from mirrorenv.io.images import read_image
    img = read_image(out)
    assert img.shape == (24, 24, 3)
    assert np.all(np.isfinite(img)) and img.min() >= 0 and img.max() > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]   # no temporary left


def test02_same_seed_same_image_other_seed_other_noise(cli, tmp_path):
    a, b, c = (tmp_path / f"{n}.npy" for n in "abc")
    for out, seed in ((a, 1), (b, 1), (c, 2)):
        assert cli("render", DEMO, "-o", out, "-D", "res=16", "--spp", "1", "--seed", seed, "-q").returncode == 0
    # Same seed, same samples, and the film sums them in a fixed order
    # (mirrorenv/rendering/determinism.py): the same bits.
    assert np.array_equal(np.load(a), np.load(b))
    assert not np.array_equal(np.load(a), np.load(c))


def test03_integrator_override(cli, tmp_path):
    # A `depth` AOV-free check: stock `direct` sees no light through the mirror sphere's
    # second bounce, so it must differ from the scene's `path` render.
    p, d = tmp_path / "p.npy", tmp_path / "d.npy"
    assert cli("render", DEMO, "-o", p, "-D", "res=16", "--spp", "4", "-q").returncode == 0
    assert cli("render", DEMO, "-o", d, "-D", "res=16", "--spp", "4", "-q", "--integrator", "direct").returncode == 0
    assert not np.allclose(np.load(p), np.load(d))


BAD = [
    (["render", "missing.xml", "-o", "{out}"], "mirrorenv render: error: scene 'missing.xml': file not found"),
    (["render", "{bad_xml}", "-o", "{out}"], "mirrorenv render: error: scene '{bad_xml}':"),
    (["render", DEMO, "-o", "{out}", "-D", "nosuch=3"], "unknown parameter(s) nosuch"),
    (["render", DEMO, "-o", "{out}", "-D", "res"], "-D 'res': expected NAME=VALUE"),
    (["render", DEMO, "-o", "{out}", "--integrator", "nosuch"], "integrator 'nosuch':"),
    (["render", DEMO, "-o", "{tmp}/nodir/x.png"], "folder '{tmp}/nodir' does not exist"),
    (["render", DEMO, "-o", "{tmp}/afile/x.png"], "'{tmp}/afile' is not a folder"),
    (["render", DEMO, "-o", "{tmp}/out.bmp"], "cannot write '.bmp' files"),
    (["render", DEMO, "-o", "{out}", "--spp", "0"], "spp: must be a positive integer, got 0"),
    (["render", DEMO, "-o", "{out}", "-t", "0"], "--threads: must be at least 1, got 0"),
    (["render", DEMO, "-o", "{out}", "-m", "llvm_typo"], "unknown Mitsuba variant 'llvm_typo'"),
    (["render", DEMO, "-o", "{out}", "--seed", "-1"], "seed: must be an integer in [0, 2^32), got -1"),
]
if not dr.has_backend(dr.JitBackend.CUDA):   # where a GPU exists this variant renders
    BAD.append((["render", DEMO, "-o", "{out}", "-m", "cuda_ad_rgb"], "variant 'cuda_ad_rgb': no CUDA device"))


@pytest.mark.parametrize("args,message", BAD, ids=[m.split(":")[-1][:30] for _, m in BAD])
def test04_bad_input(cli, tmp_path, args, message):
    bad_xml = tmp_path / "bad.xml"
    bad_xml.write_text("<scene version='3.0.0'><shape type='sphere'></scene>")
    (tmp_path / "afile").write_text("")
    subst = {"out": str(tmp_path / "out.png"), "bad_xml": str(bad_xml), "tmp": str(tmp_path)}
    res = cli(*[str(a).format(**subst) for a in args])
    assert res.returncode == 1, res.stdout + res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr          # one line, no traceback
    assert message.format(**subst) in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "bad.xml"]


def test05_usage_errors_exit_2(cli):
    assert cli("render").returncode == 2              # no scene
    # -o is optional, as for Mitsuba's command (SCENE.exr next to the scene file):
    # tests/test_cli_options.py::test04_default_output_as_mitsuba


def test06_console_script(tmp_path):
    import subprocess
    import sys
    from pathlib import Path
    exe = Path(sys.executable).parent / "mirrorenv"
    res = subprocess.run([str(exe), "--version"], capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout.startswith("mirrorenv 0.")


def test07_plugin_errors_reach_the_user(cli, tmp_path):
    # An error raised inside a plugin during mi.render (here: envmapping without an
    # environment) comes wrapped by Dr.Jit; the CLI must print the plugin's own message.
    scene = tmp_path / "noenv.xml"
    scene.write_text("""<scene version="3.0.0">
        <integrator type="envmapping"/>
        <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="4"/>
        <integer name="height" value="4"/></film></sensor>
        <shape type="sphere"><bsdf type="conductor"/></shape>
    </scene>""")
    out = tmp_path / "x.exr"
    res = cli("render", scene, "-o", out)
    assert res.returncode == 1
    assert res.stderr.strip().splitlines()[-1] == (
        "mirrorenv render: error: scene: envmapping needs an environment emitter "
        "(envmap, constant, cubemap or spheremap); the scene has none")
    assert not out.exists()
