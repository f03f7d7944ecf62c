"""Cost of bit-identical renders: :func:`mirrorenv.rendering.determinism.render` (ordered
splats) against ``mi.render`` (atomic splats) on the same loaded scene, same spp and
seed, at several image sizes (target: at most 1.1x at every size).

Baseline: ``mi.render``, measured in the same process, calls interleaved. Warm figures
(kernels compiled by a first call), best of five. Scenes: teapot (``mirror``, a Python
integrator: the ordered splat replaces ``ADIntegrator._splat_to_block``) and demo (stock
``path``, C++: its stages are run from Python), both with the Gaussian pixel filter.
Also printed: the splat alone (``put_ordered`` against ``ImageBlock.put`` of the same
samples), where the difference is concentrated.

    .venv/bin/python bench/bench_determinism.py [--quick] [--cpu]

``--cpu``: CPU seconds of this process instead of wall seconds (a shared machine).
"""

from __future__ import annotations

import sys

from common import best_of_interleaved, REPO, report





def main() -> None:
    quick = "--quick" in sys.argv
    import drjit as dr
    import mirrorenv
    mirrorenv.set_variant("llvm_ad_rgb")
    import mitsuba as mi
    from mirrorenv.rendering import determinism
    sizes = [(32, 24), (64, 48)] if quick else [(32, 24), (96, 72), (200, 150), (400, 300)]
    spp = 4 if quick else 16
    cases = [("teapot", {"res": str(w), "height": str(h)}) for w, h in sizes] + \
            [("demo", {"res": str(w)}) for w, _ in sizes]
    for name, defines in cases:
        scene = mirrorenv.load_scene(str(REPO / "scenes" / f"{name}.xml"), defines)

        def std():
            img = mi.render(scene, spp=spp, seed=1)
            dr.eval(img)
            dr.sync_thread()

        def ordered():
            img = determinism.render(scene, spp=spp, seed=1)
            dr.eval(img)
            dr.sync_thread()

        std(), ordered()            # compile the kernels
        t_ours, t_std = best_of_interleaved([ordered, std], 5)
        w, h = scene.sensors()[0].film().crop_size()
        report(f"{name} {w}x{h} {spp} spp, ordered splats vs mi.render", t_ours, t_std,
               target="<= 1.1")

    # The splat alone: the same samples into an image block, ordered vs atomic.
    scene = mirrorenv.load_scene(str(REPO / "scenes" / "teapot.xml"), {"res": "200", "height": "150"})
    film = scene.sensors()[0].film()
    film.prepare([])
    w, h = film.crop_size()
    n = w * h * spp
    s = mi.load_dict({"type": "independent"})
    s.seed(0, n)
    idx = dr.arange(mi.UInt32, n) // spp
    pos = mi.Point2f(mi.Float(idx % w), mi.Float(idx // w)) + s.next_2d()
    vals = [s.next_1d() for _ in range(4)]
    dr.eval(pos, vals)

    def put(fn):
        def run():
            block = film.create_block()
            fn(block)
            dr.eval(block.tensor())
            dr.sync_thread()
        return run
    atomic = put(lambda b: b.put(pos, vals))
    ordered = put(lambda b: determinism.put_ordered(b, film, pos, vals))
    atomic(), ordered()
    t_ours, t_std = best_of_interleaved([ordered, atomic], 5)
    report(f"splat alone, {w}x{h} {spp} spp: put_ordered vs ImageBlock.put", t_ours, t_std,
           target="info")


if __name__ == "__main__":
    main()
