"""Benchmark: noise of dispersion at equal time, ``mirror`` with the path state and the
spectral ray tree (issue 19) against today's lane redraw at every crossing, both
measured in this run.

Scenes: ``scenes/diamond.xml`` with ``integrator=mirror``, and prism.xml's SF11 prism
seen from the camera side in the same studio HDRI (mirror cannot render prism.xml: see
``_load``), in ``llvm_ad_spectral`` at a reduced size. "Today" is the same integrator with
``lane_state = False`` (every dispersive refraction keeps one of the 4 hero lanes at
random with weight 4, so a path through k crossings survives with probability
4^(1-k)); "ours" keeps the lane of the first crossing and splits the lanes in the
tree's levels (default ``split_depth = 2``). Both are unbiased estimates of one image.

Method: the time per sample of each (warm kernels, best of interleaved repeats); the
budget is the time today's takes for ``SPP_OLD`` samples per pixel, and ours gets the
samples per pixel that fit the same time. RMSE against a ``REF_SPP`` reference
rendered with ours (the reference's own error, sigma/sqrt(REF_SPP), is reported), over
``SEEDS`` independent renders, over the whole image and over the pixels where the
camera sees the glass (the dispersion is there; the environment seen directly has the
same jitter noise in both). Target: RMSE ratio
ours / today <= 0.25 at equal time.

    .venv/bin/python bench/bench_dispersion.py [--quick]
"""

from __future__ import annotations

import sys
import time

from common import REPO, report

QUICK = "--quick" in sys.argv
RES = 16 if QUICK else 32
REF_SPP = 256 if QUICK else 4096
SPP_OLD = 16 if QUICK else 64
SEEDS = 2 if QUICK else 4
SCENES = ("diamond", "prism")


def _load(name, state):
    import mitsuba as mi
    from mirrorenv.rendering.renderer import load_scene
    if name == "diamond":
        scene = load_scene(str(REPO / "scenes" / "diamond.xml"),
                           {"res": str(RES), "integrator": "mirror"})
    else:
        # prism.xml's prism (meshes/prism.ply, SF11) seen from the camera side in
        # diamond.xml's studio: mirror cannot render prism.xml itself (its beam is a
        # `directionalarea` emitter, whose eval_direction Mitsuba does not implement,
        # and its spectrum on the screen is a caustic, ptracer's job).
        T = mi.ScalarTransform4f
        scene = load_scene({
            "type": "scene", "integrator": {"type": "mirror", "max_depth": 16},
            "sensor": {"type": "perspective", "fov": 40,
                       "to_world": T().look_at([0.4, 0.5, 3.0], [0, 0, 0], [0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": RES, "height": RES}},
            "env": {"type": "envmap", "filename": str(REPO / "mirrorenv" / "data" / "hdri" / "studio.exr"),
                    "to_world": T().rotate([0, 1, 0], 120)},
            "prism": {"type": "ply", "filename": str(REPO / "scenes" / "meshes" / "prism.ply"),
                      "face_normals": True, "to_world": T().rotate([0, 1, 0], 70).scale(1.4),
                      "bsdf": {"type": "glass", "eta": "sf11"}}})
    scene.integrator().lane_state = state
    return scene


def _render(scene, spp, seed):
    import mitsuba as mi
    import numpy as np
    img = np.array(mi.render(scene, spp=spp, seed=seed), dtype=np.float64)
    return img


def _glass_pixels(scene):
    """Pixels whose centre ray first hits a glass shape (``(H, W)`` bool)."""
    import mitsuba as mi
    import numpy as np
    sensor = scene.sensors()[0]
    w, h = sensor.film().crop_size()
    y, x = np.mgrid[0:h, 0:w]
    ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(((x + 0.5) / w).ravel(), ((y + 0.5) / h).ravel()),
                               mi.Point2f(0.5))
    si = scene.ray_intersect(ray)
    glass = [s for s in scene.shapes() if s.bsdf() is not None and getattr(s.bsdf(), "dispersive", False)]
    mask = mi.Bool(False)
    for s in glass:
        mask |= si.shape == mi.ShapePtr(s)
    return np.array(mask & si.is_valid()).reshape(h, w)


def _time_per_spp(scenes, spp=4, repeat=3):
    """Seconds per sample per pixel of each scene's render, best of interleaved repeats."""
    times = [[] for _ in scenes]
    for s in scenes:                                     # warm-up: compile the kernels
        _render(s, spp, 0)
    for r in range(repeat):
        for t, s in zip(times, scenes):
            t0 = time.perf_counter()
            _render(s, spp, 100 + r)
            t.append(time.perf_counter() - t0)
    return [min(t) / spp for t in times]


def main():
    import numpy as np
    import mirrorenv
    mirrorenv.set_variant("llvm_ad_spectral")
    import mitsuba as mi
    print(f"{'quick' if QUICK else 'full'} run: {RES}x{RES}, reference {REF_SPP} spp, "
          f"today {SPP_OLD} spp, {SEEDS} seeds, {mi.variant()}")
    for name in SCENES:
        old, new = _load(name, False), _load(name, True)
        t_old, t_new = _time_per_spp([old, new])
        budget = t_old * SPP_OLD
        spp_new = max(1, int(round(budget / t_new)))
        t0 = time.perf_counter()
        quarters = [_render(new, REF_SPP // 4, 10_000 + i) for i in range(4)]
        ref = np.mean(quarters, axis=0)
        ref_err = np.sqrt(np.mean(np.var(quarters, axis=0, ddof=1) / 4))
        print(f"{name}: time per spp today {t_old * 1e3:.1f} ms, ours {t_new * 1e3:.1f} ms "
              f"({t_new / t_old:.2f}x); equal time: today {SPP_OLD} spp, ours {spp_new} spp; "
              f"reference {time.perf_counter() - t0:.0f} s", flush=True)
        mask = _glass_pixels(new)
        rmse = {}
        for label, scene, spp in (("today", old, SPP_OLD), ("ours", new, spp_new)):
            errs = [_render(scene, spp, seed) - ref for seed in range(SEEDS)]
            rmse[label] = (np.sqrt(np.mean([np.mean(e ** 2) for e in errs])),
                           np.sqrt(np.mean([np.mean(e[mask] ** 2) for e in errs])))
        # The reference's own error, from the spread of its four quarters' renders.
        print(f"{name}: glass pixels {mask.mean():.0%} of the image; reference RMS error "
              f"{ref_err:.3g} (ours {rmse['ours'][0]:.3g}, today {rmse['today'][0]:.3g})", flush=True)
        report(f"{name} RMSE at equal time, whole image", rmse["ours"][0], rmse["today"][0],
               unit="", target="<= 0.25")
        report(f"{name} RMSE at equal time, glass pixels", rmse["ours"][1], rmse["today"][1],
               unit="", target="<= 0.25")
        # For information: the lane state alone (single chains, split_depth = 0), same budget.
        alone = _load(name, True)
        alone.integrator().split_depth = 0
        t_alone = _time_per_spp([alone])[0]
        spp_alone = max(1, int(round(budget / t_alone)))
        errs = [_render(alone, spp_alone, seed) - ref for seed in range(SEEDS)]
        report(f"{name} RMSE at equal time, lane state alone (split_depth=0, {spp_alone} spp)",
               np.sqrt(np.mean([np.mean(e ** 2) for e in errs])), rmse["today"][0], unit="")


if __name__ == "__main__":
    main()
