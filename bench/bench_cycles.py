"""Benchmark: ``mirror`` at its defaults against Blender Cycles 4.5 (CPU) at equal samples
per pixel, on the same scene, each timed warm in its own process (issue 25: at least
10x faster).

The scene is built once in Blender's frame (Z up) for both: a mirror sphere and a glass
sphere (IOR 1.5) in the courtyard HDRI, 160x120, a box pixel filter, 64 spp, at most 16
bounces. Mitsuba: analytic spheres, ``conductor`` (``material="none"``) and mirrorenv's
``glass``, the lat-long ``envmap`` turned into Blender's frame by ``to_world =
[[0,0,1],[1,0,0],[0,1,0]]`` (``docs/conventions.md``: Cycles' equirectangular centre is
+X, top +Z). Cycles: UV spheres (128 x 64, smooth; its point-cloud spheres refract
15-26% off), a sharp Glossy BSDF and a Glass BSDF, the same image as Environment
Texture, no denoising, no adaptive sampling, no clamping, all bounces 16, two threads.

Times are wall seconds (``--cpu``: CPU seconds) of a warm render (the second of two; Cycles' includes its scene
sync and BVH build, as a user's render does), best of three. Both images' means are
printed: the scenes agree to the spheres' tessellation and Cycles' half-texel row
offset (a few per cent at most), so the times are for the same picture.

Cycles runs in its own interpreter, because ``bpy`` 4.5 needs Python 3.11 and
NumPy < 2: ``bash setup.sh cycles`` makes ``.venv-cycles`` with ``bpy==4.5.18``
(~1.5 GB; a ``git worktree`` uses its main checkout's); ``MIRRORENV_BPY_PYTHON`` names
another interpreter. Without one the benchmark says so and stops (exit 0).

``--cpu``: CPU seconds of each process (all its threads) instead of wall seconds: on a
shared machine Cycles' wall time suffers more from the others' load than mirrorenv's
(samples only, wall: 0.26x quiet, 0.08-0.16x at load 5-8); CPU time does not depend on
the load, but counts Cycles' worker threads whether they compute or wait (18:16, load
5: samples only 0.137x CPU, 0.122x wall; totals 0.046x, 0.038x). The quiet wall figure
is the one a user sees.

    .venv/bin/python bench/bench_cycles.py [--quick] [--cpu]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from common import CPU, clock, REPO, report, SMOKE

QUICK = "--quick" in sys.argv or SMOKE
W, H = (80, 60) if QUICK else (160, 120)
SPP = 16 if QUICK else 64
MAX_BOUNCES = 16
HDRI = REPO / "mirrorenv" / "data" / "hdri" / "courtyard.exr"
#: Blender's frame (Z up): camera, target, spheres (centre, radius).
ORIGIN, TARGET, FOV = (0.0, -5.0, 1.2), (0.0, 0.0, 0.5), 40.0
MIRROR_BALL, GLASS_BALL = ((-0.7, 0.0, 0.6), 0.6), ((0.7, 0.0, 0.6), 0.6)

CYCLES_CHILD = r"""
import json, math, sys, time
import bpy, mathutils
a = json.loads(sys.argv[1])
bpy.ops.wm.read_factory_settings(use_empty=True)
sc = bpy.context.scene
sc.render.engine = "CYCLES"
cy = sc.cycles
cy.device = "CPU"
cy.samples = a["spp"]
cy.use_adaptive_sampling = False
cy.use_denoising = False
cy.seed = 0
cy.sample_clamp_direct = cy.sample_clamp_indirect = 0.0
cy.max_bounces = cy.glossy_bounces = cy.transmission_bounces = a["bounces"]
cy.diffuse_bounces = cy.volume_bounces = 0
cy.transparent_max_bounces = a["bounces"]
cy.pixel_filter_type = "BOX"
sc.render.resolution_x, sc.render.resolution_y = a["w"], a["h"]
sc.render.resolution_percentage = 100
sc.render.threads_mode = "FIXED"
sc.render.threads = a["threads"]
sc.view_settings.view_transform = "Standard"
sc.render.image_settings.file_format = "OPEN_EXR"
sc.render.image_settings.color_depth = "32"

world = bpy.data.worlds.new("env")
sc.world = world
world.use_nodes = True
nt = world.node_tree
tex = nt.nodes.new("ShaderNodeTexEnvironment")
tex.image = bpy.data.images.load(a["hdri"])
tex.interpolation = "Linear"
nt.links.new(tex.outputs["Color"], nt.nodes["Background"].inputs["Color"])

def ball(centre, radius, shader, **inputs):
    bpy.ops.mesh.primitive_uv_sphere_add(segments=128, ring_count=64, radius=radius,
                                         location=centre)
    ob = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    m = bpy.data.materials.new(shader)
    m.use_nodes = True
    mt = m.node_tree
    mt.nodes.remove(mt.nodes["Principled BSDF"])
    s = mt.nodes.new(shader)
    for k, v in inputs.items():
        s.inputs[k].default_value = v
    if hasattr(s, "distribution"):
        s.distribution = "GGX"              # roughness 0: a perfect mirror / smooth glass
    mt.links.new(s.outputs[0], mt.nodes["Material Output"].inputs["Surface"])
    ob.data.materials.append(m)

ball(*a["mirror"], "ShaderNodeBsdfGlossy", Color=(1, 1, 1, 1), Roughness=0.0)
ball(*a["glass"], "ShaderNodeBsdfGlass", Color=(1, 1, 1, 1), Roughness=0.0, IOR=1.5)

