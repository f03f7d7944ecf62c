"""Inverse environment-map fitting (issues 6 and 14), measured in one run.

    .venv/bin/python bench/bench_fit.py [--quick] [--iters N] [--problem teapot|heldout|both]

Two problems, both fitted with the *default* options of
:class:`mirrorenv.fitting.FitConfig` (cube map of 64x64 per face, 300 iterations):

* ``teapot``: the Utah teapot (``scenes/meshes/teapot.ply``) as a perfect mirror, 4
  cameras around it at 256x256; the truth is ``courtyard`` shrunk to a 64x64-per-face
  cube map, the references rendered with it by ``mirror`` at 64 spp.
* ``heldout`` (a problem the tests never see): two mirror spheres, a mirror box and a
  glass sphere in ``sunset.exr`` (stock ``envmap`` of the full 512x1024 HDRI),
  4 views of 256x256 rendered by stock ``path`` at 128 spp; the truth for the figures is
  the HDRI averaged into a 64x64-per-face cube map.

Printed per problem (over the observed texels, solid-angle weights):

* ``clipped rel rmse`` and ``clipped psnr``: both maps clipped at the truth's 99th
  percentile (issue 14: a sun's few texels otherwise set the peak and carry nearly all
  the squared error); the baseline is the constant initial map. Targets: <= 0.15 and
  >= 35 dB.
* the unclipped PSNR and relative RMSE, the observed share, the re-render error from
  two new viewpoints (teapot).

Then the speed of one iteration: ours (``cubemap`` + ``mirror``, cached transport)
against stock Mitsuba (``envmap`` of about the same texel count, ``prb`` rendering every
iteration) on the teapot's references and loop; attribution lines change one component
at a time. ``--quick``: 2 views of 48x48, 8x8 faces, 20 iterations (a smoke test).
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


def _ring(mi, d, views, res, target, dist, fov, azimuths=None, elevation=20.0):
    if azimuths is None:
        azimuths = [360.0 * k / views + 30.0 for k in range(views)]
    el = math.radians(elevation)
    for k, az in enumerate(azimuths):
        a = math.radians(az)
        o = [target[0] + dist * math.cos(el) * math.sin(a), target[1] + dist * math.sin(el),
             target[2] + dist * math.cos(el) * math.cos(a)]
        d[f"view{k}"] = _sensor(mi, o, target, res, fov)
    return d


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
    d = _ring(mi, {"type": "scene", "object": obj}, views, res, target, dist, fov, azimuths,
              elevation)
    return d, name


def make_heldout_scene(mi, views: int, res: int):
    """Two mirror spheres, a mirror box and a glass sphere, ``views`` cameras around."""
    T = mi.ScalarTransform4f
    mirror = {"type": "conductor", "material": "none"}
    d = {"type": "scene",
         "ball_a": {"type": "sphere", "center": [-1.3, 0.0, -0.3], "radius": 0.8, "bsdf": mirror},
         "ball_b": {"type": "sphere", "center": [1.3, 0.2, 0.2], "radius": 0.7, "bsdf": mirror},
         "box": {"type": "cube", "bsdf": mirror,
                 "to_world": T().translate([0.1, -0.2, -1.8]).rotate([0, 1, 0], 30).scale(0.55)},
         "glass": {"type": "sphere", "center": [0.0, -0.3, 1.3], "radius": 0.5,
                   "bsdf": {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0}}}
    return _ring(mi, d, views, res, [0.0, 0.0, 0.0], 6.5, 45.0, elevation=25.0)


def _figures(label, r, truth, refs, fit):
    omega = r.solid_angle
    init = np.broadcast_to(np.mean([x.reshape(-1, 3).mean(0) for x in refs], 0), truth.shape)
    c = fit.clipped_metrics(r.texels, truth, weights=omega, mask=r.observed)
    c0 = fit.clipped_metrics(init, truth, weights=omega, mask=r.observed)
    report(f"{label}: fit clipped rel rmse observed (p99 clip)", c["rel_rmse"], c0["rel_rmse"],
           unit="", target="<= 0.15")
    report(f"{label}: fit clipped psnr observed (p99 clip)", c["psnr"], c0["psnr"], unit="dB",
           target=">= 35 dB")
    print(f"{label}: unclipped psnr {fit.psnr(r.texels, truth, weights=omega, mask=r.observed):.2f} dB, "
          f"rel rmse {fit.relative_rmse(r.texels, truth, weights=omega, mask=r.observed):.4f}; "
          f"observed {100 * r.observed_fraction:.1f}% of the sphere, "
          f"{100 * r.confident_fraction:.0f}% of those texels seen by >= 5 px", flush=True)
    _, m = r.period_losses()
    print(f"{label}: loss per sample period " + ", ".join(f"{x:.3g}" for x in m[::max(1, len(m) // 6)]),
          flush=True)
    return c


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--iters", type=int, default=None)
    ap.add_argument("--problem", default="both", choices=("teapot", "heldout", "both"))
    ap.add_argument("--hdri", default="courtyard")
    ap.add_argument("--timing", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a FitConfig default (for tuning them)")
    args = ap.parse_args()

    import mitsuba as mi
    import mirrorenv
    from mirrorenv.tools import convert
    from mirrorenv import fitting as fit, read_image
    from mirrorenv.fitting import FitConfig

    if args.quick:
        views, res, n, iters = 2, 48, 8, 20
    else:
        views, res, n, iters = 4, 256, 64, FitConfig().iterations
    iters = args.iters or iters
    over = {}
    for kv in args.set:
        k, v = kv.split("=", 1)
        over[k] = type(getattr(FitConfig(), k))(v) if getattr(FitConfig(), k) is not None else float(v)
    cfg = FitConfig(resolution=n, iterations=iters, **over)
    print(f"options: {', '.join(f'{k}={v}' for k, v in cfg.to_dict().items() if k not in ('checkpoint', 'resume'))}; "
          f"variant {mi.variant()}", flush=True)
    t_iters = 2 * cfg.resample_every + 1

    r_teapot = refs_teapot = scene_teapot = None
    if args.problem in ("teapot", "both"):
        hdri = read_image(REPO / "mirrorenv" / "data" / "hdri" / f"{args.hdri}.exr")
        truth = convert.latlong_to_cube(hdri[..., :3], size=n).astype(np.float32)
        scene, name = make_scene(mi, views, res)
        print(f"teapot: mirror {name}, {views} views of {res}x{res}, truth '{args.hdri}' as "
              f"{n}x{n}-per-face cube map", flush=True)
        t0 = time.perf_counter()
        ref_scene = fit.build_fit_scene(mirrorenv.load_scene(scene),
                                        fit.forms.get("cube", n).emitter_dict(truth))
        integ = mi.load_dict({"type": "mirror"})
        refs = [np.array(mi.render(ref_scene, integrator=integ, sensor=k, spp=64, seed=1000 + k))
                for k in range(views)]
        print(f"teapot: references rendered in {time.perf_counter() - t0:.1f} s", flush=True)
        r = fit.fit_environment(scene, refs, cfg, progress=False)
        print("teapot: " + r.summary(), flush=True)
        _figures("teapot", r, truth, refs, fit)
        new_views, _ = make_scene(mi, 2, max(32, res // 2), azimuths=[75.0, 255.0], elevation=35.0)
        rr = fit.rerender_error(r, "cube", truth, [new_views["view0"], new_views["view1"]],
                                scene=scene, spp=16, integrator="mirror")
        print(f"teapot: re-render from 2 new viewpoints: rel rmse {rr['rel_rmse_observed']:.4f} "
              f"over the {100 * rr['observed_pixel_fraction']:.0f}% of pixels that see observed "
              f"directions; psnr {rr['psnr_observed']:.2f} dB", flush=True)
        r_teapot, refs_teapot, scene_teapot = r, refs, scene

    if args.problem in ("heldout", "both"):
        path = REPO / "mirrorenv" / "data" / "hdri" / "sunset.exr"
        hdri = read_image(path)[..., :3]
        truth = convert.latlong_to_cube(hdri, size=n).astype(np.float32)
        scene = make_heldout_scene(mi, views, res)
        print(f"heldout: two mirror spheres, a mirror box, a glass sphere in sunset.exr "
              f"({hdri.shape[1]}x{hdri.shape[0]}); {views} views of {res}x{res} by stock path",
              flush=True)
        t0 = time.perf_counter()
        ref_scene = mirrorenv.load_scene(dict(scene, env={"type": "envmap", "filename": str(path)}))
        integ = mi.load_dict({"type": "path"})
        spp = 32 if args.quick else 128
        refs = [np.array(mi.render(ref_scene, integrator=integ, sensor=k, spp=spp, seed=2000 + k))
                for k in range(views)]
        print(f"heldout: references rendered in {time.perf_counter() - t0:.1f} s", flush=True)
        r = fit.fit_environment(scene, refs, cfg, progress=False)
        print("heldout: " + r.summary(), flush=True)
        _figures("heldout", r, truth, refs, fit)

    if not args.timing or r_teapot is None:
        return 0
    # ---- speed: stock baseline on the same references and loop: envmap + prb ----------
    ll_rows = max(2, round(math.sqrt(3) * n))        # 2 r^2 ~ 6 n^2 texels

    def timed(form, resol, integrator, transport):
        q = fit.fit_environment(scene_teapot, refs_teapot, cfg, form=form, resolution=resol,
                                iterations=t_iters, integrator=integrator, transport=transport,
                                progress=False)
        return q.seconds_per_iteration, float(q.peak_bytes)

    t_base, m_base = timed("latlong", ll_rows, "prb", "render")
    t_ours, m_ours = timed("cube", n, "mirror", "cached")
    report(f"fit time per iteration (cubemap+mirror cached vs envmap {ll_rows}x{2 * ll_rows}"
           f"+prb rendered)", t_ours, t_base, target="<= 0.5")
    report("fit peak memory per iteration", m_ours / 2**20, m_base / 2**20, unit="MiB")
    t_a, _ = timed("cube", n, "mirror", "render")
    t_b, _ = timed("latlong", ll_rows, "mirror", "cached")
    report("  attribution: cubemap+mirror rendered vs envmap+prb rendered", t_a, t_base)
    report("  attribution: envmap+mirror cached vs envmap+prb rendered", t_b, t_base)
    return 0


if __name__ == "__main__":
    sys.exit(main())
