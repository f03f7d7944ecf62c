"""Tests of the ``envmapping`` integrator (plugins/integrators/envmapping.py).

Light paths: envmapping counts E L, E (D|G) L (local direct lighting) and E S L_env with
the reflected/refracted direction looked up in the environment *as if nothing occluded
it*; mirror counts E S* L with the reflected ray actually traced. They agree exactly
where the traced reflected ray escapes (same random numbers: both shade the first hit
with the same direct-lighting code, then read the same environment texel), and differ
where it hits another object.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import DATA

HDRI = str(DATA / "hdri" / "courtyard.exr")
MIRROR = {"type": "conductor", "material": "none"}


def _scene(shapes, env="envmap", res=32):
    import mitsuba as mi
    d = {"type": "scene", "integrator": {"type": "envmapping"},
         "sensor": {"type": "perspective", "fov": 40,
                    "to_world": mi.ScalarTransform4f().look_at([0, 1, 5], [0, 0.5, 0], [0, 1, 0]),
                    "film": {"type": "hdrfilm", "width": res, "height": res,
                             "rfilter": {"type": "box"}}}}
    if env == "envmap":
        d["env"] = {"type": "envmap", "filename": HDRI}
    elif env is not None:
        d["env"] = env
    d.update(shapes)
    return mi.load_dict(d)


def _sphere(center, radius, bsdf):
    return {"type": "sphere", "center": list(center), "radius": radius, "bsdf": bsdf}


def _camera_rays(n=40):
    """A grid of n x n rays from the camera position through the scene's middle."""
    x, y = np.meshgrid(np.linspace(-1.3, 1.3, n), np.linspace(-0.2, 1.4, n))
    target = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], 1)
    o = np.tile([0.0, 1.0, 5.0], (n * n, 1))
    return o, target - o


def test01_create(variant_llvm_ad_rgb):
    import mitsuba as mi
    integ = mi.load_dict({"type": "envmapping"})
    assert integ.lookup == "fragment" and integ.shadows is True and integ.hide_emitters is False
    integ = mi.load_string('<integrator version="3.0.0" type="envmapping">'
                           '<string name="lookup" value="vertex"/>'
                           '<boolean name="shadows" value="false"/></integrator>')
    assert integ.lookup == "vertex" and integ.shadows is False
    assert isinstance(integ, mi.ad.common.ADIntegrator)


def test02_bad_input(variant_llvm_ad_rgb):
    import mitsuba as mi
    with pytest.raises(Exception, match="lookup: unknown value 'pixel' "
                                        r"\(expected one of: fragment, vertex\)"):
        mi.load_dict({"type": "envmapping", "lookup": "pixel"})
    with pytest.raises(Exception, match="shadows: must be a boolean"):
        mi.load_dict({"type": "envmapping", "shadows": "yes"})
    with pytest.raises(Exception, match="max_depth: envmapping follows no ray"):
        mi.load_dict({"type": "envmapping", "max_depth": 3})


def test03_needs_an_environment(variant_llvm_ad_rgb):
    import mitsuba as mi
    scene = _scene({"m": _sphere((0, 0.5, 0), 0.6, MIRROR),
                    "light": {"type": "point", "position": [0, 3, 3]}}, env=None)
    with pytest.raises(Exception) as info:
        mi.render(scene, spp=1)
    # mi.render wraps the integrator's exception: look along the chain of causes.
    e, messages = info.value, []
    while e is not None:
        messages.append(str(e))
        e = e.__cause__
    assert any("scene: envmapping needs an environment emitter" in m for m in messages)


