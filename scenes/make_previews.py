"""Render the gallery's preview images into scenes/previews/ (committed; shown by
scenes/README.md):

    .venv/bin/python scenes/make_previews.py [--quick] [NAME ...]

Each preview is 320 pixels wide, rendered from the scene file with only ``res``,
``height``, ``spp`` and ``integrator`` set on the command line, exactly as
``mirrorenv render`` would (the commands are listed in scenes/README.md). ``--quick``
renders at 1/4 of the samples (for checking). NAME restricts to some previews.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import mirrorenv  # noqa: E402

#: preview name -> (scene, defines)
PREVIEWS = {
    "mirror_sphere": ("mirror_sphere.xml", {"res": 320, "spp": 128}),
    "cubemap": ("cubemap.xml", {"res": 320, "spp": 64}),
    "quiz": ("quiz.xml", {"res": 320, "spp": 128}),
    "quiz_envmapping": ("quiz.xml", {"res": 320, "spp": 128, "integrator": "envmapping"}),
    "refraction": ("refraction.xml", {"res": 320, "spp": 256}),
    "refraction_envmapping": ("refraction.xml", {"res": 320, "spp": 256,
                                                 "integrator": "envmapping"}),
    "capture_ball": ("capture_ball.xml", {"res": 320, "spp": 64}),
    "capture_relight": ("capture_relight.xml", {"res": 320, "spp": 128}),
    "prism": ("prism.xml", {"res": 320, "spp": 256}),
    "prism_rgb": ("prism.xml", {"res": 320, "spp": 256, "dispersion": "off"}),
    "diamond": ("diamond.xml", {"res": 320, "spp": 64}),
}
#: previews drawn by OpenGL (``mirrorenv raster ... --supersample 2``, 4x MSAA)
RASTER_PREVIEWS = {
    "teapot_gl": ("teapot.xml", {"res": 320, "height": 240}),
}

#: previews rendered in another variant than the default llvm_ad_rgb
VARIANTS = {"prism": "llvm_ad_spectral", "diamond": "llvm_ad_spectral"}


#: comparison figures: name -> function(quick) -> path (rendered with matplotlib)
COMPARISONS = {}


def _refraction_split(out: Path, quick: bool) -> Path:
    """refraction.xml at the same spp with ``split_depth=0`` (one chain per camera ray,
    Fresnel coin) and the default ray tree (``split_depth=2``), each with its per-pixel
    error against a reference (the default at 16x the spp), with colour bars."""
    import time
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mitsuba as mi
    import numpy as np
    from mirrorenv.io.images import linear_to_srgb
    spp = 4 if quick else 16
    scene = mirrorenv.load_scene(HERE / "refraction.xml", defines={"res": "320"})
    lum = np.array([0.2126, 0.7152, 0.0722])
    imgs, times = {}, {}
    for k in (0, 2):
        integ = mi.load_dict({"type": "mirror", "split_depth": k})
        mirrorenv.render(scene, integrator=integ, spp=1, numpy=True, progress=False)  # compile
        t0 = time.perf_counter()
        imgs[k] = mirrorenv.render(scene, integrator=integ, spp=spp, seed=1, numpy=True,
                                   progress=False)[..., :3]
        times[k] = time.perf_counter() - t0
    ref = mirrorenv.render(scene, integrator=mi.load_dict({"type": "mirror"}), spp=16 * spp,
                           seed=7, numpy=True, progress=False)[..., :3]
    err = {k: np.abs((v - ref) @ lum) for k, v in imgs.items()}
    vmax = float(np.percentile(err[0], 99))
    fig, ax = plt.subplots(2, 2, figsize=(8.4, 8.4), dpi=80)
    for col, k in enumerate((0, 2)):
        rmse = float(np.sqrt(np.mean(err[k] ** 2)))
        ax[0, col].imshow(np.clip(linear_to_srgb(imgs[k]), 0, 1))
        ax[0, col].set_title(f"mirror split_depth={k}, {spp} spp ({times[k]:.1f} s)", fontsize=10)
        h = ax[1, col].imshow(err[k], cmap="inferno", vmin=0, vmax=vmax)
        ax[1, col].set_title(f"|error| vs {16 * spp} spp reference, RMSE {rmse:.3f}", fontsize=10)
        fig.colorbar(h, ax=ax[1, col], fraction=0.046, label="linear luminance")
    for a in ax.ravel():
        a.axis("off")
    fig.tight_layout()
    path = out / "refraction_split.png"
    fig.savefig(path)
    plt.close(fig)
    return path


COMPARISONS["refraction_split"] = _refraction_split


def _teapot_difference(out: Path, quick: bool) -> Path:
    """The flagship's three previews from one pair of renders (320 x 240, 128 spp, as
    ``mirrorenv render teapot -D res=320 --spp 128`` with each integrator):
    ``teapot.png`` (``mirror``), ``teapot_envmapping.png`` (``envmapping``) and
    ``teapot_difference.png``, the two side by side with their luminance difference
    (colour bar) and the share of pixels where it exceeds 0.05, well above the Monte
    Carlo noise of the table's shading at 128 spp (~0.01)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from mirrorenv.io.images import linear_to_srgb
    spp = 32 if quick else 128
    d = {"res": "320", "spp": str(spp)}
    imgs = {k: mirrorenv.render(HERE / "teapot.xml", defines=d, integrator=k, numpy=True)[..., :3]
            for k in ("mirror", "envmapping")}
    mirrorenv.write_image(out / "teapot.png", imgs["mirror"])
    mirrorenv.write_image(out / "teapot_envmapping.png", imgs["envmapping"])
    lum = np.array([0.2126, 0.7152, 0.0722])
    diff = np.abs((imgs["mirror"] - imgs["envmapping"]) @ lum)
    share = float(np.mean(diff > 0.05))
    fig, ax = plt.subplots(1, 3, figsize=(12.6, 3.5), dpi=80,
                           gridspec_kw={"width_ratios": [1, 1, 1.12]})
    ax[0].imshow(np.clip(linear_to_srgb(imgs["mirror"]), 0, 1))
    ax[0].set_title("ray traced (mirror): neighbours reflected", fontsize=10)
    ax[1].imshow(np.clip(linear_to_srgb(imgs["envmapping"]), 0, 1))
    ax[1].set_title("environment mapped (envmapping): room only", fontsize=10)
    h = ax[2].imshow(diff, cmap="inferno", vmin=0, vmax=float(np.percentile(diff, 99.5)))
    ax[2].set_title(f"|difference|: {100 * share:.0f} % of pixels > 0.05", fontsize=10)
    fig.colorbar(h, ax=ax[2], fraction=0.046, label="linear luminance")
    for a in ax:
        a.axis("off")
    fig.tight_layout()
    path = out / "teapot_difference.png"
    fig.savefig(path)
    plt.close(fig)
    print(f"teapot: {100 * share:.1f} % of pixels differ by more than 0.05")
    return path


