"""Tests of the ``blinnphong`` BSDF (plugins/bsdfs/blinnphong.py)."""

from __future__ import annotations

import numpy as np
import pytest

# (shininess, kd, ks): a flat lobe, a broad one, the default, a sharp one.
CASES = [(0.0, 0.5, 0.5), (2.0, 0.2, 0.8), (32.0, 0.5, 0.4), (300.0, 0.1, 0.9)]
WI = [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.98, 0.0, 0.198997]]


def _bsdf(s, kd, ks):
    import mitsuba as mi
    return mi.load_dict({"type": "blinnphong", "shininess": s, "kd": kd, "ks": ks})


def _si(wi, n):
    import drjit as dr
    import mitsuba as mi
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(*[float(c) for c in wi])
    if mi.is_spectral:      # visible wavelengths (zeros would have zero luminance)
        si.wavelengths = mi.UnpolarizedSpectrum(450.0, 520.0, 590.0, 660.0)
    return si


def _uniform(n, seed):
    import mitsuba as mi
    u = np.random.default_rng(seed).random((3, n)).astype(np.float32)
    return mi.Float(u[0]), mi.Point2f(mi.Float(u[1]), mi.Float(u[2]))


def test01_create(variants_all):
    import mitsuba as mi
    b = mi.load_dict({"type": "blinnphong"})
    assert "BlinnPhongBSDF" in str(b)
    assert b.flags() == (mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.GlossyReflection
                         | mi.BSDFFlags.FrontSide)
    params = mi.traverse(b)
    assert set(params.keys()) == {"kd.value", "ks.value", "shininess"}
    b = mi.load_string('<bsdf version="3.0.0" type="blinnphong"><rgb name="kd" value="0.2, 0.3, 0.4"/>'
                       '<float name="ks" value="0.5"/><float name="shininess" value="10"/></bsdf>')
    assert float(b.shininess.array[0]) == 10.0


def test02_normalization(variant_llvm_ad_rgb):
    # c(0) = 1/pi (a flat lobe is Lambertian); c(s) ~ (s + 6) / (8 pi) for large s.
    from mitsuba import Float
    import mirrorenv.rendering.registry as reg
    norm = reg.plugin_module("bsdfs", "blinnphong").normalization
    assert norm(0.0) == pytest.approx(1 / np.pi)
    assert norm(1e4) == pytest.approx((1e4 + 6) / (8 * np.pi), rel=1e-3)
    assert np.array(norm(Float(2.0)))[0] == pytest.approx(24 / (8 * np.pi * 2.5))


@pytest.mark.parametrize("case", CASES)
def test03_chi2(variants_all, case):
    # Sampling density == pdf() (Pearson chi-square over the sphere, Mitsuba's harness;
    # ires 64 as measured to avoid false rejections of sharp lobes).
    from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain
    s, kd, ks = case
    for wi in WI:
        sample, pdf = BSDFAdapter("blinnphong", {"type": "blinnphong", "shininess": s,
                                                  "kd": kd, "ks": ks}, wi=wi)
        chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                             sample_dim=3, ires=64 if s > 100 else 16)
        assert chi2.run(), f"s={s}, wi={wi}: {chi2.messages}"


@pytest.mark.parametrize("case", CASES)
def test04_weight_is_eval_over_pdf(variants_all, case):
    import mitsuba as mi
    b, n = _bsdf(*case), 4096
    ctx = mi.BSDFContext()
    for wi in WI:
        si = _si(wi, n)
        s1, s2 = _uniform(n, 1)
        bs, w = b.sample(ctx, si, s1, s2)
        f, pdf = b.eval_pdf(ctx, si, bs.wo)
        ok = np.array(bs.pdf) > 0
        assert ok.mean() > 0.3
        assert np.allclose(np.array(pdf)[ok], np.array(bs.pdf)[ok], rtol=1e-5)
        assert np.allclose(np.array(w)[:, ok], np.array(f)[:, ok] / np.array(pdf)[ok], rtol=1e-4)
        assert np.allclose(np.array(b.eval(ctx, si, bs.wo)), np.array(f))
        assert np.allclose(np.array(b.pdf(ctx, si, bs.wo)), np.array(pdf))


