"""Benchmark: the ``cubemap`` and ``spheremap`` emitters against stock ``envmap``.

One real HDRI (``mirrorenv/data/hdri/courtyard.exr``) as lat-long (stock ``envmap``),
and converted by mirrorenv to a cube map (N = H/2) and a sphere map (N = H). In the
same run:

* ``path``: stock ``path`` (max_depth 8) on a diffuse and a mirror sphere over a
  diffuse floor, same resolution and spp for all three: median wall time of several
  renders after a warm-up (kernels compiled and cached), the ratio to ``envmap``
  (target <= 1.05), and the noise of each at equal spp, measured as the RMS
  difference of two renders with different seeds divided by sqrt(2) (relative to the
  image mean).
* ``eval``: throughput of ``Emitter.eval`` on random directions (M evaluations/s)
  and the ratio to ``envmap``.

Usage: ``.venv/bin/python bench/bench_emitters.py [--quick] [--variant V]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _scene(emitter, res, spp):
    import mitsuba as mi
    T = mi.ScalarTransform4f
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 8},
        "sensor": {"type": "perspective", "fov": 45,
                   "to_world": T().look_at([0, 1.2, -5], [0, 0.4, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res, "height": res,
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "emitter": emitter,
        "diffuse": {"type": "sphere", "center": [-0.6, 0.5, 0], "radius": 0.5,
                    "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.6}}},
        "mirror": {"type": "sphere", "center": [0.6, 0.5, 0], "radius": 0.5,
                   "bsdf": {"type": "conductor", "material": "none"}},
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(3),
                  "bsdf": {"type": "diffuse"}}})
    env = scene.environment()
    if hasattr(env, "set_scene_bounds"):
        env.set_scene_bounds(scene.bbox())
    return scene


def _time(fn, repeats):
    import drjit as dr
    fn()                                  # warm-up: trace + compile (then cached)
    dr.sync_thread()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        dr.sync_thread()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (seconds)")
    ap.add_argument("--variant", default=None, help="Mitsuba variant (default llvm_ad_rgb)")
    args = ap.parse_args(argv)

    import drjit as dr
    import mirrorenv
    mirrorenv.set_variant(args.variant)
    import mitsuba as mi
    from mirrorenv.tools.convert import convert
    from mirrorenv.io.images import read_image
    from tqdm.auto import tqdm

    ll = np.maximum(read_image(REPO / "mirrorenv" / "data" / "hdri" / "courtyard.exr"), 0)
    if args.quick:
        ll = ll.reshape(128, 4, 256, 4, 3).mean(axis=(1, 3)).astype(np.float32)
    res, spp, repeats = (64, 4, 3) if args.quick else (256, 16, 7)
    n_eval = 1 << (18 if args.quick else 22)
    emitters = {
        "envmap": {"type": "envmap", "bitmap": mi.Bitmap(ll)},
        "cubemap": {"type": "cubemap", "data": mi.TensorXf(convert(ll, "latlong", "cube"))},
        "spheremap": {"type": "spheremap", "data": mi.TensorXf(convert(ll, "latlong", "sphere"))},
    }
    print(f"variant {mi.variant()}, lat-long {ll.shape[1]}x{ll.shape[0]}, "
          f"cube 6x{ll.shape[0] // 2}^2, sphere {ll.shape[0]}^2; path {res}x{res} at {spp} spp")

    rng = np.random.default_rng(0)
    d = rng.normal(size=(n_eval, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    wi = -mi.Vector3f(d[:, 0], d[:, 1], d[:, 2])

    # Build and warm up everything first, then time the three round-robin, so that
    # load from other processes on the machine affects all of them alike.
    scenes, evals, noises = {}, {}, {}
    for name, props in tqdm(emitters.items(), desc="set-up", leave=False):
        scene = scenes[name] = _scene(props, res, spp)
        a = np.array(mi.render(scene, spp=spp, seed=11))
        b = np.array(mi.render(scene, spp=spp, seed=12))
        noises[name] = float(np.sqrt(np.mean((a - b) ** 2) / 2) / np.mean(a))
        si = dr.zeros(mi.SurfaceInteraction3f, n_eval)
        si.wi = wi
        evals[name] = (scene.environment(), si)
    t_render = {k: [] for k in emitters}
    t_eval = {k: [] for k in emitters}
    for _ in tqdm(range(repeats), desc="timing", leave=False):
        for name in emitters:
            t_render[name].append(_time(lambda: dr.eval(mi.render(scenes[name], spp=spp, seed=1)), 1))
            em, si = evals[name]
            t_eval[name].append(_time(lambda: dr.eval(em.eval(si)), 1))
    results = {k: (statistics.median(t_render[k]), noises[k], n_eval / statistics.median(t_eval[k]) / 1e6)
               for k in emitters}

    base_t, base_noise, base_eval = results["envmap"]
    for name in ("cubemap", "spheremap"):
        t, noise, rate = results[name]
        print(f"path {name}: ours {t:.3f} s, baseline envmap {base_t:.3f} s, ratio {t / base_t:.3f} "
              f"(target <= 1.05)")
        print(f"noise {name} at {spp} spp: ours {noise:.4f}, baseline envmap {base_noise:.4f}, "
              f"ratio {noise / base_noise:.3f} (relative RMS)")
        print(f"eval {name}: ours {rate:.1f} M/s, baseline envmap {base_eval:.1f} M/s, "
              f"ratio {base_eval / rate:.3f} (time ratio)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
