"""Benchmark: what the ``mirror`` ray tree costs, measured with Dr.Jit's own tools, and
the figures of issue 25, each a ratio against a baseline measured in the same run.

Scenes (lat-long ``envmap`` of a bundled HDRI, box filter, warm kernels unless said):

* ``balls``: a mirror sphere and a glass sphere, 160x120, 64 spp: stock ``path``
  against ``mirror`` with ``split_depth`` 0 and 2; the rays each traces are counted
  (``bounces + 1`` per chain for the chain, the recorded level widths for the tree),
  so that the time *per traced ray* of the tree is compared with the chain's.
* ``tree rays/s vs raw``: the tree's rays (every level's batch plus the chains below,
  recorded with the same compaction) cast with raw ``scene.ray_intersect``.
* ``two mirrors``: two mirror spheres and the glass sphere at 320x240, time per sample
  from 1 to 64 spp (2^16.2 to 2^22.2 lanes) for ``mirror`` and ``path``: the largest
  step of the time per sample between consecutive sizes, and the first call at a new
  size (kernel cache on disk warm, in a fresh process) against a warm call.
* ``kernels per level``: ``dr.kernel_history`` of one warm ``split_depth=2`` render:
  number of kernels, their sizes (lanes) and run time, and how many were compiled.

Measured (``--cpu balls``, 2 shared cores, two runs each, issue 25's fold-back of the
coin into the two one-lobe samples): the tree's loop 1393 -> 1203 operations; mirror vs
path 1.205, 1.205 -> 1.098, 1.149; time per traced ray vs the chain 1.39, 1.51 -> 1.29,
1.38; tree rays/s vs raw 0.375, 0.341 -> 0.370, 0.336 (open: target 0.7).

Where the time goes (``balls``): the tree and the chain in the same scene without its
environment (the delta chains do not depend on it: the same rays, no lookups), so the
loop alone per traced ray and the lookups (escaped rays, counted) per lookup; and the
tree with its session-6 changes (``one_call``, ``skip_misses``) each off and both off.
Measured (``--cpu balls``, 2 shared cores at load 4-6, five runs 18:06-18:20 against
one at 17:33 before the changes, load 0.3): mirror vs path 1.17 -> 1.02-1.09; time per
traced ray vs the chain 1.46 -> 1.20-1.39; tree rays/s vs raw 0.36 -> 0.41-0.45; both
changes vs neither, same run, 0.88-0.93; lookups 0.3-0.38 of the tree's time, 1.3-1.6x
the chain's per lookup (the glass's second children: incoherent directions). At that
load a best of 7 is sometimes hit throughout (one run's breakdown had the tree 1.2x
its own other figures): read the ranges. ``sizes`` (18:07): largest step 1.03 -> 1.01,
first call 1.16 -> 1.26 (both within their targets, noise at that load).

After the merge with issue 24's tree (levels count forks, the main branch splits below
them; ``--cpu balls``, load 0.7-1.2, 18:38): mirror vs path 1.27-1.30 (1.08 with
``main_splits = False``, same run: the main branch traces 5% more rays for 1.2x the
time, its extra stack slot); the tree's rays counted by the tree itself
(``count_rays``) 2.26 M against the chain's 1.67 M; time per traced ray vs the chain
1.41-1.50; tree rays/s vs raw 0.31-0.34.

The compact stack (``compact_stack``: loop state and slots without the ray's maxt, time
and wavelengths, the lane without dispersion, a slot's level; same bits; the stack of
before in the same run, ``whole TreeRays``; ``--cpu balls``, load 2-5.5, 18:57-19:16,
five runs): the loop 1323 -> 1259 operations (1251 with the main branch's children not
swapped wholesale); time 1.003, 0.973, 0.986, 0.962, 0.947 of before; mirror vs path
1.30-1.37 -> 1.25-1.34; time per traced ray vs the chain 1.50-1.60 -> 1.44-1.56; tree
rays/s vs raw 0.34-0.43 (targets 1.4 and 0.7 not
met: the stack's selects are not what costs; the main branch's 1.2x is 1.066x the
lane-iterations times 1.08x the operations per iteration, the same without lookups).

Also writes a time-per-sample vs lanes plot (2^16 to 2^24, log-log, labelled) to the
path it prints (``$TMPDIR/bench_tree_lanes.png`` by default, ``--plot PATH``).

    .venv/bin/python bench/bench_tree.py [--quick] [--cpu] [--plot PATH] [balls] [sizes]
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

from common import best_of_interleaved, CPU, REPO, report

QUICK = "--quick" in sys.argv
HDRI = str(REPO / "mirrorenv" / "data" / "hdri" / "courtyard.exr")
MIRROR = {"type": "conductor", "material": "none"}
GLASS = {"type": "glass", "eta": 1.5}






def scene_dict(w, h, two_mirrors=False, integrator=None):
    import mitsuba as mi
    shapes = {"m": {"type": "sphere", "center": [-0.7, 0.6, 0], "radius": 0.6, "bsdf": MIRROR},
              "g": {"type": "sphere", "center": [0.7, 0.6, 0], "radius": 0.6, "bsdf": GLASS}}
    if two_mirrors:
        shapes["m2"] = {"type": "sphere", "center": [0.0, 0.45, 1.1], "radius": 0.45,
                        "bsdf": MIRROR}
    d = {"type": "scene",
         "sensor": {"type": "perspective", "fov": 40,
                    "to_world": mi.ScalarTransform4f().look_at([0, 1.2, 5], [0, 0.5, 0], [0, 1, 0]),
                    "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"}},
                    "sampler": {"type": "independent"}},
         "env": {"type": "envmap", "filename": HDRI}, **shapes}
    if integrator:
        d["integrator"] = integrator
    return d


def render_fn(scene, integ, spp):
    import drjit as dr
    import mitsuba as mi

    def fn():
        img = mi.render(scene, integrator=integ, spp=spp, seed=1)
        dr.eval(img)
        dr.sync_thread()
    return fn


def camera_rays(scene, spp, seed=0):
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
    return ray


def tree_batches(scene, ray, split, max_depth):
    """The batches of rays the tree traces: level widths from the tree's own
    compaction (both children at a glass hit), then the single chains below (Fresnel
    coin) as compacted survivors. Returns a list of ``mi.Ray3f``."""
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering.lighting import delta_context
    sampler = mi.load_dict({"type": "independent"})
    batches = []
    for depth in range(max_depth + 1):
        dr.eval(ray)
        batches.append(ray)
        n = dr.width(ray.o)
        sampler.seed(depth, n)
        si = scene.ray_intersect(ray)
        hit = si.is_valid()
        bsdf = si.bsdf()
        kids = []
        if depth < split:
            ctxs = (mi.BSDFContext(mi.TransportMode.Radiance, +mi.BSDFFlags.DeltaReflection),
                    mi.BSDFContext(mi.TransportMode.Radiance,
                                   mi.BSDFFlags.DeltaTransmission | mi.BSDFFlags.Null))
        else:
            ctxs = (delta_context(),)
        for ctx in ctxs:
            bs, w = bsdf.sample(ctx, si, sampler.next_1d(), sampler.next_2d(), hit)
            ok = hit & (bs.pdf > 0) & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
            r = si.spawn_ray(si.to_world(bs.wo))
            idx = dr.compress(ok)
            if dr.width(idx):
                kids.append(mi.Ray3f(dr.gather(mi.Point3f, r.o, idx), dr.gather(mi.Vector3f, r.d, idx)))
        if not kids:
            break
        ray = kids[0] if len(kids) == 1 else mi.Ray3f(
            mi.Point3f(*[dr.concat([k.o[i] for k in kids]) for i in range(3)]),
            mi.Vector3f(*[dr.concat([k.d[i] for k in kids]) for i in range(3)]))
    return batches


def raw_cast_fn(scene, batches):
    import drjit as dr

    def fn():
        for b in batches:
            si = scene.ray_intersect(b)
            dr.eval(si.t, si.p, si.n)
        dr.sync_thread()
    return fn


def kernels_of(fn):
    """Run ``fn`` with Dr.Jit's kernel history on: list of the launched kernels."""
    import drjit as dr
    dr.kernel_history_clear()
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        fn()
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    return [k for k in dr.kernel_history() if k.get("type") == dr.KernelType.JIT or True]


