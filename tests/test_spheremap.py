"""The ``spheremap`` emitter: creation, validation, orientation (OpenGL and Blender),
the sphere-map identity, sampling (chi-square, never outside the disk), weights,
every stock integrator, agreement with stock ``envmap``, gradients."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import DATA, assert_renders_like_envmap, check_direction_sampling


def _hdri(h=64, name="courtyard"):
    from mirrorenv.io.images import read_image
    a = np.maximum(read_image(DATA / "hdri" / f"{name}.exr"), 0)
    f = a.shape[0] // h
    return a.reshape(h, f, 2 * h, f, 3).mean(axis=(1, 3)).astype(np.float32)


def _disk(n):
    from mirrorenv.forms import mapping as M
    return M.sphere_texel_solid_angle(n) > 0


def _emitter(img, **kw):
    import mitsuba as mi
    return mi.load_dict({"type": "spheremap", "data": mi.TensorXf(np.asarray(img, np.float32)), **kw})


def _eval(em, d):
    import drjit as dr
    import mitsuba as mi
    d = np.asarray(d, np.float32).reshape(-1, 3)
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = -mi.Vector3f(d[:, 0], d[:, 1], d[:, 2])
    return np.array(em.eval(si)).T


def _scene(emitter, integrator="path", res=24, camera_z=-5.0, **integ):
    """A diffuse and a mirror sphere over a diffuse floor; the camera on the -z axis
    looks towards +Z (the well-resolved centre of an "opengl" sphere map)."""
    import mitsuba as mi
    T = mi.ScalarTransform4f
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": integrator, **integ},
        "sensor": {"type": "perspective", "fov": 45,
                   "to_world": T().look_at([0, 1.2, camera_z], [0, 0.4, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res, "height": res,
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent"}},
        "emitter": emitter,
        "diffuse": {"type": "sphere", "center": [-0.6, 0.5, 0], "radius": 0.5,
                    "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.6}}},
        "mirror": {"type": "sphere", "center": [0.6, 0.5, 0], "radius": 0.5,
                   "bsdf": {"type": "conductor", "material": "none"}},
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(3),
                  "bsdf": {"type": "diffuse"}}})
    env = scene.environment()
    if hasattr(env, "set_scene_bounds"):        # stock envmap gets set_scene instead
        env.set_scene_bounds(scene.bbox())
    return scene


def test01_create(variants_all_ad_rgb, tmp_path):
    import mitsuba as mi
    img = np.random.default_rng(0).random((8, 8, 3)).astype(np.float32) * _disk(8)[..., None]
    em = _emitter(img)
    assert em.is_environment()
    assert "resolution = 8 x 8" in str(em) and "orientation = opengl" in str(em)
    assert mi.traverse(em)["data"].shape == (8, 8, 3)
    from mirrorenv.io.images import write_image
    write_image(tmp_path / "ball.exr", img)
    em2 = mi.load_dict({"type": "spheremap", "filename": str(tmp_path / "ball.exr")})
    np.testing.assert_allclose(np.array(mi.traverse(em2)["data"]), img, rtol=1e-6)
    (tmp_path / "scene.xml").write_text(     # a file name relative to the XML file
        '<scene version="3.0.0"><emitter type="spheremap">'
        '<string name="filename" value="ball.exr"/></emitter></scene>')
    env = mi.load_file(str(tmp_path / "scene.xml")).environment()
    np.testing.assert_allclose(np.array(mi.traverse(env)["data"]), img, rtol=1e-6)
    em3 = mi.load_dict({"type": "spheremap", "data": mi.Bitmap(img)})     # a Bitmap works too
    np.testing.assert_allclose(np.array(mi.traverse(em3)["data"]), img, rtol=1e-6)


def test02_bad_input(variant_llvm_ad_rgb, tmp_path):
    import mitsuba as mi
    good = np.ones((4, 4, 3), np.float32)
    bad = [({"data": mi.TensorXf(np.ones((4, 5, 3), np.float32))}, "data: a sphere map must be square"),
           ({"data": mi.TensorXf(np.ones((4, 4, 2), np.float32))}, "data: wrong channel count 2"),
           ({"data": mi.TensorXf(np.full((4, 4, 3), np.inf, np.float32))}, "data: .*texels with (NaN|Inf)"),
           ({"data": mi.TensorXf(-good)}, "data: .*texels? with negative values"),
           ({"data": mi.TensorXf(good), "scale": 0.0}, "scale: must be positive"),
           ({"data": mi.TensorXf(good), "orientation": "y-up"}, "orientation: unknown sphere-map orientation"),
           ({"data": mi.TensorXf(good), "to_world": mi.ScalarTransform4f().scale([1, 1, -1])},
            "to_world: must be a rotation"),
           ({"data": 3.0}, "data: expected an mi.TensorXf or mi.Bitmap"),
           ({}, "give exactly one of 'filename' or 'data'"),
           ({"filename": str(tmp_path / "nothere.exr")}, "nothere.exr")]
    for props, msg in bad:
        with pytest.raises(Exception, match=msg):
            mi.load_dict({"type": "spheremap", **props})
    from mirrorenv.io.images import write_image
    write_image(tmp_path / "wide.exr", np.ones((4, 6, 3), np.float32))
    with pytest.raises(Exception, match="wide.exr"):
        mi.load_dict({"type": "spheremap", "filename": str(tmp_path / "wide.exr")})


def test03_orientation(variant_llvm_ad_rgb):
    """opengl: centre +Z, top +Y, right +X. blender: Blender's centre -Y, top +Z,
    right +X = Mitsuba's -X, +Y, +Z.
    Pixels outside the disk carry no light."""
    n = 16
    img = np.ones((n, n, 3), np.float32)
    img[n // 2 - 1:n // 2 + 1, n // 2 - 1:n // 2 + 1] = 5     # centre
    img[2:4, n // 2 - 1:n // 2 + 1] = 7                        # near the top
    img[n // 2 - 1:n // 2 + 1, n - 4:n - 2] = 9                # near the right
    img[0, 0] = 1000                                           # outside the disk: ignored
    img *= _disk(n)[..., None]
    rho = 1 - 6 / n                   # disk radius (2s - 1) of the block at rows 2..3
    alpha = 2 * np.arcsin(rho)        # their angle from the centre direction
    up, side = np.cos(alpha), np.sin(alpha)
    em = _emitter(img)
    got = _eval(em, [[0, 0, 1], [0, side, up], [side, 0, up]])[:, 0]
    np.testing.assert_allclose(got, [5, 7, 9], rtol=1e-4)
    emb = _emitter(img, orientation="blender")
    # sphere frame (x, y, z) is Mitsuba's (z, y, -x) for blender: centre -X, top +Y, right +Z
    got = _eval(emb, [[-1, 0, 0], [-up, side, 0], [-up, 0, side]])[:, 0]
    np.testing.assert_allclose(got, [5, 7, 9], rtol=1e-4)
    d = np.random.default_rng(0).normal(size=(20000, 3))
    assert _eval(em, d / np.linalg.norm(d, axis=1, keepdims=True)).max() < 10


def test04_sphere_map_identity(variant_llvm_ad_rgb):
    """An orthographic camera on +z looking at a unit mirror sphere lit by the sphere
    map reproduces the map inside the disk: pixel (row, col) sees the reflection
    direction of texel (row, col). Averaging the bilinear lookup over a pixel (box
    filter) is the separable kernel [1/8, 3/4, 1/8] applied to the image, which is the
    reference; pixels cut by the silhouette or next to the rim (renormalized taps)
    are left out. 64 spp with stratified pixel positions leave ~1 % noise."""
    import mitsuba as mi
    n = 32
    rng = np.random.default_rng(4)
    img = (0.2 + rng.random((n, n, 3))).astype(np.float32) * _disk(n)[..., None]
    T = mi.ScalarTransform4f
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 2},
        "sensor": {"type": "orthographic",
                   "to_world": T().look_at([0, 0, 5], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": n, "height": n, "rfilter": {"type": "box"}},
                   "sampler": {"type": "stratified", "sample_count": 64}},
        "emitter": {"type": "spheremap", "data": mi.TensorXf(img)},
        "ball": {"type": "sphere", "radius": 1.0, "bsdf": {"type": "conductor", "material": "none"}}})
    out = np.array(mi.render(scene, spp=64, seed=0))
    k = np.array([1 / 8, 3 / 4, 1 / 8])
    ref = img.copy()
    ref = k[0] * np.roll(ref, 1, 0) + k[1] * ref + k[2] * np.roll(ref, -1, 0)
    ref = k[0] * np.roll(ref, 1, 1) + k[1] * ref + k[2] * np.roll(ref, -1, 1)
    y, x = np.mgrid[0:n, 0:n]
    r = np.hypot((x + 0.5) / n * 2 - 1, (y + 0.5) / n * 2 - 1)
    inner = r < 1 - 4.0 / n
    rel = np.abs(out - ref)[inner] / ref[inner]
    assert np.median(rel) < 0.02 and rel.max() < 0.1, (np.median(rel), rel.max())


def _maps(n=8):
    rng = np.random.default_rng(6)
    one_hot = np.zeros((n, n, 3), np.float32)
    one_hot[2, 5] = 1.0
    rim = np.zeros((n, n, 3), np.float32)
    rim[n // 2, 0] = 1.0                          # a rim texel, next to -z
    constant = np.ones((n, n, 3), np.float32) * _disk(n)[..., None]
    hdr = (rng.random((n, n, 3)) ** 8 * 1000).astype(np.float32) * _disk(n)[..., None]
    return {"one_hot": one_hot, "rim": rim, "constant": constant, "hdr": hdr}


@pytest.mark.parametrize("name", ["one_hot", "rim", "constant", "hdr"])
def test05_chi2(variants_all, name, tmp_path, monkeypatch):
    """Pearson's chi-square of the sampler against its pdf (ires=64, see test_cubemap)."""
    import mitsuba as mi
    from mitsuba.chi2 import ChiSquareTest, EmitterAdapter, SphericalDomain
    monkeypatch.chdir(tmp_path)          # a rejected test writes chi2_data.py here
    props = {"type": "spheremap", "data": mi.TensorXf(_maps()[name]),
             "to_world": mi.ScalarTransform4f().rotate([0.6, 0.0, 0.8], 25)}
    sample, pdf = EmitterAdapter("spheremap", props)
    chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=2, res=41, ires=64, sample_count=400000)
    assert chi2.run(), chi2.messages


