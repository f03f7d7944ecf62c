"""Inverse environment-map fitting (issues 6, 14 and 23), measured in one run.

    .venv/bin/python bench/bench_fit.py [--quick] [--full] [--iters N]
        [--problem sun,ior,eta,timing | teapot | heldout | all]

Every fit uses the *default* options of :class:`mirrorenv.fitting.FitConfig` (300
iterations, ...) but the resolution, which is the problem's size. The default run
(``sun,ior,eta,timing``) is bounded to a few minutes on a desktop CPU; ``--full`` is
the issue's size (cube 64, 4 views of 256x256), ``--quick`` a smoke test.

* ``sun`` (issue 23): two mirror spheres and a mirror box in the bundled ``sunrise``
  HDRI, where 55% of the energy lies in the brightest 0.1% of the sphere; 4 views
  rendered by stock ``path`` with stock ``envmap`` of the full 512x1024 HDRI (conductor
  = the fit's mirror: the same paths). Truth: the HDRI box-filtered into the cube.
  Printed against the issue's targets: total energy and the brightest 0.1%'s energy of
  the fit over the truth's (observed texels; each map's own brightest 0.1%), the
  relit diffuse probe (white sphere on a grey floor, stock ``path`` under the fitted
  map and under the truth; mean ratio and relative RMSE against its Monte Carlo floor,
  two seeds of the truth), clipPSNR (both maps clipped at the truth's 99th percentile)
  and the median relative texel error; the baseline is the same fit with the design
  before issue 23 (``init_iterations=0``: no sun component; ``energy_weight=0``).
* ``ior``: a glass sphere (true IOR 1.5, references by stock ``dielectric``) beside a
  mirror sphere in ``sunset``; the fit starts at ``--fit-ior 1.3`` and must end within
  0.01 of 1.5 in at most 150 iterations.
* ``eta``: the spread over 16 seeds of the estimate of the IOR derivative that each
  step rule uses, at IOR 1.4 with the true map, on the ``ior`` problem: today's AD
  gradient of the data term (one ``mi.render`` backward pass, 4 spp, point-sampled as
  when the issue measured it; also with ``mirror``'s later default footprint filter,
  whose strata centres remove most of the camera's noise) and the line
  search's common-random-number secant of the image term (:meth:`FitProblem.eta_search`),
  with the two other combinations for attribution. Target: a quarter of today's.
* ``timing``: time per iteration, ours (``cubemap`` + ``mirror``, cached transport)
  against stock Mitsuba's recipe (``envmap`` of about the same texel count, ``prb``
  rendering every iteration) on the ``sun`` problem's references and loop.
* ``teapot`` and ``heldout`` (issues 6 and 14): the mirror teapot in ``courtyard`` and
  two mirror spheres, a mirror box and a glass sphere in ``sunset``.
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


def make_sun_scene(mi, views: int, res: int):
    """Two mirror spheres and a mirror box, ``views`` cameras around them."""
    T = mi.ScalarTransform4f
    mirror = {"type": "conductor", "material": "none"}
    d = {"type": "scene",
         "ball_a": {"type": "sphere", "center": [-1.1, 0.0, -0.2], "radius": 0.8, "bsdf": mirror},
         "ball_b": {"type": "sphere", "center": [1.1, 0.1, 0.2], "radius": 0.7, "bsdf": mirror},
         "box": {"type": "cube", "bsdf": mirror,
                 "to_world": T().translate([0.0, -0.3, -1.6]).rotate([0, 1, 0], 30).scale(0.45)}}
    return _ring(mi, d, views, res, [0.0, 0.0, 0.0], 6.0, 45.0, elevation=25.0)


def make_ior_scene(mi, views: int, res: int, eta_bsdf: dict):
    """A glass sphere (``eta_bsdf``) beside a mirror sphere, ``views`` cameras around."""
    mirror = {"type": "conductor", "material": "none"}
    d = {"type": "scene",
         "ball": {"type": "sphere", "center": [-0.9, 0.0, 0.0], "radius": 0.7, "bsdf": mirror},
         "glass": {"type": "sphere", "center": [0.8, 0.0, 0.2], "radius": 0.7, "bsdf": eta_bsdf}}
    return _ring(mi, d, views, res, [0.0, 0.0, 0.0], 5.0, 40.0, elevation=20.0)


def box_truth(convert, hdri, n):
    """The lat-long ``hdri`` box-filtered into an ``n``-per-face cube: float32. The
    sub-points per texel axis are four per source row the texel spans: convert's
    default 4 x 4 misses a sun of a few source texels when a cube texel spans many
    (the 512-row ``sunrise`` into cube 12 kept 57% of the energy, into cube 32 93%;
    at cube 32 two per row give 0.7% less than four, eight 0.1% less than four)."""
    samples = max(4, math.ceil(4 * hdri.shape[0] / (2 * n)))
    return convert.latlong_to_cube(hdri[..., :3], size=n, samples=samples).astype(np.float32)


def _stock_references(mi, scene, hdri_path, views, spp, seed, max_depth=16):
    import mirrorenv
    ref = mirrorenv.load_scene(dict(scene, env={"type": "envmap", "filename": str(hdri_path)}))
    integ = mi.load_dict({"type": "path", "max_depth": max_depth})
    return [np.array(mi.render(ref, integrator=integ, sensor=k, spp=spp, seed=seed + k))
            for k in range(views)]


def _light_figures(label, r, truth, fit, relight_spp):
    """The issue-23 table for fit ``r`` against ``truth`` (same cube)."""
    from mirrorenv.fitting import relight
    e = relight.compare_energy(r, truth)
    rel = relight.relight_compare("cube", r.rgba()[..., :3], "cube", truth, spp=relight_spp)
    c = fit.clipped_metrics(r.texels, truth, weights=r.solid_angle, mask=r.observed)
    t = truth.mean(-1)[r.observed]
    med = float(np.median(np.abs(r.texels.mean(-1)[r.observed] - t) / np.maximum(t, 1e-12)))
    return {"total": e["total"], "sun": e["top"], "relit_mean": rel["mean_ratio"],
            "relit_rmse": rel["rel_rmse"], "relit_floor": rel["floor"], "clip_psnr": c["psnr"],
            "median": med, "spi": r.seconds_per_iteration}


def _map_line(fit, r, texels, truth):
    """Energy, clipped PSNR and median texel error of ``texels`` against ``truth`` over
    ``r``'s observed texels (one line)."""
    from mirrorenv.fitting import relight
    a = relight.map_energy(texels, r.solid_angle, r.observed)
    b = relight.map_energy(truth, r.solid_angle, r.observed)
    c = fit.clipped_metrics(texels, truth, weights=r.solid_angle, mask=r.observed)
    t = truth.mean(-1)[r.observed]
    med = float(np.median(np.abs(np.asarray(texels).mean(-1)[r.observed] - t) / np.maximum(t, 1e-12)))
    return (f"energy {a['total'] / b['total']:.3f}, brightest 0.1% {a['top'] / b['top']:.3f}, "
            f"clipped psnr {c['psnr']:.2f} dB, median texel error {med:.4f}")