cam = bpy.data.cameras.new("cam")
cam.sensor_fit = "HORIZONTAL"
cam.angle = math.radians(a["fov"])
ob = bpy.data.objects.new("cam", cam)
sc.collection.objects.link(ob)
ob.location = a["origin"]
d = mathutils.Vector(a["target"]) - mathutils.Vector(a["origin"])
ob.rotation_euler = d.to_track_quat("-Z", "Y").to_euler()
sc.camera = ob

def timed(spp):
    cy.samples = spp
    times = []
    clock = time.process_time if a["cpu"] else time.perf_counter
    for _ in range(a["repeat"] + 1):      # the first call loads kernels: not counted
        t0 = clock()
        bpy.ops.render.render()
        times.append(clock() - t0)
    return min(times[1:])
one = timed(1)                             # the fixed cost: sync, BVH, background map
full = timed(a["spp"])
bpy.data.images["Render Result"].save_render(a["exr"])
print("RESULT " + json.dumps({"seconds": full, "one": one, "version": bpy.app.version_string}))
"""


def best_of_clock(fn, repeat):
    """Smallest :data:`common.clock` time (wall, or CPU with ``--cpu``) of ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return min(times)


def bpy_python() -> str | None:
    """The interpreter that has ``bpy``: ``MIRRORENV_BPY_PYTHON``, else ``.venv-cycles`` of
    this checkout, else that of the main checkout when this one is a ``git worktree``
    (``.venv-cycles`` is ignored by git, so a worktree has none of its own)."""
    if os.environ.get("MIRRORENV_BPY_PYTHON"):
        p = Path(os.environ["MIRRORENV_BPY_PYTHON"])
        return str(p) if p.is_file() else None
    roots = [REPO]
    try:
        common = subprocess.run(["git", "rev-parse", "--path-format=absolute", "--git-common-dir"],
                                cwd=REPO, capture_output=True, text=True, timeout=10).stdout.strip()
        if common:
            roots.append(Path(common).parent)
    except (OSError, subprocess.SubprocessError):
        pass
    for root in roots:
        p = root / ".venv-cycles" / "bin" / "python"
        if p.is_file():
            return str(p)
    return None


def cycles(python: str, exr: Path, repeat: int) -> dict:
    args = {"spp": SPP, "bounces": MAX_BOUNCES, "w": W, "h": H, "threads": os.cpu_count() or 1,
            "hdri": str(HDRI), "mirror": MIRROR_BALL, "glass": GLASS_BALL, "fov": FOV,
            "origin": ORIGIN, "target": TARGET, "exr": str(exr), "repeat": repeat,
            "cpu": CPU}
    r = subprocess.run([python, "-c", CYCLES_CHILD, json.dumps(args)], capture_output=True,
                       text=True, timeout=900)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    if r.returncode != 0 or not lines:
        raise SystemExit(f"bench_cycles: Cycles failed: {(r.stderr or r.stdout).strip().splitlines()[-1:]}")
    return json.loads(lines[-1][len("RESULT "):])


def mitsuba_scene():
    import mitsuba as mi
    T = mi.ScalarTransform4f
    to_blender = T([[0, 0, 1, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
    return {
        "type": "scene", "integrator": {"type": "mirror"},
        "sensor": {"type": "perspective", "fov": FOV,
                   "to_world": T().look_at(ORIGIN, TARGET, [0, 0, 1]),
                   "film": {"type": "hdrfilm", "width": W, "height": H,
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": SPP}},
        "env": {"type": "envmap", "filename": str(HDRI), "to_world": to_blender},
        "m": {"type": "sphere", "center": list(MIRROR_BALL[0]), "radius": MIRROR_BALL[1],
              "bsdf": {"type": "conductor", "material": "none"}},
        "g": {"type": "sphere", "center": list(GLASS_BALL[0]), "radius": GLASS_BALL[1],
              "bsdf": {"type": "glass", "eta": 1.5}}}


def main():
    python = bpy_python()
    if python is None:
        print("bench_cycles: no interpreter with bpy (bash setup.sh cycles, or set "
              "MIRRORENV_BPY_PYTHON): skipped")
        return
    import numpy as np
    import mirrorenv
    mirrorenv.set_variant()
    print(f"{'quick' if QUICK else 'full'} run: {W}x{H}, {SPP} spp, at most {MAX_BOUNCES} bounces")
    repeat = 1 if QUICK else 3
    with tempfile.TemporaryDirectory() as tmp:
        exr = Path(tmp) / "cycles.exr"
        c = cycles(python, exr, repeat)
        img_c = mirrorenv.read_image(exr)[..., :3]
    scene = mirrorenv.load_scene(mitsuba_scene())
    img_m = mirrorenv.render(scene, progress=False, numpy=True)[..., :3]    # warm-up
    mirrorenv.render(scene, spp=1, progress=False)
    t_m = best_of_clock(lambda: mirrorenv.render(scene, progress=False, numpy=True), repeat)
    t_m1 = best_of_clock(lambda: mirrorenv.render(scene, spp=1, progress=False, numpy=True), repeat)
    print(f"Blender {c['version']} Cycles CPU; image means: mirror {img_m.mean():.4f}, "
          f"Cycles {img_c.mean():.4f} (ratio {img_m.mean() / img_c.mean():.3f})")
    print(f"fixed cost (a 1-spp render): mirror {t_m1:.3f} s, Cycles {c['one']:.3f} s")
    report(f"mirror (defaults) vs Cycles at equal spp, mirror + glass ball", t_m, c["seconds"],
           target="<= 0.1")
    # The second look: Cycles' time has a fixed part (scene sync, BVH, the background's
    # importance map) that a longer render amortizes; the samples alone compare too.
    report(f"  samples only ({SPP} spp minus 1 spp), mirror vs Cycles", t_m - t_m1,
           c["seconds"] - c["one"], target="info")


if __name__ == "__main__":
    main()