def test06_weights_pdf_and_disk(variants_all_ad_rgb):
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.forms import mapping as M
    em = _emitter(_maps()["hdr"], scale=3.0)
    n = 100000
    it, ds, e, p, rng = check_direction_sampling(em, n)   # pdf, weights, its integral
    # every sample lies in the disk, on a texel that overlaps it
    st = M.sphere_map_st(ds.d)
    i = np.clip((np.array(st.x) * 8).astype(int), 0, 7)
    j = np.clip(((1 - np.array(st.y)) * 8).astype(int), 0, 7)
    assert np.all(_disk(8)[j, i]) and np.all(p > 0)
    # a lone rim texel is found by the sampler: the samples go near -z, and most of
    # them where it shines (cells are weighted by 4 probes of the lookup, so a cell's
    # edge may reach past the texel's bilinear footprint)
    em_rim = _emitter(_maps()["rim"])
    ds3, w3 = em_rim.sample_direction(it, mi.Point2f(rng.random(n), rng.random(n)))
    assert np.mean(np.array(w3).max(axis=0) > 0) > 0.5
    # and everywhere the texel shines the pdf is positive (no light is missed)
    d4 = rng.normal(size=(200000, 3))
    d4 /= np.linalg.norm(d4, axis=1, keepdims=True)
    ds4 = dr.zeros(mi.DirectionSample3f, len(d4))
    ds4.d = mi.Vector3f(d4[:, 0], d4[:, 1], d4[:, 2])
    lit = _eval(em_rim, d4)[:, 0] > 0
    assert lit.sum() > 100 and np.all(np.array(em_rim.pdf_direction(it, ds4))[lit] > 0)


