"""Hostile input and faults (issue 9): bad input through every command and the API, and
the faults a user meets: Ctrl-C, one thread, repeated renders.

Every bad input must give exactly one line on stderr that names the input and the
problem, exit status 1 (argparse usage errors: 2), nothing on stdout, no output file
(and an existing output untouched, no temporary left beside it), and never a Python
traceback or a C++ source position (``[parser.cpp:1718]``), also when the error starts
inside a plugin that Mitsuba's XML parser constructs.

The ~90 CLI cases run through ``mirrorenv.cli.main`` in *one* worker process (the
imports and plugin registration are paid once), each with its file descriptors 1 and 2
redirected, so that what native libraries print (OpenEXR's messages, Mitsuba's log) is
caught as well; a few run as true ``mirrorenv`` subprocesses. Then: two processes (and
two thread counts) render bit-identical images, ``-t 1`` finishes on every scene, and
SIGINT at several moments always ends in ``interrupted`` with exit 130.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, SCENES, run_cli, run_cli_cases

CROSS = SCENES / "envmaps" / "courtyard_cross.exr"
SPHERE = SCENES / "envmaps" / "city_sphere.exr"
HDRI = REPO / "mirrorenv" / "data" / "hdri" / "courtyard.exr"

# Noise that must never reach a user.
FORBIDDEN = re.compile(r"Traceback|\[\w+\.(cpp|h|inl):\d+\]|\.cpp:\d+|EXR_ERR|Warning:")



# ------------------------------------------------------------------------------------
# Files: broken environment maps, photos, scenes
# ------------------------------------------------------------------------------------

def _write_exr(path, channels: dict):
    import OpenEXR
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {k: np.ascontiguousarray(v, np.float32)
                               for k, v in channels.items()}) as f:
        f.write(str(path))


def _rgb(path, a):
    a = np.asarray(a, np.float32)
    _write_exr(path, {"R": a[..., 0], "G": a[..., 1], "B": a[..., 2]})
    return path


XML = """<scene version="3.0.0">
    <integrator type="{integrator}">{iprops}</integrator>
    <sensor type="perspective">
        <transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/></film>
        <sampler type="independent"><integer name="sample_count" value="1"/></sampler>
    </sensor>
    <emitter type="{emitter}">{eprops}</emitter>
    <shape type="sphere"><bsdf type="{bsdf}">{bprops}</bsdf></shape>
