"""Which filtered lookup: error of one lookup per pixel against a supersampled
reference on a minified mirror ball, for OpenGL's isotropic rule and for
:mod:`mirrorenv.forms.pyramid`'s footprint rule at several anisotropies and LOD biases.

Scene: a unit mirror sphere seen by an orthographic camera (P x P pixels over
[-1, 1]^2, rays along -z), reflecting a detailed HDRI (``courtyard``) stored as a cube
map of N = 128 (``--form sphere``: a 256 sphere map). The reflected direction and its
differentials per pixel step are analytic (the ray differentials that h24b's
integrators carry, computed here in closed form: ``r = d - 2 (d.n) n`` at pixel
offsets +-1e-3, central differences). Reference: 16 x 16 stratified point lookups per
pixel (a box pixel filter). Error: RMSE over the pixels with ``rho = |(x, y)| < 0.9``
(away from the silhouette), relative to the reference's mean there.

Rows: ``point`` (one lookup at the pixel centre, what a 1-spp render without
footprints sees; ``jitter`` one at a random point in the pixel), ``gl`` (trilinear at
OpenGL's ``log2 max(|J_x|, |J_y|)``), ``fp N b`` (footprint rule, always N taps, bias
b: the study that chose :data:`~mirrorenv.forms.pyramid.ANISOTROPY` and the bias),
``cap N b`` (the emitters' rule since issue 24: at most N taps along the major axis,
as many as the footprint's eccentricity needs, times up to 2 across a minified minor
axis, :func:`~mirrorenv.forms.pyramid.footprint_count`). Measured (cube 128, 96 px):
fp 4 -0.79 0.110, cap 4 -0.79 0.114; sphere 256: 0.118 and 0.115 (one tap across);
with the grid (``--quick``, cube): cap 2 / 4 0.1335 / 0.1332 -> 0.103 / 0.069. The ``cost x`` of the ``fp``/``cap`` rows is that of the unrolled taps into the
pyramid (the derivative path); ``eval_footprint`` is the emitters' fast path.
Cost: time of 2^20 lookups of each row relative to ``point`` (the emitter's ``eval``),
same run, compiled first (on a loaded 2-core machine the ratios vary by ~30 %);
``eval_footprint`` is the emitter's default (both the point and the filtered lookup,
selected per lane).

    .venv/bin/python bench/bench_footprint_filter.py [--quick] [--form cube|sphere]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import SMOKE, report  # noqa: E402


def mirror_ball(p: int, sub: int = 1, jitter=None):
    """Reflected directions ``(M, 3)`` at ``sub x sub`` stratified points per pixel (or
    one at ``jitter`` offsets) and the pixel-step differentials at the pixel centres."""
    idx = np.arange(p)
    if jitter is not None:
        ox, oy = jitter
        x = (idx[None, :] + ox) * 2.0 / p - 1.0
        y = 1.0 - (idx[:, None] + oy) * 2.0 / p
    else:
        o = (np.arange(sub) + 0.5) / sub
        x = ((idx[:, None] + o[None, :]).ravel() * 2.0 / p - 1.0)[None, :]
        y = (1.0 - (idx[:, None] + o[None, :]).ravel() * 2.0 / p)[:, None]
    x, y = np.broadcast_arrays(x, y)
    return reflect(x, y)


def reflect(x, y):
    rho2 = np.minimum(x * x + y * y, 1.0)
    n = np.stack([x, y, np.sqrt(1.0 - rho2)], -1)
    d = np.array([0.0, 0.0, -1.0])
    return d - 2.0 * (n @ d)[..., None] * n


def differentials(p: int):
    idx = np.arange(p) + 0.5
    x = (idx[None, :] * 2.0 / p - 1.0) * np.ones((p, 1))
    y = (1.0 - idx[:, None] * 2.0 / p) * np.ones((1, p))
    h = 1e-3
    step = 2.0 / p                        # one pixel in image-plane units
    r = reflect(x, y)
    drx = (reflect(x + h, y) - reflect(x - h, y)) / (2 * h) * step
    dry = (reflect(x, y - h) - reflect(x, y + h)) / (2 * h) * step   # +y pixel = down
    return r, drx, dry, np.hypot(x, y)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--form", choices=("cube", "sphere"), default="cube")
    args = ap.parse_args(argv)
    import mirrorenv
    mirrorenv.set_variant("llvm_ad_rgb")
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.forms import pyramid
    from mirrorenv.io.images import read_image
    from mirrorenv.tools import convert

    p = 48 if args.quick else 96
    sub = 8 if args.quick else 16
    lat = np.maximum(read_image(Path(mirrorenv.__file__).parent / "data" / "hdri" / "courtyard.exr"), 0)
    if args.form == "cube":
        env = convert.latlong_to_cube(lat, size=64 if args.quick else 128)
        em = mi.load_dict({"type": "cubemap", "data": mi.TensorXf(env.astype(np.float32))})
    else:
        env = convert.latlong_to_sphere(lat, size=128 if args.quick else 256)
        em = mi.load_dict({"type": "spheremap", "data": mi.TensorXf(env.astype(np.float32))})

    def v3(a):
        a = np.asarray(a, np.float32).reshape(-1, 3)
        return mi.Vector3f(a[:, 0], a[:, 1], a[:, 2])

    def lum(c):
        return np.array(c).T @ np.array([0.2126, 0.7152, 0.0722])

    zero = dr.zeros(mi.Vector3f, 1)
    ref = np.zeros(p * p * sub * sub)
    dirs = mirror_ball(p, sub).reshape(-1, 3)
    ref = lum(em.eval_footprint(v3(dirs), zero, zero))
    ref = ref.reshape(p, sub, p, sub).mean(axis=(1, 3))
    r, drx, dry, rho = differentials(p)
    mask = rho < 0.9
    scale = ref[mask].mean()

    def err(img):
        return float(np.sqrt(np.mean((img[mask] - ref[mask]) ** 2)) / scale)

    R, DX, DY = v3(r), v3(drx), v3(dry)
    # timing on 2^20 lanes (the ball's pixels repeated), error on the ball itself
    reps = max(1, (1 << 20) // (p * p))
    big = [v3(np.tile(np.asarray(a, np.float32).reshape(-1, 3), (reps, 1))) for a in (r, drx, dry)]
    zero_big = dr.zeros(mi.Vector3f, p * p * reps)
    pyr = em._pyramid
    values = em.pyramid_values()                 # every level's texels, built once
    dr.eval(values)

    def trilinear(R, DX, DY, gl=False, n=1, bias=0.0, adaptive=False):
        if gl:
            taps = pyr.trilinear_taps(R, pyramid.gl_lod(pyr.forms[0], R, DX, DY))
        else:
            taps = pyr.footprint_taps(R, DX, DY, n, bias, adaptive=adaptive)
        c = mi.Color3f(0.0)
        for i, w in taps:
            c += w * dr.gather(mi.Color3f, values, i, w > 0)
        return c

    rows = []

    def run(name, fn, small=(R, DX, DY), timed=big):
        out = fn(*small)
        dr.eval(out)
        img = lum(out).reshape(p, p)
        dr.eval(fn(*timed))                      # compile once
        t0 = time.perf_counter()
        for _ in range(3):
            dr.eval(fn(*timed))
        dr.sync_thread()
        rows.append((name, err(img), (time.perf_counter() - t0) / 3))

    def point(R, DX, DY):                        # the emitter's eval (no footprint code)
        si = dr.zeros(mi.SurfaceInteraction3f, dr.width(R))
        si.wi = -R
        return em.eval(si)
    run("point", point)
    rng = np.random.default_rng(1)
    jit = mirror_ball(p, jitter=(rng.random((p, p)), rng.random((p, p))))
    jit_big = v3(np.tile(jit.reshape(-1, 3).astype(np.float32), (reps, 1)))
    run("jitter", point,
        small=(v3(jit), DX, DY), timed=(jit_big, big[1], big[2]))
    run("gl", lambda R, DX, DY: trilinear(R, DX, DY, gl=True))
    # (the smoke run: one row of the sweep, each row is a compile of its own)
    for n in ((4,) if SMOKE else (1, 4, 8) if args.quick else (1, 2, 4, 8, 16)):
        for b in ((pyramid.LOD_BIAS,) if SMOKE else (0.0, -0.5, pyramid.LOD_BIAS, -1.0)):
            run(f"fp {n:2d} {b:+.2f}", lambda R, DX, DY, n=n, b=b: trilinear(R, DX, DY, n=n, bias=b))
    for n in ((pyramid.ANISOTROPY,) if SMOKE else (2, 4, 8)):
        run(f"cap {n:2d} {pyramid.LOD_BIAS:+.2f}",
            lambda R, DX, DY, n=n: trilinear(R, DX, DY, n=n, bias=pyramid.LOD_BIAS, adaptive=True))
    run("eval_footprint", lambda R, DX, DY: em.eval_footprint(R, DX, DY))
    _ = zero_big
    t_point = rows[0][2]
    print(f"{args.form}: mirror ball {p}x{p}, reference {sub}x{sub} per pixel, "
          f"map {'x'.join(map(str, pyr.forms[0].grid))}, {pyr.levels} levels")
    print(f"{'lookup':14s} {'rel. RMSE':>9s} {'vs point':>9s} {'cost x':>7s}")
    for name, e, t in rows:
        print(f"{name:14s} {e:9.4f} {e / rows[0][1]:9.3f} {t / t_point:7.2f}")
    best = min(rows[2:], key=lambda x: x[1])
    print(f"best: {best[0]} ({best[1]:.4f}; gl {rows[2][1]:.4f}, point {rows[0][1]:.4f})")
    # the headline: the emitter's default lookup against the point lookup, same run
    report("eval_footprint (defaults) vs point lookup, rel. RMSE", rows[-1][1], rows[0][1],
           unit="", target="as low as the best row")


if __name__ == "__main__":
    main()
