"""Cost of bit-identical renders: :func:`mirrorenv.rendering.determinism.render` (ordered splats)
against ``mi.render`` (atomic splats) on the same loaded scene, same spp and seed.

Baseline: ``mi.render``, measured in the same process. Warm figures (kernels compiled
by a first call), best of three. Scenes: teapot (``mirror``, a Python integrator) and
demo (stock ``path``, C++), both with the Gaussian pixel filter.

    .venv/bin/python bench/bench_determinism.py [--quick]
"""

from __future__ import annotations

import sys

from common import REPO, best_of, report


def main() -> None:
    quick = "--quick" in sys.argv
    import drjit as dr
    import mirrorenv
    mirrorenv.set_variant("llvm_ad_rgb")
    import mitsuba as mi
    from mirrorenv.rendering import determinism
    cases = [("teapot", {"res": "64", "height": "48"} if quick else {}, 4 if quick else 64),
             ("demo", {"res": "64"} if quick else {"res": "320"}, 4 if quick else 32)]
    for name, defines, spp in cases:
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
        w, h = scene.sensors()[0].film().crop_size()
        report(f"{name} {w}x{h} {spp} spp, ordered splats vs mi.render",
               best_of(ordered), best_of(std))


if __name__ == "__main__":
    main()