@pytest.mark.parametrize("env", ["envmap", "constant", "cubemap", "spheremap"])
def test04_single_convex_mirror_equals_mirror(variant_llvm_ad_rgb, env):
    # A single convex mirror: the reflected ray can never hit the object again, so the
    # traced ray of mirror escapes and reads the same environment value envmapping looks
    # up: equal up to float rounding (same seeds, same camera rays).
    import mitsuba as mi
    import mirrorenv
    spec = {"envmap": "envmap", "constant": {"type": "constant"}}.get(env)
    if spec is None:
        try:
            mirrorenv.rendering.registry.plugin_module("emitters", env)
        except KeyError:
            pytest.skip(f"{env} plugin not present")
        rng = np.random.default_rng(0)
        shape = (6, 8, 8, 3) if env == "cubemap" else (16, 16, 3)
        spec = {"type": env, "data": mi.TensorXf(rng.random(shape).astype(np.float32))}
    scene = _scene({"m": _sphere((0, 0.5, 0), 0.8, MIRROR)}, env=spec)
    a = np.array(mi.render(scene, spp=4, seed=3))
    b = np.array(mi.render(scene, integrator=mi.load_dict({"type": "mirror"}), spp=4, seed=3))
    assert a.max() > 0 and np.allclose(a, b, rtol=1e-5, atol=1e-6)


def test04b_single_convex_blend_equals_mirror(variant_llvm_ad_rgb):
    # Blinn and Newell's teapot material: a blendbsdf of diffuse and mirror. Both
    # integrators shade the diffuse part with the same direct-lighting code and pick
    # the blend's component with the same sample, so on a single convex object (the
    # mirror ray always escapes) they agree up to float rounding; and the mirror part
    # must be present, with about its weight of the pure mirror's radiance.
    import mitsuba as mi
    w = 0.35
    blend = {"type": "blendbsdf", "weight": w,
             "bsdf_0": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.5}},
             "bsdf_1": MIRROR}
    scene = _scene({"m": _sphere((0, 0.5, 0), 0.8, blend)})
    a = np.array(mi.render(scene, spp=64, seed=5))
    b = np.array(mi.render(scene, integrator=mi.load_dict({"type": "mirror"}), spp=64, seed=5))
    assert a.max() > 0 and np.allclose(a, b, rtol=1e-4, atol=1e-5)
    # Without the mirror component the sphere is darker by the mirror's share: compare
    # the mean over the sphere's pixels with a blend whose mirror part is black.
    black = dict(blend, bsdf_1={"type": "conductor", "material": "none",
                                "specular_reflectance": {"type": "rgb", "value": 0.0}})
    c = np.array(mi.render(_scene({"m": _sphere((0, 0.5, 0), 0.8, black)}), spp=64, seed=5))
    m = np.array(mi.render(_scene({"m": _sphere((0, 0.5, 0), 0.8, MIRROR)}), spp=64, seed=5))
    # Pixels wholly on the sphere (the silhouette's pixels mix in background samples).
    hit = np.abs(a - c).sum(-1) > 0
    for axis in (0, 1):
        for shift in (1, -1):
            hit &= np.roll(hit, shift, axis)
    # 64 spp Bernoulli(w) choices per pixel: the mirror share of a pixel is w to
    # +-3 sqrt(w (1 - w) / 64) ~ 0.18; averaged over the sphere's pixels far tighter.
    share = (a - c)[hit].sum() / m[hit].sum()
    assert share == pytest.approx(w, abs=0.05)