</scene>
"""


def _scene(d: Path, name: str, integrator="mirror", iprops="", emitter="cubemap", eprops=None,
           bsdf="conductor", bprops='<string name="material" value="none"/>') -> Path:
    if eprops is None:
        eprops = f'<string name="filename" value="{CROSS if emitter == "cubemap" else SPHERE}"/>'
    p = d / f"{name}.xml"
    p.write_text(XML.format(integrator=integrator, iprops=iprops, emitter=emitter,
                            eprops=eprops, bsdf=bsdf, bprops=bprops))
    return p


def _files(d: Path) -> dict:
    f = {}
    f["corrupt"] = d / "corrupt.exr"
    f["corrupt"].write_bytes(b"v/1\x01" + bytes(range(256)) * 8)
    f["trunc"] = d / "trunc.exr"
    f["trunc"].write_bytes(HDRI.read_bytes()[:30000])
    f["alpha"] = d / "alpha.exr"
    _write_exr(f["alpha"], {"A": np.ones((8, 16))})
    f["nan_cross"] = _rgb(d / "nan_cross.exr", np.full((24, 32, 3), np.nan))
    f["cross53"] = _rgb(d / "cross53.exr", np.ones((18, 30, 3)))
    s = np.ones((16, 16, 3), np.float32)
    s_nan = s.copy()
    s_nan[...] = np.nan
    s_inf = s.copy()
    s_inf[3, 4, 1] = np.inf
    f["sphere_nan"] = _rgb(d / "sphere_nan.exr", s_nan)
    f["sphere_inf"] = _rgb(d / "sphere_inf.exr", s_inf)
    f["sphere_rect"] = _rgb(d / "sphere_rect.exr", np.ones((16, 20, 3)))
    f["ll_neg"] = _rgb(d / "ll_neg.exr", -np.ones((8, 16, 3)))
    f["ll_nan"] = _rgb(d / "ll_nan.exr", np.where(np.arange(16)[None, :, None] == 3, np.nan,
                                                   np.ones((8, 16, 3))))
    f["ratio5"] = _rgb(d / "ratio5.exr", np.ones((10, 50, 3)))   # (3:1 is a cylinder map)
    f["empty"] = d / "empty.exr"
    f["empty"].write_bytes(b"")
    f["text"] = d / "notes.txt"
    f["text"].write_text("not an image\n")
    f["pickle"] = d / "objects.npy"
    np.save(f["pickle"], np.array([{"a": 1}], dtype=object), allow_pickle=True)
    f["photo_nan"] = _rgb(d / "photo_nan.exr", np.full((32, 32, 3), np.nan))
    f["bad_xml"] = d / "bad.xml"
    f["bad_xml"].write_text("<scene version='3.0.0'><shape type='sphere'></scene>")
    f["not_xml"] = d / "notxml.xml"
    f["not_xml"].write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 64)
    return f


def _cases(d: Path) -> list[dict]:
    """``(command-line, substrings the one error line must contain, options)``"""
    f = _files(d)
    cube = str(SCENES / "cubemap.xml")
    demo = str(SCENES / "demo.xml")
    relight = str(SCENES / "capture_relight.xml")
    small = ["-D", "res=8", "-D", "spp=1"]
    cases = []

    def add(cmd, args, *needles, usage=False, existing=False, out_ext=".exr", out_opt="-o",
            out_dir=False, stdout_ok=False):
        i = len(cases)
        folder = d / f"case{i:03d}"
        folder.mkdir()
        out = folder / (f"out" if out_dir else f"out{out_ext}")
        if existing:
            out.write_bytes(b"existing output")
        argv = [cmd, *[str(a) for a in args]]
        if out_opt and "-o" not in args:
            argv += [out_opt, str(out)]
        cases.append({"argv": argv, "needles": [str(n) for n in needles], "usage": usage,
                      "stdout_ok": stdout_ok,
                      "existing": existing, "out": str(out), "folder": str(folder),
                      "before": sorted(os.listdir(folder))})

    # --- render: the environment files the scene's plugins read -------------------
    add("render", [cube, *small, "-D", "cubemap=does-not-exist.exr"], "does-not-exist.exr",
        "file not found", "line 35")
    add("render", [cube, *small, "-D", "cubemap=does-not-exist.exr"], "does-not-exist.exr",
        existing=True)
    add("render", [cube, *small, "-D", f"cubemap={f['corrupt']}"], "corrupt.exr")
    add("render", [cube, *small, "-D", f"cubemap={f['trunc']}"], "trunc.exr", "corrupt")
    add("render", [cube, *small, "-D", f"cubemap={f['nan_cross']}"], "nan_cross.exr", "NaN")
    add("render", [cube, *small, "-D", f"cubemap={f['cross53']}"], "cross53.exr", "5:3")
    add("render", [cube, *small, "-D", f"cubemap={f['alpha']}"], "alpha.exr", "alpha")
    add("render", [cube, *small, "-D", f"cubemap={d / 'nothing_{face}.exr'}"], "nothing_")
    add("render", [cube, *small, "-D", f"cubemap={f['text']}"], "notes.txt")
    add("render", [cube, *small, "-D", f"cubemap={f['empty']}"], "empty.exr", "empty")
    add("render", [relight, *small, "-D", "spheremap=missing_sphere.exr"], "missing_sphere.exr",
        "file not found")
    add("render", [relight, *small, "-D", f"spheremap={f['sphere_nan']}"], "sphere_nan.exr", "NaN")
    add("render", [relight, *small, "-D", f"spheremap={f['sphere_inf']}"], "sphere_inf.exr", "Inf")
    add("render", [relight, *small, "-D", f"spheremap={f['sphere_rect']}"], "sphere_rect.exr")
    add("render", [demo, *small, "-D", f"envmap={f['trunc']}"], "trunc.exr", "truncated")
    add("render", [demo, *small, "-D", "envmap=no_such_envmap.exr"], "no_such_envmap.exr")
    add("render", [demo, *small, "-D", f"envmap={f['alpha']}"], "demo.xml", "envmap")
    # --- render: sizes, samples, seeds, parameters, files --------------------------
    add("render", [cube, "-D", "res=0", "-D", "spp=1"], "film size 0x0")
    add("render", [cube, "-D", "res=1000000"], "1000000x1000000", "2^32")
    add("render", [cube, "-D", "res=20000"], "20000x20000", "memory")
    add("render", [cube, "-D", "res=-3"], "cubemap.xml")
    add("render", [cube, "-D", "res=abc"], "cubemap.xml")
    add("render", [cube, "-D", "res=8", "-D", "spp=0"], "spp")
    add("render", [cube, *small, "--spp", "0"], "spp")
    add("render", [cube, *small, "--spp", "-5"], "spp")
    add("render", [cube, *small, "--seed", "-1"], "seed")
    add("render", [cube, *small, "--seed", str(2 ** 32)], "seed")
    add("render", [cube, *small, "-D", "nonexistent=3"], "nonexistent", "unknown parameter")
    add("render", [cube, *small, "-D", "noequals"], "noequals", "NAME=VALUE")
    add("render", [cube, *small, "-D", "integrator=bogus"], "bogus", "not found")
    add("render", [cube, *small, "--integrator", "bogus"], "bogus", "not found")
    add("render", [cube, *small, "--sensor", "5"], "sensor", "out of range")
    add("render", [cube, *small, "-m", "bogus_variant"], "bogus_variant")
    add("render", [cube, *small, "-t", "0"], "--threads")
    add("render", [d / "missing.xml"], "missing.xml", "file not found")
    add("render", [f["bad_xml"]], "bad.xml")
    add("render", [f["not_xml"]], "notxml.xml")
    add("render", [cube, *small], ".xyz", out_ext=".xyz")
    add("render", [cube, *small, "-o", d / "no_such_folder" / "x.exr"], "no_such_folder",
        "does not exist")
    (d / "folder.exr").mkdir()
    add("render", [cube, *small, "-o", d / "folder.exr"], "folder.exr", "is a folder")
    add("render", [cube, *small, "--spp", "abc"], "--spp", usage=True)
    add("render", [], "scene", usage=True, out_opt=None)
    # --- the plugins' XML parameters -------------------------------------------------
    add("render", [_scene(d, "layout", eprops=f'<string name="filename" value="{CROSS}"/>'
                          '<string name="layout" value="bogus"/>')], "layout", "bogus")
    add("render", [_scene(d, "cscale", eprops=f'<string name="filename" value="{CROSS}"/>'
                          '<float name="scale" value="-1"/>')], "scale", "-1")
    add("render", [_scene(d, "cworld", eprops=f'<string name="filename" value="{CROSS}"/>'
                          '<transform name="to_world"><scale value="2"/></transform>')],
        "to_world")
    add("render", [_scene(d, "sorient", emitter="spheremap",
                          eprops=f'<string name="filename" value="{SPHERE}"/>'
                          '<string name="orientation" value="sideways"/>')],
        "orientation", "sideways")
    add("render", [_scene(d, "sscale", emitter="spheremap",
                          eprops=f'<string name="filename" value="{SPHERE}"/>'
                          '<float name="scale" value="-2"/>')], "scale")
    add("render", [_scene(d, "depth_neg", iprops='<integer name="max_depth" value="-1"/>')],
        "max_depth", "-1")
    add("render", [_scene(d, "depth_huge", iprops='<integer name="max_depth" value="4294967296"/>')],
        "max_depth", "1024")
    add("render", [_scene(d, "depth_big", iprops='<integer name="max_depth" value="2147483647"/>')],
        "max_depth", "1024")
    add("render", [_scene(d, "depth_float", iprops='<float name="max_depth" value="2.5"/>')],
        "max_depth", "2.5")
    add("render", [_scene(d, "hide", iprops='<integer name="hide_emitters" value="1"/>')],
        "hide_emitters")
    add("render", [_scene(d, "lookup", integrator="envmapping",
                          iprops='<string name="lookup" value="bogus"/>')], "lookup", "bogus")
    add("render", [_scene(d, "eta", bsdf="glass", bprops='<float name="eta" value="-1"/>')],
        "eta")
    add("render", [_scene(d, "shiny", bsdf="blinnphong",
                          bprops='<float name="shininess" value="-1"/>')], "shininess")
    add("render", [_scene(d, "cmissing", eprops='<string name="filename" value="gone.exr"/>')],
        "gone.exr", "file not found")
    # --- convert ---------------------------------------------------------------------
    add("convert", [d / "missing.exr", "--to", "cube"], "missing.exr", "file not found")
    add("convert", [d / "missing.exr", "--to", "cube"], "missing.exr", existing=True)
    add("convert", [f["trunc"], "--to", "cube"], "trunc.exr", "truncated or corrupt")
    add("convert", [f["trunc"], "--to", "cube"], "trunc.exr", existing=True)
    add("convert", [f["corrupt"], "--to", "sphere"], "corrupt.exr")
    add("convert", [f["alpha"], "--to", "cube"], "alpha.exr", "alpha")
    add("convert", [f["ll_nan"], "--to", "cube"], "ll_nan.exr", "NaN")
    add("convert", [f["ll_neg"], "--to", "cube"], "ll_neg.exr", "negative")
    add("convert", [f["ratio5"], "--to", "cube"], "ratio5.exr", "5:1")
    add("convert", [f["sphere_rect"], "--to", "cube", "--from", "sphere"], "sphere_rect.exr")
    add("convert", [f["empty"], "--to", "cube"], "empty.exr", "empty")
    add("convert", [f["text"], "--to", "cube"], "notes.txt")
    add("convert", [f["pickle"], "--to", "cube"], "objects.npy")
    add("convert", [d / "nothing_{face}.exr", "--to", "latlong"], "nothing_")
    add("convert", [HDRI, "--to", "cube", "--size", "0"], "--size")
    add("convert", [HDRI, "--to", "cube", "--size", "1000000"], "--size", "memory")
    add("convert", [HDRI, "--to", "latlong", "--samples", "0"], "--samples")
    add("convert", [HDRI, "--to", "latlong", "--samples", "100000"], "--samples", "2^32")
    add("convert", [HDRI, "--to", "latlong"], ".xyz", out_ext=".xyz")
    add("convert", [HDRI, "--to", "latlong", "-o", d / "o_{face}.exr"], "{face}")
    add("convert", [HDRI, "--to", "latlong", "--layout", "cross_h"], "--layout")
    add("convert", [HDRI, "--to", "sphere", "--in-layout", "cross_h"], "--in-layout")
    add("convert", [HDRI, "--to", "bogus"], "--to", usage=True)
    add("convert", [HDRI, "--to", "cube", "--size", "x"], "--size", usage=True)
    # --- capture ---------------------------------------------------------------------
    add("capture", [d / "missing_photo.exr"], "missing_photo.exr", "file not found")
    add("capture", [d / "missing_photo.exr"], "missing_photo.exr", existing=True)
    add("capture", [SPHERE, "--radius", "-3"], "--radius")
    add("capture", [SPHERE, "--center", "abc"], "--center", "abc")
    add("capture", [SPHERE, "--center", "nan,1"], "--center")
    add("capture", [SPHERE, "--size", "0"], "--size")
    add("capture", [SPHERE, "--size", "1000000"], "--size", "memory")
    add("capture", [SPHERE, "--samples", "100000"], "--samples", "memory")
    add("capture", [SPHERE, "--samples", "0"], "--samples")
    add("capture", [SPHERE, "-o", d / "ball_{face}.exr"], "{face}")
    add("capture", [f["photo_nan"]], "photo_nan.exr", "NaN")
    add("capture", [f["trunc"]], "trunc.exr", "corrupt")
    # --- compare ---------------------------------------------------------------------
    add("compare", [d / "missing.xml", "--a", "mirror", "--b", "envmapping"], "missing.xml",
        out_dir=True)
    add("compare", [cube, "--a", "bogus", "--b", "envmapping", *small], "bogus", out_dir=True)
    add("compare", [cube, "--a", "mirror", "--b", "envmapping", "--spp", "0", *small], "--spp",
        out_dir=True)
    add("compare", [cube, "--a", "mirror", "--b", "envmapping", "-k", "-1", *small], "-k",
        out_dir=True)
    add("compare", [cube, "--a", "mirror", "--b", "envmapping", *small,
                    "-D", "cubemap=nope.exr"], "nope.exr", "file not found", out_dir=True)
    add("compare", [cube, "--a", "mirror", "--b", "envmapping", *small, "-o", f["text"]],
        "notes.txt", "not a folder", out_opt=None)
    # --- fit -------------------------------------------------------------------------
    msph = str(SCENES / "mirror_sphere.xml")
    ref = _rgb(d / "ref.exr", np.ones((8, 8, 3)))
    add("fit", [msph, *small, "--refs", d / "missing_ref.exr", "--iters", "1"],
        "missing_ref.exr", "file not found")
    add("fit", [msph, *small, "--refs", ref, ref, "--iters", "1"], "references", "2")
    add("fit", [msph, *small, "--refs", ref, "--iters", "-1"], "iterations", "-1")
    add("fit", [msph, *small, "--refs", ref, "--init-iters", "-1"], "init_iterations", "-1")
    add("fit", [msph, *small, "--refs", ref, "--energy-weight", "nan"], "energy_weight")
    add("fit", [msph, *small, "--refs", ref, "--relight-spp", "-2"], "relight_spp", "-2")
    add("fit", [msph, *small, "--refs", ref, "--res", "0", "--iters", "1"], "resolution")
    add("fit", [msph, *small, "--refs", ref], ".png", out_ext=".png")
    add("fit", [msph, *small, "--refs", ref, "--plot", d / "loss.jpg"], "--plot")
    add("fit", [d / "missing.xml", "--refs", ref], "missing.xml", "file not found")
    add("fit", [msph, *small, "--refs", f["trunc"], "--iters", "1"], "trunc.exr")
    add("fit", [msph, *small, "--refs", ref, "--iters", "1", "--spp", "100000000"], "100000000 spp",
        "2^32")
    add("fit", [msph, *small, "--refs", ref, "--iters", "1", "--lr", "nan"], "lr")
    # every other flag of fit that takes a value
    fit = [msph, *small, "--refs", ref, "--iters", "1"]
    add("fit", [*fit, "--levels", "40", "--res", "4"], "coarse_to_fine", "40", "resolution 4")
    add("fit", [*fit, "--levels", "0"], "coarse_to_fine")
    add("fit", [*fit, "--form", "octahedral"], "octahedral")
    add("fit", [*fit, "--mask", d / "missing_mask.exr"], "missing_mask.exr")
    add("fit", [*fit, "--val-refs", d / "missing_val.exr"], "val_refs", "sensor")
    add("fit", [*fit, "--lr-final", "-1"], "lr_final")
    add("fit", [*fit, "--ior-lr", "inf"], "ior_lr")
    add("fit", [*fit, "--ior-spp", "0"], "ior_spp")
    add("fit", [*fit, "--average", "1.5"], "average")
    add("fit", [*fit, "--spp", "0"], "spp")
    add("fit", [*fit, "--integrator", "bogus"], "bogus")
    add("fit", [*fit, "--transport", "bogus"], "transport", "bogus")
    add("fit", [*fit, "--resample-every", "0"], "resample_every")
    add("fit", [*fit, "--average-resample-every", "0"], "average_resample_every")
    add("fit", [*fit, "--loss", "bogus"], "loss", "bogus")
    add("fit", [*fit, "--tonemap", "bogus"], "tonemap", "bogus")
    add("fit", [*fit, "--smoothness", "-1"], "smoothness")
    add("fit", [*fit, "--fit-ior", "0.5"], "fit_ior")
    add("fit", [*fit, "--ior-key", "x.eta"], "ior_key")
    add("fit", [*fit, "--observed-min", "nan"], "observed_min")
    add("fit", [*fit, "--mask-spp", "0"], "mask_spp")
    add("fit", [*fit, "--exposure", "nan"], "exposure", "nan")
    add("fit", [*fit, "--response", "bogus"], "response", "bogus")
    add("fit", [*fit, "--gamma", "0"], "gamma")
    add("fit", [*fit, "--seed", "-1"], "seed")
    add("fit", [*fit, "--checkpoint-every", "0"], "checkpoint_every")
    add("fit", [*fit, "--checkpoint", d / "no_such_folder" / "c.npz"], "no_such_folder")
    add("fit", [*fit, "-t", "0"], "--threads")
    add("fit", [*fit, "-m", "bogus_variant"], "bogus_variant")
    add("fit", [*fit, "-D", "noequals"], "NAME=VALUE")
    add("fit", [*fit, "--iters", "x"], "--iters", usage=True)
    # --- render: absurd counts and the remaining flags -------------------------------
    add("render", [cube, *small, "--exposure", "1e9"], "--exposure", "1000000000", out_ext=".png")
    add("render", [cube, *small, "--exposure", "nan"], "--exposure", "nan", out_ext=".png")
    add("render", [cube, *small, "--exposure", "1"], "exposure", ".exr")
    add("render", [cube, *small, "--turntable", "10000000"], "--turntable", "10000")
    add("render", [cube, *small, "--turntable", "0"], "--turntable")
    add("render", [cube, *small, "--tonemap", "bogus"], "--tonemap", usage=True)
    add("render", [cube, *small, "--sensor", "x"], "--sensor", usage=True)
    add("render", [cube, *small, "--seed", "x"], "--seed", usage=True)
    # --- compare: the remaining flags ------------------------------------------------
    add("compare", [cube, "--a", "mirror", "--b", "bogus_b", *small], "bogus_b", out_dir=True)
    add("compare", [cube, "--a", "mirror", "--b", "envmapping", "--seed", "-1", *small], "seed",
        out_dir=True)
    add("compare", [cube, "--a", "mirror", "--b", "envmapping", "-t", "0", *small], "--threads",
        out_dir=True)
    add("compare", [cube, "--a", "mirror", "--b", "envmapping", "-m", "bogus_variant", *small],
        "bogus_variant", out_dir=True)
    add("compare", [cube, "--a", "mirror", "--b", "envmapping", "-D", "noequals"], "NAME=VALUE",
        out_dir=True)
    # --- capture, convert: the remaining flags ---------------------------------------
    add("capture", [SPHERE, "--to", "latlong"], "--to", usage=True)
    add("capture", [SPHERE, "--radius", "nan"], "--radius")
    add("convert", [HDRI, "--to", "cube", "--from", "bogus"], "--from", usage=True)
    add("convert", [HDRI, "--to", "cube", "--layout", "bogus"], "--layout", "bogus")
    add("convert", [HDRI, "--to", "cube", "--face-names", "bogus"], "--face-names", usage=True)
    add("convert", [HDRI, "--to", "sphere", "--sphere-orientation", "bogus"],
        "--sphere-orientation", usage=True)
    add("convert", [HDRI, "--to", "sphere", "--from", "sphere"], "courtyard.exr")
    # --- raster ----------------------------------------------------------------------
    add("raster", [cube, "-D", "res=0"], "film size 0x0", out_ext=".png")
    add("raster", [cube, *small, "--msaa", "3"], "msaa", "3")
    add("raster", [cube, *small, "--msaa", "-1"], "msaa")
    add("raster", [cube, *small, "--supersample", "0"], "supersample")
    add("raster", [cube, *small, "--supersample", "100000"], "supersample")
    add("raster", [cube, *small, "--sensor", "5"], "sensor", "out of range")
    add("raster", [cube, *small, "--lookup", "bogus"], "--lookup", usage=True)
    add("raster", [cube, *small, "-t", "0"], "--threads")
    add("raster", [cube, *small, "-m", "bogus_variant"], "bogus_variant")
    add("raster", [cube, *small, "-D", "noequals"], "NAME=VALUE")
    add("raster", [cube, *small, "-D", "cubemap=nope.exr"], "nope.exr", "file not found")
    add("raster", [d / "missing.xml"], "missing.xml", "file not found")
    add("raster", [cube, *small], ".xyz", out_ext=".xyz")
    # --- batch: every check before the output folder exists --------------------------
    ball = SCENES / "jobs" / "shiny_ball.xml"

    def job(name, text):
        path = d / f"{name}.toml"
        path.write_text(text)
        return path
    jobs = {
        "res0": f'scenes = ["{ball.as_posix()}"]\ndefines = {{ res = "0" }}\n',
        "lanes": f'scenes = ["{ball.as_posix()}"]\ndefines = {{ res = "200000" }}\n',
        "define": f'scenes = ["{ball.as_posix()}"]\ndefines = {{ nonexistent = "1" }}\n',
        "spp": f'scenes = ["{ball.as_posix()}"]\nspp = 0\n',
        "env": f'scenes = ["{ball.as_posix()}"]\nenvironments = ["nowhere"]\n',
        "integrator": f'scenes = ["{ball.as_posix()}"]\nintegrators = ["bogus"]\n',
        "views": f'scenes = ["{ball.as_posix()}"]\n[[views]]\nturntable = 10000000\n',
        "toml": "scenes = [\n",
        "missing": 'scenes = ["no_such_scene.xml"]\n',
    }
    for name, needle in (("res0", "film size 0x0"), ("lanes", "2^32"), ("define", "nonexistent"),
                         ("spp", "spp"), ("env", "nowhere"), ("integrator", "bogus"),
                         ("views", "10000"), ("toml", "TOML"), ("missing", "no_such_scene.xml")):
        add("batch", [job(name, jobs[name]), "-q"], needle, out_dir=True)
    good = job("good", f'scenes = ["{ball.as_posix()}"]\ndefines = {{ res = "8" }}\n')
    add("batch", [d / "missing_job.toml"], "missing_job.toml", out_dir=True)
    add("batch", [good, "--timeout", "nan"], "--timeout", "nan", out_dir=True)
    add("batch", [good, "--timeout", "-1"], "--timeout", "-1", out_dir=True)
    add("batch", [good, "--timeout", "x"], "--timeout", usage=True, out_dir=True)
    add("batch", [good, "--workers", "0"], "--workers", out_dir=True)
    add("batch", [good, "-t", "0"], "--threads", out_dir=True)
    add("batch", [good, "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers",
        out_dir=True)
    add("batch", [good, "--scheduler", "not an address"], "scheduler", "tcp://", out_dir=True)
    add("batch", [good, "--format", "bogus"], "--format", usage=True, out_dir=True)
    # --- mitsuba (Mitsuba's own flags; its log goes to stdout, as mitsuba's does) -----
    mit = dict(stdout_ok=True)
    add("mitsuba", [cube, *small, "-m", "bogus_variant"], "bogus_variant", **mit)
    add("mitsuba", [cube, *small, "-t", "0"], "-t", **mit)
    add("mitsuba", [cube, *small, "-D", "noequals"], "NAME=VALUE", **mit)
    add("mitsuba", [cube, *small, "-D", "nonexistent=1"], "nonexistent", **mit)
    add("mitsuba", [cube, *small, "-s", "9"], "-s", "9", **mit)
    add("mitsuba", [cube, *small, "-O", "9"], "-O", **mit)
    add("mitsuba", [cube, *small, "-V", "4"], "-V", **mit)
    add("mitsuba", [cube, *small, "-o", d / "no_such_folder" / "m.exr"], "no_such_folder", **mit)
    add("mitsuba", [d / "missing.xml"], "missing.xml", **mit)
    add("mitsuba", [cube, *small, "-s", "x"], "-s", usage=True, **mit)
    add("mitsuba", [cube, *small, "-a", d / "no_such_folder"], "-a", "no_such_folder", **mit)
    # --- tonemap, and the display flags of raster, compare and batch ----------------
    add("tonemap", [d / "missing.exr"], "missing.exr", out_ext=".png")
    add("tonemap", [HDRI, "--exposure", "nan"], "--exposure", out_ext=".png")
    add("tonemap", [HDRI, "--tonemap", "bogus"], "--tonemap", usage=True, out_ext=".png")
    add("raster", [cube, *small, "--exposure", "nan"], "--exposure", out_ext=".png")
    add("raster", [cube, *small, "--tonemap", "bogus"], "--tonemap", usage=True, out_ext=".png")
    add("compare", [cube, "--a", "mirror", "--b", "envmapping", *small, "--exposure", "nan"], "--exposure", out_dir=True)
    add("compare", [cube, "--a", "mirror", "--b", "envmapping", *small, "--tonemap", "bogus"], "--tonemap", usage=True, out_dir=True)
    add("batch", [good, "--image-format", "bogus"], "--image-format", usage=True, out_dir=True)
    add("batch", [good, "--exposure", "nan"], "--exposure", out_dir=True)
    add("batch", [good, "--tonemap", "bogus"], "--tonemap", usage=True, out_dir=True)
    # --- view: every bad value is refused before the server listens ----------------
    view = dict(out_opt=None)
    add("view", ["teapot", "--host", "127.0.0.1", "--port", "70000"], "--port", **view)
    add("view", ["teapot", "--width", "2", "--export-dir", d / "exports"], "--width", **view)
    add("view", ["teapot", "--height", "100000"], "--height", **view)
    add("view", ["teapot", "--renderer", "bogus"], "--renderer", "bogus", **view)
    add("view", ["teapot", "--environment", "nowhere"], "--environment", "nowhere", **view)
    add("view", ["teapot", "--form", "bogus"], "--form", "bogus", **view)
    add("view", ["teapot", "--max-spp", "0"], "--max-spp", **view)
    add("view", ["teapot", "-D", "noequals"], "NAME=VALUE", **view)
    add("view", ["teapot", "-m", "bogus_variant"], "bogus_variant", **view)
    add("view", ["teapot", "-t", "0"], "--threads", **view)
    add("view", [d / "missing.xml"], "missing.xml", **view)
    add("view", ["teapot", "--port", "x"], "--port", usage=True, **view)
    # --- data, doctor ----------------------------------------------------------------
    add("data", ["no_such_name"], "no_such_name", out_opt=None)
    add("data", ["courtyard", "--folder"], "--folder", out_opt=None)
    add("doctor", ["-m", "bogus_variant"], "bogus_variant", out_opt=None, stdout_ok=True)
    return cases


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    cases = _cases(d)
    results = run_cli_cases([c["argv"] for c in cases])
    if os.environ.get("MIRRORENV_HOSTILE_DUMP"):
        for c, r in zip(cases, results):
            print(r.returncode, " ".join(c["argv"][:1] + [a for a in c["argv"][1:] if "/" not in a]),
                  "\n   ", r.stderr.strip().splitlines()[-1:] if r.stderr.strip() else r)
    return list(zip(cases, results))


def _check(case, result):
    argv = " ".join(case["argv"])
    err, out, rc = result.stderr, result.stdout, result.returncode
    lines = err.strip().splitlines()
    cmd = case["argv"][0]
    assert not FORBIDDEN.search(err), f"{argv}\n{err}"
    assert "internal error" not in err, f"{argv}\n{err}"
    assert not re.search(r"\bnp\.\w+\(|array\(", err), f"{argv}: a NumPy repr\n{err}"
    if not case["stdout_ok"]:        # Mitsuba's own log (mitsuba), doctor's report
        assert not FORBIDDEN.search(out) and out.strip() == "", f"{argv}: stdout {out!r}"
    if case["usage"]:
        assert rc == 2, f"{argv}: rc {rc}\n{err}"
        assert lines and lines[-1].startswith(f"mirrorenv {cmd}: error: "), err
    else:
        assert rc == 1, f"{argv}: rc {rc}\n{err}"
        assert len(lines) == 1, f"{argv}: {len(lines)} lines\n{err}"
        assert lines[0].startswith(f"mirrorenv {cmd}: error: "), err
    for needle in case["needles"]:
        assert needle in lines[-1], f"{argv}: {needle!r} not in {lines[-1]!r}"
    out_path = Path(case["out"])
    if case["existing"]:
        assert out_path.read_bytes() == b"existing output", argv
    else:
        assert not out_path.exists(), f"{argv}: {out_path} written"
    # nothing else (no temporary, no partial file) in the output's folder
    assert sorted(os.listdir(case["folder"])) == case["before"], argv


def _value_flags() -> dict:
    """``{command: {flag: {its spellings}}}`` for every option that takes a value,
    from the parsers themselves (mitsuba's own parser for ``mirrorenv mitsuba``)."""
    import argparse
    from mirrorenv.cli import build_parser
    from mirrorenv.commands.mitsuba import _parser as mitsuba_parser
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    parsers = dict(sub.choices, mitsuba=mitsuba_parser())
    out = {}
    for cmd, parser in parsers.items():
        out[cmd] = {a.option_strings[0]: set(a.option_strings) for a in parser._actions
                    if a.option_strings and a.nargs != 0 and a.help != argparse.SUPPRESS}
    return out


@pytest.mark.slow      # over 10 s (still run by the suite)
def test01_bad_input_cli_batch(batch):
    """Cases for every command and every flag that takes a value (and the plugins' XML
    parameters); every one must satisfy the four properties, and none may be an
    "internal error" (a bug reached the user)."""
    from mirrorenv.cli import _commands
    cmds = {c["argv"][0] for c, _ in batch}
    assert len(batch) >= 200 and cmds == {m.NAME for m in _commands()}
    untried = [f"{cmd} {flag}" for cmd, flags in _value_flags().items() for flag in flags
               if not any(c["argv"][0] == cmd and set(c["argv"]) & flags[flag] for c, _ in batch)]
    assert not untried, f"flags that take a value and no case tries: {untried}"
    failures = []
    for case, result in batch:
        try:
            _check(case, result)
        except AssertionError as e:
            failures.append(str(e).splitlines()[0] if str(e) else " ".join(case["argv"]))
    assert not failures, f"{len(failures)} of {len(batch)} cases fail:\n" + "\n".join(failures)


def test02_plugin_error_is_one_line_subprocess(tmp_path):
    """The pre-stop hook's case, as a real `mirrorenv` process: exactly one line."""
    out = tmp_path / "x.exr"
    exe = Path(sys.executable).with_name("mirrorenv")
    res = subprocess.run([str(exe), "render", str(SCENES / "cubemap.xml"), "-o", str(out),
                          "-D", "cubemap=does-not-exist.exr"], capture_output=True, text=True,
                         cwd=REPO, timeout=300)
    assert res.returncode == 1
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr, res.stderr
    assert res.stderr.startswith("mirrorenv render: error: scene ")
    assert "filename 'does-not-exist.exr': file not found" in res.stderr
    assert "line 35, col 6" in res.stderr and "[parser.cpp" not in res.stderr
    assert not out.exists() and os.listdir(tmp_path) == []


def test03_truncated_exr_prints_nothing_else(tmp_path):
    """A truncated EXR: no OpenEXR message, no `Warning:` on stdout (with or without
    -q), one line; and the stock envmap's read of it does not abort the process."""
    bad = tmp_path / "trunc.exr"
    bad.write_bytes(HDRI.read_bytes()[:30000])
    for args in (["convert", bad, "-o", tmp_path / "o.exr", "--to", "cube"],
                 ["render", SCENES / "demo.xml", "-o", tmp_path / "o.exr", "-D", f"envmap={bad}"]):
        res = run_cli(*args, timeout=300)
        assert res.returncode == 1, res.stderr
        assert res.stdout == "", res.stdout
        assert len(res.stderr.strip().splitlines()) == 1, res.stderr
        assert "trunc.exr" in res.stderr and not FORBIDDEN.search(res.stderr)
    assert sorted(os.listdir(tmp_path)) == ["trunc.exr"]


# ------------------------------------------------------------------------------------
# The API
# ------------------------------------------------------------------------------------

def _one_line_error(fn, *needles):
    import mirrorenv
    with pytest.raises(mirrorenv.MirrorenvError) as info:
        fn()
    msg = str(info.value)
    assert "\n" not in msg and not FORBIDDEN.search(msg), msg
    for n in needles:
        assert n in msg, msg
    return msg


def test04_api_bad_scene_dicts(variant_llvm_ad_rgb):
    import mirrorenv
    bad = np.ones((6, 4, 5, 3), np.float32)
    _one_line_error(lambda: mirrorenv.load_scene(
        {"type": "scene", "env": {"type": "cubemap", "data": bad}}), "data", "(6, 4, 5, 3)")
    import mitsuba as mi
    _one_line_error(lambda: mirrorenv.load_scene(
        {"type": "scene", "env": {"type": "cubemap", "data": mi.TensorXf(bad)}}),
        "data", "(6, 4, 5, 3)", "node 'env'")
    nan = np.ones((16, 16, 3), np.float32)
    nan[2, 2] = np.nan
    _one_line_error(lambda: mirrorenv.load_scene(
        {"type": "scene", "env": {"type": "spheremap", "data": nan}}), "data", "NaN")
    _one_line_error(lambda: mirrorenv.load_scene(
        {"type": "scene", "i": {"type": "mirror", "max_depth": -1}}), "max_depth")
    _one_line_error(lambda: mirrorenv.load_scene(
        {"type": "scene", "i": {"type": "mirror", "max_depth": 2 ** 32}}), "max_depth", "1024")
    _one_line_error(lambda: mirrorenv.load_scene(
        {"type": "scene", "e": {"type": "envmapping", "lookup": "bogus"}}), "lookup")


def test05_api_bad_render_arguments(variant_llvm_ad_rgb, tmp_path):
    import mirrorenv
    cube = str(SCENES / "cubemap.xml")
    d = {"res": 8, "spp": 1}
    _one_line_error(lambda: mirrorenv.render(cube, defines=d, spp=0), "spp")
    _one_line_error(lambda: mirrorenv.render(cube, defines=d, seed=-1), "seed")
    _one_line_error(lambda: mirrorenv.render(cube, defines={"res": 0}), "film size 0x0")
    _one_line_error(lambda: mirrorenv.render(cube, defines={"res": 10 ** 6}), "2^32")
    _one_line_error(lambda: mirrorenv.render(cube, defines={**d, "cubemap": "x.exr"}), "x.exr")
    _one_line_error(lambda: mirrorenv.load_scene(str(tmp_path / "none.xml")), "file not found")
    _one_line_error(lambda: mirrorenv.load_scene("<scene version='3.0.0'><bogus/></scene>"),
                    "scene XML string")


def test06_memory_estimate_refuses_under_address_space_limit(tmp_path):
    """Under an 8 GiB address-space limit (``ulimit -v``), `-D res=20000` is refused
    before the render (it used to segfault), while a render that fits still runs."""
    import resource
    limit = 8 << 30

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    cmd = [sys.executable, "-m", "mirrorenv", "render", str(SCENES / "cubemap.xml"), "-q",
           "-o", str(tmp_path / "big.exr"), "-D", "res=20000"]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, preexec_fn=cap,
                         timeout=300)
    assert res.returncode == 1 and "memory" in res.stderr and "available" in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    cmd[-1] = "res=64"
    cmd[cmd.index(str(tmp_path / "big.exr"))] = str(tmp_path / "ok.exr")
    res = subprocess.run(cmd + ["-D", "spp=1"], capture_output=True, text=True, cwd=REPO,
                         preexec_fn=cap, timeout=300)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "ok.exr").is_file() and not (tmp_path / "big.exr").exists()


