"""The flagship scene (scenes/teapot.xml) shows the lecture's point: ray tracing shows
the teapot's neighbours (cup, ball, checkerboard table) reflected in it, environment
mapping cannot. Checked by tracing the reflected rays, and by removing the neighbours:
the environment-mapped teapot does not change, the ray-traced one does."""

from __future__ import annotations

import re

import numpy as np

import mirrorenv
from conftest import SCENES
from mirrorenv.tools.lecture import interior
from test_scenes import trace_mirror_pixels

NEIGHBOURS = ("cup", "ball", "table")


def _without_neighbours() -> str:
    xml = (SCENES / "teapot.xml").read_text()
    for name in NEIGHBOURS:
        xml, n = re.subn(rf'<shape type="\w+" id="{name}">.*?</shape>', "", xml, flags=re.S)
        assert n == 1, name
    return xml


def test01_the_teapot_reflects_its_neighbours(variant_llvm_ad_rgb):
    # Mirror rays from the pixel centres on the teapot: a good share hits a neighbour
    # (measured 30-40 % at this view; 15 % leaves room for edits of the layout), and
    # each neighbour is seen.
    scene = mirrorenv.load_scene(SCENES / "teapot.xml", defines={"res": 96})
    t = trace_mirror_pixels(scene, ["teapot"])
    on = t["on_mirror"]
    assert on.shape == (72, 96) and on.mean() > 0.15            # the teapot fills the view
    hits = {name: int(np.sum(on & (t["reflected"] == name))) for name in NEIGHBOURS}
    assert sum(hits.values()) > 0.15 * on.sum(), hits
    assert all(v >= 5 for v in hits.values()), hits


def test02_environment_mapping_cannot_show_them(variant_llvm_ad_rgb):
    # Same seed, same camera samples: on the teapot's interior pixels (a pure,
    # tinted mirror) envmapping's value is tint * E(r) whether or not the neighbours
    # exist (to float rounding), while mirror's changes where r hits one of them.
    d = {"res": "48", "spp": "2"}
    scene = mirrorenv.load_scene(SCENES / "teapot.xml", defines={"res": 48})
    # 5 x 5 neighbourhoods on the teapot: the scene's Gaussian pixel filter reaches 2
    # pixels, so a pixel nearer an outline mixes in samples of the table behind.
    mask = interior(interior(trace_mirror_pixels(scene, ["teapot"])["direct"] == "teapot"))
    assert mask.sum() > 100
    img = {}
    for integ in ("envmapping", "mirror"):
        for which, src in (("with", SCENES / "teapot.xml"), ("without", _without_neighbours())):
            img[integ, which] = mirrorenv.render(src, defines=d, integrator=integ, numpy=True,
                                                 progress=False)[..., :3]
    em = np.abs(img["envmapping", "with"] - img["envmapping", "without"]).max(-1)[mask]
    rt = np.abs(img["mirror", "with"] - img["mirror", "without"]).max(-1)[mask]
    assert em.max() < 1e-5, em.max()
    assert np.mean(rt > 0.02) > 0.1, np.mean(rt > 0.02)
