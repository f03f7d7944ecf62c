"""Inverse environment-map fitting (issue 6 targets), measured in one run.

    .venv/bin/python bench/bench_fit.py [--quick] [--iters N] [--hdri NAME]

Problem: the Utah teapot (``scenes/meshes/teapot.ply``) as a perfect mirror, seen by 4
cameras around it at 256x256; the truth is a real HDRI (``mirrorenv/data/hdri``, default
``courtyard``, the one of the smallest dynamic range) shrunk to a 64x64-per-face cube
map (:func:`mirrorenv.convert.latlong_to_cube`). The references are rendered with the
truth map (``mirror`` integrator, 64 spp); the fit starts from a constant map.

Printed:

* ``fit psnr observed``: PSNR over the observed directions after the iterations (cube
  texels, solid-angle weights, peak = the truth's maximum over them); the baseline is
  the PSNR of the constant initial map (what a fit that learnt nothing scores). Target:
  >= 35 dB within 300 iterations. Also the relative RMSE, which does not depend on the
  peak, and the same comparison in a common lat-long domain.
* ``fit time per iteration``: ours (``cubemap``, ``mirror`` path semantics with the
  cached transport: the delta chains traced once per 10 iterations, then only the
  map is looked up) against stock Mitsuba (``envmap`` of about the same texel count,
  ``prb`` rendering every iteration) on the same references and loop, same run;
  mean of the iterations after the first (re-tracing included). Target: ratio <= 0.5. Attribution lines
  change one component at a time (``mirror`` rendering every iteration; ``envmap``
  with the cached transport).
* ``fit peak memory per iteration``: Dr.Jit's ``malloc_watermark`` during one
  iteration, the allocation cache flushed before it (host memory on LLVM); the
  cached transport keeps its chains (direction, throughput, taps) between
  iterations, which counts.

``--quick``: 2 views of 48x48, 8x8 faces, 20 iterations (a smoke test, < 1 min).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from common import REPO, report


def _sensor(mi, origin, target, res, fov):
    return {"type": "perspective", "fov": fov,
            "to_world": mi.ScalarTransform4f().look_at(origin=origin, target=target, up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": 4}}


def make_scene(mi, views: int, res: int, azimuths=None, elevation=20.0):
    """The mirror teapot (or a mirror sphere when the mesh is absent) and ``views``
    cameras on a circle around it. Returns ``(scene dict, object name)``."""
    ply = REPO / "scenes" / "meshes" / "teapot.ply"
    mirror = {"type": "conductor", "material": "none"}
    if ply.is_file():
        obj = {"type": "ply", "filename": str(ply), "bsdf": mirror}
        target, dist, fov, name = [0.0, 1.2, 0.0], 8.0, 34.0, "teapot"
    else:
        obj = {"type": "sphere", "bsdf": mirror}
        target, dist, fov, name = [0.0, 0.0, 0.0], 4.0, 35.0, "sphere (teapot.ply absent)"
    d = {"type": "scene", "object": obj}
    if azimuths is None:
        azimuths = [360.0 * k / views + 30.0 for k in range(views)]
    el = math.radians(elevation)
    for k, az in enumerate(azimuths):
        a = math.radians(az)
        o = [target[0] + dist * math.cos(el) * math.sin(a), target[1] + dist * math.sin(el),
             target[2] + dist * math.cos(el) * math.cos(a)]
        d[f"view{k}"] = _sensor(mi, o, target, res, fov)
    return d, name


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--iters", type=int, default=None)
    ap.add_argument("--hdri", default="courtyard")
    ap.add_argument("--lr", type=float, default=0.05)
    ap.add_argument("--lr-final", type=float, default=0.005)
    ap.add_argument("--resample-every", type=int, default=10)
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--transport", default="cached", choices=("cached", "render"),
                    help="transport of our fit (default cached)")
    args = ap.parse_args()

    import mitsuba as mi
    import mirrorenv
    from mirrorenv import convert, fit, read_image

    if args.quick:
        views, res, n, iters = 2, 48, 8, 20
    else:
        views, res, n, iters = 4, 256, 64, 300
    # timed runs: two re-tracings of the cached transport in the mean, as in the fit
    t_iters = 2 * args.resample_every + 1
    iters = args.iters or iters
    ll_rows = max(2, round(math.sqrt(3) * n))        # 2 r^2 ~ 6 n^2 texels

    hdri = read_image(REPO / "mirrorenv" / "data" / "hdri" / f"{args.hdri}.exr")
    truth = convert.latlong_to_cube(hdri[..., :3], size=n).astype(np.float32)
    scene, name = make_scene(mi, views, res)
    print(f"problem: mirror {name}, {views} views of {res}x{res}, truth '{args.hdri}' as "
          f"{n}x{n}-per-face cube map; {iters} iterations, lr {args.lr} -> {args.lr_final}, {args.spp} spp; "
          f"variant {mi.variant()}", flush=True)

    # References: the truth map through the same mirror integrator, 64 spp.
    t0 = time.perf_counter()
    base = mirrorenv.load_scene(scene)
    ref_scene = fit.build_fit_scene(base, fit.layout("cube", n).emitter_dict(truth))
    integ = mi.load_dict({"type": "mirror"})
    refs = [np.array(mi.render(ref_scene, integrator=integ, sensor=k, spp=64, seed=1000 + k))
            for k in range(views)]
    print(f"references rendered in {time.perf_counter() - t0:.1f} s", flush=True)

    # ---- ours: cubemap + mirror, the full fit ------------------------------------------
    r = fit.fit_environment(scene, refs, parameterization="cube", resolution=n,
                            iterations=iters, lr=args.lr, spp=args.spp, integrator="mirror",
                            transport=args.transport, lr_final=args.lr_final,
                            resample_every=args.resample_every, progress=True)
    print(r.summary(), flush=True)
    omega = r.solid_angle
    init = np.broadcast_to(np.mean([x.reshape(-1, 3).mean(0) for x in refs], 0), truth.shape)
    p_fit = fit.psnr(r.texels, truth, weights=omega, mask=r.observed)
    p_init = fit.psnr(init, truth, weights=omega, mask=r.observed)
    report("fit psnr observed (cube texels)", p_fit, p_init, unit="dB", target=">= 35 dB")
    print(f"fit relative rmse observed: {fit.relative_rmse(r.texels, truth, weights=omega, mask=r.observed):.4f} "
          f"(initial constant map {fit.relative_rmse(init, truth, weights=omega, mask=r.observed):.4f}); "
          f"observed {100 * r.observed_fraction:.1f}% of the sphere; per view "
          + ", ".join(f"{100 * f:.0f}%" for f in r.view_observed_fraction), flush=True)
    for it in sorted({min(iters, k) for k in (50, 100, 200, 300)}):
        print(f"  loss after {it} iterations: {r.losses[it - 1]:.4g}")
    cmp = fit.compare_maps(r, "cube", truth, height=max(16, 2 * n))
    print(f"fit psnr observed (common lat-long {max(16, 2 * n)} rows): {cmp['psnr']:.2f} dB, "
          f"rel rmse {cmp['rel_rmse']:.4f}, observed {100 * cmp['observed_fraction']:.1f}%")
    new_views, _ = make_scene(mi, 2, max(32, res // 2), azimuths=[75.0, 255.0], elevation=35.0)
    rr = fit.rerender_error(r, "cube", truth, [new_views["view0"], new_views["view1"]], spp=16,
                            integrator="mirror")
    print(f"re-render from 2 new viewpoints: rel rmse {rr['rel_rmse_observed']:.4f} over the "
          f"{100 * rr['observed_pixel_fraction']:.0f}% of pixels that see observed directions "
          f"({rr['rel_rmse_all']:.4f} over all pixels); psnr {rr['psnr_observed']:.2f} dB",
          flush=True)

    # ---- stock baseline on the same references and loop: envmap + prb ------------------
    def timed(param, resol, integrator, transport):
        q = fit.fit_environment(scene, refs, parameterization=param, resolution=resol,
                                iterations=t_iters, lr=args.lr, spp=args.spp,
                                integrator=integrator, transport=transport,
                                resample_every=args.resample_every, progress=False)
        return q.seconds_per_iteration, float(q.peak_bytes)

    t_base, m_base = timed("latlong", ll_rows, "prb", "render")
    t_ours = r.seconds_per_iteration
    m_ours = float(r.peak_bytes)
    report(f"fit time per iteration (cubemap+mirror {r.transport} vs envmap "
           f"{ll_rows}x{2 * ll_rows}+prb rendered)", t_ours, t_base, target="<= 0.5")
    report("fit peak memory per iteration", m_ours / 2**20, m_base / 2**20, unit="MiB")
    t_a, _ = timed("cube", n, "mirror", "render")
    t_b, _ = timed("latlong", ll_rows, "prb", "cached")
    report("  attribution: cubemap+mirror rendered vs envmap+prb rendered", t_a, t_base)
    report("  attribution: envmap+prb cached vs envmap+prb rendered", t_b, t_base)
    return 0


if __name__ == "__main__":
    sys.exit(main())