# ------------------------------------------------------------------------------------
# Same seed, same bits
# ------------------------------------------------------------------------------------

@pytest.mark.slow      # over 10 s (still run by the suite)
def test07_two_processes_bit_identical(tmp_path):
    """Two processes render scenes/teapot.xml (Gaussian pixel filter, `mirror`; 96 x 72,
    small enough for the suite) with the same seed: bit-identical, also with one thread against the default two; and stock
    `path` (scenes/demo.xml, a C++ integrator) likewise. Another seed differs."""
    teapot = SCENES / "teapot.xml"
    outs = [tmp_path / f"t{i}.npy" for i in range(3)]
    for out, extra in zip(outs, ([], ["-t", "1"], ["--seed", "5"])):
        res = run_cli("render", teapot, "-o", out, "-q", "--seed", "3", "-D", "res=96",
                      "-D", "height=72", "-D", "spp=8", *extra, timeout=600)
        assert res.returncode == 0, res.stderr
    a, b, c = (np.load(o) for o in outs)
    assert a.tobytes() == b.tobytes(), f"{np.mean(a != b):.1%} of the values differ"
    assert not np.array_equal(a, c)
    outs = [tmp_path / f"d{i}.npy" for i in range(2)]
    for out in outs:
        res = run_cli("render", SCENES / "demo.xml", "-o", out, "-q", "-D", "res=96",
                      "--spp", "8", timeout=600)
        assert res.returncode == 0, res.stderr
    assert np.load(outs[0]).tobytes() == np.load(outs[1]).tobytes()