def summarize_kernels(label, hist):
    import drjit as dr
    jit = [k for k in hist if k.get("type") == dr.KernelType.JIT]
    other = [k for k in hist if k.get("type") != dr.KernelType.JIT]
    compiled = [k for k in jit if not k.get("cache_hit", True)]
    run_ms = sum(k.get("execution_time", 0.0) for k in jit)
    print(f"{label}: {len(jit)} JIT kernels ({len(compiled)} compiled, "
          f"{sum(k.get('codegen_time', 0) + k.get('backend_time', 0) for k in compiled):.0f} ms), "
          f"{len(other)} other ops, kernel run time {run_ms:.1f} ms")
    for k in jit:
        print(f"    size {k.get('size', 0):>9d}  {k.get('execution_time', 0):7.2f} ms  "
              f"ops {k.get('operation_count', 0):>6d}  {'compiled' if not k.get('cache_hit', True) else ''}")
    for k in other:
        print(f"    {str(k.get('type')).split('.')[-1]:>12s} size {k.get('size', 0)}")


def bench_balls():
    import drjit as dr
    import mitsuba as mi
    w, h, spp = (80, 60, 16) if QUICK else (160, 120, 64)
    scene = mi.load_dict(scene_dict(w, h))
    integs = {"path": mi.load_dict({"type": "path", "max_depth": 17}),
              "mirror split_depth=0": mi.load_dict({"type": "mirror", "split_depth": 0}),
              "mirror split_depth=2": mi.load_dict({"type": "mirror"}),
              "mirror split_depth=2, whole TreeRays": mi.load_dict({"type": "mirror"})}
    # The stack of before (every TreeRay field in every slot; same bits, same rays).
    integs["mirror split_depth=2, whole TreeRays"].compact_stack = False
    fns = [render_fn(scene, i, spp) for i in integs.values()]
    for f in fns:
        f()
    times = dict(zip(integs, best_of_interleaved(fns)))
    for name, t in times.items():
        print(f"balls {w}x{h} {spp} spp: {name} {t:.3f} s")
    report("mirror (default split_depth=2) vs path, same spp, mirror + glass",
           times["mirror split_depth=2"], times["path"], target="<= 1.5")
    report("mirror split_depth=0 vs path, same spp", times["mirror split_depth=0"], times["path"],
           target="info")
    report("  before (whole TreeRays in the stack) vs path, same spp",
           times["mirror split_depth=2, whole TreeRays"], times["path"], target="info")
    report("  mirror, compact stack vs whole TreeRays (same bits)", times["mirror split_depth=2"],
           times["mirror split_depth=2, whole TreeRays"], target="info")

    # Rays traced: chain = sum of (bounces + 1); tree = its batches' widths.
    ray = camera_rays(scene, spp)
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(0, dr.width(ray.o))
    _, _, b = integs["mirror split_depth=0"].trace(scene, sampler, ray, primal=True)
    n_chain = int(dr.sum(b + 1).array[0])
    # The tree's own count (``count_rays``: one ray per live lane and loop iteration;
    # its levels count forks and its main branch splits below them, which
    # ``tree_batches``' depth-counted levels do not follow). ``batches`` stands in for
    # its rays in the raw casting below: the same kinds of rays (camera rays, both
    # children at the glass, coin chains), within a few percent of the count.
    batches = tree_batches(scene, ray, 2, 16)
    tree = integs["mirror split_depth=2"]
    tree.count_rays = True
    try:
        s = mi.load_dict({"type": "independent"})
        s.seed(0, dr.width(ray.o))
        tree.trace(scene, s, ray, primal=True)
        n_tree = tree.rays_traced
    finally:
        tree.count_rays = False
    n_batches = sum(dr.width(x.o) for x in batches)
    t0, t2 = times["mirror split_depth=0"], times["mirror split_depth=2"]
    print(f"rays traced: chain {n_chain / 1e6:.2f} M, tree {n_tree / 1e6:.2f} M "
          f"({n_tree / n_chain:.2f}x); raw casting's batches {n_batches / 1e6:.2f} M, "
          f"levels: {[dr.width(x.o) for x in batches]}")
    report("time per traced ray, split_depth=2 vs split_depth=0", t2 / n_tree, t0 / n_chain,
           unit="s/ray", target="<= 1.4")
    report("  before (whole TreeRays), time per traced ray vs split_depth=0",
           times["mirror split_depth=2, whole TreeRays"] / n_tree, t0 / n_chain, unit="s/ray",
           target="info")

    # Tree rays/s vs raw ray_intersect of the same batches.
    integ = integs["mirror split_depth=2"]

    def ours():
        s = mi.load_dict({"type": "independent"})
        s.seed(0, dr.width(ray.o))
        L, _, bb = integ.trace(scene, s, ray, primal=True)
        dr.eval(L, bb)
        dr.sync_thread()
    raw = raw_cast_fn(scene, batches)
    ours(), raw()
    t_ours, t_raw = best_of_interleaved([ours, raw])
    report("tree rays/s vs raw ray_intersect of the same rays", n_tree / t_ours, n_batches / t_raw,
           unit="rays/s", target=">= 0.7")

    # Where the time goes: the same rays without an environment emitter (the delta
    # chains do not depend on it: same rays, no lookups), and both one-lobe samples as
    # one virtual call or two.
    breakdown(scene, ray, integs, n_chain, n_tree, w, h)

    # Dr.Jit's view: kernels of one warm render, per level.
    hist = kernels_of(fns[2])
    summarize_kernels(f"mirror split_depth=2 render, {w}x{h}x{spp}", hist)
    hist = kernels_of(fns[1])
    summarize_kernels(f"mirror split_depth=0 render, {w}x{h}x{spp}", hist)
    hist = kernels_of(fns[3])
    summarize_kernels(f"before: mirror split_depth=2, whole TreeRays, {w}x{h}x{spp}", hist)


