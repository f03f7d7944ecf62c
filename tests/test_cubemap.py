"""The ``cubemap`` emitter: creation, validation, orientation, sampling (chi-square),
weights, every stock integrator, agreement with stock ``envmap``, gradients."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import DATA, assert_renders_like_envmap, check_direction_sampling


def _hdri(h=64, name="courtyard"):
    from mirrorenv.io.images import read_image
    a = np.maximum(read_image(DATA / "hdri" / f"{name}.exr"), 0)
    f = a.shape[0] // h
    return a.reshape(h, f, 2 * h, f, 3).mean(axis=(1, 3)).astype(np.float32)


def _emitter(faces, **kw):
    import mitsuba as mi
    return mi.load_dict({"type": "cubemap", "data": mi.TensorXf(np.asarray(faces, np.float32)), **kw})


def _eval(em, d):
    import drjit as dr
    import mitsuba as mi
    d = np.asarray(d, np.float32).reshape(-1, 3)
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = -mi.Vector3f(d[:, 0], d[:, 1], d[:, 2])
    return np.array(em.eval(si)).T


def _scene(emitter, integrator="path", res=24, camera_z=-5.0, mirror=True, **integ):
    """A diffuse and (optionally) a mirror sphere over a diffuse floor; the camera on
    the z axis looks at the origin."""
    import mitsuba as mi
    T = mi.ScalarTransform4f
    shapes = {
        "diffuse": {"type": "sphere", "center": [-0.6, 0.5, 0], "radius": 0.5,
                    "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.6}}},
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(3),
                  "bsdf": {"type": "diffuse"}},
    }
    if mirror:
        shapes["mirror"] = {"type": "sphere", "center": [0.6, 0.5, 0], "radius": 0.5,
                            "bsdf": {"type": "conductor", "material": "none"}}
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": integrator, **integ},
        "sensor": {"type": "perspective", "fov": 45,
                   "to_world": T().look_at([0, 1.2, camera_z], [0, 0.4, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res, "height": res,
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent"}},
        "emitter": emitter, **shapes})
    env = scene.environment()
    if hasattr(env, "set_scene_bounds"):
        env.set_scene_bounds(scene.bbox())
    return scene


def test01_create(variants_all_ad_rgb, tmp_path):
    import mitsuba as mi
    faces = np.random.default_rng(0).random((6, 4, 4, 3)).astype(np.float32)
    em = _emitter(faces)
    assert em.is_environment()
    assert "resolution = 6 x 4 x 4" in str(em)
    params = mi.traverse(em)
    assert params["data"].shape == (6, 4, 4, 3)
    # A 6:1 strip file (+x -x +y -y +z -z left to right) read through cubeio
    from mirrorenv.io.images import write_image
    path = tmp_path / "strip.exr"
    write_image(path, np.concatenate(list(faces), axis=1))
    em2 = mi.load_dict({"type": "cubemap", "filename": str(path), "layout": "strip_h"})
    np.testing.assert_allclose(np.array(mi.traverse(em2)["data"]), faces, rtol=1e-6)
    # a horizontal cross (4:3, detected by layout "auto") from XML
    from mirrorenv.io import cubelayouts
    cross = tmp_path / "cross.exr"
    write_image(cross, cubelayouts.join_layout(faces, "cross_h"))
    scene = mi.load_string(f"""<scene version="3.0.0">
        <emitter type="cubemap"><string name="filename" value="{cross}"/>
            <float name="scale" value="2"/></emitter></scene>""")
    env = scene.environment()
    assert hasattr(env, "set_scene_bounds")
    np.testing.assert_allclose(np.array(mi.traverse(env)["data"]), faces, rtol=1e-6)
    assert _eval(env, [0, 0, 1])[0, 0] == pytest.approx(2 * faces[4, 1:3, 1:3, 0].mean(), rel=1e-5)
    # a file name relative to the XML file, as for stock plugins (cwd elsewhere)
    (tmp_path / "scene.xml").write_text(
        '<scene version="3.0.0"><emitter type="cubemap">'
        '<string name="filename" value="cross.exr"/></emitter></scene>')
    scene = mi.load_file(str(tmp_path / "scene.xml"))
    np.testing.assert_allclose(np.array(mi.traverse(scene.environment())["data"]), faces, rtol=1e-6)
    # one grey channel is broadcast to RGB
    em3 = _emitter(faces[..., :1])
    assert mi.traverse(em3)["data"].shape == (6, 4, 4, 3)


def test02_bad_input(variant_llvm_ad_rgb, tmp_path):
    import mitsuba as mi
    good = np.ones((6, 4, 4, 3), np.float32)
    bad = [({"data": mi.TensorXf(np.ones((5, 4, 4, 3), np.float32))}, "data: a cube map must have shape"),
           ({"data": mi.TensorXf(np.ones((6, 4, 3, 3), np.float32))}, "six square faces"),
           ({"data": mi.TensorXf(np.ones((6, 4, 4, 2), np.float32))}, "data: wrong channel count 2"),
           ({"data": mi.TensorXf(np.where(good > 0, np.nan, 0).astype(np.float32))}, "data: .*texels with NaN"),
           ({"data": mi.TensorXf(-good)}, "data: .*texels? with negative values"),
           ({"data": mi.TensorXf(good), "scale": 0.0}, "scale: must be positive"),
           ({"data": mi.TensorXf(good), "scale": -2.0}, "scale: must be positive"),
           ({"data": mi.TensorXf(good), "layout": "cross_h"}, "layout: only meaningful with 'filename'"),
           ({"data": mi.TensorXf(good), "to_world": mi.ScalarTransform4f().scale(2)},
            "to_world: must be a rotation"),
           ({}, "give exactly one of 'filename' or 'data'"),
           ({"filename": str(tmp_path / "missing.exr")}, "missing.exr"),
           ]
    for props, msg in bad:
        with pytest.raises(Exception, match=msg):
            mi.load_dict({"type": "cubemap", **props})
    from mirrorenv.io.images import write_image
    path = tmp_path / "five.exr"
    write_image(path, np.ones((4, 20, 3), np.float32))
    with pytest.raises(Exception, match="five.exr"):
        mi.load_dict({"type": "cubemap", "filename": str(path), "layout": "strip_h"})
    with pytest.raises(Exception, match="layout: unknown layout 'diamond'"):
        mi.load_dict({"type": "cubemap", "filename": str(path), "layout": "diamond"})


def test03_orientation(variant_llvm_ad_rgb):
    """Faces in OpenGL orientation: +z is where envmap's image centre is (+Z), the
    cross's right neighbour of +z (+x) is on the right of it seen from inside (world
    -X in Mitsuba's right-handed, Y-up world), +y is up, and the top-left texel of +z
    is up and to the left (+X) of the view towards +Z."""
    import mitsuba as mi
    n = 8
    faces = np.zeros((6, n, n, 3), np.float32)
    for f in range(6):
        faces[f] = f + 1
    faces[4, 0, 0] = 100
    em = _emitter(faces)
    got = _eval(em, [[0, 0, 1], [-1, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, -1]])[:, 0]
    np.testing.assert_allclose(got, [5, 1, 2, 3, 4, 6])
    corner = np.array([1, 1, 1]) * np.array([(1 - 1 / n), (1 - 1 / n), 1])
    assert _eval(em, corner / np.linalg.norm(corner))[0, 0] == pytest.approx(100)
    # to_world rotates it: 90 degrees about +Y brings local +Z to world +X
    em_r = _emitter(faces, to_world=mi.ScalarTransform4f().rotate([0, 1, 0], 90))
    assert _eval(em_r, [1, 0, 0])[0, 0] == pytest.approx(5)


def _maps(n=8):
    rng = np.random.default_rng(5)
    one_hot = np.zeros((6, n, n, 3), np.float32)
    one_hot[2, 3, 5] = 1.0
    constant = np.ones((6, n, n, 3), np.float32)
    hdr = (rng.random((6, n, n, 3)) ** 8 * 1000).astype(np.float32)   # 5 decades
    return {"one_hot": one_hot, "constant": constant, "hdr": hdr}


@pytest.mark.parametrize("name", ["one_hot", "constant", "hdr"])
def test04_chi2(variants_all, name, tmp_path, monkeypatch):
    """Pearson's chi-square of the sampler against its pdf. ires=64: the default (4)
    rejects even stock envmap on per-texel densities."""
    import mitsuba as mi
    from mitsuba.chi2 import ChiSquareTest, EmitterAdapter, SphericalDomain
    monkeypatch.chdir(tmp_path)          # a rejected test writes chi2_data.py here
    props = {"type": "cubemap", "data": mi.TensorXf(_maps()[name]),
             "to_world": mi.ScalarTransform4f().rotate((np.array([1, 2, 3]) / 14**0.5).tolist(), 20)}
    sample, pdf = EmitterAdapter("cubemap", props)
    chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=2, res=41, ires=64, sample_count=400000)
    assert chi2.run(), chi2.messages


def test05_weights_and_pdf_normalization(variants_all_ad_rgb):
    import drjit as dr
    import mitsuba as mi
    em = _emitter(_maps()["hdr"], scale=2.0, to_world=mi.ScalarTransform4f().rotate([0, 0.6, 0.8], 33))
    it, ds, e, p, rng = check_direction_sampling(em)   # pdf, weights, its integral
    np.testing.assert_allclose(np.array(em.eval_direction(it, ds)), e, rtol=1e-6)


@pytest.mark.parametrize("integrator", ["path", "direct", "prb", "volpath", "ptracer"])
def test06_every_integrator_renders(variants_all, integrator):
    """Each stock integrator renders the cube map, finite and equal in mean to the
    same environment as stock envmap (the cube converted from it) within 4 sigma of
    the pixel-mean noise (estimated from the image) plus 1 % resampling error."""
    import mitsuba as mi
    from mirrorenv.tools.convert import convert
    ll = _hdri(32)
    cube = convert(ll, "latlong", "cube")
    spp = 64
    ref = np.array(mi.render(_scene({"type": "envmap", "bitmap": mi.Bitmap(ll)}, integrator), spp=spp, seed=1))
    img = np.array(mi.render(_scene({"type": "cubemap", "data": mi.TensorXf(cube)}, integrator), spp=spp, seed=2))
    assert np.all(np.isfinite(img)) and img.mean() > 0
    sigma = np.sqrt(img.var() / img[..., 0].size + ref.var() / ref[..., 0].size)
    assert abs(img.mean() - ref.mean()) < 4 * sigma + 0.01 * ref.mean()


def test07_three_forms_match_envmap(variant_llvm_ad_rgb):
    """A real HDRI as lat-long (stock envmap) and as the cube map mirrorenv converts
    it to, rendered with stock path around a diffuse and a mirror sphere.

    Tolerance: both renders are unbiased, so their difference is Monte Carlo noise
    plus the resampling error. The noise is measured as the difference of two envmap
    renders with other seeds (same spp); images are compared in 4x4-pixel blocks
    (averaging the noise down by 4). The resampling (a 16-point box filter over
    cube texels of the lat-long's angular size, then bilinear) blurs the mirror's
    reflection by about one texel: allowed as 3 % of the mean on top of the noise."""
    import mitsuba as mi
    from mirrorenv.tools.convert import convert
    ll = _hdri(512)                       # the full 1024 x 512 HDRI
    cube = convert(ll, "latlong", "cube")   # N = 256: the lat-long's angular resolution
    assert_renders_like_envmap(ll, {"type": "cubemap", "data": mi.TensorXf(cube)}, _scene)


def test08_gradient_matches_finite_differences(variant_llvm_ad_rgb):
    """d(sum of image)/d(texels) by AD vs central differences with matched seeds.
    The scene (camera, mirror sphere, env seen directly) only evaluates the emitter
    (no light sampling), so both estimates use the same paths and agree to float
    precision. ``prb`` traces its adjoint pass with ``seed_grad`` (Mitsuba 3.9 refuses
    ``seed == seed_grad``), so the finite differences are rendered with that seed."""
    import drjit as dr
    import mitsuba as mi
    rng = np.random.default_rng(2)
    faces = (0.5 + rng.random((6, 4, 4, 3))).astype(np.float32)
    T = mi.ScalarTransform4f
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "prb", "max_depth": 3},
        "sensor": {"type": "perspective", "fov": 60, "to_world": T().look_at([0, 0, -3], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 16, "height": 16, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": 4}},
        "emitter": {"type": "cubemap", "data": mi.TensorXf(faces)},
        "ball": {"type": "sphere", "radius": 0.8, "bsdf": {"type": "conductor", "material": "none"}}})
    params = mi.traverse(scene)
    key = "emitter.data"
    x = mi.TensorXf(params[key])
    dr.enable_grad(x)
    params[key] = x
    params.update()
    img = mi.render(scene, params, seed=3, seed_grad=7)
    dr.backward(dr.sum(img, axis=None))
    g = np.array(dr.grad(x))
    # texels seen directly (+z, ahead of the camera) and in the mirror (-z, behind it)
    for f, r, c in [(4, 1, 2), (5, 2, 1)]:
        assert g[f, r, c].sum() != 0
        eps = 0.05
        vals = []
        for s in (+1, -1):
            y = faces.copy()
            y[f, r, c] += s * eps
            params[key] = mi.TensorXf(y)
            params.update()
            vals.append(np.array(mi.render(scene, params, seed=7)).sum())
        fd = (vals[0] - vals[1]) / (2 * eps)
        # the render is linear in the texels: central differences are exact up to
        # float32 summation (relative 1e-3 of the image sum)
        assert float(g[f, r, c].sum()) == pytest.approx(float(fd), rel=5e-3)


def test09_traverse_update_rebuilds(variant_llvm_ad_rgb):
    import mitsuba as mi
    from mirrorenv.runtime.errors import MirrorenvError
    em = _emitter(np.ones((6, 4, 4, 3), np.float32))
    params = mi.traverse(em)
    assert set(params.keys()) >= {"data", "scale", "to_world"}
    hot = np.zeros((6, 4, 4, 3), np.float32)
    hot[0, 1, 1] = 5
    params["data"] = mi.TensorXf(hot)
    params.update()
    import drjit as dr
    ds, w = em.sample_direction(dr.zeros(mi.Interaction3f), mi.Point2f(np.linspace(0.01, 0.99, 50), 0.3))
    face = np.argmax(np.abs(np.array(ds.d)), axis=0)
    assert np.all(face == 0)                 # all samples now go to the hot +x texel (world -X)
    # to_world: 180 degrees about +Y moves the hot texel from world -X to +X
    params["to_world"] = mi.Transform4f().rotate([0, 1, 0], 180)
    params.update()
    ds, w = em.sample_direction(dr.zeros(mi.Interaction3f), mi.Point2f(0.5, 0.5))
    assert np.array(ds.d)[0, 0] > 0.5
    params["data"] = mi.TensorXf(-hot)
    with pytest.raises(MirrorenvError, match="data: .*texels? with negative values"):
        params.update()


def test10_scene_bounds(variant_llvm_ad_rgb):
    """Shadow-ray end points lie outside the scene's bounding sphere once
    ``set_scene_bounds`` is called, and far away (1e5) before."""
    import drjit as dr
    import mitsuba as mi
    em = _emitter(np.ones((6, 2, 2, 3), np.float32))
    it = dr.zeros(mi.Interaction3f)
    it.p = mi.Point3f(1, 2, 3)
    ds, _ = em.sample_direction(it, mi.Point2f(0.3, 0.6))
    assert ds.dist[0] >= 2e5
    bbox = mi.ScalarBoundingBox3f([-10, -1, -1], [10, 1, 1])
    em.set_scene_bounds(bbox)
    ds, _ = em.sample_direction(it, mi.Point2f(0.3, 0.6))
    c, r = bbox.bounding_sphere().center, bbox.bounding_sphere().radius
    assert np.linalg.norm(np.array(ds.p).ravel() - np.array(c)) > r
    assert ds.dist[0] == pytest.approx(2 * r, rel=1e-3)


def test11_shadow_rays_reach_occluders(variant_llvm_ad_rgb):
    """A floor under a wide roof 20 units up: light sampling must find the roof. With
    the scene's bounds (or the 1e5 fallback) the floor matches stock envmap; bounds
    that are too small end shadow rays below the roof and light leaks through."""
    import mitsuba as mi
    T = mi.ScalarTransform4f
    faces = np.ones((6, 4, 4, 3), np.float32)

    def scene(emitter):
        return mi.load_dict({
            "type": "scene", "integrator": {"type": "direct", "bsdf_samples": 0},
            "sensor": {"type": "perspective", "fov": 30,
                       "to_world": T().look_at([0, 2, 0], [0, 0, 0], [0, 0, 1]),
                       "film": {"type": "hdrfilm", "width": 8, "height": 8},
                       "sampler": {"type": "independent"}},
            "emitter": emitter,
            "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2),
                      "bsdf": {"type": "diffuse"}},
            "roof": {"type": "rectangle", "flip_normals": True,
                     "to_world": T().translate([0, 20, 0]).rotate([1, 0, 0], 90).scale(200),
                     "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}}}})

    ref = np.array(mi.render(scene({"type": "envmap", "bitmap": mi.Bitmap(np.ones((8, 16, 3), np.float32))}),
                             spp=256)).mean()
    cube = {"type": "cubemap", "data": mi.TensorXf(faces)}
    fallback = np.array(mi.render(scene(cube), spp=256)).mean()
    s = scene(cube)
    s.environment().set_scene_bounds(s.bbox())
    bounded = np.array(mi.render(s, spp=256)).mean()
    s.environment().set_scene_bounds(mi.ScalarBoundingBox3f([-1, -1, -1], [1, 1, 1]))
    leaky = np.array(mi.render(s, spp=256)).mean()
    # the roof hides all but ~1 % of the sky (|cos| beyond 20/200): floor radiance
    # ~0.005 vs 1 unoccluded; noise at 256 spp x 64 pixels is far below 0.01
    assert ref < 0.02
    assert abs(fallback - ref) < 0.01 and abs(bounded - ref) < 0.01
    assert leaky > 0.4            # the unoccluded floor: albedo 0.5 x radiance 1


def test12_gradient_through_light_sampling(variant_llvm_ad_rgb):
    """With light sampling and MIS (diffuse objects, prb): the render is linear in
    the texels given the (detached) sampling distribution, so by Euler's theorem
    sum(grad * texels) equals the render itself; prb's adjoint pass replays the paths
    of seed_grad, so it equals the primal rendered with that seed to float precision."""
    import drjit as dr
    import mitsuba as mi
    faces = (np.random.default_rng(0).random((6, 4, 4, 3)) ** 4 * 10).astype(np.float32)
    scene = _scene({"type": "cubemap", "data": mi.TensorXf(faces)}, "prb", res=16)
    params = mi.traverse(scene)
    x = mi.TensorXf(params["emitter.data"])
    dr.enable_grad(x)
    params["emitter.data"] = x
    params.update()
    img = mi.render(scene, params, spp=16, seed=1, seed_grad=2)
    dr.backward(dr.sum(img, axis=None))
    euler = float(np.sum(np.array(dr.grad(x)) * faces))
    ref = float(np.array(mi.render(scene, spp=16, seed=2)).sum())
    assert euler == pytest.approx(ref, rel=1e-4)


def test13_lookup_matches_opengl_seamless_cube_sampling(variant_llvm_ad_rgb):
    """The bilinear lookup is OpenGL's own: a real OpenGL 4.5 context (Mesa's
    llvmpipe through EGL, via moderngl, when installed) samples the same float cube
    texture with GL_TEXTURE_CUBE_MAP_SEAMLESS and GL_LINEAR in a compute shader, at
    random directions, directions pushed onto cube edges and into cube corners (where
    the seamless rule averages the three texels that meet). Both are float32 bilinear
    interpolations of values in [0, 1): they agree to 2 ulp (2.4e-7); a different tap,
    weight or corner rule gives errors of order 1e-2."""
    moderngl = pytest.importorskip("moderngl")
    import drjit as dr
    import mitsuba as mi
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=450)
    except Exception as e:                      # no EGL / GL 4.5 on this machine
        pytest.skip(f"no OpenGL 4.5 context through EGL: {e}")
    n = 8
    rng = np.random.default_rng(0)
    faces = rng.random((6, n, n, 4)).astype(np.float32)
    m = 20000
    d = rng.normal(size=(m, 3))
    e = rng.normal(size=(m, 3))
    e /= np.abs(e).max(axis=1, keepdims=True)
    k = rng.integers(0, 3, m)
    e[np.arange(m), k] = np.sign(e[np.arange(m), k]) * (1 - 0.2 * rng.random(m))   # near an edge
    c = np.sign(rng.normal(size=(m, 3))) * (1 - 0.15 * rng.random((m, 3)))          # near a corner
    dirs = np.concatenate([d, e, c])
    dirs = (dirs / np.linalg.norm(dirs, axis=1, keepdims=True)).astype(np.float32)
    try:
        ctx.enable_direct(0x884F)              # GL_TEXTURE_CUBE_MAP_SEAMLESS
        tex = ctx.texture_cube((n, n), 4, faces.tobytes(), dtype="f4")
        tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
        cs = ctx.compute_shader("""#version 450
            layout(local_size_x = 64) in;
            layout(std430, binding = 0) buffer D { vec4 dirs[]; };
            layout(std430, binding = 1) buffer O { vec4 outv[]; };
            uniform samplerCube env;
            void main() { uint i = gl_GlobalInvocationID.x;
                          outv[i] = textureLod(env, dirs[i].xyz, 0.0); }""")
        # the cube frame is the local frame mirrored in x (mapping.local_to_cube)
        d_gl = np.concatenate([dirs * np.float32([-1, 1, 1]), np.zeros((len(dirs), 1), np.float32)], 1)
        bd, bo = ctx.buffer(d_gl.tobytes()), ctx.buffer(reserve=len(dirs) * 16)
        bd.bind_to_storage_buffer(0)
        bo.bind_to_storage_buffer(1)
        tex.use(0)
        cs["env"] = 0
        cs.run((len(dirs) + 63) // 64)
        gl = np.frombuffer(bo.read(), np.float32).reshape(-1, 4)[:, :3]
    finally:
        ctx.release()
    em = _emitter(faces[..., :3].copy())
    ours = _eval(em, dirs)
    np.testing.assert_allclose(ours, gl, atol=2.4e-7, rtol=0)
