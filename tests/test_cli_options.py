"""The command line's shared options (issue 20): integrator parameters, default output
names, --exposure/--tonemap wherever a PNG is written, `mirrorenv tonemap`, a height
that follows `res`, `data --folder` for stock `mitsuba -a`, no colour codes in pipes.
Hostile cases: one line on stderr naming the flag, exit 1, no file."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mirrorenv
from mirrorenv.commands.options import default_output, parse_integrator
from mirrorenv.runtime.errors import MirrorenvError

from conftest import SCENES, run_cli

TINY = ("-D", "res=24", "--spp", "2", "-q")


def _one_line_error(r, flag: str):
    assert r.returncode == 1, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert flag in lines[0], lines[0]


def test01_integrator_syntax():
    assert parse_integrator("mirror") == ("mirror", {})
    assert parse_integrator("mirror:max_depth=4,split_depth=3") == (
        "mirror", {"max_depth": 4, "split_depth": 3})
    kind, props = parse_integrator("envmapping:lookup=vertex,shadows=false")
    assert kind == "envmapping" and props == {"lookup": "vertex", "shadows": False}
    assert parse_integrator("path:rr_depth=2, max_depth = 5") == ("path", {"rr_depth": 2, "max_depth": 5})
    assert isinstance(parse_integrator("x:a=0.5")[1]["a"], float)
    for bad in ("", ":max_depth=1", "mirror:", "mirror:max_depth", "mirror:=3",
                "mirror:max_depth=1,max_depth=2", "mirror:type=path", "mirror max_depth=1"):
        with pytest.raises(MirrorenvError, match="--integrator"):
            parse_integrator(bad)


def test02_integrator_options_reach_the_plugin(tmp_path):
    # The CLI's render with mirror:max_depth=0 is bit-identical to the library's render
    # with that integrator (same seed: renders are deterministic).
    import mitsuba as mi
    out = tmp_path / "a.exr"
    r = run_cli("render", "teapot", "-o", out, *TINY, "--integrator", "mirror:max_depth=0,split_depth=1")
    assert r.returncode == 0, r.stderr
    mirrorenv.set_variant()
    ref = mirrorenv.render("teapot", defines={"res": 24}, spp=2, numpy=True, progress=False,
                           integrator=mi.load_dict({"type": "mirror", "max_depth": 0, "split_depth": 1}))
    default = mirrorenv.render("teapot", defines={"res": 24}, spp=2, numpy=True, progress=False)
    got = mirrorenv.read_image(out)
    assert np.array_equal(got, ref[..., :got.shape[-1]]) and not np.array_equal(got, default[..., :got.shape[-1]])


@pytest.mark.parametrize("spec, says", [("mirror:max_depth=x", "max_depth"),
                                         ("mirror:bogus=1", "bogus"),
                                         ("nosuch", "nosuch"),
                                         ("mirror:max_depth", "NAME=VALUE")])
def test03_bad_integrator_is_one_line_and_no_file(tmp_path, spec, says):
    out = tmp_path / "x.png"
    r = run_cli("render", "teapot", "-o", out, *TINY, "--integrator", spec)
    _one_line_error(r, "--integrator")
    assert says in r.stderr and not out.exists()


def test04_default_output_as_mitsuba(tmp_path):
    scene = tmp_path / "sub" / "my.xml"
    scene.parent.mkdir()
    shutil.copy(SCENES / "quiz.xml", scene)
    assert default_output(str(scene)) == scene.with_suffix(".exr")
    assert default_output("teapot") == Path("teapot.exr")
    with pytest.raises(MirrorenvError, match="file not found"):
        default_output("no/such.xml")
    r = run_cli("render", scene, "-D", "res=16", "--spp", "1", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr and (tmp_path / "sub" / "my.exr").is_file()
    r = run_cli("render", "quiz", "-D", "res=16", "--spp", "1", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "quiz.exr").is_file()          # in the working folder, not the package's
    assert not (SCENES / "quiz.exr").exists()


def test05_res_keeps_the_aspect_and_the_guard_sees_the_final_film(tmp_path):
    out = tmp_path / "t.exr"
    r = run_cli("render", "teapot", "-o", out, "-D", "res=40", "--spp", "1", "-q")
    assert r.returncode == 0, r.stderr
    assert mirrorenv.read_image(out).shape[:2] == (30, 40)          # the scene's 4:3
    r = run_cli("render", "teapot", "-o", out, "-D", "res=40", "-D", "height=10", "--spp", "1", "-q")
    assert mirrorenv.read_image(out).shape[:2] == (10, 40)          # an explicit height wins
    big = tmp_path / "big.png"
    r = run_cli("render", "teapot", "-o", big, "-D", "res=200000", "-q",
                env={"MIRRORENV_MEMORY_LIMIT": "8G"})
    assert r.returncode == 1 and "200000x150000" in r.stderr and not big.exists(), r.stderr


def test06_tonemap_command_equals_renders_png(tmp_path):
    exr, png = tmp_path / "r.exr", tmp_path / "r.png"
    assert run_cli("render", "quiz", "-o", exr, *TINY).returncode == 0
    assert run_cli("render", "quiz", "-o", png, *TINY, "--exposure", "1", "--tonemap", "aces").returncode == 0
    r = run_cli("tonemap", exr, "-o", tmp_path / "t.png", "--exposure", "1", "--tonemap", "aces", "-q")
    assert r.returncode == 0, r.stderr
    assert np.array_equal(mirrorenv.read_image(tmp_path / "t.png"), mirrorenv.read_image(png))
    r = run_cli("tonemap", exr, "-q")                                # default: r.png beside it
    assert r.returncode == 0 and png.is_file()
    _one_line_error(run_cli("tonemap", exr, "-o", tmp_path / "o.exr"), "-o")
    _one_line_error(run_cli("tonemap", tmp_path / "none.exr", "-o", tmp_path / "o.png"), "none.exr")
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"not an exr")
    r = run_cli("tonemap", bad, "-o", tmp_path / "o.png")
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and not (tmp_path / "o.png").exists()
    assert run_cli("tonemap", exr, "--tonemap", "nope").returncode == 2


def test07_compare_and_raster_take_exposure_and_tonemap(tmp_path):
    out = tmp_path / "cmp"
    r = run_cli("compare", "quiz", "--a", "mirror:max_depth=2", "--b", "envmapping", "-o", out,
                "-D", "res=16", "--spp", "1", "-q", "--exposure", "-1", "--tonemap", "reinhard")
    assert r.returncode == 0, r.stderr
    assert (out / "side_by_side.png").is_file() and (out / "a.exr").is_file()
    _one_line_error(run_cli("compare", "quiz", "--a", "mirror:max_depth", "--b", "path",
                            "-o", tmp_path / "c2", "-D", "res=16"), "--a")
    png = tmp_path / "gl.png"
    r = run_cli("raster", "quiz", "-o", png, "-D", "res=16", "--msaa", "0", "--exposure", "1",
                "--tonemap", "aces", "-q")
    assert r.returncode == 0, r.stderr
    assert mirrorenv.read_image(png).shape[:2] == (16, 16)
    _one_line_error(run_cli("raster", "quiz", "-o", tmp_path / "gl.exr", "-D", "res=16",
                            "--exposure", "1"), "-o")
    assert not (tmp_path / "gl.exr").exists()


def test08_data_folder_is_what_stock_mitsuba_needs(tmp_path):
    # Mitsuba's own executable renders a stock-plugin scene naming bundled files
    # (hdri/..., meshes/...) with `-a "$(mirrorenv data --folder)"`, and not without.
    r = run_cli("data", "--folder")
    assert r.returncode == 0
    scene = tmp_path / "s.xml"
    scene.write_text("""<scene version="3.0.0">
    <integrator type="path"/>
    <sensor type="perspective">
        <transform name="to_world"><lookat origin="0, 3, 10" target="0, 1, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="6"/></film>
        <sampler type="independent"><integer name="sample_count" value="1"/></sampler>
    </sensor>
    <emitter type="envmap"><string name="filename" value="hdri/courtyard.exr"/></emitter>
    <shape type="ply"><string name="filename" value="meshes/teapot.ply"/></shape>