def escapes(scene, batches):
    """Environment lookups of a set of batches: the rays that leave the scene."""
    import drjit as dr
    return sum(dr.count(~scene.ray_intersect(x).is_valid())[0] for x in batches)


def breakdown(scene, ray, integs, n_chain, n_tree, w, h):
    """The tree's and the chain's time split into their loop (the scene without its
    environment: the same rays, no lookups) and their environment lookups (counted:
    escaped rays), and the tree with its one-lobe samples as two virtual calls and with
    the delta lobes' code masked for packets without a hit (``one_call``, ``skip_misses``
    False: the loop of before)."""
    import drjit as dr
    import mitsuba as mi
    bare = mi.load_dict({k: v for k, v in scene_dict(w, h).items() if k != "env"})
    tree, chain = integs["mirror split_depth=2"], integs["mirror split_depth=0"]

    def traced(sc, integ, two_calls=False, masked=False):
        def fn():
            s = mi.load_dict({"type": "independent"})
            s.seed(0, dr.width(ray.o))
            integ.one_call, integ.skip_misses = not two_calls, not masked
            try:
                L, _, b = integ.trace(sc, s, ray, primal=True)
                dr.eval(L, b)
                dr.sync_thread()
            finally:
                integ.one_call = integ.skip_misses = True
        return fn
    fns = [traced(scene, tree), traced(bare, tree), traced(scene, chain), traced(bare, chain),
           traced(scene, tree, two_calls=True), traced(scene, tree, masked=True),
           traced(scene, tree, two_calls=True, masked=True)]
    for f in fns:
        f()
    t_tree, t_tree0, t_chain, t_chain0, t_two, t_masked, t_before = best_of_interleaved(fns, 11)
    e_tree = escapes(scene, tree_batches(scene, ray, 2, 16))
    e_chain = escapes(scene, tree_batches(scene, ray, 0, 16))
    print(f"lookups (escaped rays): tree {e_tree / 1e6:.3f} M, chain {e_chain / 1e6:.3f} M; "
          f"lookups' share of the time: tree {1 - t_tree0 / t_tree:.2f}, chain {1 - t_chain0 / t_chain:.2f}")
    report("  loop alone (no lookups), time per traced ray, tree vs chain", t_tree0 / n_tree,
           t_chain0 / n_chain, unit="s/ray", target="info")
    report("  lookups, time per lookup, tree (in the loop) vs chain (after it)",
           (t_tree - t_tree0) / e_tree, (t_chain - t_chain0) / e_chain, unit="s", target="info")
    report("  tree, one-lobe samples in one virtual call vs two (same bits)", t_tree, t_two,
           target="info")
    report("  tree, packets without a hit skip the delta lobes vs masked (same bits)", t_tree,
           t_masked, target="info")
    report("  tree, both (issue 25, session 6) vs neither (before)", t_tree, t_before, target="info")