def test08_ordered_splats_match_mitsuba(variant_llvm_ad_rgb):
    """The ordered splat computes the same image as Mitsuba's atomic one (same samples;
    the two differ only by the order of float additions: a relative 1e-5 allows ~100
    ulps of rounding in the sums of a few hundred weighted contributions)."""
    import mitsuba as mi
    import mirrorenv
    from mirrorenv.rendering import determinism
    for name, integrator in (("cubemap", None), ("demo", None), ("cubemap", "envmapping")):
        scene = mirrorenv.load_scene(str(SCENES / f"{name}.xml"), {"res": "32", "spp": "8"})
        integ = mi.load_dict({"type": integrator}) if integrator else scene.integrator()
        ours = np.array(determinism.render(scene, integrator=integ, seed=2))
        ref = np.array(mi.render(scene, integrator=integ, seed=2))
        assert ours.shape == ref.shape
        np.testing.assert_allclose(ours, ref, rtol=1e-5, atol=1e-5 * float(ref.max()))


def test09_ordered_splats_differentiable(variant_llvm_ad_rgb):
    """Through ``params=`` the ordered render gives mi.render's gradient (up to float
    rounding) and the same primal bits on every call."""
    import drjit as dr
    import mitsuba as mi
    import mirrorenv
    from mirrorenv.rendering import determinism
    scene = mirrorenv.load_scene(str(SCENES / "cubemap.xml"), {"res": "24", "spp": "2"})
    params = mi.traverse(scene)
    key = next(k for k in params.keys() if k.endswith(".data"))
    grads, images = [], []
    for fn in (mi.render, determinism.render, determinism.render):
        dr.enable_grad(params[key])
        params.update()
        img = fn(scene, params, seed=1)
        dr.backward(dr.mean(dr.square(img), axis=None))
        grads.append(np.array(dr.grad(params[key])))
        images.append(np.array(img))
        dr.disable_grad(params[key])
    assert images[1].tobytes() == images[2].tobytes()
    assert np.abs(grads[0]).max() > 0
    np.testing.assert_allclose(grads[1], grads[0], rtol=1e-4, atol=1e-4 * np.abs(grads[0]).max())