def bilinear_optimum(fit, hdri, truth, observed, iterations=100):
    """The noise-free, prior-free optimum: a cube whose bilinear lookup (the emitter's,
    which the fit renders through) matches the noise-free ``hdri`` (lat-long, at its
    pixel centres, solid-angle weights) as well as a non-negative map can:
    ``iterations`` of Richardson-Lucy per channel from the box-filtered ``truth``
    (converged by 100 at cube 32; unconstrained least squares rings around the sun,
    below zero): what a fit with infinitely many samples and no prior approaches.
    Returns its clipped PSNR and median relative texel error against ``truth`` over
    ``observed``. They are not 0 where the map has contrast within a texel or two
    (bilinear weights are not a box average): more samples alone do not remove that
    part of a fit's error; a smoothness prior moves a fit towards the box average."""
    import mitsuba as mi
    import scipy.sparse as sp
    n = truth.shape[1]
    cube, ll = fit.forms.get("cube", n), fit.forms.get("latlong", hdri.shape[0])
    d = ll.directions().reshape(-1, 3).astype(np.float32)
    om = ll.solid_angles().ravel()
    taps = cube.lookup_taps(mi.Vector3f(d[:, 0], d[:, 1], d[:, 2]))
    rows = np.concatenate([np.arange(len(d))] * len(taps))
    A = sp.csr_matrix((np.concatenate([np.array(w) for _, w in taps]),
                       (rows, np.concatenate([np.array(i) for i, _ in taps]))),
                      shape=(len(d), int(np.prod(cube.grid))))
    At = A.T.tocsr()
    den = np.maximum(At @ om, 1e-30)
    src = np.asarray(hdri, np.float64)[..., :3].reshape(-1, 3)
    T = np.maximum(np.asarray(truth, np.float64).reshape(-1, 3), 1e-12).copy()
    for c in range(3):
        for _ in range(iterations):
            T[:, c] *= (At @ (om * src[:, c] / np.maximum(A @ T[:, c], 1e-30))) / den
    T = T.reshape(truth.shape)
    c = fit.clipped_metrics(T, truth, weights=cube.solid_angles(), mask=observed)
    t = truth.mean(-1)[observed]
    med = float(np.median(np.abs(T.mean(-1)[observed] - t) / np.maximum(t, 1e-12)))
    return c["psnr"], med, T.astype(np.float32)


