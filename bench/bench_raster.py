"""Benchmark: the OpenGL pipeline (:mod:`mirrorenv.raster`) against the ray tracers,
frames per second in the same run on the same scene and resolution.

The scene is the quiz (``scenes/quiz.xml``: the framed square mirror, two spheres, two
cubes, a floor, a lat-long HDRI) at 512 x 512. One frame is:

* raster: drawing the scene (per-fragment or per-vertex shaders; without and with
  4x MSAA) and reading the float image back into NumPy; the scene is uploaded once;
* ``envmapping`` and ``mirror``: ``mi.render`` at 1 sample per pixel, evaluated (the
  image in memory), kernels compiled beforehand (warm).

Printed as ``ours`` = raster frames/s, ``baseline`` = the ray tracer's frames/s,
ratio = how many raster frames fit in one ray-traced frame. On a machine without a
GPU OpenGL runs on Mesa's llvmpipe (CPU threads), like Dr.Jit's LLVM backend.

    .venv/bin/python bench/bench_raster.py [--quick]
"""

from __future__ import annotations

import sys
import time

from common import REPO, best_of, report

QUICK = "--quick" in sys.argv
RES = 64 if QUICK else 512
FRAMES = 3 if QUICK else 10


def ray_tracer_fps(scene, integrator) -> float:
    import drjit as dr
    import mitsuba as mi

    def frame():
        img = mi.render(scene, integrator=integrator, spp=1)
        dr.eval(img)
        dr.sync_thread()
    frame()                                         # compile (or load) the kernel
    return 1.0 / best_of(frame, repeat=3)


def main() -> int:
    import mitsuba as mi
    import mirrorenv
    from mirrorenv import raster
    from mirrorenv.rendering.renderer import load_scene
    mirrorenv.set_variant("llvm_ad_rgb")
    scene_file = str(REPO / "scenes" / "quiz.xml")
    scene = load_scene(scene_file, defines={"res": str(RES)})
    fps_env = ray_tracer_fps(scene, mi.load_dict({"type": "envmapping"}))
    fps_mirror = ray_tracer_fps(scene, mi.load_dict({"type": "mirror"}))
    print(f"ray tracers at {RES}x{RES}, 1 spp: envmapping {fps_env:.3g} frames/s "
          f"({1e3 / fps_env:.1f} ms/frame), mirror {fps_mirror:.3g} frames/s "
          f"({1e3 / fps_mirror:.1f} ms/frame)", flush=True)
    ctx = raster.create_context()
    print(f"OpenGL: {raster.gl_info(ctx)}", flush=True)
    for msaa in (0, 4):
        t0 = time.perf_counter()
        r = raster.Renderer(scene, msaa=msaa, ctx=ctx)
        setup = time.perf_counter() - t0
        for lookup in ("fragment", "vertex"):
            fps = r.frames_per_second(lookup, frames=FRAMES)
            name = f"raster {lookup} msaa {msaa}"
            print(f"{name}: {fps:.3g} frames/s ({1e3 / fps:.1f} ms/frame; scene upload "
                  f"{setup:.2f} s once)", flush=True)
            report(f"{name} vs envmapping", fps, fps_env, unit="frames/s")
            report(f"{name} vs mirror", fps, fps_mirror, unit="frames/s")
        r.release()
    ctx.release()
    return 0


if __name__ == "__main__":
    sys.exit(main())