# ------------------------------------------------------------------------------------
# One thread, Ctrl-C
# ------------------------------------------------------------------------------------

def _small_defines(scene: Path) -> list[str]:
    text = scene.read_text()
    out = []
    for name, value in (("res", "12"), ("height", "9"), ("spp", "2")):
        if re.search(rf'<default\s+name="{name}"', text):
            out += ["-D", f"{name}={value}"]
    return out


def test10_one_thread_every_scene(tmp_path):
    """`-t 1` finishes on every scene (stock `envmap` reading an EXR used to deadlock
    in OpenEXR's thread pool), with the same bits as two threads. One process renders
    them all (the thread count switches between renders, as `-t` sets it); that two
    *processes* give the same bits is test07's."""
    scenes = sorted(SCENES.glob("*.xml"))
    argvs = [["render", path, "-o", tmp_path / f"{path.stem}_t{t}.npy", "-q", "-t", t,
              *_small_defines(path)] for path in scenes for t in ("1", "2")]
    results = run_cli_cases(argvs)            # (one process)
    for argv, r in zip(argvs, results):
        assert r.returncode == 0, f"{' '.join(map(str, argv))}\n{r.stderr}"
    for path in scenes:
        a, b = (np.load(tmp_path / f"{path.stem}_t{t}.npy") for t in ("1", "2"))
        assert a.tobytes() == b.tobytes(), path.name