def in_box_basis(convert, texels):
    """The cube ``texels``' own radiance (the emitter's bilinear lookup) box-filtered
    into the same cube (``convert`` cube -> cube, 8 x 8 sub-points per texel): the
    texels ``convert`` would have made of the environment the fit renders, i.e. the
    fit in the basis of the box-filtered truth. Where the map has contrast within a
    texel or two a bilinear map's texels are not its box averages (1-D: the mean of
    the linear interpolant over a texel is ``(t[i-1] + 6 t[i] + t[i+1]) / 8``), so a
    fit that renders the references right differs from the box truth by that much.
    An extra figure only: the targets are scored on the fit's own texels."""
    return convert.convert(np.asarray(texels, np.float32), "cube", "cube",
                           np.shape(texels)[1], samples=8, progress=False)


def _print_light(label, ours, base):
    def line(name, key, target, unit=""):
        report(f"{label}: {name}", ours[key], base[key], unit=unit, target=target)
    line("total energy, fit / truth", "total", "within 3% of 1")
    line("brightest 0.1% energy (sun), fit / truth", "sun", "within 10% of 1")
    line("relit diffuse probe mean, fit / truth", "relit_mean", "within 3% of 1")
    print(f"{label}: relit diffuse probe rel rmse: ours {ours['relit_rmse']:.4f}, baseline "
          f"{base['relit_rmse']:.4f}; Monte Carlo floor {ours['relit_floor']:.4f}; ours / floor "
          f"{ours['relit_rmse'] / ours['relit_floor']:.2f}  (target <= 2)", flush=True)
    line("clipped psnr (p99)", "clip_psnr", ">= 35 dB", unit="dB")
    line("median relative texel error", "median", "<= 0.03")