SIZES_CHILD = r"""
import sys, time, json
sys.path.insert(0, sys.argv[1])
import mirrorenv
import drjit as dr, mitsuba as mi
from bench_tree import scene_dict, render_fn
w, h, spps, integ = int(sys.argv[2]), int(sys.argv[3]), json.loads(sys.argv[4]), sys.argv[5]
repeat = int(sys.argv[6])
clock = time.process_time if sys.argv[7] == "cpu" else time.perf_counter
scene = mi.load_dict(scene_dict(w, h, two_mirrors=True))
it = mi.load_dict(json.loads(integ))
out, seen = [], set()
for spp in spps:
    f = render_fn(scene, it, spp)
    dr.kernel_history_clear()
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    t0 = clock(); f(); first = clock() - t0
    dr.set_flag(dr.JitFlag.KernelHistory, False)
    hist = [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
    new = [k for k in hist if k["hash"] not in seen]
    compiled = sum(1 for k in hist if not k["cache_hit"] and not k["cache_disk"])
    seen |= {k["hash"] for k in hist}
    ts = [first]
    for _ in range(repeat if spp * w * h < 2 ** 23 else min(repeat, 2)):
        t0 = clock(); f(); ts.append(clock() - t0)
    out.append((spp, first, min(ts[1:]) if len(ts) > 1 else first, len(new), compiled, len(hist)))
print(json.dumps(out))
"""