def _cpu_seconds(pid: int) -> float:
    """CPU time (user + system) process ``pid`` has used so far (Linux ``/proc``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.slow      # over 10 s (still run by the suite)
def test11_sigint_at_several_moments(tmp_path):
    """SIGINT during start-up and scene loading, during the first kernel trace and
    during later passes (a render of ~128 passes of 1M samples, far longer than the
    last moment even on a fast machine): always `interrupted`, exit 130, one line, no
    traceback, no output file (or, if the render finished first, exit 0 and the file).

    The moments are CPU time the process has used, not wall time: on a loaded machine
    a wall-clock delay lands anywhere, and waiting on the process's own progress
    (polled every 20 ms) costs no more than the work up to that moment."""
    exe = Path(sys.executable).with_name("mirrorenv")
    # CPU seconds of the child; the first is past the interpreter's own start-up (site
    # imports, ~0.05 s), before which a SIGINT is Python's, not ours.
    moments = [0.3, 0.6, 1.0, 1.5, 2.5, 4.0]
    interrupted = 0
    for i, moment in enumerate(moments):
        out = tmp_path / f"r{i}.exr"
        # SIGINT as a terminal has it: a test run in the background (a non-interactive
        # shell's `&`) would hand the child SIGINT ignored.
        p = subprocess.Popen([str(exe), "render", str(SCENES / "cubemap.xml"), "-o", str(out),
                              "-D", "res=256", "-D", "spp=2048", "-q"], cwd=REPO,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        deadline = time.monotonic() + 120
        try:
            while p.poll() is None and _cpu_seconds(p.pid) < moment and time.monotonic() < deadline:
                time.sleep(0.02)
        except (OSError, IndexError):     # the process ended between poll and read
            pass
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=300)
        if p.returncode == 0:
            assert out.is_file()
            continue
        assert p.returncode == 130, f"at {moment} CPU s: rc {p.returncode}\n{stderr}"
        assert stderr.strip().endswith("interrupted") and len(stderr.strip().splitlines()) == 1, \
            f"at {moment} CPU s: {stderr}"
        assert not FORBIDDEN.search(stderr + stdout) and stdout == ""
        assert not out.exists()
        interrupted += 1
    assert sorted(os.listdir(tmp_path)) == sorted(f"r{i}.exr" for i in range(len(moments))
                                                  if (tmp_path / f"r{i}.exr").exists())
    assert interrupted >= len(moments) - 1


@pytest.mark.parametrize("mode", ["symbolic", "evaluated"])
def test12_interrupt_inside_a_loop_body_is_recognised(variant_llvm_ad_rgb, mode):
    """A Ctrl-C landing inside a Dr.Jit loop body (a plugin's code, run while the
    kernel is traced: the ~6-in-100 case of issue 9) reaches the CLI as a RuntimeError
    wrapping the KeyboardInterrupt; the CLI must still call it an interrupt."""
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.cli import _interrupted

    def body(i):
        raise KeyboardInterrupt
    with pytest.raises(BaseException) as info:
        dr.while_loop((mi.UInt32(0, 1),), lambda i: i < 3, body, mode=mode)
    assert not isinstance(info.value, KeyboardInterrupt)     # it does arrive wrapped
    assert _interrupted(info.value)
    assert not _interrupted(RuntimeError("dr.while_loop(): encountered an exception"))