@pytest.mark.parametrize("integrator", ["path", "direct", "prb", "volpath", "ptracer"])
def test07_every_integrator_renders(variants_all, integrator):
    """As in test_cubemap: finite, and equal in mean to stock envmap on the map it
    was converted from, within 4 sigma of noise plus 1 % resampling error."""
    import mitsuba as mi
    from mirrorenv.tools.convert import convert
    ll = _hdri(32)
    sph = convert(ll, "latlong", "sphere")
    spp = 64
    ref = np.array(mi.render(_scene({"type": "envmap", "bitmap": mi.Bitmap(ll)}, integrator), spp=spp, seed=1))
    img = np.array(mi.render(_scene({"type": "spheremap", "data": mi.TensorXf(sph)}, integrator), spp=spp, seed=2))
    assert np.all(np.isfinite(img)) and img.mean() > 0
    sigma = np.sqrt(img.var() / img[..., 0].size + ref.var() / ref[..., 0].size)
    assert abs(img.mean() - ref.mean()) < 4 * sigma + 0.01 * ref.mean()


def test08_three_forms_match_envmap(variant_llvm_ad_rgb):
    """The real HDRI as lat-long (stock envmap) and as mirrorenv's sphere map
    (N = 512), rendered with stock path around a diffuse and a mirror sphere; the
    camera looks towards +Z, the sphere map's well-resolved centre (behind the
    camera, near -Z, a sphere-map texel spans up to ~20 degrees of polar angle).
    Tolerance as in test_cubemap.test07: the noise measured between two envmap
    renders in 4x4 blocks, plus 3 % of the mean for the resampling blur."""
    import mitsuba as mi
    from mirrorenv.tools.convert import convert
    ll = _hdri(512)
    sph = convert(ll, "latlong", "sphere")
    assert_renders_like_envmap(ll, {"type": "spheremap", "data": mi.TensorXf(sph)}, _scene)