def test05_nearby_objects_break_the_assumption(variant_llvm_ad_rgb):
    # A mirror sphere beside a diffuse sphere. Per camera ray, geometry decides which
    # reflected rays hit the diffuse sphere (ray-traced object id). There the two
    # integrators must differ (envmapping shows the sky, mirror the red sphere); on
    # every other ray they must agree exactly (same random numbers, see the module
    # docstring): rays on the diffuse sphere, rays that escape, mirror rays that escape.
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering.lighting import reflect
    from mirrorenv.rendering.tracing import trace
    diffuse = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.9, 0.1, 0.1]}}
    shapes = {"m": _sphere((-0.5, 0.5, 0), 0.6, MIRROR), "d": _sphere((0.7, 0.5, 0.3), 0.5, diffuse)}
    scene = _scene(shapes)
    o, d = _camera_rays()
    La, _ = trace(scene, o, d, integrator="envmapping", seed=5)
    Lb, _ = trace(scene, o, d, integrator="mirror", seed=5)

    # Object id of the reflected ray, by ray tracing.
    ray = mi.Ray3f(mi.Point3f(*[mi.Float(o[:, i].astype(np.float32)) for i in range(3)]),
                   dr.normalize(mi.Vector3f(*[mi.Float(d[:, i].astype(np.float32)) for i in range(3)])))
    si = scene.ray_intersect(ray)
    mirror_shape = next(s for s in scene.shapes() if s.id() == "m")
    on_mirror = si.is_valid() & (si.shape == mi.ShapePtr(mirror_shape))
    si2 = scene.ray_intersect(si.spawn_ray(reflect(ray.d, si.sh_frame.n)), on_mirror)
    broken = np.array(on_mirror & si2.is_valid())
    assert broken.sum() > 20 and (~broken).sum() > 500
    diff = np.abs(La - Lb).max(axis=1)
    scale = np.abs(Lb).max(axis=1) + 1e-3
    assert np.all(diff[~broken] <= 1e-4 * scale[~broken])
    assert np.median(diff[broken] / scale[broken]) > 0.2


def test06_glass_single_interface(variant_llvm_ad_rgb):
    # A glass sphere in a constant environment E: F E + (1 - F) E = E exactly (the
    # transmitted lobe carries no 1/eta^2: importance mode), whatever the angle.
    import mitsuba as mi
    scene = _scene({"g": _sphere((0, 0.5, 0), 0.8, {"type": "glass", "eta": 1.7})},
                   env={"type": "constant", "radiance": {"type": "rgb", "value": [0.25, 0.5, 1.0]}})
    img = np.array(mi.render(scene, spp=2))
    assert np.allclose(img, [0.25, 0.5, 1.0], rtol=1e-5)


def test07_glass_matches_optics(variant_llvm_ad_rgb):
    # Against the formula written out with mirrorenv.rendering.lighting: L = F E(reflect(d, n)) +
    # (1 - F) E(refract(d, n, eta)) at the hit of each ray on a glass sphere.
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering.lighting import reflect, refract
    from mirrorenv.rendering.tracing import trace
    scene = _scene({"g": _sphere((0, 0.5, 0), 0.8, {"type": "glass", "eta": 1.33})})
    o, d = _camera_rays(16)
    L, lookups = trace(scene, o, d, integrator="envmapping")
    ray = mi.Ray3f(mi.Point3f(*[mi.Float(o[:, i].astype(np.float32)) for i in range(3)]),
                   dr.normalize(mi.Vector3f(*[mi.Float(d[:, i].astype(np.float32)) for i in range(3)])))
    si = scene.ray_intersect(ray)
    n = si.sh_frame.n
    t, F, ok = refract(ray.d, n, 1.33)
    env = scene.environment()

    def E(w):
        s = dr.zeros(mi.SurfaceInteraction3f)
        s.wi, s.t = -w, dr.inf
        return env.eval(s)
    ref = dr.select(si.is_valid(), F * E(reflect(ray.d, n)) + dr.select(ok, (1 - F) * E(t), 0.0),
                    env.eval(si))
    ref = np.array(ref).T
    assert np.array_equal(lookups, np.array(si.is_valid()).astype(np.int64))
    assert np.allclose(L, ref, rtol=1e-4, atol=1e-5)


def _square_mirror_scene(lookup):
    import mitsuba as mi
    scene = _scene({"sq": {"type": "rectangle", "bsdf": MIRROR,
                           "to_world": mi.ScalarTransform4f().translate([0, 0.5, 0]).scale(0.8)}})
    return scene, mi.load_dict({"type": "envmapping", "lookup": lookup})


