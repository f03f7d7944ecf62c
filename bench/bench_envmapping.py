"""Benchmark: ``envmapping`` against raw primary ray casting on two spheres (a mirror
and a glass ball), per environment emitter, baselines measured in the same run.

The same camera rays (``RES x RES x SPP``), ``envmapping.trace`` against
``scene.ray_intersect`` (the interaction's ``t``, ``p`` and ``n`` evaluated), best of
interleaved repeats (ours, raw, ours, ...), warm kernels. The environment is one real
HDRI as stock ``envmap`` (lat-long) and converted by mirrorenv to ``cubemap`` (N = H/2)
and ``spheremap`` (N = H). Target (issue 11 item 5): ratio <= 2. Also, for
information, the floor of any environment-map shader: raw casting plus one
environment lookup per ray, and the lobes' samples in one virtual call against two,
the lobes skipped by SIMD packets without a hit against masked, and both against neither.

Measured (issue 25, ``--cpu``, 2 shared cores, load 3-5): see the module docstring of
``envmapping``; the lookups are gathers bound by memory (random directions over a
1024x512 map: 27 ms per 2^20 lookups, of which 1.8 ms is the direction-to-texel
arithmetic), so the shader's cost above raw casting is its lookups first.

    .venv/bin/python bench/bench_envmapping.py [--quick] [--cpu]
"""

from __future__ import annotations

import sys

from common import best_of_interleaved, REPO, report

QUICK = "--quick" in sys.argv
RES = 64 if QUICK else 256
SPP = 2 if QUICK else 16
HDRI = REPO / "mirrorenv" / "data" / "hdri" / "courtyard.exr"




def _emitters():
    import mitsuba as mi
    import numpy as np
    from mirrorenv.tools.convert import convert
    from mirrorenv.io.images import read_image
    ll = np.maximum(read_image(HDRI), 0).astype(np.float32)
    if QUICK:
        ll = ll.reshape(64, ll.shape[0] // 64, 128, ll.shape[1] // 128, 3).mean(axis=(1, 3))
    cube = convert(ll, "latlong", "cube", progress=False)
    sphere = convert(ll, "latlong", "sphere", progress=False)
    return {"envmap": {"type": "envmap", "bitmap": mi.Bitmap(ll)},
            "cubemap": {"type": "cubemap", "data": mi.TensorXf(cube)},
            "spheremap": {"type": "spheremap", "data": mi.TensorXf(sphere)}}


def main():
    import drjit as dr
    import mirrorenv
    mirrorenv.set_variant()
    import mitsuba as mi
    T = mi.ScalarTransform4f
    print(f"{'quick' if QUICK else 'full'} run: {RES}x{RES}, {SPP} spp, {mi.variant()}")
    for name, emitter in _emitters().items():
        scene = mirrorenv.load_scene({
            "type": "scene", "integrator": {"type": "envmapping"},
            "sensor": {"type": "perspective", "fov": 40,
                       "to_world": T().look_at([0, 1.2, 5], [0, 0.5, 0], [0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": RES, "height": RES,
                                "rfilter": {"type": "box"}}},
            "env": emitter,
            "m": {"type": "sphere", "center": [-0.7, 0.6, 0], "radius": 0.6,
                  "bsdf": {"type": "conductor", "material": "none"}},
            "g": {"type": "sphere", "center": [0.7, 0.6, 0], "radius": 0.6,
                  "bsdf": {"type": "glass", "eta": 1.5}}})
        integ = scene.integrator()
        sensor = scene.sensors()[0]
        n = RES * RES * SPP
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(0, n)
        idx = dr.arange(mi.UInt32, n) // SPP
        pos = mi.Point2f(mi.Float(idx % RES), mi.Float(idx // RES)) + sampler.next_2d()
        ray, _ = sensor.sample_ray(0.0, 0.5, pos / RES, mi.Point2f(0.5))
        dr.eval(ray)
        env = scene.environment()

        def raw():
            si = scene.ray_intersect(ray)
            dr.eval(si.t, si.p, si.n)
            dr.sync_thread()

        def one_lookup():
            si = scene.ray_intersect(ray)
            dr.eval(env.eval(si))
            dr.sync_thread()

        # The sampler's state is an input like the rays: seeded and stored outside the
        # timed part (a render seeds it for the camera rays anyway).
        seeded = mi.load_dict({"type": "independent"})
        seeded.seed(0, n)
        dr.eval(seeded)

        def ours():
            # primal=True: what a primal mi.render traces (no derivatives wanted).
            L, valid, _ = integ.trace(scene, seeded.clone(), ray, primal=True)
            dr.eval(L, valid)
            dr.sync_thread()

        def ours_two_calls():
            # The lobes' two one-lobe samples as two virtual calls (before issue 25's
            # one dr.dispatch for both; same bits).
            integ.one_call = False
            try:
                ours()
            finally:
                integ.one_call = True

        def ours_masked():
            # The lobes masked for SIMD packets without a hit (before issue 25's branch).
            integ.skip_misses = False
            try:
                ours()
            finally:
                integ.skip_misses = True

        def ours_before():
            integ.one_call = integ.skip_misses = False
            try:
                ours()
            finally:
                integ.one_call = integ.skip_misses = True

        fns = [ours, raw, one_lookup, ours_two_calls, ours_masked, ours_before]
        for f in fns:
            f()
        t_ours, t_raw, t_one, t_two, t_masked, t_before = best_of_interleaved(fns, 15)
        report(f"envmapping vs raw primary rays, two spheres ({name})", t_ours, t_raw, target="<= 2")
        report(f"  raw rays + one lookup per ray ({name})", t_one, t_raw, target="info")
        report(f"  both lobes in one virtual call vs two ({name})", t_ours, t_two, target="info")
        report(f"  packets without a hit skip the lobes vs masked ({name})", t_ours, t_masked,
               target="info")
        report(f"  both (issue 25, session 6) vs neither (before) ({name})", t_ours, t_before,
               target="info")


if __name__ == "__main__":
    main()