def eta_spread(mi, fit, scene, refs, truth, n, seeds=16, eta=1.4, h=0.01):
    """Relative standard deviations over ``seeds`` of estimates of the IOR derivative at
    ``eta`` with the true map (the same seeds for all): ``{"ad", "crn", "ad_image",
    "crn_image"}``, each ``(relative std, values)``. ``ad``: the AD gradient of the data
    term of one render (today's step input); ``crn``: its common-random-number secant
    over +-h; ``*_image``: the same of the image term alone; ``crn_image`` is ours, the
    line search's (:meth:`FitProblem.eta_search`: the image term at ``ior_spp``, twice
    the fit's samples), the others at the fit's ``spp``."""
    import drjit as dr
    from mirrorenv.fitting import FitConfig, FitProblem
    prob = FitProblem(scene, refs, FitConfig(resolution=n, fit_ior=eta))
    # today's (the issue's) conditions: point-sampled lookups at jittered camera
    # samples; mirror's default filter="footprint" (issue 24, later) centres them
    point = FitProblem(scene, refs, FitConfig(resolution=n, fit_ior=eta, integrator=mi.load_dict(
        {"type": "mirror", "filter": "none"})))
    texels = mi.TensorXf(np.asarray(truth, np.float32))
    w = prob.config.energy_weight
    ior = prob._make_transport(prob.transport_name, prob.config.ior_samples)
    out = {k: [] for k in ("ad_point", "ad", "crn", "ad_image", "crn_image")}
    for s in range(seeds):
        sd = prob.seeds(10 * s + 7, prob.views)
        e = mi.Float(eta)
        dr.enable_grad(e)
        t = point.data_terms(point.transport.images(texels, e, point.views, sd), {})
        dr.backward(t[0] + w * t[1])
        out["ad_point"].append(float(dr.grad(e)[0]))
        for key, pick in (("ad", lambda t: t[0] + w * t[1]), ("ad_image", lambda t: t[0])):
            e = mi.Float(eta)
            dr.enable_grad(e)
            dr.backward(pick(prob.data_terms(prob.transport.images(texels, e, prob.views, sd), {})))
            out[key].append(float(dr.grad(e)[0]))
        with dr.suspend_grad():
            tp, tm = (prob.data_terms(prob.transport.images(
                texels, dr.opaque(mi.Float, eta + d), prob.views, sd), {}) for d in (h, -h))
            ip, im = (prob.data_terms(ior.images(
                texels, dr.opaque(mi.Float, eta + d), prob.views, sd), {})[0] for d in (h, -h))
        out["crn"].append(float((tp[0] + w * tp[1] - tm[0] - w * tm[1])[0]) / (2 * h))
        out["crn_image"].append(float((ip - im)[0]) / (2 * h))
    return {k: (float(np.std(v, ddof=1) / abs(np.mean(v))), np.array(v)) for k, v in out.items()}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smoke test (tiny sizes)")
    ap.add_argument("--full", action="store_true", help="the issue's size (slow on a CPU)")
    ap.add_argument("--iters", type=int, default=None)
    ap.add_argument("--problem", default="sun,ior,eta,timing",
                    help="comma-separated: sun, ior, eta, timing, teapot, heldout; or all")
    ap.add_argument("--hdri", default="courtyard", help="HDRI of the teapot problem")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a FitConfig default (for tuning them)")
    args = ap.parse_args()
    todo = set(args.problem.split(","))
    if "all" in todo:
        todo = {"sun", "ior", "eta", "timing", "teapot", "heldout"}

    import mitsuba as mi
    import mirrorenv
    from mirrorenv.tools import convert
    from mirrorenv import fitting as fit, read_image
    from mirrorenv.fitting import FitConfig

    if args.quick:
        views, res, n, iters, ref_spp, relight_spp = 2, 48, 8, 20, 32, 16
        ior = dict(views=2, res=32, n=8, iters=20)
    elif args.full:
        views, res, n, iters, ref_spp, relight_spp = 4, 256, 64, FitConfig().iterations, 128, 256
        ior = dict(views=4, res=128, n=32, iters=150)
    else:
        views, res, n, iters, ref_spp, relight_spp = 4, 128, 32, FitConfig().iterations, 128, 128
        ior = dict(views=3, res=64, n=32, iters=150)
    iters = args.iters or iters
    over = {}
    for kv in args.set:
        k, v = kv.split("=", 1)
        over[k] = type(getattr(FitConfig(), k))(v) if getattr(FitConfig(), k) is not None else float(v)
    cfg = FitConfig(resolution=n, iterations=iters, **over)
    print(f"options: {', '.join(f'{k}={v}' for k, v in cfg.to_dict().items() if k not in ('checkpoint', 'resume'))}; "
          f"variant {mi.variant()}", flush=True)
    hdri_dir = REPO / "mirrorenv" / "data" / "hdri"
    t_iters = 2 * cfg.resample_every + 1
    timing_problem = None

    if "sun" in todo or "timing" in todo:
        path = hdri_dir / "sunrise.exr"
        truth = box_truth(convert, read_image(path), n)
        share = fit.relight.map_energy(truth, fit.forms.get("cube", n).solid_angles())
        scene = make_sun_scene(mi, views, res)
        t0 = time.perf_counter()
        refs = _stock_references(mi, scene, path, views, ref_spp, 3000)
        print(f"sun: two mirror spheres and a mirror box in sunrise.exr (brightest 0.1% of "
              f"the {n}x{n}-per-face cube: {100 * share['top'] / share['total']:.0f}% of the "
              f"energy); {views} views of {res}x{res} by stock path at {ref_spp} spp "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
        timing_problem = (scene, refs)
    if "sun" in todo:
        r = fit.fit_environment(scene, refs, cfg, progress=False)
        print("sun: " + r.summary(), flush=True)
        ours = _light_figures("sun", r, truth, fit, relight_spp)
        print("sun: the implied map (EM start) against the truth: " + _map_line(fit, r, r.implied, truth),
              flush=True)
        print("sun: the fitted map against the truth: " + _map_line(fit, r, r.texels, truth),
              flush=True)
        if cfg.average > 0:
            q = fit.fit_environment(scene, refs, cfg, average=0.0, relight_spp=0, progress=False)
            print("sun: the same fit's last iterate (average=0) against the truth: "
                  + _map_line(fit, q, q.texels, truth), flush=True)
        b = fit.fit_environment(scene, refs, cfg, init_iterations=0, energy_weight=0.0,
                                progress=False)
        base = _light_figures("sun", b, truth, fit, relight_spp)
        _print_light("sun", ours, base)
        fp, fm, opt = bilinear_optimum(fit, read_image(path), truth, r.observed)
        print(f"sun: the noise-free, prior-free bilinear cube of the HDRI "
              f"(Richardson-Lucy): clipped psnr {fp:.2f} dB, median texel error {fm:.4f}",
              flush=True)
        print("sun: extra figures, not the targets': the maps in the truth's basis (their "
              "bilinear radiance box-filtered into the cube, as convert does): the fit: "
              + _map_line(fit, r, in_box_basis(convert, r.texels), truth)
              + "; the Richardson-Lucy cube: "
              + _map_line(fit, r, in_box_basis(convert, opt), truth), flush=True)

    if "ior" in todo or "eta" in todo:
        path = hdri_dir / "sunset.exr"
        m = ior["n"]
        truth_i = box_truth(convert, read_image(path), m)
        stock = make_ior_scene(mi, ior["views"], ior["res"],
                               {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0})
        t0 = time.perf_counter()
        refs_i = _stock_references(mi, stock, path, ior["views"], ref_spp, 4000)
        scene_i = make_ior_scene(mi, ior["views"], ior["res"], {"type": "glass", "eta": 1.3})
        print(f"ior: a glass sphere (IOR 1.5, stock dielectric) beside a mirror sphere in "
              f"sunset.exr; {ior['views']} views of {ior['res']}x{ior['res']} by stock path "
              f"({time.perf_counter() - t0:.1f} s); cube {m}", flush=True)
    if "ior" in todo:
        r = fit.fit_environment(scene_i, refs_i, cfg, resolution=m, iterations=ior["iters"],
                                fit_ior=1.3, progress=False)
        h = np.asarray(r.eta_history)
        ok = np.abs(h - 1.5) < 0.01
        within = next((i + 1 for i in range(len(h)) if ok[i:].all()), None)
        print(f"ior: eta every 10 iterations " + ", ".join(f"{x:.4f}" for x in h[::10]), flush=True)
        print(f"ior: final IOR {r.eta:.4f} (true 1.5; error {abs(r.eta - 1.5):.4f}, target "
              f"<= 0.01); within 0.01 from iteration {within} on (target <= 150); "
              f"{r.seconds_per_iteration * 1e3:.0f} ms/iteration", flush=True)
    if "eta" in todo:
        sp = eta_spread(mi, fit, scene_i, refs_i, truth_i, ior["n"], seeds=4 if args.quick else 16)
        for key, what in (("ad_point", "AD gradient of the data term, point-sampled "
                                       "(mirror filter='none': today's step input, as the "
                                       "issue measured it)"),
                          ("ad", "AD gradient of the data term (mirror's default "
                                 "filter='footprint')"),
                          ("crn", "CRN secant of the data term (h = 0.01)"),
                          ("ad_image", "AD gradient of the image term"),
                          ("crn_image", "CRN secant of the image term at ior_spp (the "
                                        "line search's)")):
            rs, v = sp[key]
            print(f"eta: d(loss)/d(IOR) at 1.4 over {len(v)} seeds, {what}: mean {v.mean():.4g}, "
                  f"std {v.std(ddof=1):.3g}, relative std {rs:.3f}", flush=True)
        report("eta: relative std of the IOR derivative estimate over seeds (line search's "
               "image-term CRN secant vs today's AD gradient, point-sampled)",
               sp["crn_image"][0], sp["ad_point"][0], unit="", target="<= 0.25")
        report("eta:   the same against the AD gradient with mirror's default filter "
               "(footprints, issue 24)", sp["crn_image"][0], sp["ad"][0], unit="")

    r_teapot = refs_teapot = scene_teapot = None
    if "teapot" in todo:
        hdri = read_image(hdri_dir / f"{args.hdri}.exr")
        truth = box_truth(convert, hdri, n)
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

    if "heldout" in todo:
        path = hdri_dir / "sunset.exr"
        hdri = read_image(path)[..., :3]
        truth = box_truth(convert, hdri, n)
        scene = make_heldout_scene(mi, views, res)
        print(f"heldout: two mirror spheres, a mirror box, a glass sphere in sunset.exr "
              f"({hdri.shape[1]}x{hdri.shape[0]}); {views} views of {res}x{res} by stock path",
              flush=True)
        refs = _stock_references(mi, scene, path, views, ref_spp, 2000)
        r = fit.fit_environment(scene, refs, cfg, progress=False)
        print("heldout: " + r.summary(), flush=True)
        _figures("heldout", r, truth, refs, fit)

    if "timing" not in todo or timing_problem is None:
        return 0
    # ---- speed: stock baseline on the same references and loop: envmap + prb ----------
    scene_t, refs_t = timing_problem
    ll_rows = max(2, round(math.sqrt(3) * n))        # 2 r^2 ~ 6 n^2 texels

    def timed(form, resol, integrator, transport):
        q = fit.fit_environment(scene_t, refs_t, cfg, form=form, resolution=resol,
                                iterations=t_iters, integrator=integrator, transport=transport,
                                relight_spp=0, progress=False)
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
