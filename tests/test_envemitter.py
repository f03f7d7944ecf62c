"""The environment-emitter base (:mod:`mirrorenv.rendering.envemitter`) that ``cubemap`` and
``spheremap`` share: one class per variant, RGB / monochrome / spectral radiance as
stock ``envmap`` computes it, ``parameters_changed(keys)`` rebuilding only what
changed, the one place that hands scene bounds over."""

from __future__ import annotations

import numpy as np
import pytest

PLUGINS = {"cubemap": "cube", "spheremap": "sphere", "angularmap": "angular"}


def _texels(form, rgb_top, rgb_bottom, n=16):
    """A map of one colour above the horizon (y > 0) and another below, in ``form``,
    with ``n`` texels across (lat-long: H = n)."""
    from mirrorenv import forms
    f = forms.get(form, n)
    d = f.directions()
    out = np.where(d[..., 1:2] > 0, np.float32(rgb_top), np.float32(rgb_bottom))
    return out.astype(np.float32) * f.valid()[..., None]


def _wavelength_si(d, wavelengths):
    import drjit as dr
    import mitsuba as mi
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = -mi.Vector3f(d[:, 0], d[:, 1], d[:, 2])
    if mi.is_spectral:
        si.wavelengths = mi.Spectrum(*[mi.Float(np.full(len(d), w, np.float32)) for w in wavelengths])
    return si


def test01_one_base_per_variant(variants_all):
    import mitsuba as mi
    from mirrorenv.rendering import envemitter
    base = envemitter.environment_emitter()
    assert base is envemitter.environment_emitter()          # cached per variant
    for plugin in PLUGINS:
        em = mi.load_dict({"type": plugin, "data": mi.TensorXf(np.ones((6, 2, 2, 3) if plugin == "cubemap"
                                                                         else (4, 4, 3), np.float32))})
        assert isinstance(em, base) and isinstance(em, mi.Emitter)


@pytest.mark.parametrize("plugin", list(PLUGINS))
def test02_eval_matches_stock_envmap(variants_all, plugin):
    """Away from the horizon (where the forms' bilinear blurs differ) the radiance
    of the same two-colour environment equals stock ``envmap``'s in every variant: the
    same RGB, the same luminance (mono), the same upsampled spectrum times D65
    (spectral) at the same wavelengths. Both evaluate the same float32 formulas on
    equal texels, so the tolerance is a few float32 ulps (1e-5 relative)."""
    import mitsuba as mi
    top, bottom = (3.0, 1.2, 0.2), (0.1, 0.5, 2.0)           # HDR, coloured
    ours = mi.load_dict({"type": plugin, "data": mi.TensorXf(_texels(PLUGINS[plugin], top, bottom)),
                         "scale": 1.5})
    stock = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(_texels("latlong", top, bottom, 32)),
                          "scale": 1.5})
    rng = np.random.default_rng(3)
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # > 17 degrees from the horizon, and away from the sphere map's rim (-z), where a
    # texel spans tens of degrees
    d = d[(np.abs(d[:, 1]) > 0.3) & (d[:, 2] > -0.5)]
    si = _wavelength_si(d, (420.0, 500.0, 580.0, 660.0))
    a, b = np.array(ours.eval(si)), np.array(stock.eval(si))
    assert np.all(b > 0)
    np.testing.assert_allclose(a, b, rtol=1e-5)


