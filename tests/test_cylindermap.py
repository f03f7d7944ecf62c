"""The ``cylinder`` form and its ``cylindermap`` emitter (Blinn's cylindrical
environment): mapping round trip, Jacobian against numeric areas, the clamp rule
beyond top and bottom, the sampler (chi-square, weights), agreement with stock
``envmap`` under ``path``, conversion by the command line, and ``latlongmap`` (the
lat-long form through the same emitter base) against stock ``envmap``."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import DATA, assert_renders_like_envmap, check_direction_sampling


def _v3(a):
    import mitsuba as mi
    a = np.asarray(a, np.float32).reshape(-1, 3)
    return mi.Vector3f(a[:, 0], a[:, 1], a[:, 2])


def _hdri(h=64, name="courtyard"):
    from mirrorenv.io.images import read_image
    a = np.maximum(read_image(DATA / "hdri" / f"{name}.exr"), 0)
    f = a.shape[0] // h
    return a.reshape(h, f, 2 * h, f, 3).mean(axis=(1, 3)).astype(np.float32)


def _eval(em, d):
    import drjit as dr
    import mitsuba as mi
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = -_v3(d)
    return np.array(em.eval(si)).T


def test01_mapping_round_trip_and_clamp_rule(variant_llvm_ad_rgb):
    """``cylinder_direction(cylinder_uh(d)) = d`` inside the stored band (float32,
    1e-5); beyond it the height is clamped: a direction above +60° reads the top row
    exactly as the top row's own elevation at the same azimuth does."""
    import math
    from mirrorenv.forms import mapping
    from mirrorenv.forms.base import np3
    rng = np.random.default_rng(0)
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    elev = np.arcsin(d[:, 1])
    band = np.abs(elev) < math.pi / 3 - 1e-3
    back = np3(mapping.cylinder_direction(mapping.cylinder_uh(_v3(d))))
    np.testing.assert_allclose(back[band], d[band], atol=1e-5)
    uh = np.array(mapping.cylinder_uh(_v3(d)))
    np.testing.assert_allclose(np.abs(uh[1][~band & (np.abs(elev) > math.pi / 3 + 1e-3)]), math.sqrt(3), rtol=1e-6)
    # azimuth is envmap's: u = 0.5 at +Z, 0.25 at +X
    np.testing.assert_allclose(np.array(mapping.cylinder_uh(_v3([[0, 0, 1], [1, 0, 0]])))[0], [0.5, 0.25], atol=1e-6)


def test02_jacobian_and_solid_angles(variant_llvm_ad_rgb):
    """The Jacobian ``2 pi (1 + h^2)^(-3/2)`` equals the numeric area of the mapped
    image of a small (u, height) square (cross product of central differences,
    step 1e-3: O(1e-6) relative, float64 in NumPy); the texel solid angles integrate
    it over each band (caps added to the first and last row) and sum to 4 pi."""
    import mitsuba as mi
    from mirrorenv import forms
    from mirrorenv.forms import mapping
    from mirrorenv.forms.base import np3
    rng = np.random.default_rng(1)
    u = rng.random(200)
    h = rng.uniform(-1.7, 1.7, 200)

    def direction(u, h):
        k = 1 / np.sqrt(1 + h * h)
        return np.stack([np.sin(2 * np.pi * u) * k, h * k, -np.cos(2 * np.pi * u) * k], -1)
    e = 1e-3
    du = (direction(u + e, h) - direction(u - e, h)) / (2 * e)
    dh = (direction(u, h + e) - direction(u, h - e)) / (2 * e)
    numeric = np.linalg.norm(np.cross(du, dh), axis=1)
    jac = np.array(mapping.cylinder_jacobian(mi.Point2f(u.astype(np.float32), h.astype(np.float32))))
    np.testing.assert_allclose(jac, numeric, rtol=1e-5)
    # the float32 mapping agrees with the NumPy one
    np.testing.assert_allclose(np3(mapping.cylinder_direction(mi.Point2f(u.astype(np.float32), h.astype(np.float32)))),
                               direction(u, h), atol=1e-6)
    f = forms.get("cylinder", 16)
    omega = f.solid_angles()
    assert omega.sum() == pytest.approx(4 * np.pi, rel=1e-12)
    # an inner row: 2 pi / W * integral of (1 + h^2)^(-3/2) dh over its band
    y = 5
    H = mapping.CYLINDER_HEIGHT
    hh = np.linspace(H * (1 - 2 * (y + 1) / 16), H * (1 - 2 * y / 16), 20001)
    integral = np.trapezoid((1 + hh * hh) ** -1.5, hh) * 2 * np.pi / 48
    assert omega[y, 0] == pytest.approx(integral, rel=1e-7)


def _maps(h=8):
    rng = np.random.default_rng(5)
    one_hot = np.zeros((h, 3 * h, 3), np.float32)
    one_hot[0, 5] = 1.0                   # the top row: its cap is sampled too
    hdr = (rng.random((h, 3 * h, 3)) ** 8 * 1000).astype(np.float32)
    return {"one_hot": one_hot, "constant": np.ones((h, 3 * h, 3), np.float32), "hdr": hdr}


