"""Benchmark: noise of dispersion at equal time, ``mirror`` with the path state and the
spectral ray tree (issue 19) against today's lane redraw at every crossing, both
measured in this run.

Scenes, in ``llvm_ad_spectral``, each at its own resolution (200 x 200) over a 64 x 64
crop of the glass (where the dispersion is; the film's ``crop_offset``):
``scenes/diamond.xml`` with ``integrator=mirror``, one crop on the brilliant (its
"fire"), one on the BK7 ball; and prism.xml's SF11 prism seen from the camera side in
the same studio HDRI (``mirror`` cannot render prism.xml: see ``_load``). Why the
scene's resolution and not a small image: at 32 x 32 a pixel of the brilliant holds
dozens of facets and lamp sparkles, so the noise of the pixel's own integral (the
jitter), which both estimators share, is most of the error and one pixel held 70% of
it; at the resolution users render, a pixel sees a facet or two.

"Today" is the same integrator with ``lane_state = False`` (the code path of before
issue 19: no lane state in the loop, the glass redraws one of the 4 hero lanes at every
dispersive refraction with weight 4, so a path through k crossings survives with
probability 4^(1-k) with weight 4^k; its bits are those of before, camera samples
i.i.d. as the scene's ``independent`` sampler draws them); "ours" is ``mirror`` at its
defaults: it keeps the lane of the first crossing, splits the lanes in the tree's
levels (default ``split_depth = 2``, levels counted in forks), takes the escapes below
them out of the Fresnel coin (``plugins/integrators/mirror.py``, Dispersion) and
stratifies each pixel's film positions and wavelength samples over its spp
(:class:`mirrorenv.rendering.dispersion.PixelStrataSampler`). Both are unbiased
estimates of one image, the reference's. Footprints do not apply here (stock
``envmap`` has no ``eval_footprint``: both integrators point-sample it, as a user of
these scenes gets); with ``latlongmap`` and ``filter="footprint"`` the tree's filtered
lookups cost 2.5-2.7x its point ones on the ball for 37% less variance per sample, a
loss at equal time.

Measured (2-core LLVM, shared, load 4-6; RMSE ratio ours / today at equal CPU time,
median over renders in brackets; three runs): brilliant 0.277-0.279 (0.314-0.316) at
8.7-10.8x today's time per sample, BK7 ball 0.505 (0.492) at 5.2-5.6x, prism
0.075-0.103 at 7.2-8.4x; with i.i.d. pixel samples (``pixel_strata = False``, the
tree of before this change) 0.285, 0.68-0.77 and 0.22-0.23. (Timed as before, 4 spp with the
per-render tracing cost counted, the tree without the strata had read 0.24-0.26,
0.55-0.63 and 0.14-0.16.) What limits the ball and the
brilliant is the time per sample: 15.8 and 42 loop iterations per camera ray against
today's 5.8 and 7.3 (four lanes each followed through the glass, where today's chains
die), and a per-sample variance 85-99% of which sits in the 1% of pixels that see the
studio's small lamps (through the coin's continuations, the pixel's position and the
wavelengths, in comparable parts on the brilliant).

Method: CPU time per sample of each (:func:`_time_per_spp`: the slope between two
sample counts, warm kernels, best of interleaved repeats; CPU time, not wall time: the
machine is shared); the budget is the time today's takes for ``SPP_OLD`` samples per
pixel, and ours gets the samples per pixel that fit in it.
RMSE against a ``REF_SPP`` reference rendered once with ours and cached in the
temporary folder (``mirrorenv-bench-dispersion/``; its own error, from the spread of
its four quarters, is printed). Today's error is heavy-tailed (a weight of 4^k on a
lamp: one sample in millions decides its mean square), so its RMSE is the root of the
mean square error over ``SEEDS_OLD`` independent renders, and the median over renders
is printed beside it (what a typical render shows). Target: RMSE ratio ours / today
<= 0.25 at equal time.

    .venv/bin/python bench/bench_dispersion.py [--quick]
"""

from __future__ import annotations

import hashlib
import sys
import tempfile
import time
from pathlib import Path

from common import REPO, SMOKE, report

QUICK = "--quick" in sys.argv or SMOKE
RES = 200
CROP = 16 if QUICK else 64
REF_SPP = 256 if QUICK else 4096
SPP_OLD = 16 if QUICK else 64
SEEDS_OLD = 4 if QUICK else 48
SEEDS = 2 if QUICK else 8
#: (label, scene, crop offset (x, y) of the CROP x CROP window at RES x RES)
VIEWS = (("diamond (brilliant)", "diamond", (26, 78)),
         ("diamond (BK7 ball)", "diamond", (124, 44)),
         ("prism", "prism", (68, 68)))
CACHE = Path(tempfile.gettempdir()) / "mirrorenv-bench-dispersion"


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


def _crop(scene, offset):
    """Render only the CROP x CROP window at ``offset`` of the RES x RES film."""
    import mitsuba as mi
    params = mi.traverse(scene.sensors()[0])
    params["film.crop_size"] = mi.ScalarVector2u(CROP, CROP)
    params["film.crop_offset"] = mi.ScalarPoint2u(*offset)
    params.update()
    return scene


def _render(scene, spp, seed):
    import mitsuba as mi
    import numpy as np
    img = np.array(mi.render(scene, spp=spp, seed=seed), dtype=np.float64)
    return img


