"""Tests of :func:`mirrorenv.rendering.tracing.trace`: arbitrary ray batches through a scene."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import DATA, SCENES

HDRI = str(DATA / "hdri" / "courtyard.exr")
MIRROR = {"type": "conductor", "material": "none"}


def _scene():
    return {"type": "scene", "env": {"type": "envmap", "filename": HDRI},
            "m": {"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "bsdf": MIRROR}}


def test01_shapes_and_types(variant_llvm_ad_rgb):
    from mirrorenv.rendering.tracing import trace
    o = np.array([[0.0, 0.0, 5.0], [3.0, 3.0, 5.0], [0.0, 0.0, 5.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0], [0.0, 0.0, -2.0]])   # not unit
    L, bounces = trace(_scene(), o, d)
    assert L.shape == (3, 3) and L.dtype == np.float32 and np.all(np.isfinite(L))
    assert bounces.shape == (3,) and bounces.dtype == np.int64
    assert list(bounces) == [1, 0, 1]
    assert np.allclose(L[0], L[2])          # directions are normalized


def test02_escaped_ray_is_the_environment(variant_llvm_ad_rgb):
    # A ray that misses everything takes E(d); a ray reflected straight back by the
    # sphere's pole takes E(-d) (mirror reflection at normal incidence).
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering.tracing import trace
    scene = mi.load_dict(_scene())
    env = scene.environment()

    def E(w):
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.wi, si.t = -mi.Vector3f(*w), dr.inf
        return np.array(env.eval(si)).ravel()
    L, b = trace(scene, [[3.0, 0.0, 5.0], [0.0, 0.0, 5.0]], [[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    assert np.allclose(L[0], E([0, 0, -1]), rtol=1e-5)
    assert np.allclose(L[1], E([0, 0, 1]), rtol=1e-4)
    assert list(b) == [0, 1]


def test03_mirror_and_envmapping_agree_on_a_convex_mirror(variant_llvm_ad_rgb):
    from mirrorenv.rendering.tracing import trace
    rng = np.random.default_rng(0)
    o = np.tile([0.0, 0.0, 4.0], (500, 1))
    d = np.concatenate([rng.uniform(-0.3, 0.3, (500, 2)), -np.ones((500, 1))], 1)
    La, ba = trace(_scene(), o, d, integrator="mirror")
    Lb, bb = trace(_scene(), o, d, integrator="envmapping")
    assert np.allclose(La, Lb, rtol=1e-5, atol=1e-6) and np.array_equal(ba, bb)


def test04_spp_averages(variant_llvm_ad_rgb):
    # A diffuse floor lit by the environment: the estimate is random; spp samples
    # average it (the mean of 4 x 256 samples is within 5 standard errors of 1024).
    from mirrorenv.rendering.tracing import trace
    import mitsuba as mi
    scene = {"type": "scene", "env": {"type": "envmap", "filename": HDRI},
             "floor": {"type": "rectangle", "bsdf": {"type": "diffuse"},
                       "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(5)}}
    o, d = [[0.0, 1.0, 0.0]], [[0.0, -1.0, 0.0]]
    runs = np.array([trace(scene, o, d, spp=256, seed=s)[0][0] for s in range(4)])
    big, _ = trace(scene, o, d, spp=1024, seed=9)
    se = runs.std(axis=0, ddof=1) / 2
    assert np.all(np.abs(runs.mean(axis=0) - big[0]) < 5 * se + 1e-4)
    assert np.all(runs.std(axis=0) > 0)


def test05_scene_forms(variant_llvm_ad_rgb):
    from mirrorenv.rendering.tracing import trace
    import mitsuba as mi
    L1, _ = trace(str(SCENES / "demo.xml"), [[0, 0.7, 6]], [[-0.1, 0, -1]])
    L2, _ = trace(mi.load_file(str(SCENES / "demo.xml")), [[0, 0.7, 6]], [[-0.1, 0, -1]])
    assert np.all(np.isfinite(L1)) and np.allclose(L1, L2)


@pytest.mark.parametrize("kwargs, match", [
    ({"origins": [[0, 0]]}, r"origins: expected an \(N, 3\) array, got shape \(1, 2\)"),
    ({"directions": [[0, 0, 0]]}, "directions: row 0 is the zero vector"),
    ({"directions": [[0, np.nan, 1]]}, "directions: contains NaN or Inf"),
    ({"directions": [[0, 0, 1], [0, 0, 1]]}, "origins, directions: different numbers of rays"),
    ({"max_depth": -1}, "max_depth: must be an integer >= 0, got -1"),
    ({"max_depth": 2.5}, "max_depth: must be an integer >= 0, got 2.5"),
    ({"integrator": "path"}, "integrator: unknown 'path'"),
    ({"integrator": "envmapping", "max_depth": 3}, "max_depth: only the mirror integrator"),
    ({"spp": 0}, "spp: must be a positive integer"),
    ({"integrator": "envmapping", "lookup": "corner"}, "lookup: unknown value 'corner'"),
])
def test06_bad_input(variant_llvm_ad_rgb, kwargs, match):
    from mirrorenv.runtime.errors import MirrorenvError
    from mirrorenv.rendering.tracing import trace
    args = {"origins": [[0, 0, 5]], "directions": [[0, 0, -1]], **kwargs}
    with pytest.raises(MirrorenvError, match=match):
        trace(_scene(), **args)


def test07_envmapping_without_environment(variant_llvm_ad_rgb):
    from mirrorenv.rendering.tracing import trace
    scene = {"type": "scene", "m": {"type": "sphere", "bsdf": MIRROR},
             "light": {"type": "point", "position": [0, 3, 3]}}
    with pytest.raises(Exception, match="scene: envmapping needs an environment emitter"):
        trace(scene, [[0, 0, 5]], [[0, 0, -1]], integrator="envmapping")
    L, _ = trace(scene, [[0, 0, 5]], [[0, 0, -1]])          # mirror does not need one
    assert np.all(L == 0)