@pytest.mark.parametrize("plugin", ["cylindermap", "latlongmap"])
@pytest.mark.parametrize("name", ["one_hot", "constant", "hdr"])
def test03_chi2(variant_llvm_ad_rgb, plugin, name, tmp_path, monkeypatch):
    """Pearson's chi-square of the sampler against its pdf (as test_cubemap.test04;
    ires=64 for per-texel densities). ``latlongmap`` gets the same maps as (H, 2H)."""
    import mitsuba as mi
    from mitsuba.chi2 import ChiSquareTest, EmitterAdapter, SphericalDomain
    monkeypatch.chdir(tmp_path)
    a = _maps()[name]
    if plugin == "latlongmap":
        a = np.ascontiguousarray(a[:, :16])
    props = {"type": plugin, "data": mi.TensorXf(a),
             "to_world": mi.ScalarTransform4f().rotate((np.array([1, 2, 3]) / 14**0.5).tolist(), 20)}
    sample, pdf = EmitterAdapter(plugin, props)
    chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=2, res=41, ires=64, sample_count=400000)
    assert chi2.run(), chi2.messages


@pytest.mark.parametrize("plugin", ["cylindermap", "latlongmap"])
def test04_weights_and_pdf(variant_llvm_ad_rgb, plugin):
    """``weight = eval / pdf``, ``sample_direction``'s pdf = ``pdf_direction``'s, and
    the pdf integrates to 1 over the sphere (mean over uniform directions x 4 pi,
    within 3 sigma measured from the same samples)."""
    import drjit as dr
    import mitsuba as mi
    a = _maps()["hdr"]
    if plugin == "latlongmap":
        a = np.ascontiguousarray(a[:, :16])
    em = mi.load_dict({"type": plugin, "data": mi.TensorXf(a), "scale": 2.0})
    it, ds, e, p, rng = check_direction_sampling(em)   # pdf, weights, its integral


def test05_latlongmap_is_envmaps_lookup(variant_llvm_ad_rgb):
    """``latlongmap`` looks up exactly what stock ``envmap`` does (float32 bilinear
    of the same texels, 2e-6 on values below 1), at the poles and seam too."""
    import mitsuba as mi
    a = np.random.default_rng(2).random((8, 16, 3)).astype(np.float32)
    ours = mi.load_dict({"type": "latlongmap", "data": mi.TensorXf(a)})
    stock = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(a)})
    rng = np.random.default_rng(3)
    d = rng.normal(size=(5000, 3))
    d[:100, [0, 2]] *= 1e-4                                  # near the poles
    d[100:200, 0] = 0                                        # on the seam (u = 0)
    d[100:200, 2] = -np.abs(d[100:200, 2])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    np.testing.assert_allclose(_eval(ours, d), _eval(stock, d), atol=2e-6)


@pytest.mark.parametrize("plugin", ["cylindermap", "latlongmap"])
def test06_renders_like_envmap(variant_llvm_ad_rgb, plugin):
    """The HDRI converted to the form renders under stock ``path`` like stock
    ``envmap`` on the lat-long (conftest's shared check, the cube's scene). The
    cylinder's caps above 60° are the clamp rule's averages (a mirror reflects them
    blurred), within the check's 3 % resampling allowance."""
    import mitsuba as mi
    from test_cubemap import _scene
    from mirrorenv.tools.convert import convert
    ll = _hdri(256)
    env = ll if plugin == "latlongmap" else convert(ll, "latlong", "cylinder")
    assert_renders_like_envmap(ll, {"type": plugin, "data": mi.TensorXf(env)}, _scene)


def test07_convert_to_cylinder(cli, tmp_path):
    """``mirrorenv convert --to cylinder`` writes a 3:1 image that reads back as a
    cylinder (by its aspect ratio) and converts back to a lat-long equal to the
    original on the stored band (mean within 2 %: two resamplings' blur) with the
    same total power as the original (1 %: the cap rows average the caps)."""
    from mirrorenv.io.images import read_image, write_image
    from mirrorenv import forms
    ll = _hdri(32)
    src = tmp_path / "sky.exr"
    write_image(src, ll)
    out = tmp_path / "cyl.exr"
    r = cli("convert", src, "-o", out, "--to", "cylinder")
    assert r.returncode == 0, r.stderr
    c = read_image(out)
    assert c.shape[1] == 3 * c.shape[0]
    back = tmp_path / "back.exr"
    r = cli("convert", out, "-o", back, "--to", "latlong", "--size", "32")
    assert r.returncode == 0, r.stderr
    b = read_image(back)
    rows = slice(32 // 6 + 1, 32 - 32 // 6 - 1)             # elevations inside +-60 deg
    assert b[rows].mean() == pytest.approx(ll[rows].mean(), rel=0.02)
    p = [float((forms.get(n, x.shape[0]).solid_angles()[..., None] * x).sum())
         for n, x in (("latlong", ll), ("cylinder", c))]
    assert p[1] == pytest.approx(p[0], rel=0.01)


def test08_bad_shape(variant_llvm_ad_rgb):
    """A map that is not 3:1 is refused naming the shape rule."""
    import mitsuba as mi
    with pytest.raises(Exception, match=r"\(H, 3H, C\)"):
        mi.load_dict({"type": "cylindermap", "data": mi.TensorXf(np.ones((8, 16, 3), np.float32))})