@pytest.mark.parametrize("shininess", [0.0, 1.0, 10.0, 100.0, 1000.0])
def test05_energy_conservation(variants_all, shininess):
    # Albedo a(wi) = E[weight] over sampled directions (2^18 samples: the standard error
    # is < 0.002). kd + ks = 1 must give a <= 1 at every angle (normal incidence is the
    # maximum, where a pure specular lobe with ks = 1 reflects everything: a ~ 1); and
    # the diffuse part alone is exactly kd.
    import mitsuba as mi
    n = 1 << 18
    albedo = []
    for theta in (0.0, 30.0, 60.0, 85.0, 89.9):
        t = np.radians(theta)
        si = _si([np.sin(t), 0.0, np.cos(t)], n)
        s1, s2 = _uniform(n, 2)
        _, w = _bsdf(shininess, 0.3, 0.7).sample(mi.BSDFContext(), si, s1, s2)
        albedo.append(np.array(w).mean(axis=1))
    albedo = np.array(albedo)
    assert np.all(albedo <= 1.0 + 0.005) and np.all(albedo >= 0)
    assert albedo[0] == pytest.approx(1.0, abs=0.01)
    si = _si([0.6, 0.0, 0.8], n)
    s1, s2 = _uniform(n, 3)
    _, w = _bsdf(shininess, 0.4, 0.0).sample(mi.BSDFContext(), si, s1, s2)
    assert np.array(w).mean() == pytest.approx(0.4, abs=0.005)


def test06_energy_rule_and_bad_input(variants_all):
    import mitsuba as mi
    with pytest.raises(Exception, match=r"blinnphong: kd \+ ks must lie in \[0, 1\]"):
        mi.load_dict({"type": "blinnphong", "kd": 0.7, "ks": 0.5})
    with pytest.raises(Exception, match="blinnphong: shininess must be a finite number >= 0"):
        mi.load_dict({"type": "blinnphong", "shininess": -1.0})
    with pytest.raises(Exception, match="blinnphong: shininess must be a number"):
        mi.load_dict({"type": "blinnphong", "shininess": "shiny"})
    b = mi.load_dict({"type": "blinnphong"})
    params = mi.traverse(b)
    with pytest.raises(Exception, match="kd \\+ ks must lie in"):
        params["ks.value"] = 0.9
        params.update()


def test07_back_side_and_lobe_selection(variants_all):
    # One-sided: nothing below the surface. A context with only the diffuse lobe gives
    # exactly kd/pi cos (the pdf is then cos/pi).
    import mitsuba as mi
    b, n = _bsdf(20.0, 0.3, 0.6), 256
    si = _si([0.0, 0.3, -0.95], n)
    s1, s2 = _uniform(n, 4)
    bs, w = b.sample(mi.BSDFContext(), si, s1, s2)
    assert np.all(np.array(w) == 0) and np.all(np.array(bs.pdf) == 0)
    si = _si([0.0, 0.6, 0.8], n)
    ctx = mi.BSDFContext(mi.TransportMode.Radiance, +mi.BSDFFlags.DiffuseReflection)
    bs, w = b.sample(ctx, si, s1, s2)
    assert np.allclose(np.array(w), 0.3, rtol=1e-5)
    assert np.all(np.array(bs.sampled_type) == +mi.BSDFFlags.DiffuseReflection)