def test08_vertex_lookup(variant_llvm_ad_rgb):
    # The lecture's square mirror: with lookup="vertex" the colour of a pixel is the
    # barycentric blend of the four corners' E(r) (two triangles), so at a corner it
    # equals the fragment lookup, in the middle of the square it differs (a whole
    # environment is squeezed into bilinear-ish interpolation of 4 colours), and off the
    # mirror both are the same background.
    from mirrorenv.rendering.tracing import trace
    scene, _ = _square_mirror_scene("vertex")
    corners = np.array([[-0.8, -0.3, 0.0], [0.8, -0.3, 0.0], [0.8, 1.3, 0.0], [-0.8, 1.3, 0.0]])
    inner = corners * 0.999 + np.array([0, 0.5, 0]) * 0.001        # just inside
    centre = np.array([[0.05, 0.55, 0.0], [-0.3, 0.2, 0.0], [0.4, 0.9, 0.0]])
    outside = np.array([[1.2, 0.5, 0.0], [0.0, 1.5, 0.0]])
    pts = np.concatenate([inner, centre, outside])
    o = np.tile([0.0, 1.0, 5.0], (len(pts), 1))
    Lv, _ = trace(scene, o, pts - o, integrator="envmapping", lookup="vertex")
    Lf, _ = trace(scene, o, pts - o, integrator="envmapping", lookup="fragment")
    rel = np.abs(Lv - Lf).max(axis=1) / (np.abs(Lf).max(axis=1) + 1e-3)
    assert np.all(rel[:4] < 0.05)           # corners (within 0.1% of the corner)
    assert np.all(rel[4:7] > 0.05)          # interior: interpolation != lookup
    assert np.all(rel[7:] == 0)             # background


def test09_vertex_falls_back_for_spheres(variant_llvm_ad_rgb):
    # A sphere is not a triangle mesh: lookup="vertex" shades it like "fragment".
    import mitsuba as mi
    scene = _scene({"m": _sphere((0, 0.5, 0), 0.8, MIRROR)})
    a = np.array(mi.render(scene, integrator=mi.load_dict({"type": "envmapping", "lookup": "vertex"}),
                           spp=2, seed=1))
    b = np.array(mi.render(scene, spp=2, seed=1))
    assert np.array_equal(a, b)