</scene>""")
    mitsuba = Path(sys.executable).with_name("mitsuba")
    run = lambda *a: subprocess.run([str(mitsuba), *a, str(scene), "-o", str(tmp_path / "o.exr")],  # noqa: E731
                                    cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert run().returncode != 0 and not (tmp_path / "o.exr").exists()
    got = run("-a", r.stdout.strip())
    assert got.returncode == 0 and (tmp_path / "o.exr").is_file(), got.stdout[-2000:]


def test09_no_colour_codes_in_a_pipe(tmp_path):
    # Mitsuba's own warning (a stratified sampler's count that is no square power of
    # two) reaches the pipe as plain text.
    scene = tmp_path / "warn.xml"
    scene.write_text('<scene version="3.0.0"><integrator type="mirror"/>'
                     '<sensor type="perspective"><sampler type="stratified">'
                     '<integer name="sample_count" value="5"/></sampler><film type="hdrfilm">'
                     '<integer name="width" value="8"/><integer name="height" value="8"/>'
                     '</film></sensor><emitter type="constant"/>'
                     '<shape type="sphere"><bsdf type="conductor"/></shape></scene>')
    r = run_cli("render", scene, "-o", tmp_path / "d.exr", "--spp", "1")
    assert r.returncode == 0, r.stderr
    assert "WARN" in r.stdout and "\x1b[" not in r.stdout and "\x1b[" not in r.stderr


def _tiny_job(tmp_path, extra: str = "") -> Path:
    job = tmp_path / "job.toml"
    job.write_text(f'scenes = ["{(SCENES / "jobs" / "shiny_ball.xml").as_posix()}"]\n'
                   f'spp = 1\ndefines = {{ res = "16" }}\n{extra}\n[[views]]\nsensors = [0]\n')
    return job


def test10_batch_plans_display_options(tmp_path):
    from mirrorenv.batch.job import plan
    j = plan(_tiny_job(tmp_path, 'image_format = "png"\nexposure = 1.5\ntonemap = "aces"'),
             output=tmp_path / "o")
    assert [(t.spec["exposure"], t.spec["tonemap"]) for t in j.tasks] == [(1.5, "aces")]
    assert j.tasks[0].spec["output"].endswith(".png")
    j = plan(_tiny_job(tmp_path), output=tmp_path / "o", image_format="jpg", exposure=-1.0,
             tonemap="reinhard")                    # the command's flags override the job
    assert j.tasks[0].spec["output"].endswith(".jpg") and j.tasks[0].spec["tonemap"] == "reinhard"
    with pytest.raises(MirrorenvError, match="linear radiance"):
        plan(_tiny_job(tmp_path, "exposure = 1"), output=tmp_path / "o")     # exr
    with pytest.raises(MirrorenvError, match="exposure"):
        plan(_tiny_job(tmp_path, 'image_format = "png"\nexposure = "bright"'), output=tmp_path / "o")


@pytest.mark.slow
def test11_batch_writes_tone_mapped_pngs(tmp_path):
    out = tmp_path / "out"
    r = run_cli("batch", _tiny_job(tmp_path), "-o", out, "--workers", "1", "-q",
                "--image-format", "png", "--exposure", "1", "--tonemap", "aces")
    assert r.returncode == 0, r.stderr[-2000:]
    pngs = list(out.rglob("*.png"))
    assert len(pngs) == 1 and mirrorenv.read_image(pngs[0]).shape[:2] == (16, 16)
    r = run_cli("batch", _tiny_job(tmp_path), "-o", tmp_path / "o2", "--exposure", "1")
    _one_line_error(r, "image_format")
    assert not (tmp_path / "o2").exists() or not any((tmp_path / "o2").rglob("*.exr"))