def test08_textures_and_stock_path(variants_all):
    # Textured kd and ks; rendered by stock path in a white furnace (constant
    # environment of radiance 1, one sphere): a pixel is the albedo averaged over the
    # sphere's directions, so it stays in [0, 1] and every pixel on the sphere is > 0.
    import mitsuba as mi
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 4},
        "sensor": {"type": "perspective", "fov": 30,
                   "to_world": mi.ScalarTransform4f().look_at([0, 0, 4], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 24, "height": 24}},
        "env": {"type": "constant"},
        "ball": {"type": "sphere", "radius": 1.0,
                 "bsdf": {"type": "blinnphong", "shininess": 50.0,
                          "kd": {"type": "checkerboard", "color0": 0.1, "color1": 0.6},
                          "ks": {"type": "checkerboard", "color0": 0.4, "color1": 0.2}}}})
    img = np.array(mi.render(scene, spp=64, seed=0))
    centre = img[8:16, 8:16]
    assert np.all(np.isfinite(img)) and centre.min() > 0.1 and centre.max() < 1.05


def test09_gradients(variants_all):
    # eval is linear in kd and ks and smooth in the shininess: AD vs central
    # differences (h = 1e-2 on s = 20: the two float32 evaluations differ by ~1e-3
    # relative, so rounding alone gives ~1e-4 / 1e-3: 1e-2 relative).
    import drjit as dr
    import mitsuba as mi
    n = 64
    si = _si([0.3, 0.0, 0.954], n)
    wo = mi.Vector3f(-0.25, 0.05, 0.967)
    b = _bsdf(20.0, 0.3, 0.5)
    s = mi.Float(20.0)
    dr.enable_grad(s)
    b.shininess = s
    f = b.eval(mi.BSDFContext(), si, dr.normalize(wo))
    dr.forward(s)
    ad = np.array(dr.grad(f[0]))[0]
    vals = []
    for v in (20.01, 19.99):
        b.shininess = mi.Float(v)
        vals.append(np.array(b.eval(mi.BSDFContext(), si, dr.normalize(wo))[0])[0])
    assert ad != 0 and ad == pytest.approx((vals[0] - vals[1]) / 0.02, rel=1e-2)


@pytest.mark.parametrize("integrator", ["path", "direct"])
def test10_diffuse_limit_equals_stock_diffuse(variants_all, integrator):
    # ks = 0 leaves the diffuse lobe alone: the same cosine-hemisphere warp of the same
    # random numbers, weight kd, pdf cos/pi, as stock `diffuse`. Stock path and direct
    # with a stock envmap and a stock point light then give the same image for the same
    # seed in every variant (the spectral upsampling of kd is the same texture), up to
    # float rounding of the two evaluation orders.
    import mitsuba as mi
    from conftest import DATA
    def render(bsdf):
        scene = mi.load_dict({
            "type": "scene", "integrator": {"type": integrator},
            "sensor": {"type": "perspective", "fov": 35,
                       "to_world": mi.ScalarTransform4f().look_at([0, 1.5, 4], [0, 0, 0], [0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": 24, "height": 18}},
            "env": {"type": "envmap", "filename": str(DATA / "hdri" / "sunset.exr")},
            "lamp": {"type": "point", "position": [1.5, 2.5, 1.0],
                     "intensity": {"type": "rgb", "value": [4.0, 3.0, 2.0]}},
            "ball": {"type": "sphere", "radius": 0.8, "bsdf": bsdf},
            "floor": {"type": "rectangle", "to_world": mi.ScalarTransform4f().translate([0, -0.8, 0])
                      .rotate([1, 0, 0], -90).scale(3), "bsdf": bsdf}})
        return np.array(mi.render(scene, spp=8, seed=5))
    kd = {"type": "rgb", "value": [0.6, 0.3, 0.15]}
    a = render({"type": "blinnphong", "kd": kd, "ks": 0.0})
    b = render({"type": "diffuse", "reflectance": kd})
    assert a.mean() > 0.01
    assert np.allclose(a, b, rtol=1e-4, atol=1e-5), np.abs(a - b).max()
