"""Benchmark: the ``mirror`` and ``envmapping`` integrators against raw ray casting and
stock ``path``, all baselines measured in the same run.

* ``mirror ray rate``: a mirrors-only scene (four mirror spheres over a mirror floor in
  a lat-long ``envmap``). The bounce chain is deterministic, so the very ray batches the
  integrator traces are recorded first (camera rays, then each bounce's surviving rays,
  compacted). Baseline: ``scene.ray_intersect`` of those batches (the interaction's
  ``t``, ``p`` and ``n`` evaluated, one kernel per batch). Ours: ``mirror`` tracing the
  same camera rays (one kernel, the whole loop). Ratio = our rays/s over raw rays/s
  (target >= 0.8).
* ``mirror ray rate, ray tree``: mirrors and glass (the time-to-error scene),
  ``split_depth = max_depth = 6``: the tree is deterministic, so its batches (camera
  rays, then every level's reflected and refracted children, compacted) are recorded
  with ``mirrorenv.rendering.lighting`` and cast raw; ours traces the tree (one
  depth-first loop, a stack of waiting children per lane). Ratio = our rays/s over
  raw rays/s (target >= 0.8; issue 25: >= 0.7).
* ``fresnel choice noise``: ``mirror`` picks reflection or refraction at glass with
  probability F. Fixed rays through a glass ball (no pixel jitter, no diffuse surface:
  the choice is the only randomness) give the standard deviation of one sample
  relative to the mean, and the samples needed for 1% error (the noise splitting would
  remove at 2^depth times the rays).
* ``fixed rays through glass, time to 1% error``: the same fixed rays, the tree with
  ``split_depth = max_depth`` (one exact sample) against the coin's samples for 1%
  error (target <= 0.2).
* ``time to equal error``: ``mirror`` with its default ray tree (``split_depth`` 2)
  against stock ``path`` and against ``mirror`` with ``split_depth=0`` (the single
  chain with the Fresnel coin), on a mirror ball and two glass balls over a mirror
  floor (mirrors and glass only: all count the same paths, so the reference is
  ``path`` at high spp, shared) and on ``scenes/refraction.xml`` (its diffuse board
  gets global illumination and caustics from ``path`` only, so there each integrator
  is measured against its own high-spp reference). The error at ``spp`` is the RMS
  difference to the reference, with the reference's own variance (from its two
  halves) subtracted; the time to reach an error e is ``t(spp) (rmse(spp) / e)^2``,
  so the ratio of times to equal error is ``t_ours rmse_ours^2 / (t_base
  rmse_base^2)`` (target <= 0.2 against path, i.e. 5x faster).
* ``envmapping vs raw primary rays``: the same camera rays, ``envmapping.trace`` against
  ``scene.ray_intersect`` (target <= 1.2), on mirrors-and-glass (pure environment
  lookups), and, for information, with a diffuse floor lit unshadowed and shadowed.
* ``peak memory``: Dr.Jit's allocation watermark, each case in a fresh process: primal
  render, reverse mode (``dr.backward`` to the environment texels) and forward mode, for
  both integrators; baselines stock ``path`` (primal) and ``prb`` (all three); and
  ``mirror`` (default ray tree) against ``split_depth=0`` at 512x512 x 16 spp in reverse
  mode (target <= 3).

    .venv/bin/python bench/bench_integrators.py [--quick] [--cpu] [--only ray_rate_tree,envmapping]
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np

from common import best_of, best_of_interleaved, REPO, report





HDRI = str(REPO / "mirrorenv" / "data" / "hdri" / "courtyard.exr")
QUICK = "--quick" in sys.argv
RES = 64 if QUICK else 256
SPP = 2 if QUICK else 16


def _setup():
    import mirrorenv  # noqa: F401  (variant + plugins)


def _scene(shapes, res=RES, integrator="mirror"):
    import mitsuba as mi
    d = {"type": "scene", "integrator": {"type": integrator},
         "sensor": {"type": "perspective", "fov": 40,
                    "to_world": mi.ScalarTransform4f().look_at([0, 1.2, 5], [0, 0.5, 0], [0, 1, 0]),
                    "film": {"type": "hdrfilm", "width": res, "height": res,
                             "rfilter": {"type": "box"}},
                    "sampler": {"type": "independent"}},
         "env": {"type": "envmap", "filename": HDRI}}
    d.update(shapes)
    return mi.load_dict(d)


MIRROR = {"type": "conductor", "material": "none"}
GLASS = {"type": "glass", "eta": 1.5}


def _sphere(c, r, bsdf):
    return {"type": "sphere", "center": list(c), "radius": r, "bsdf": bsdf}


def _floor(bsdf):
    import mitsuba as mi
    return {"type": "rectangle", "bsdf": bsdf,
            "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(4)}


def _camera_rays(scene, spp, seed=0):
    """Camera rays of every pixel sample (the sensor's sampling, box filter)."""
    import drjit as dr
    import mitsuba as mi
    sensor = scene.sensors()[0]
    w, h = sensor.film().crop_size()
    n = w * h * spp
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, n)
    idx = dr.arange(mi.UInt32, n) // spp
    pos = mi.Point2f(mi.Float(idx % w), mi.Float(idx // w)) + sampler.next_2d()
    ray, _ = sensor.sample_ray(0.0, 0.5, pos / mi.ScalarPoint2f(w, h), mi.Point2f(0.5))
    dr.eval(ray)
    return ray, sampler


def bench_ray_rate():
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering.lighting import reflect
    shapes = {f"m{i}": _sphere(c, 0.5, MIRROR) for i, c in
              enumerate([(-0.6, 0.5, -0.6), (0.6, 0.5, -0.6), (-0.6, 0.5, 0.6), (0.6, 0.5, 0.6)])}
    shapes["floor"] = _floor(MIRROR)
    scene = _scene(shapes)
    max_depth = 8
    integ = mi.load_dict({"type": "mirror", "max_depth": max_depth})
    ray0, _ = _camera_rays(scene, SPP)

    # Record the batches: compacted surviving rays of each bounce.
    batches, ray = [], mi.Ray3f(ray0)
    for _ in range(max_depth + 1):
        dr.eval(ray)
        batches.append(ray)
        si = scene.ray_intersect(ray)
        alive = si.is_valid()
        idx = dr.compress(alive)
        if dr.width(idx) == 0:
            break
        nxt = si.spawn_ray(reflect(ray.d, si.sh_frame.n))
        ray = mi.Ray3f(dr.gather(mi.Point3f, nxt.o, idx), dr.gather(mi.Vector3f, nxt.d, idx))
    n_rays = sum(dr.width(b.o) for b in batches)

    def raw():
        for b in batches:
            si = scene.ray_intersect(b)
            dr.eval(si.t, si.p, si.n)
        dr.sync_thread()

    def ours():
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(0, dr.width(ray0.o))
        L, _, bounces = integ.trace(scene, sampler, ray0, primal=True)
        dr.eval(L, bounces)
        dr.sync_thread()
        return bounces

    raw()
    bounces = ours()
    # Same chains up to rounding (a few rays graze a sphere differently): within 0.1%.
    n_loop = int(dr.sum(bounces + 1).array[0])
    assert abs(n_loop - n_rays) <= 1e-3 * n_rays, f"recorded {n_rays} rays, the loop {n_loop}"
    t_ours, t_raw = best_of_interleaved([ours, raw])
    print(f"mirror ray rate: {n_rays / 1e6:.2f} M rays in {len(batches)} batches; "
          f"ours {n_rays / t_ours / 1e6:.1f} M rays/s, raw {n_rays / t_raw / 1e6:.1f} M rays/s")
    report("mirror ray rate (rays/s ours / raw)", n_rays / t_ours, n_rays / t_raw, unit="rays/s",
           target=">= 0.8")


def bench_ray_rate_tree():
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering.lighting import reflect, refract
    depth = 6
    scene = _scene(_time_to_error_shapes(), res=RES // 2)
    integ = mi.load_dict({"type": "mirror", "max_depth": depth, "split_depth": depth})
    ray0, _ = _camera_rays(scene, SPP)

    # Record the tree's batches: every hit spawns its reflected child, a glass hit
    # (a BSDF with delta transmission) also its refracted child unless TIR.
    batches, ray = [], mi.Ray3f(ray0)
    for level in range(depth + 1):
        dr.eval(ray)
        batches.append(ray)
        if level == depth:
            break
        si = scene.ray_intersect(ray)
        hit = si.is_valid()
        n = si.sh_frame.n
        glass = hit & mi.has_flag(si.bsdf().flags(), mi.BSDFFlags.DeltaTransmission)
        t, _, ok_t = refract(ray.d, n, 1.5)
        kids = [(si.spawn_ray(reflect(ray.d, n)), hit), (si.spawn_ray(t), glass & ok_t)]
        parts = []
        for r, ok in kids:
            idx = dr.compress(ok)
            if dr.width(idx):
                parts.append((dr.gather(mi.Point3f, r.o, idx), dr.gather(mi.Vector3f, r.d, idx)))
        if not parts:
            break
        o = [dr.concat([p[0][i] for p in parts]) if len(parts) > 1 else parts[0][0][i] for i in range(3)]
        d = [dr.concat([p[1][i] for p in parts]) if len(parts) > 1 else parts[0][1][i] for i in range(3)]
        ray = mi.Ray3f(mi.Point3f(*o), mi.Vector3f(*d))
    n_rays = sum(dr.width(b.o) for b in batches)

    def raw():
        for b in batches:
            si = scene.ray_intersect(b)
            dr.eval(si.t, si.p, si.n)
        dr.sync_thread()

    def ours():
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(0, dr.width(ray0.o))
        L, _, bounces = integ.trace(scene, sampler, ray0, primal=True)
        dr.eval(L, bounces)
        dr.sync_thread()

    raw(), ours()
    t_ours, t_raw = best_of_interleaved([ours, raw], 5)
    print(f"mirror ray rate, ray tree (split_depth = max_depth = {depth}): {n_rays / 1e6:.2f} M rays "
          f"in {len(batches)} levels; ours {n_rays / t_ours / 1e6:.1f} M rays/s, "
          f"raw {n_rays / t_raw / 1e6:.1f} M rays/s")
    report("mirror ray rate, ray tree (rays/s ours / raw)", n_rays / t_ours, n_rays / t_raw,
           unit="rays/s", target=">= 0.8")


def _split(scene, o, d, eta, depth):
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering.lighting import reflect, refract
    si = scene.ray_intersect(mi.Ray3f(o, d))
    L = scene.environment().eval(si, ~si.is_valid())
    if depth == 0 or not dr.any(si.is_valid()):
        return L
    n = si.sh_frame.n
    t, F, ok = refract(d, n, eta)
    F = dr.select(ok, F, 1.0)
    r = reflect(d, n)
    Lr = _split(scene, si.spawn_ray(r).o, r, eta, depth - 1)
    Lt = _split(scene, si.spawn_ray(t).o, t, eta, depth - 1)
    return dr.select(si.is_valid(), L + F * Lr + dr.select(ok, (1 - F) * Lt, 0.0), L)


def bench_fresnel_noise():
    import drjit as dr
    import mitsuba as mi
    scene = _scene({"g": _sphere((0, 0, 0), 0.8, GLASS)}, res=8)
    depth, n, spp = 8, 64, (256 if QUICK else 4096)
    x = np.linspace(-0.75, 0.75, n).astype(np.float32)
    o = mi.Point3f(mi.Float(np.repeat(x, spp)), 0.05, 4.0)
    d = mi.Vector3f(0.0, 0.0, -1.0)
    # split_depth=0: the single chain's Fresnel coin (the ray tree has none to split).
    integ = mi.load_dict({"type": "mirror", "max_depth": depth, "split_depth": 0})
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(0, n * spp)
    L, _, _ = integ.trace(scene, sampler, mi.Ray3f(o, d), primal=True)
    y = np.array(mi.luminance(L)).reshape(n, spp)
    mean, std = y.mean(1), y.std(1)
    ref = np.array(mi.luminance(_split(scene, mi.Point3f(mi.Float(x), 0.05, 4.0), d, mi.Float(1.5), depth)))
    rel = std / np.maximum(mean, 1e-6)
    bias = np.abs(mean - ref) / np.maximum(ref, 1e-6)
    print(f"fresnel choice noise: glass ball, {n} fixed rays x {spp} samples, depth {depth}: "
          f"one-sample relative std median {np.median(rel):.3f} (90th pct {np.percentile(rel, 90):.3f}); "
          f"samples for 1% error: median {np.median((rel / 0.01) ** 2):.0f}; "
          f"mean vs split reference: median rel. diff {np.median(bias):.4f} "
          f"(expected ~ std/sqrt(spp) = {np.median(rel) / np.sqrt(spp):.4f})")

    # The ray tree on the same fixed rays: split_depth = max_depth leaves no Fresnel
    # coin, one sample is the exact split value. Time to 1% error (median ray): the
    # coin needs (rel / 0.01)^2 samples per ray, the tree one.
    tree = mi.load_dict({"type": "mirror", "max_depth": depth, "split_depth": depth})
    o1 = mi.Point3f(mi.Float(x), 0.05, 4.0)
    m = 4096 // n                         # enough rays for a stable timing
    o_many = mi.Point3f(mi.Float(np.repeat(x, m)), 0.05, 4.0)

    def run(integ, origins):
        s = mi.load_dict({"type": "independent"})
        s.seed(0, dr.width(origins))
        L, _, _ = integ.trace(scene, s, mi.Ray3f(origins, d), primal=True)
        dr.eval(L)
        dr.sync_thread()
        return L
    L_tree = np.array(mi.luminance(run(tree, o1)))
    exact = float(np.median(np.abs(L_tree - ref) / np.maximum(ref, 1e-6)))
    run(integ, o_many)
    t_coin, t_tree = best_of_interleaved([lambda: run(integ, o_many), lambda: run(tree, o_many)], 5)
    need = float(np.median((rel / 0.01) ** 2))
    print(f"fixed rays, time to 1% error per ray: coin {need:.0f} samples x {t_coin / (n * m) * 1e9:.0f} ns, "
          f"tree 1 sample x {t_tree / (n * m) * 1e9:.0f} ns (its median rel. difference to the "
          f"split reference {exact:.1e})")
    report("fixed rays through glass, time to 1% error, tree (split_depth = max_depth) vs coin",
           t_tree, t_coin * need, target="<= 0.2")


def _time_to_error_shapes():
    return {"m": _sphere((-0.7, 0.6, 0), 0.6, MIRROR), "g": _sphere((0.7, 0.6, 0), 0.6, GLASS),
            "g2": _sphere((0.0, 0.35, 1.0), 0.35, GLASS), "floor": _floor(MIRROR)}


def bench_time_to_error():
    import drjit as dr
    import mitsuba as mi
    import mirrorenv
    res = 48 if QUICK else 128
    spp, ref_spp, k = (4, 64, 2) if QUICK else (16, 1024, 4)
    integrators = {"mirror": mi.load_dict({"type": "mirror", "max_depth": 16}),
                   "mirror split_depth=0": mi.load_dict({"type": "mirror", "max_depth": 16,
                                                         "split_depth": 0}),
                   "path": mi.load_dict({"type": "path", "max_depth": 17}),
                   # For information: (almost) no Fresnel noise left, what remains is the
                   # pixel jitter and the direct lighting: the floor of any splitting.
                   "mirror split_depth=6": mi.load_dict({"type": "mirror", "max_depth": 16,
                                                         "split_depth": 6})}
    cases = [("mirrors and glass", _scene(_time_to_error_shapes(), res=res), True),
             ("scenes/refraction.xml",
              mirrorenv.load_scene(REPO / "scenes" / "refraction.xml", defines={"res": str(res)}), False)]
    for label, scene, shared_reference in cases:
        def render(name, s=spp, seed=1):
            img = mi.render(scene, integrator=integrators[name], spp=s, seed=seed)
            dr.eval(img)
            dr.sync_thread()
            return np.array(img, dtype=np.float64)

        def reference(name):
            # Two independent halves: their mean is the reference, their difference
            # its variance (var of the mean = E[(a - b)^2] / 4 per pixel).
            a, b = render(name, ref_spp // 2, seed=100), render(name, ref_spp // 2, seed=200)
            return (a + b) / 2, float(np.mean((a - b) ** 2) / 4)

        names = list(integrators)
        for name in names:
            render(name)
        times = dict(zip(names, best_of_interleaved([lambda n=n: render(n) for n in names], 3)))
        refs = {}
        if shared_reference:
            refs = dict.fromkeys(names, reference("path"))
        else:
            refs = {name: reference(name) for name in names}
        err = {}
        for name in names:
            ref, ref_var = refs[name]
            mse = np.mean([np.mean((render(name, spp, seed=10 + i) - ref) ** 2) for i in range(k)])
            err[name] = float(np.sqrt(max(mse - ref_var, 1e-12)))
        print(f"time to equal error ({label}) at {res}x{res}, {spp} spp, reference {ref_spp} spp "
              f"({'path, shared' if shared_reference else 'each its own'}): " +
              "; ".join(f"{n} {times[n]:.3f} s RMSE {err[n]:.4f}" for n in names))
        e = err["mirror"]
        for base, target in (("path", "<= 0.2, i.e. 5x faster"), ("mirror split_depth=0", "info")):
            # Time to reach mirror's error e: t (rmse / e)^2.
            report(f"mirror (split_depth 2) vs {base}, time to equal error (RMSE {e:.3f}), {label}",
                   times["mirror"], times[base] * (err[base] / e) ** 2, target=target)
        report(f"  mirror (split_depth 2) vs split_depth=0, time per sample, {label}",
               times["mirror"], times["mirror split_depth=0"], target="<= ~2")


def _teapot(bsdf, n=16):
    """The Newell teapot as a triangle mesh (mirrorenv.geometry.teapot), ~1.6 units wide."""
    import mitsuba as mi
    from mirrorenv.geometry import shapes, teapot
    m = teapot.tessellate(n)
    m = m._replace(vertices=m.vertices * 0.5 + np.array([-0.6, 0.0, 0.0]))
    return shapes.to_mitsuba_mesh(m, "teapot", bsdf=bsdf)


def bench_envmapping():
    import drjit as dr
    import mitsuba as mi
    spheres = {"m": _sphere((-0.7, 0.6, 0), 0.6, MIRROR), "g": _sphere((0.7, 0.6, 0), 0.6, GLASS)}
    floor = {"floor": _floor({"type": "diffuse"})}
    cases = [("mirrors and glass", spheres, {}),
             ("mirror teapot mesh and glass", {"teapot": _teapot(MIRROR), "g": spheres["g"]}, {}),
             ("+ diffuse floor, shadows=False", {**spheres, **floor}, {"shadows": False}),
             ("+ diffuse floor, shadows=True", {**spheres, **floor}, {})]
    for label, shapes, props in cases:
        scene = _scene(shapes, integrator="envmapping")
        integ = mi.load_dict({"type": "envmapping", **props})
        ray, _ = _camera_rays(scene, SPP)
        env = scene.environment()

        def raw():
            si = scene.ray_intersect(ray)
            dr.eval(si.t, si.p, si.n)
            dr.sync_thread()

        def raw_one_lookup():
            # The floor of any environment-map shader: one lookup per ray.
            si = scene.ray_intersect(ray)
            dr.eval(env.eval(si))
            dr.sync_thread()

        # The sampler's state is an input like the rays: seeded and stored outside the
        # timed part (a render seeds it for the camera rays anyway).
        seeded = mi.load_dict({"type": "independent"})
        seeded.seed(0, dr.width(ray.o))
        dr.eval(seeded)

        def ours():
            # primal=True: what a primal mi.render traces (no derivatives wanted).
            L, valid, _ = integ.trace(scene, seeded.clone(), ray, primal=True)
            dr.eval(L, valid)
            dr.sync_thread()
        raw(), raw_one_lookup(), ours()
        t_ours, t_raw, t_one = best_of_interleaved([ours, raw, raw_one_lookup])
        # Issue 25: two spheres (a glass one needs a second lookup) <= 2, teapot <= 1.2.
        target = {"mirrors and glass": "<= 2", "mirror teapot mesh and glass": "<= 1.2"}.get(label, "info")
        report(f"envmapping vs raw primary rays ({label})", t_ours, t_raw, target=target)
        report(f"  raw rays + one envmap lookup per ray ({label})", t_one, t_raw, target="info")


MEMORY_CHILD = r"""
import json, sys
import drjit as dr, mitsuba as mi
import mirrorenv
sys.path.insert(0, sys.argv[1])
from bench_integrators import _scene, _sphere, _floor, MIRROR, GLASS
integrator, mode, res, spp = sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5])
props = json.loads(sys.argv[6]) if len(sys.argv) > 6 else {}
shapes = {"m": _sphere((-0.7, 0.6, 0), 0.6, MIRROR), "g": _sphere((0.7, 0.6, 0), 0.6, GLASS),
          "floor": _floor({"type": "diffuse"})}
scene = _scene(shapes, res=res, integrator=integrator)
if props:
    integ = mi.load_dict({"type": integrator, **props})
else:
    integ = scene.integrator()
params = mi.traverse(scene)
backend = dr.JitBackend.CUDA if mi.variant().startswith("cuda") else dr.JitBackend.LLVM
dr.eval(); dr.sync_thread()
dr.detail.malloc_clear_statistics()
if mode == "primal":
    img = mi.render(scene, integrator=integ, spp=spp); dr.eval(img)
elif mode != "scene":
    v = mi.TensorXf(params["env.data"]); dr.enable_grad(v); params["env.data"] = v; params.update()
    img = mi.render(scene, params, integrator=integ, spp=spp, seed=0, seed_grad=1)
    if mode == "backward":
        dr.backward(dr.sum(img, axis=None)); dr.eval(dr.grad(v))
    else:
        dr.set_grad(v, 1.0); dr.enqueue(dr.ADMode.Forward, v); dr.traverse(dr.ADMode.Forward)
        dr.eval(dr.grad(img))
dr.sync_thread()
print(json.dumps(dr.detail.malloc_watermark(backend) / 2**20))
"""


def bench_memory():
    # Dr.Jit's allocation watermark (peak bytes allocated by the JIT backend, scene data
    # included: the "scene" row is the loaded scene alone), each case in a fresh process.
    res, spp = (64, 2) if QUICK else (512, 32)
    rows = {}
    cases = [("-", "scene")] + [(i, m) for i in ("mirror", "envmapping", "prb")
                                for m in ("primal", "backward", "forward")] + [("path", "primal")]
    for integrator, mode in cases:
        r = subprocess.run([sys.executable, "-c", MEMORY_CHILD, str(REPO / "bench"),
                            integrator if integrator != "-" else "mirror", mode, str(res), str(spp)],
                           cwd=REPO, capture_output=True, text=True)
        if r.returncode:
            print(f"peak memory {integrator} {mode}: failed: {r.stderr.strip().splitlines()[-1]}")
            continue
        rows[integrator, mode] = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"peak Dr.Jit memory, {res}x{res} x {spp} spp (MiB, malloc watermark):")
    for (integrator, mode), mib in rows.items():
        print(f"  {integrator:10s} {mode:8s} {mib:8.1f}")
    # The ray tree's memory bound: default split_depth against 0, reverse mode, at
    # 512x512 x 16 spp (the figure the docstring quotes; 128x128 with --quick).
    tree, tree_res = {}, 128 if QUICK else 512
    for label, props in (("split_depth=0", {"split_depth": 0}), ("default", {})):
        r = subprocess.run([sys.executable, "-c", MEMORY_CHILD, str(REPO / "bench"), "mirror",
                            "backward", str(tree_res), "16", json.dumps(props or {"max_depth": 16})],
                           cwd=REPO, capture_output=True, text=True)
        if r.returncode:
            print(f"peak memory mirror {label}: failed: {r.stderr.strip().splitlines()[-1]}")
            continue
        tree[label] = json.loads(r.stdout.strip().splitlines()[-1])
    if len(tree) == 2:
        report(f"peak memory mirror backward {tree_res}x{tree_res}x16, default split_depth vs 0",
               tree["default"], tree["split_depth=0"], unit="MiB", target="<= 3")
    for integrator in ("mirror", "envmapping"):
        for mode, base in (("primal", ("path", "primal")), ("backward", ("prb", "backward")),
                           ("forward", ("prb", "forward"))):
            if (integrator, mode) in rows and base in rows:
                report(f"peak memory {integrator} {mode} vs {base[0]} {base[1]}",
                       rows[integrator, mode], rows[base], unit="MiB")


def main():
    _setup()
    t0 = time.perf_counter()
    print(f"{'quick' if QUICK else 'full'} run: {RES}x{RES}, {SPP} spp")
    benches = [bench_ray_rate, bench_ray_rate_tree, bench_fresnel_noise, bench_time_to_error,
               bench_envmapping, bench_memory]
    # --only NAME[,NAME]: e.g. --only ray_rate_tree,envmapping
    only = sys.argv[sys.argv.index("--only") + 1].split(",") if "--only" in sys.argv else None
    for b in benches:
        if only is None or b.__name__.removeprefix("bench_") in only:
            b()
    print(f"total {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