@pytest.mark.parametrize("plugin", list(PLUGINS))
def test03_same_image_as_envmap_under_path(variants_all, plugin):
    """A diffuse and a mirror sphere in a constant coloured environment, stock
    ``path``: the image with our emitter equals the image with stock ``envmap`` in
    RGB, mono and spectral (spectral: the film develops each sample's wavelengths to
    RGB). The two sample the environment differently, so they differ by Monte Carlo
    noise only: measured as the difference of two envmap renders with other seeds,
    allowed 2x that per 4x4 block (plus 0.5 % for float32 sums)."""
    import mitsuba as mi
    rgb = (1.5, 0.9, 0.3)
    form = PLUGINS[plugin]
    ours = {"type": plugin, "data": mi.TensorXf(_texels(form, rgb, rgb, 8))}
    env = {"type": "envmap", "bitmap": mi.Bitmap(_texels("latlong", rgb, rgb, 8))}
    res, spp = 16, 32
    T = mi.ScalarTransform4f

    def render(emitter, seed):
        scene = mi.load_dict({
            "type": "scene", "integrator": {"type": "path", "max_depth": 3},
            "sensor": {"type": "perspective", "fov": 40,
                       "to_world": T().look_at([0, 0.5, -4], [0, 0.3, 0], [0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": res, "height": res,
                                "rfilter": {"type": "box"}},
                       "sampler": {"type": "independent"}},
            "emitter": emitter,
            "d": {"type": "sphere", "center": [-0.55, 0.3, 0], "radius": 0.5,
                  "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.7, 0.5, 0.3]}}},
            "m": {"type": "sphere", "center": [0.55, 0.3, 0], "radius": 0.5,
                  "bsdf": {"type": "conductor", "material": "none"}}})
        img = np.array(mi.render(scene, spp=spp, seed=seed))[..., :3]
        return img.reshape(res // 4, 4, res // 4, 4, -1).mean(axis=(1, 3))

    a, b, c = render(env, 1), render(env, 2), render(ours, 3)
    assert np.all(np.isfinite(c)) and c.mean() > 0
    noise = np.abs(a - b).mean()
    err = np.abs(c - a).mean()
    assert err < 2 * noise + 0.005 * a.mean(), (err, noise, a.mean())


@pytest.mark.parametrize("plugin", list(PLUGINS))
def test04_parameters_changed_rebuilds_only_what_changed(variant_llvm_ad_rgb, plugin):
    import mitsuba as mi
    import drjit as dr
    form = PLUGINS[plugin]
    em = mi.load_dict({"type": plugin, "data": mi.TensorXf(_texels(form, (1, 1, 1), (2, 2, 2), 8))})
    params = mi.traverse(em)
    distr = em._distr
    params["scale"] = 3.0
    params.update()
    assert em._distr is distr                      # scale: no new distribution
    params["to_world"] = mi.Transform4f().rotate([0, 1, 0], 30)
    params.update()
    assert em._distr is distr
    params["data"] = mi.TensorXf(_texels(form, (5, 5, 5), (1, 1, 1), 8))
    params.update()
    assert em._distr is not distr                  # new texels: a new distribution
    d = np.array([[0.0, 0.9, 0.1]]) / np.linalg.norm([0.0, 0.9, 0.1])
    si = _wavelength_si(d, ())
    assert np.array(em.eval(si))[0, 0] == pytest.approx(15.0, rel=1e-5)
    dr.eval()


def test05_one_place_hands_over_scene_bounds(variant_llvm_ad_rgb):
    import mitsuba as mi
    import mirrorenv
    from mirrorenv.rendering import renderer, envemitter
    assert renderer.attach_scene_bounds(mi.load_dict({"type": "scene"})) is not None
    scene = mi.load_dict({"type": "scene", "e": {"type": "cubemap", "data": mi.TensorXf(np.ones((6, 2, 2, 3), np.float32))},
                          "s": {"type": "sphere", "center": [10, 0, 0], "radius": 1}})
    env = scene.environment()
    assert not env._bounds_set
    # rendering does not mutate the scene (integrators never call it)
    mi.render(mirrorenv.load_scene({"type": "scene", "integrator": {"type": "envmapping"},
                                    "sensor": {"type": "perspective", "film": {"type": "hdrfilm", "width": 2, "height": 2}},
                                    "e": {"type": "cubemap", "data": mi.TensorXf(np.ones((6, 2, 2, 3), np.float32))}}))
    integ = mi.load_dict({"type": "envmapping"})
    sensor = mi.load_dict({"type": "perspective", "film": {"type": "hdrfilm", "width": 2, "height": 2}})
    mi.render(scene, integrator=integ, sensor=sensor)
    assert not env._bounds_set
    envemitter.attach_scene_bounds(scene)
    assert env._bounds_set and env._center[0] == pytest.approx(10) and env._radius < 2


def test06_scalar_variants_are_refused_in_one_line():
    """Variants the base cannot serve (scalar: no JIT arrays) are a one-line error
    naming the plugin and the variant, never a traceback from deep inside."""
    import subprocess
    import sys
    code = ("import mirrorenv, mitsuba as mi, numpy as np\n"
            "mirrorenv.set_variant('scalar_rgb')\n"
            "try:\n"
            "    mi.load_dict({'type': 'cubemap', 'data': mi.TensorXf(np.ones((6, 2, 2, 3), np.float32))})\n"
            "except Exception as e:\n"
            "    print(str(e).splitlines()[-1])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert "cubemap: needs a JIT variant (llvm_ad_* or cuda_ad_*), " \
           "got scalar_rgb" in out.stdout, out.stdout + out.stderr