def sizes(integ, w, h, spps, repeat):
    import json
    r = subprocess.run([sys.executable, "-c", SIZES_CHILD, str(REPO / "bench"), str(w), str(h),
                        json.dumps(spps), json.dumps(integ), str(repeat),
                        "cpu" if CPU else "wall"],
                       cwd=REPO, capture_output=True, text=True)
    if r.returncode:
        sys.exit(f"bench_tree: size sweep failed:\n{r.stderr}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def bench_sizes(plot_path):
    w, h = (160, 120) if QUICK else (320, 240)
    n = w * h
    # 320x240 = 2^16.2 lanes per spp: 1 to 218 spp spans 2^16 to 2^24 lanes.
    spps = [1, 2, 4] if QUICK else [1, 2, 3, 4, 8, 13, 16, 32, 64, 128, 218]
    repeat = 1 if QUICK else 3
    rows = {}
    integrators = [("path", {"type": "path", "max_depth": 17}), ("mirror", {"type": "mirror"})]
    if not QUICK:
        integrators.append(("mirror split_depth=0", {"type": "mirror", "split_depth": 0}))
    for name, integ in integrators:
        # A first process fills the on-disk kernel cache at every size, so that the
        # measured process's first call at a size finds its kernels on disk (the
        # issue's "kernel cache on disk warm").
        if not QUICK:
            sizes(integ, w, h, spps, 0)
        rows[name] = sizes(integ, w, h, spps, repeat)
    for name, r in rows.items():
        per = [x[2] / x[0] for x in r]
        steps = [b / a for a, b in zip(per, per[1:])]
        print(f"{name}: time per sample (ms), [kernels new to the process / compiled / launched] "
              f"at the first call of each size:")
        for (spp, first, t, new, compiled, launched), p in zip(r, per):
            print(f"    {spp:4d} spp {n * spp / 2**20:6.2f} M lanes  {p * 1e3:8.2f} ms/spp  "
                  f"first call {first / t:5.2f}x warm  [{new} / {compiled} / {launched}]")
        report(f"{name}: largest step of time per sample between sizes (warm)",
               max(steps), 1.0, unit="x", target="<= 1.2" if name == "mirror" else "info")
        first = max(x[1] / x[2] for x in r[1:])
        report(f"{name}: first call at a new size (disk cache warm) vs warm, worst size",
               first, 1.0, unit="x", target="<= 2" if name == "mirror" else "info")
    for spp in (3, 16):
        t_m = dict((x[0], x[2]) for x in rows["mirror"]).get(spp)
        t_p = dict((x[0], x[2]) for x in rows["path"]).get(spp)
        if t_m and t_p:
            report(f"two mirrors {w}x{h} {spp} spp ({n * spp / 1e6:.2f} M lanes): mirror vs path",
                   t_m, t_p, target="<= 1.5")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(matplotlib not installed: no plot)")
        return
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for name, r in rows.items():
        ax.plot([n * x[0] for x in r], [x[2] / x[0] * 1e3 for x in r], "o-", label=name)
    ax.axvline(2 ** 20, color="grey", ls=":", label="2^20 lanes")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("lanes per render call (pixels x spp)")
    ax.set_ylabel(f"{'CPU' if CPU else 'wall'} time per sample (ms; warm, best of runs)")
    ax.set_title(f"two mirror spheres + glass sphere, {w}x{h}, {os.cpu_count()}-core LLVM")
    ax.legend()
    fig.tight_layout()
    fig.savefig(plot_path, dpi=100)
    print(f"plot: {plot_path}")


def main():
    import mirrorenv
    mirrorenv.set_variant("llvm_ad_rgb")
    plot = os.path.join(tempfile.gettempdir(), "bench_tree_lanes.png")
    if "--plot" in sys.argv:
        plot = sys.argv[sys.argv.index("--plot") + 1]
    only = [a for a in sys.argv[1:] if a in ("balls", "sizes")]
    if not only or "balls" in only:
        bench_balls()
    if not only or "sizes" in only:
        bench_sizes(plot)


if __name__ == "__main__":
    main()