def test10_shadows_option(variant_llvm_ad_rgb):
    # shadows=False ignores occluders: a diffuse floor under a blocker is lit as if the
    # blocker were not there (compare with a scene without the blocker seen from below
    # it, where the blocker is not visible); shadows=True darkens it.
    import mitsuba as mi
    from mirrorenv.rendering.tracing import trace
    floor = {"type": "rectangle", "bsdf": {"type": "diffuse"},
             "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(4)}
    blocker = {"type": "rectangle", "bsdf": {"type": "diffuse"},
               "to_world": mi.ScalarTransform4f().translate([0, 0.3, 0]).rotate([1, 0, 0], 90).scale(0.5)}
    light = {"type": "point", "position": [0, 3, 0], "intensity": {"type": "rgb", "value": 10.0}}
    env = {"type": "constant", "radiance": {"type": "rgb", "value": 1e-3}}
    o, d = np.array([[0.1, 0.1, 0.0]]), np.array([[0.0, -1.0, 0.0]])   # below the blocker
    with_b = _scene({"floor": floor, "blocker": blocker, "light": light}, env=env)
    without = _scene({"floor": floor, "light": light}, env=env)
    L_shadow, _ = trace(with_b, o, d, integrator="envmapping", spp=64)
    L_noshadow, _ = trace(with_b, o, d, integrator="envmapping", spp=64, shadows=False)
    L_free, _ = trace(without, o, d, integrator="envmapping", spp=64, shadows=False)
    assert L_shadow.max() < 0.01 * L_free.max()
    # The point light dominates (1e-3 ambient) and is sampled deterministically.
    assert np.allclose(L_noshadow, L_free, rtol=0.02)


def test11_hide_emitters(variant_llvm_ad_rgb):
    import mitsuba as mi
    scene = _scene({"m": _sphere((0, 0.5, 0), 0.6, MIRROR)})
    img = np.array(mi.render(scene, integrator=mi.load_dict({"type": "envmapping",
                                                             "hide_emitters": True}), spp=2))
    assert np.all(img[:4, :4] == 0) and img[14:18, 14:18].min() > 0


@pytest.mark.parametrize("mode", ["reverse", "forward"])
def test12_gradients(variant_llvm_ad_rgb, mode):
    # Environment texel (linear: exact) and glass eta. envmapping is deterministic in
    # eta (F E(r) + (1 - F) E(t), no random choice), so with the same camera-ray seed
    # central differences (h = 1e-3, a smooth 32 x 64 environment) match AD to ~1%.
    import drjit as dr
    import mitsuba as mi
    v, u = np.meshgrid(np.linspace(0, 1, 32), np.linspace(0, 1, 64, endpoint=False), indexing="ij")
    img = np.stack([1 + 0.5 * np.sin(2 * np.pi * u) * np.sin(np.pi * v),
                    0.8 + 0.4 * np.cos(3 * np.pi * v), 0.6 + 0 * u], -1).astype(np.float32)
    shapes = {"m": _sphere((-0.7, 0.5, 0), 0.6, MIRROR),
              "g": _sphere((0.7, 0.5, 0), 0.6, {"type": "glass", "eta": 1.5})}
    env = {"type": "envmap", "bitmap": mi.Bitmap(img)}
    for key, index, h, rel in (("g.bsdf.eta", 0, 1e-3, 0.02), ("env.data", None, 0.05, 1e-3)):
        scene = _scene(shapes, env=env, res=16)
        params = mi.traverse(scene)
        v0 = np.array(params[key])
        value = type(params[key])(params[key])
        dr.enable_grad(value)
        params[key] = value
        params.update()
        image = mi.render(scene, params, spp=4, seed=2, seed_grad=1)
        if index is None:       # the texel with the largest gradient
            dr.backward(dr.sum(image, axis=None))
            g = np.array(dr.grad(value))
            index = np.unravel_index(np.argmax(g[..., 0]), g[..., 0].shape) + (0,)
            value = type(value)(dr.detach(value))   # fresh AD edges for the second pass
            dr.enable_grad(value)
            params[key] = value
            params.update()
            image = mi.render(scene, params, spp=4, seed=2, seed_grad=1)
        if mode == "reverse":
            dr.backward(dr.sum(image, axis=None))
            ad = float(np.array(dr.grad(value))[index])
        else:
            one_hot = np.zeros(v0.shape, np.float32)
            one_hot[index] = 1
            dr.set_grad(value, type(value)(one_hot))
            dr.enqueue(dr.ADMode.Forward, value)
            dr.traverse(dr.ADMode.Forward)
            ad = float(np.array(dr.grad(image), dtype=np.float64).sum())
        sums = []
        for sign in (1, -1):
            vv = v0.copy()
            vv[index] += sign * h
            params[key] = type(value)(vv)
            params.update()
            sums.append(np.array(mi.render(scene, spp=4, seed=1), dtype=np.float64).sum())
        fd = (sums[0] - sums[1]) / (2 * h)
        assert abs(ad) > 0 and ad == pytest.approx(fd, rel=rel), key


@pytest.mark.parametrize("env", ["envmap", "cubemap"])
def test13_mono_and_spectral_match_stock_path(variants_all, env):
    """In every variant (RGB, mono, spectral) a single convex mirror sphere under
    envmapping renders as under stock ``path`` (the reflected ray can never hit the
    sphere again, so both count the same paths E S L_env). They draw different random
    numbers (pixel jitter, wavelengths), so they differ by Monte Carlo noise only:
    measured as the difference of two path renders with other seeds, allowed 2x that
    per 4x4 block, plus 0.5 % for float32 sums."""
    import mitsuba as mi
    rng = np.random.default_rng(0)
    spec = ("envmap" if env == "envmap" else
            {"type": "cubemap", "data": mi.TensorXf((rng.random((6, 8, 8, 3)) * 2).astype(np.float32))})
    res, spp = 16, 16
    scene = _scene({"m": _sphere((0, 0.5, 0), 0.8, MIRROR)}, env=spec, res=res)
    path = mi.load_dict({"type": "path", "max_depth": 4})

    def blocks(img):
        img = np.array(img)[..., :3]
        return img.reshape(res // 4, 4, res // 4, 4, -1).mean(axis=(1, 3))

    # envmapping with point lookups, as path's (footprints would blur the texels)
    a = blocks(mi.render(scene, integrator=mi.load_dict({"type": "envmapping", "filter": "none"}),
                         spp=spp, seed=1))
    b, c = blocks(mi.render(scene, integrator=path, spp=spp, seed=2)), \
        blocks(mi.render(scene, integrator=path, spp=spp, seed=3))
    assert np.all(np.isfinite(a)) and a.mean() > 0
    noise = np.abs(b - c).mean()
    assert np.abs(a - b).mean() < 2 * noise + 0.005 * b.mean(), (np.abs(a - b).mean(), noise)


# ----------------------------------------------------------------- dispersion (issue 19)

def _prism_face_rays(theta_deg, n_rays=None):
    """Rays in the xy plane hitting the prism's left face (scenes/meshes/prism.ply, apex
    up, outward normal n1 = (-cos 30, sin 30, 0)) at (-0.25, 0.144, z) with incidence
    angles ``theta_deg`` (rising towards the apex): origins, unit directions, n1."""
    n1 = np.array([-np.cos(np.pi / 6), np.sin(np.pi / 6), 0.0])
    m = -n1
    t = np.array([-m[1], m[0], 0.0])                  # the face's in-plane tangent
    th = np.radians(np.asarray(theta_deg, np.float64))
    d = np.cos(th)[:, None] * m + np.sin(th)[:, None] * t
    p = np.stack([np.full(len(th), -0.25), np.full(len(th), 0.144), np.linspace(-0.4, 0.4, len(th))], 1)
    return p - 2.0 * d, d, n1


def test14_dispersion_deviation_is_snell_per_channel(variants_rgb_spectral):
    # The chromatic-dispersion shader refracts each lane (RGB: channel, with its
    # response-averaged index; spectral: hero wavelength) by its own index. On a prism
    # face of SF11, from incidences of 10 to 80 degrees, each lane's refracted direction
    # is Snell's with that lane's index (the glass's own lane_indices, as float32
    # values) written out in float64: to 1e-6 rad (float32 directions carry ~1e-7).
    # The lanes' directions differ by far more (dispersion, > 1e-3 rad at 60 degrees),
    # blue bent most; each lane's weight is (1 - F_k) on lane k alone.
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering.dispersion import dispersive_bsdfs, lane_count, lane_refractions
    from conftest import SCENES
    scene = _scene({"prism": {"type": "ply", "filename": str(SCENES / "meshes" / "prism.ply"),
                              "face_normals": True, "bsdf": {"type": "glass", "eta": "sf11"}}})
    theta = np.linspace(10.0, 80.0, 15)
    o, d, n1 = _prism_face_rays(theta)
    ray = mi.Ray3f(mi.Point3f(*[mi.Float(o[:, i].astype(np.float32)) for i in range(3)]),
                   mi.Vector3f(*[mi.Float(d[:, i].astype(np.float32)) for i in range(3)]))
    if mi.is_spectral:
        ray.wavelengths = mi.UnpolarizedSpectrum(440.0, 510.0, 580.0, 650.0)
    si = scene.ray_intersect(ray)
    assert np.all(np.array(si.is_valid()))
    bsdf = si.bsdf()
    disp = dispersive_bsdfs(scene)
    assert len(disp) == 1
    N = lane_count()
    lobes, on = lane_refractions(si, bsdf, si.is_valid(), disp, mi.TransportMode.Importance)
    assert np.all(np.array(on))
    n = [float(np.array(x).ravel()[0]) for x in disp[0].lane_indices(si)]
    cos_i = -(d @ n1)
    dirs = []
    for k, (bs, w, ok) in enumerate(lobes):
        assert np.all(np.array(ok))
        got = np.array(si.to_world(bs.wo), np.float64).T
        got /= np.linalg.norm(got, axis=1, keepdims=True)
        eta = 1.0 / n[k]                                    # air -> glass
        cos_t = np.sqrt(1.0 - eta ** 2 * (1.0 - cos_i ** 2))
        snell = eta * d + (eta * cos_i - cos_t)[:, None] * n1
        err = np.arccos(np.clip((got * snell).sum(axis=1), -1.0, 1.0))
        assert err.max() < 1e-6, (k, err.max())
        w = np.array(w).reshape(N, -1)
        F = np.array(mi.fresnel(mi.Float(cos_i.astype(np.float32)), n[k])[0])
        assert np.allclose(w[k], 1.0 - F, rtol=1e-5) and np.all(np.delete(w, k, axis=0) == 0.0)
        dirs.append(got)
    dev = [np.arccos(np.clip((g * d).sum(axis=1), -1, 1)) for g in dirs]
    blue, red = (0, N - 1) if mi.is_spectral else (N - 1, 0)
    assert np.all(dev[blue] > dev[red] + 1e-3 * (theta > 50))   # blue bends most


def test15_dispersion_shader_image(variants_rgb_spectral):
    # The rendered pixel at a dispersive glass is sum over lanes k of F_k E_k(r) +
    # (1 - F_k) E_k(t_k) (Fernando & Kilgard 2003, ch. 7), written out here with
    # mirrorenv.rendering.lighting per lane (the lane's index from the glass) at pixel
    # centres of a diamond ball in a real HDRI (float rounding: 1e-4). The same scene
    # with dispersion="off" differs visibly (the shader is not the one-index one).
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering.lighting import reflect, refract
    from mirrorenv.rendering.dispersion import lane_count
    N = lane_count()
    imgs = {}
    for disp in ("on", "off"):
        scene = _scene({"g": _sphere((0, 0.5, 0), 0.8, {"type": "glass", "eta": "diamond",
                                                        "dispersion": disp})}, res=24)
        sensor = scene.sensors()[0]
        y, x = np.mgrid[0:24, 0:24]
        ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(((x + 0.5) / 24).ravel(), ((y + 0.5) / 24).ravel()),
                                   mi.Point2f(0.5))
        if mi.is_spectral:
            ray.wavelengths = mi.UnpolarizedSpectrum(440.0, 510.0, 580.0, 650.0)
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(0, 24 * 24)
        L, valid, _ = scene.integrator().trace(scene, sampler, ray)
        imgs[disp] = np.array(L)
    si = scene.ray_intersect(ray)
    n_ = si.sh_frame.n
    scene_on = _scene({"g": _sphere((0, 0.5, 0), 0.8, {"type": "glass", "eta": "diamond"})}, res=24)
    glass = scene_on.shapes()[0].bsdf()
    env = scene_on.environment()

    def E(w):
        s = dr.zeros(mi.SurfaceInteraction3f)
        s.wi, s.t, s.wavelengths = -w, dr.inf, ray.wavelengths
        return np.array(env.eval(s)).reshape(N, -1)
    ref = np.zeros((N, 24 * 24))
    E_r = E(reflect(ray.d, n_))
    for k, eta in enumerate(glass.lane_indices(si)):
        t, F, ok = refract(ray.d, n_, eta)
        F = np.array(F)
        ref[k] = F * E_r[k] + np.where(np.array(ok), (1 - F) * E(t)[k], 0.0)
    hit = np.array(si.is_valid())
    ref[:, ~hit] = E(ray.d)[:, ~hit]
    assert hit.sum() > 50
    got = imgs["on"].reshape(N, -1)
    assert np.allclose(got, ref, rtol=1e-4, atol=1e-5), np.abs(got - ref).max()
    assert np.abs(imgs["off"] - imgs["on"]).max() > 1e-2