def _reference(label, scene):
    """The REF_SPP reference of ``scene`` (ours) and its RMS error, cached on disk."""
    import numpy as np
    import mitsuba as mi
    xml = (REPO / "scenes" / "diamond.xml").read_text() if "diamond" in label else ""
    key = hashlib.sha256(repr((label, RES, CROP, REF_SPP, mi.variant(), xml,
                               str(scene.sensors()[0].film().crop_offset()))).encode()).hexdigest()[:16]
    path = CACHE / f"{key}.npz"
    if path.exists():
        data = np.load(path)
        return data["ref"], float(data["err"]), 0.0
    t0 = time.perf_counter()
    quarters = [_render(scene, REF_SPP // 4, 10_000 + i) for i in range(4)]
    ref = np.mean(quarters, axis=0)
    err = float(np.sqrt(np.mean(np.var(quarters, axis=0, ddof=1) / 4)))
    CACHE.mkdir(exist_ok=True)
    np.savez(path, ref=ref, err=err)
    return ref, err, time.perf_counter() - t0


def _time_per_spp(scenes, spp=(4, 16), repeat=3):
    """CPU seconds per sample per pixel of each scene's render: the slope between
    renders at ``spp[0]`` and ``spp[1]`` (best of interleaved repeats each), i.e.
    without the per-render cost (tracing the kernel in Python, ~40 ms today's and
    ~140 ms ours), which a 64 x 64 crop weighs ten times as much as the scene's own
    200 x 200 frame does (timing 4 spp with it counted today's samples 2.7x, ours'
    1.6x too dear, and so favoured ours by sqrt(1.7))."""
    lo, hi = [[] for _ in scenes], [[] for _ in scenes]
    for s in scenes:                                     # warm-up: compile the kernels
        _render(s, spp[0], 0)
        _render(s, spp[1], 0)
    for r in range(repeat):
        for a, b, s in zip(lo, hi, scenes):
            for t, n in ((a, spp[0]), (b, spp[1])):
                t0 = time.process_time()
                _render(s, n, 100 + r)
                t.append(time.process_time() - t0)
    return [max(min(b) - min(a), 1e-9) / (spp[1] - spp[0]) for a, b in zip(lo, hi)]


def main():
    import numpy as np
    import mirrorenv
    mirrorenv.set_variant("llvm_ad_spectral")
    import mitsuba as mi
    print(f"{'quick' if QUICK else 'full'} run: {CROP}x{CROP} crops of {RES}x{RES}, reference "
          f"{REF_SPP} spp, today {SPP_OLD} spp x {SEEDS_OLD} renders, ours {SEEDS} renders, "
          f"{mi.variant()}")
    for label, name, offset in VIEWS:
        old, new = _crop(_load(name, False), offset), _crop(_load(name, True), offset)
        t_old, t_new = _time_per_spp([old, new])
        budget = t_old * SPP_OLD
        spp_new = max(1, int(round(budget / t_new)))
        ref, ref_err, t_ref = _reference(label, new)
        print(f"{label}: CPU time per spp today {t_old * 1e3:.1f} ms, ours {t_new * 1e3:.1f} ms "
              f"({t_new / t_old:.2f}x); equal time: today {SPP_OLD} spp, ours {spp_new} spp; "
              f"reference RMS error {ref_err:.3g}" + (f" (rendered in {t_ref:.0f} s)" if t_ref else " (cached)"),
              flush=True)
        mse = {}
        for who, scene, spp, seeds in (("today", old, SPP_OLD, SEEDS_OLD), ("ours", new, spp_new, SEEDS)):
            mse[who] = np.array([np.mean((_render(scene, spp, seed) - ref) ** 2) for seed in range(seeds)])
        rmse = {who: float(np.sqrt(m.mean())) for who, m in mse.items()}
        med = {who: float(np.sqrt(np.median(m))) for who, m in mse.items()}
        print(f"{label}: per-render RMSE today {np.sqrt(mse['today'].min()):.3g} .. "
              f"{np.sqrt(mse['today'].max()):.3g} (median {med['today']:.3g}), ours "
              f"{np.sqrt(mse['ours'].min()):.3g} .. {np.sqrt(mse['ours'].max()):.3g} "
              f"(median {med['ours']:.3g}); median ratio {med['ours'] / med['today']:.3f}", flush=True)
        report(f"{label} RMSE at equal time", rmse["ours"], rmse["today"], unit="", target="<= 0.25")
        # For information, same budget: ours with i.i.d. pixel samples (no
        # PixelStrataSampler), and the lane state alone (single chains, split_depth = 0).
        iid = _crop(_load(name, True), offset)
        iid.integrator().pixel_strata = False
        alone = _crop(_load(name, True), offset)
        alone.integrator().split_depth = 0
        for what, scene in (("i.i.d. pixel samples", iid), ("lane state alone (split_depth=0)", alone)):
            t_k = _time_per_spp([old, scene])
            spp_k = max(1, int(round(SPP_OLD * t_k[0] / t_k[1])))
            m = np.array([np.mean((_render(scene, spp_k, seed) - ref) ** 2) for seed in range(SEEDS)])
            report(f"{label} RMSE at equal time, {what}, {spp_k} spp ({t_k[1] / t_k[0]:.2f}x today's time per spp)",
                   float(np.sqrt(m.mean())), rmse["today"], unit="")


if __name__ == "__main__":
    main()