def test09_gradient_matches_finite_differences(variant_llvm_ad_rgb):
    """AD vs central differences as in test_cubemap.test08 (eval-only scene, prb,
    finite differences rendered with the adjoint pass's seed)."""
    import drjit as dr
    import mitsuba as mi
    n = 8
    img = ((0.5 + np.random.default_rng(3).random((n, n, 3))) * _disk(n)[..., None]).astype(np.float32)
    T = mi.ScalarTransform4f
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "prb", "max_depth": 3},
        "sensor": {"type": "perspective", "fov": 60, "to_world": T().look_at([0, 0, -3], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 16, "height": 16, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": 4}},
        "emitter": {"type": "spheremap", "data": mi.TensorXf(img)},
        "ball": {"type": "sphere", "radius": 0.8, "bsdf": {"type": "conductor", "material": "none"}}})
    params = mi.traverse(scene)
    key = "emitter.data"
    x = mi.TensorXf(params[key])
    dr.enable_grad(x)
    params[key] = x
    params.update()
    out = mi.render(scene, params, seed=3, seed_grad=7)
    dr.backward(dr.sum(out, axis=None))
    g = np.array(dr.grad(x))
    # the centre (+Z, seen directly ahead) and a texel the mirror shows (behind: -Z side)
    for r, c in [(3, 4), (4, 3)]:
        assert g[r, c].sum() != 0
        eps = 0.05
        vals = []
        for s in (+1, -1):
            y = img.copy()
            y[r, c] += s * eps
            params[key] = mi.TensorXf(y)
            params.update()
            vals.append(np.array(mi.render(scene, params, seed=7)).sum())
        fd = (vals[0] - vals[1]) / (2 * eps)
        assert float(g[r, c].sum()) == pytest.approx(float(fd), rel=5e-3)


def test10_traverse_and_bounds(variant_llvm_ad_rgb):
    import drjit as dr
    import mitsuba as mi
    em = _emitter(_maps()["constant"])
    params = mi.traverse(em)
    params["scale"] = 2.0
    params.update()
    assert _eval(em, [0, 0, 1])[0, 0] == pytest.approx(2.0)
    it = dr.zeros(mi.Interaction3f)
    em.set_scene_bounds(mi.ScalarBoundingBox3f([-1, -1, -1], [1, 1, 1]))
    ds, _ = em.sample_direction(it, mi.Point2f(0.2, 0.7))
    assert ds.dist[0] == pytest.approx(2 * np.sqrt(3), rel=1e-3)


def test11_gradient_through_light_sampling(variant_llvm_ad_rgb):
    """Euler's theorem as in test_cubemap.test12: with light sampling and MIS, the
    render is linear in the texels (sampling detached), so sum(grad * texels) equals
    the primal rendered with prb's seed_grad."""
    import drjit as dr
    import mitsuba as mi
    img0 = ((np.random.default_rng(0).random((8, 8, 3)) ** 4 * 10) * _disk(8)[..., None]).astype(np.float32)
    scene = _scene({"type": "spheremap", "data": mi.TensorXf(img0)}, "prb", res=16)
    params = mi.traverse(scene)
    x = mi.TensorXf(params["emitter.data"])
    dr.enable_grad(x)
    params["emitter.data"] = x
    params.update()
    out = mi.render(scene, params, spp=16, seed=1, seed_grad=2)
    dr.backward(dr.sum(out, axis=None))
    euler = float(np.sum(np.array(dr.grad(x)) * img0))
    ref = float(np.array(mi.render(scene, spp=16, seed=2)).sum())
    assert euler == pytest.approx(ref, rel=1e-4)
