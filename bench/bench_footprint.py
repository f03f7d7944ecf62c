"""Benchmark: ray footprints (``filter="footprint"``, the default of ``mirror`` and
``envmapping``) against point lookups (``filter="none"``) and stock ``path``, every
baseline measured in the same run (issue 24's targets).

Scene: a mirror ball, two glass balls (stock ``dielectric``) and a flat mirror floor in
a detailed HDRI (``courtyard.exr``, 512 x 1024) stored as a ``cubemap`` (256 x 256 per
face, converted in memory), box pixel filter. Mirrors and glass only, so ``mirror`` and
``path`` count the same paths.

* ``clean single samples``: per integrator, the 1-spp image at its defaults against a
  high-spp ``filter="none"`` reference (``REF_SPP``, its variance from two halves
  subtracted), away from silhouettes and total-internal-reflection boundaries, against
  the RMSE of 64 spp with ``filter="none"`` (target ratio <= 1); image means against
  the reference (targets: within 1% at 1 spp, 0.5% at 64 spp).
* ``share at boundaries``: the part of the 1-spp squared error in pixels whose 4 x 4
  sub-pixel rays do not all follow the same sequence of shapes (silhouettes, TIR
  boundaries, reflected silhouettes; traced deterministically, two chains per ray:
  transmission first and reflection first).
* ``time to equal error``: ``mirror`` at its defaults against stock ``path`` at 16 and
  64 spp (error: RMSE to the reference, its variance subtracted; time to equal error
  ``t rmse^2``; target ratio <= 0.2, i.e. 5x faster).
* ``cost``: time per sample of the defaults against ``filter="none"`` (target <= 1.3):
  kernel time on one thread (Dr.Jit's kernel history), interleaved, min of 9.
* ``memory``: Dr.Jit's allocation watermark in reverse mode (``dr.backward`` to the cube
  map's texels), defaults against ``filter="none"``, each in a fresh process (target
  <= 1.5).

Rows marked ``info``: ``jittered`` is the defaults with the camera samples jittered in
their strata (``footprint_strata = False``, before issue 24's strata centres);
``split_depth`` rows show what the remaining error of ``mirror`` is (the Fresnel coin
at the forks below the ray tree's split levels: a glass seen through or in another
has three or four forks).

    .venv/bin/python bench/bench_footprint.py [--quick]
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np

from common import REPO, best_of, report

QUICK = "--quick" in sys.argv
# --quick: a smoke test of the benchmark itself (tiny sizes, figures meaningless).
RES = (24, 18) if QUICK else (128, 96)
FACE = 32 if QUICK else 256
REF_SPP = 16 if QUICK else 1024
PASS_SPP = 8 if QUICK else 64
SEEDS = 1 if QUICK else 4
HIGH_SPP = 8 if QUICK else 64           # the "64 spp" of the targets
TTE_SPP = (4,) if QUICK else (16, 64)   # time to equal error
HDRI = REPO / "mirrorenv" / "data" / "hdri" / "courtyard.exr"

MIRROR = {"type": "conductor", "material": "none"}
GLASS = {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0}


def _setup():
    import mirrorenv
    mirrorenv.set_variant("llvm_ad_rgb")


def cube_faces(face=FACE):
    """The courtyard HDRI as a (6, face, face, 3) cube map (mirrorenv convert)."""
    from mirrorenv.io.images import read_image
    from mirrorenv.tools.convert import convert
    return convert(read_image(str(HDRI)), "latlong", "cube", size=face, samples=2, progress=False)


def scene(faces, res=RES, **env_props):
    import mitsuba as mi
    T = mi.ScalarTransform4f
    return mi.load_dict({
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 42,
                   "to_world": T().look_at([0, 1.6, 5.2], [0, 0.55, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res[0], "height": res[1],
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent"}},
        "env": {"type": "cubemap", "data": mi.TensorXf(faces), **env_props},
        "m": {"type": "sphere", "center": [-0.75, 0.6, 0], "radius": 0.6, "bsdf": MIRROR},
        "g": {"type": "sphere", "center": [0.75, 0.6, 0], "radius": 0.6, "bsdf": GLASS},
        "g2": {"type": "sphere", "center": [0.0, 0.35, 1.1], "radius": 0.35, "bsdf": GLASS},
        "floor": {"type": "rectangle", "bsdf": MIRROR,
                  "to_world": T().rotate([1, 0, 0], -90).scale(4.0)}})


def integrator(name, **props):
    import mitsuba as mi
    if name == "path":
        return mi.load_dict({"type": "path", "max_depth": 17})
    return mi.load_dict({"type": name, **props})


def render(sc, integ, spp, seed):
    import drjit as dr
    import mitsuba as mi
    if hasattr(integ, "footprint_spp"):
        integ.footprint_spp = spp
    img = mi.render(sc, integrator=integ, spp=spp, seed=seed)
    dr.eval(img)
    dr.sync_thread()
    return np.array(img, dtype=np.float64)


def reference(sc, name):
    """``REF_SPP`` spp of ``filter="none"`` in passes; returns (mean, variance of the
    mean per pixel, averaged) from two independent halves."""
    integ = integrator(name, filter="none") if name != "path" else integrator("path")
    halves = []
    for h in range(2):
        n = REF_SPP // 2 // PASS_SPP
        halves.append(sum(render(sc, integ, PASS_SPP, 1000 * (h + 1) + i) for i in range(n)) / n)
    a, b = halves
    return (a + b) / 2, np.mean((a - b) ** 2, axis=-1) / 4


# ------------------------------------------------------------------ boundaries
def boundary_mask(sc, res=RES, sub=4, depth=8):
    """Pixels whose ``sub x sub`` sub-pixel rays do not all meet the same sequence of
    shapes, along two deterministic delta chains per ray (transmission preferred and
    reflection preferred): silhouettes, TIR boundaries and the silhouettes seen in
    mirrors and through glass. (H, W) bool."""
    import drjit as dr
    import mitsuba as mi
    w, h = res
    sensor = sc.sensors()[0]
    j, i = np.meshgrid(np.arange(h * sub), np.arange(w * sub), indexing="ij")
    u = mi.Point2f(((i + 0.5) / (w * sub)).ravel().astype(np.float32),
                   ((j + 0.5) / (h * sub)).ravel().astype(np.float32))
    ray0, _ = sensor.sample_ray(0.0, 0.5, u, mi.Point2f(0.5))
    ids = {s.id(): k + 1 for k, s in enumerate(sc.shapes())}
    ptrs = [(mi.ShapePtr(s), ids[s.id()]) for s in sc.shapes()]
    sig = np.zeros(dr.width(ray0), np.int64)
    for first, second in ((mi.BSDFFlags.DeltaTransmission, mi.BSDFFlags.DeltaReflection),
                          (mi.BSDFFlags.DeltaReflection, mi.BSDFFlags.DeltaTransmission)):
        ray, alive = mi.Ray3f(ray0), dr.full(mi.Bool, True, dr.width(ray0))
        for k in range(depth):
            si = sc.ray_intersect(ray, alive)
            alive &= si.is_valid()
            sid = mi.UInt32(0)
            for p, n in ptrs:
                sid = dr.select(alive & (si.shape == p), n, sid)
            sig = sig * 7 + np.array(sid, np.int64)
            wo = None
            for lobe in (first, second):
                bs, wt = si.bsdf().sample(mi.BSDFContext(mi.TransportMode.Radiance, +lobe), si,
                                          0.5, mi.Point2f(0.5), alive)
                ok = alive & (bs.pdf > 0) & dr.any(wt != 0)
                d = si.to_world(bs.wo)
                wo = d if wo is None else dr.select(wo_ok, wo, d)
                wo_ok = ok if lobe == first else wo_ok | ok
            alive &= wo_ok
            ray = si.spawn_ray(wo)
            sig %= 1 << 59
    sig = sig.reshape(h, sub, w, sub).transpose(0, 2, 1, 3).reshape(h, w, sub * sub)
    return np.any(sig != sig[..., :1], axis=-1)


# -------------------------------------------------------------------- the cases
def bench_clean_samples(sc, refs, mask):
    for name in ("envmapping", "mirror"):
        ref, ref_var = refs[name]
        default, none = integrator(name), integrator(name, filter="none")

        def mse(img, m=None):
            e = np.mean((img - ref) ** 2, axis=-1) - ref_var
            return float(np.mean(e if m is None else e[m]))

        def stats(integ, spp):
            imgs = [render(sc, integ, spp, 10 + s) for s in range(SEEDS)]
            away = np.mean([mse(x, ~mask) for x in imgs])
            full = np.mean([mse(x) for x in imgs])
            at = np.mean([np.sum((np.mean((x - ref) ** 2, axis=-1) - ref_var)[mask]) for x in imgs])
            tot = np.mean([np.sum(np.mean((x - ref) ** 2, axis=-1) - ref_var) for x in imgs])
            mean = np.mean([x.mean() for x in imgs]) / ref.mean() - 1.0
            return dict(away=np.sqrt(max(away, 1e-12)), full=np.sqrt(max(full, 1e-12)),
                        share=at / tot if tot > 0 else 0.0, mean=mean)

        f1, n1 = stats(default, 1), stats(none, 1)
        jittered = integrator(name)
        jittered.footprint_strata = False
        j1 = stats(jittered, 1)
        f64, n64 = stats(default, HIGH_SPP), stats(none, HIGH_SPP)
        print(f"{name}: RMSE away from boundaries ({(~mask).mean():.0%} of pixels): "
              f"footprint 1 spp {f1['away']:.4f}, none 1 spp {n1['away']:.4f}, "
              f"none {HIGH_SPP} spp {n64['away']:.4f}, footprint {HIGH_SPP} spp {f64['away']:.4f}; whole image: "
              f"footprint 1 spp {f1['full']:.4f}, none {HIGH_SPP} spp {n64['full']:.4f}")
        report(f"{name} clean single samples: RMSE of 1 spp (defaults) vs {HIGH_SPP} spp filter=none, "
               f"away from boundaries", f1["away"], n64["away"], unit="", target="<= 1")
        report(f"  {name} 1 spp: RMSE defaults vs filter=none, away from boundaries",
               f1["away"], n1["away"], unit="", target="info")
        report(f"  {name} 1 spp: RMSE jittered samples vs {HIGH_SPP} spp filter=none, away from "
               f"boundaries", j1["away"], n64["away"], unit="", target="info")
        if name == "mirror":
            for sd in (3, 4):
                s1 = stats(integrator(name, split_depth=sd), 1)
                report(f"  {name} split_depth={sd} 1 spp: RMSE vs {HIGH_SPP} spp filter=none, away "
                       f"from boundaries", s1["away"], n64["away"], unit="", target="info")
        report(f"  {name} image mean, 1 spp defaults vs the reference (|ratio - 1|)",
               1.0 + f1["mean"], 1.0, unit="", target="within 1%")
        report(f"  {name} image mean, {HIGH_SPP} spp defaults vs the reference (|ratio - 1|)",
               1.0 + f64["mean"], 1.0, unit="", target="within 0.5%")
        print(f"  {name} share of the 1-spp squared error at silhouettes/TIR boundaries "
              f"({mask.mean():.0%} of pixels): defaults {f1['share']:.0%}, filter=none "
              f"{n1['share']:.0%}; at {HIGH_SPP} spp defaults {f64['share']:.0%}")


def bench_time_to_error(sc, refs, faces):
    ref, ref_var = refs["mirror"]
    names = {"mirror": (sc, integrator("mirror")),
             "mirror filter=none": (sc, integrator("mirror", filter="none")),
             "path": (sc, integrator("path")),
             "mirror split_depth=3": (sc, integrator("mirror", split_depth=3)),
             "mirror split_depth=4": (sc, integrator("mirror", split_depth=4))}
    try:       # for information: the emitter's isotropic trilinear lookups (cheaper)
        names["mirror, emitter anisotropy=1"] = (scene(faces, anisotropy=1), integrator("mirror"))
    except Exception:
        pass
    for spp in TTE_SPP:
        t = {n: best_of(lambda s=s, i=i: render(s, i, spp, 1), 2) for n, (s, i) in names.items()}
        err = {}
        for n, (s, i) in names.items():
            e = np.mean([np.mean((render(s, i, spp, 20 + k) - ref) ** 2) for k in range(SEEDS)])
            err[n] = max(float(e - ref_var.mean()), 1e-12)
        print(f"time to equal error at {spp} spp: " + "; ".join(
            f"{n} {t[n]:.3f} s RMSE {np.sqrt(err[n]):.4f}" for n in names))
        report(f"mirror defaults vs path, time to equal error, {spp} spp",
               t["mirror"] * err["mirror"], t["path"] * err["path"], unit="s", target="<= 0.2")
        for n in names:
            if n not in ("mirror", "path"):
                report(f"  {n} vs path, time to equal error, {spp} spp",
                       t[n] * err[n], t["path"] * err["path"], unit="s", target="info")


def bench_cost(sc, faces):
    # The same scene with the emitter's lookup options (issue 24's mip-mapped forms):
    # mipmap=false (the lookup a point one) and anisotropy=1 (one trilinear tap). With
    # mipmap=false the differentials go unused and Dr.Jit leaves them out of the kernel
    # (its ratio is ~1.0 whatever they cost): it does not measure them. Measured with a
    # point lookup that still reads them (issue 24): ~1.15 of the defaults' ratio.
    variants = [("defaults", sc)]
    for label, props in (("emitter mipmap=false", {"mipmap": False}),
                         ("emitter anisotropy=1", {"anisotropy": 1})):
        try:
            variants.append((label, scene(faces, **props)))
        except Exception:
            pass
    spp = 2 if QUICK else 16
    import drjit as dr
    threads = dr.thread_count()
    dr.set_thread_count(1)       # kernel time on one thread: the work, less the load
    try:
        for name in ("envmapping", "mirror"):
            a, b = integrator(name), integrator(name, filter="none")
            for label, s in variants:
                kernel_time(s, a, spp), kernel_time(s, b, spp)
                ta, tb = [], []
                for _ in range(3 if QUICK else 9):       # interleaved, min of each
                    ta.append(kernel_time(s, a, spp))
                    tb.append(kernel_time(s, b, spp))
                report(f"{'' if label == 'defaults' else '  '}{name} cost of a sample, footprint vs "
                       f"filter=none ({spp} spp, {label}; kernel time, one thread, min of "
                       f"{len(ta)})", min(ta), min(tb),
                       target="<= 1.3" if label == "defaults" else "info")
    finally:
        dr.set_thread_count(threads)


def kernel_time(sc, integ, spp):
    """Seconds the kernels of one render ran (Dr.Jit's kernel history): without the
    tracing and the Python around them, which do not scale with the samples."""
    import drjit as dr
    import mitsuba as mi
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history()
    try:
        img = mi.render(sc, integrator=integ, spp=spp, seed=0)
        dr.eval(img)
        dr.sync_thread()
        return sum(k.get("execution_time", 0.0) for k in dr.kernel_history()) / 1000.0
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)


MEMORY_CHILD = r"""
import json, sys
import numpy as np
import drjit as dr, mitsuba as mi
sys.path.insert(0, sys.argv[1])
import bench_footprint as B
B._setup()
name, filt, w, h, spp, face = sys.argv[2], sys.argv[3], *map(int, sys.argv[4:8])
sc = B.scene(np.asarray(B.cube_faces(face)), res=(w, h))
integ = B.integrator(name, filter=filt)
params = mi.traverse(sc)
dr.eval(); dr.sync_thread()
dr.detail.malloc_clear_statistics()
v = mi.TensorXf(params["env.data"]); dr.enable_grad(v); params["env.data"] = v; params.update()
img = mi.render(sc, params, integrator=integ, spp=spp, seed=0, seed_grad=1)
dr.backward(dr.sum(img, axis=None)); dr.eval(dr.grad(v))
dr.sync_thread()
print(json.dumps(dr.detail.malloc_watermark(dr.JitBackend.LLVM) / 2**20))
"""


def bench_memory():
    w, h, spp = (24, 18, 1) if QUICK else (128, 96, 16)
    for name in ("envmapping", "mirror"):
        mib = {}
        for filt in ("footprint", "none"):
            r = subprocess.run([sys.executable, "-c", MEMORY_CHILD, str(REPO / "bench"), name, filt,
                                str(w), str(h), str(spp), str(FACE)],
                               cwd=REPO, capture_output=True, text=True)
            if r.returncode:
                print(f"peak memory {name} {filt}: failed: {r.stderr.strip().splitlines()[-1]}")
                break
            mib[filt] = json.loads(r.stdout.strip().splitlines()[-1])
        if len(mib) == 2:
            report(f"{name} reverse-mode peak memory {w}x{h}x{spp}, defaults vs filter=none",
                   mib["footprint"], mib["none"], unit="MiB", target="<= 1.5")


def main():
    _setup()
    t0 = time.perf_counter()
    faces = cube_faces()
    sc = scene(faces)
    em = sc.environment()
    print(f"{'quick' if QUICK else 'full'} run: {RES[0]}x{RES[1]}, cube faces {FACE}, reference "
          f"{REF_SPP} spp; emitter has eval_footprint: {hasattr(em, 'eval_footprint')}")
    mask = boundary_mask(sc)
    refs = {n: reference(sc, n) for n in ("envmapping", "mirror")}
    bench_clean_samples(sc, refs, mask)
    bench_time_to_error(sc, refs, faces)
    bench_cost(sc, faces)
    bench_memory()
    print(f"total {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