COMPARISONS["teapot_difference"] = _teapot_difference


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="1/4 of the samples")
    p.add_argument("names", nargs="*", help=f"previews to render (default all: "
                   f"{', '.join(list(PREVIEWS) + list(COMPARISONS))})")
    args = p.parse_args(argv)
    unknown = sorted(set(args.names) - set(PREVIEWS) - set(RASTER_PREVIEWS) - set(COMPARISONS))
    if unknown:
        p.error(f"unknown preview(s) {', '.join(unknown)}")
    out = HERE / "previews"
    out.mkdir(exist_ok=True)
    for name in args.names or [*PREVIEWS, *RASTER_PREVIEWS, *COMPARISONS]:
        if name in RASTER_PREVIEWS:
            from mirrorenv import raster
            scene, defines = RASTER_PREVIEWS[name]
            img = raster.render(HERE / scene, defines={k: str(v) for k, v in defines.items()},
                                msaa=4, supersample=2)
            path = mirrorenv.write_image(out / f"{name}.png", img)
            print(f"previews/{name}.png: {scene} {defines} (OpenGL)")
            continue
        if name in COMPARISONS:
            t0 = time.perf_counter()
            path = COMPARISONS[name](out, args.quick)
            print(f"previews/{path.name}: comparison in {time.perf_counter() - t0:.1f} s, "
                  f"{path.stat().st_size / 1024:.0f} KiB")
            continue
        scene, defines = PREVIEWS[name]
        d = {k: str(v) for k, v in defines.items()}
        if args.quick:
            d["spp"] = str(max(1, int(d["spp"]) // 4))
        t0 = time.perf_counter()
        img = mirrorenv.render(HERE / scene, defines=d, numpy=True, variant=VARIANTS.get(name, mirrorenv.DEFAULT_VARIANT))
        path = mirrorenv.write_image(out / f"{name}.png", img)
        print(f"previews/{name}.png: {scene} {d} in {time.perf_counter() - t0:.1f} s, "
              f"{path.stat().st_size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
