"""Tests of the ``mirror`` integrator (plugins/integrators/mirror.py).

Agreement tests compare Monte Carlo estimates of the *same* quantity: each integrator is
rendered with K independent seeds; per 4x4-pixel block the difference of the two means
is divided by its standard error estimated from the spread over the seeds (a Student t
with K-1 dof per integrator). With K = 12 and fixed seeds a correct integrator gives
|z| < 5 in every block (P(|t_11| > 5) ~ 4e-4 per block: ~3% over 64 blocks, and the
seeds are fixed, so the test is deterministic); a systematic difference of a few
standard errors in a region fails. A relative floor of 1e-3 covers float rounding.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import DATA

HDRI = str(DATA / "hdri" / "courtyard.exr")


def _sensor(res=32, origin=(0, 1.0, 5.0), target=(0, 0.5, 0), fov=40):
    import mitsuba as mi
    return {"type": "perspective", "fov": fov,
            "to_world": mi.ScalarTransform4f().look_at(list(origin), list(target), [0, 1, 0]),
            "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}},
            "sampler": {"type": "independent"}}


def _scene(shapes, env=None, res=32, integrator="mirror", **kw):
    import mitsuba as mi
    d = {"type": "scene", "sensor": _sensor(res, **kw),
         "integrator": integrator if isinstance(integrator, dict) else {"type": integrator}}
    d["env"] = env if env is not None else {"type": "envmap", "filename": HDRI}
    d.update(shapes)
    return mi.load_dict(d)


def _sphere(center, radius, bsdf):
    return {"type": "sphere", "center": list(center), "radius": radius, "bsdf": bsdf}


MIRROR = {"type": "conductor", "material": "none"}
GLASS = {"type": "glass", "eta": 1.5}


def _plane(y=0.0, scale=3.0, bsdf=None):
    import mitsuba as mi
    return {"type": "rectangle",
            "to_world": mi.ScalarTransform4f().translate([0, y, 0]).rotate([1, 0, 0], -90).scale(scale),
            "bsdf": bsdf or {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.6, 0.5, 0.4]}}}


def _renders(scene, integrator, k=12, spp=8, seed0=0):
    import mitsuba as mi
    return np.stack([np.array(mi.render(scene, integrator=integrator, spp=spp, seed=seed0 + i))
                     for i in range(k)]).astype(np.float64)


def _block_z(a, b, block=4):
    """Per-block z-scores of mean(a) - mean(b) for stacks (K, H, W, C)."""
    def blocks(x):
        k, h, w, c = x.shape
        return x.reshape(k, h // block, block, w // block, block, c).mean(axis=(2, 4))
    A, B = blocks(a), blocks(b)
    diff = A.mean(0) - B.mean(0)
    se = np.sqrt(A.var(0, ddof=1) / len(A) + B.var(0, ddof=1) / len(B))
    floor = 1e-3 * np.maximum(np.abs(A.mean(0)), np.abs(B.mean(0))) + 1e-6
    return np.abs(diff) / (se + floor)


def _integrator(t, **props):
    import mitsuba as mi
    return mi.load_dict({"type": t, **props})


def test01_create(variant_llvm_ad_rgb):
    import mitsuba as mi
    integ = mi.load_dict({"type": "mirror"})
    assert integ.max_depth == 16 and integ.hide_emitters is False
    assert integ.split_depth == 2     # the default: the gradient tests below run with splitting on
    assert "MirrorIntegrator" in str(integ)
    integ = mi.load_string('<integrator version="3.0.0" type="mirror">'
                           '<integer name="max_depth" value="3"/>'
                           '<boolean name="hide_emitters" value="true"/></integrator>')
    assert integ.max_depth == 3 and integ.hide_emitters is True
    assert isinstance(integ, mi.ad.common.ADIntegrator)


@pytest.mark.parametrize("value, match", [(-1, r"max_depth: must be an integer in \[0, 1024\], got -1"),
                                          (2.5, r"max_depth: must be an integer in \[0, 1024\], got 2.5"),
                                          (1025, r"max_depth: must be an integer in \[0, 1024\], got 1025"),
                                          ("deep", "max_depth: must be an integer")])
def test02_bad_max_depth(variant_llvm_ad_rgb, value, match):
    import mitsuba as mi
    with pytest.raises(Exception, match=match):
        mi.load_dict({"type": "mirror", "max_depth": value})


def test03_bad_hide_emitters(variant_llvm_ad_rgb):
    import mitsuba as mi
    with pytest.raises(Exception, match="hide_emitters: must be a boolean"):
        mi.load_dict({"type": "mirror", "hide_emitters": 1})


def test04_equals_path_mirrors_and_glass(variant_llvm_ad_rgb):
    # Light paths: with only delta BSDFs (mirror, glass) in an environment, stock path
    # counts E S* L_env (its emitter sampling is skipped at delta vertices), mirror
    # counts the same E S* L_env: both pick reflection or refraction at the glass with
    # probability F and weight 1, so they estimate the same expectation. They also cut
    # the same paths: mirror's max_depth 64 counts delta bounces, path's 65 counts
    # segments (64 bounces + the escaping one); path's Russian roulette is unbiased.
    scene = _scene({"m": _sphere((-0.7, 0.6, 0), 0.6, MIRROR),
                    "g": _sphere((0.7, 0.6, 0), 0.6, GLASS),
                    "g2": _sphere((0.0, 1.4, -1.0), 0.4, GLASS)})
    # (filter="none": point lookups, as path's; footprints would blur the texels)
    a = _renders(scene, _integrator("mirror", max_depth=64, filter="none"))
    b = _renders(scene, _integrator("path", max_depth=65), seed0=100)
    z = _block_z(a, b)
    assert z.max() < 5.0, f"max block z = {z.max():.2f}"


def test05_equals_direct_without_mirrors(variant_llvm_ad_rgb):
    # Light paths: without delta BSDFs mirror stops at the first hit and counts E L and
    # E (D|G) L with one emitter sample + one BSDF sample under MIS, exactly stock
    # direct's estimator (both emitters and shadows): the expectations are equal.
    import mitsuba as mi
    shapes = {"plane": _plane(),
              "d": _sphere((-0.7, 0.6, 0), 0.6, {"type": "blinnphong", "kd": 0.4, "ks": 0.5,
                                                   "shininess": 40.0}),
              "r": _sphere((0.7, 0.6, 0), 0.6, {"type": "roughconductor", "alpha": 0.2}),
              "light": {"type": "rectangle",
                        "to_world": mi.ScalarTransform4f().translate([0, 3, 1]).rotate([1, 0, 0], 90),
                        "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 4.0}}},
              "point": {"type": "point", "position": [2, 2, 2], "intensity": {"type": "rgb", "value": 5.0}}}
    scene = _scene(shapes)
    a = _renders(scene, _integrator("mirror", filter="none"))
    b = _renders(scene, _integrator("direct"), seed0=100)
    z = _block_z(a, b)
    assert z.max() < 5.0, f"max block z = {z.max():.2f}"


def test06_mixed_bsdfs_equal_path(variant_llvm_ad_rgb):
    # A single convex object in an environment: a ray leaving its surface never hits it
    # again, so stock path counts E (S|D) L_env, one bounce. mirror counts the same: the
    # smooth part by direct lighting (env emitter sampling + BSDF sampling, MIS) and the
    # delta part by the continued mirror ray, weighted by the specular weight.
    for bsdf in ({"type": "plastic", "diffuse_reflectance": {"type": "rgb", "value": [0.3, 0.5, 0.2]}},
                 {"type": "blendbsdf", "weight": 0.4,
                  "a": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.8, 0.2, 0.2]}},
                  "b": MIRROR}):
        scene = _scene({"s": _sphere((0, 0.6, 0), 0.9, bsdf)})
        a = _renders(scene, _integrator("mirror", filter="none"))
        b = _renders(scene, _integrator("path", max_depth=8), seed0=100)
        z = _block_z(a, b)
        assert z.max() < 5.0, f"{bsdf['type']}: max block z = {z.max():.2f}"


def test07_hide_emitters(variant_llvm_ad_rgb):
    import mitsuba as mi
    scene = _scene({"m": _sphere((0, 0.5, 0), 0.6, MIRROR)})
    shown = np.array(mi.render(scene, integrator=_integrator("mirror"), spp=4))
    hidden = np.array(mi.render(scene, integrator=_integrator("mirror", hide_emitters=True), spp=4))
    corner = (slice(0, 4), slice(0, 4))            # background: the environment
    centre = (slice(14, 18), slice(14, 18))        # the mirror: env seen in a mirror stays
    assert shown[corner].min() > 0 and np.all(hidden[corner] == 0)
    assert np.allclose(hidden[centre], shown[centre])


def test08_max_depth_counts_delta_bounces(variant_llvm_ad_rgb):
    # A camera ray that hits a mirror sphere: max_depth 0 follows no mirror ray (the
    # conductor has no smooth part: black), max_depth 1 sees the environment in it.
    import mitsuba as mi
    scene = _scene({"m": _sphere((0, 0.5, 0), 0.6, MIRROR)})
    centre = (slice(14, 18), slice(14, 18))
    d0 = np.array(mi.render(scene, integrator=_integrator("mirror", max_depth=0), spp=2))
    d1 = np.array(mi.render(scene, integrator=_integrator("mirror", max_depth=1), spp=2))
    assert np.all(d0[centre] == 0) and d1[centre].min() > 0


def test09_facing_mirrors_terminate(variant_llvm_ad_rgb):
    # Two parallel mirrors and a ray between them perpendicular to both: it bounces
    # forever; the loop must stop at max_depth with zero radiance (nothing escapes).
    import mitsuba as mi
    from mirrorenv.rendering.tracing import trace
    t = mi.ScalarTransform4f()
    scene = {"type": "scene", "env": {"type": "constant"},
             "a": {"type": "rectangle", "to_world": t.translate([0, 0, -1]), "bsdf": MIRROR},
             "b": {"type": "rectangle", "to_world": t.translate([0, 0, 1]).rotate([1, 0, 0], 180),
                   "bsdf": MIRROR}}
    for depth in (0, 7, 200):
        L, bounces = trace(scene, [[0, 0, 0]], [[0, 0, 1]], max_depth=depth)
        assert bounces[0] == depth and np.all(L == 0)


def _fd_scene(env=None, **integrator):
    scene = _scene({"m": _sphere((-0.7, 0.6, 0), 0.6, MIRROR),
                    "g": _sphere((0.7, 0.6, 0), 0.6, GLASS)}, env=env, res=24,
                   integrator={"type": "mirror", **integrator} if integrator else "mirror")
    return scene


def _ad_vs_fd(scene, key, index, h, mode, spp=16, seed=7):
    """(AD, FD) derivative of the image sum w.r.t. element ``index`` of parameter
    ``key`` with matched seeds: the AD pass uses seed_grad=seed, the finite-difference
    renders use seed, so both see the same samples."""
    import drjit as dr
    import mitsuba as mi
    params = mi.traverse(scene)
    v0 = np.array(params[key])
    value = type(params[key])(params[key])
    dr.enable_grad(value)
    params[key] = value
    params.update()
    img = mi.render(scene, params, spp=spp, seed=seed + 1, seed_grad=seed)
    one_hot = np.zeros(v0.shape, np.float32)
    one_hot[index] = 1.0
    if mode == "reverse":
        dr.backward(dr.sum(img, axis=None))
        ad = float(np.array(dr.grad(value))[index])
    else:
        dr.set_grad(value, type(value)(one_hot))
        dr.enqueue(dr.ADMode.Forward, value)
        dr.traverse(dr.ADMode.Forward)
        ad = float(np.array(dr.grad(img), dtype=np.float64).sum())
    out = []
    for sign in (1, -1):
        v = v0.copy()
        v[index] += sign * h
        params[key] = type(value)(v)
        params.update()
        out.append(np.array(mi.render(scene, spp=spp, seed=seed), dtype=np.float64).sum())
    params[key] = type(value)(v0)
    params.update()
    return ad, (out[0] - out[1]) / (2 * h)


def _visible_texel(scene, key="env.data", spp=16, seed=7):
    """Index of the environment texel with the largest reverse-mode gradient, for the
    samples that :func:`_ad_vs_fd` uses (same spp and gradient seed)."""
    import drjit as dr
    import mitsuba as mi
    params = mi.traverse(scene)
    value = type(params[key])(params[key])
    dr.enable_grad(value)
    params[key] = value
    params.update()
    dr.backward(dr.sum(mi.render(scene, params, spp=spp, seed=seed + 1, seed_grad=seed), axis=None))
    g = np.array(dr.grad(value))
    params[key] = dr.detach(value)
    params.update()
    return np.unravel_index(np.argmax(g[..., 0]), g[..., 0].shape) + (0,)


@pytest.mark.parametrize("mode", ["reverse", "forward"])
def test10_grad_envmap_texel(variant_llvm_ad_rgb, mode):
    # The image is linear in each texel (bilinear lookups of escaped mirror/glass rays;
    # no emitter sampling in this scene), so central differences are exact up to float
    # rounding: 1e-3 relative.
    scene = _fd_scene()
    index = _visible_texel(scene)
    ad, fd = _ad_vs_fd(_fd_scene(), "env.data", index, h=0.5, mode=mode)
    assert abs(ad) > 0 and ad == pytest.approx(fd, rel=1e-3)


@pytest.mark.parametrize("mode", ["reverse", "forward"])
def test11_grad_mirror_reflectance(variant_llvm_ad_rgb, mode):
    # Linear in the conductor's specular_reflectance: exact up to rounding.
    ad, fd = _ad_vs_fd(_fd_scene(), "m.bsdf.specular_reflectance.value", 0, h=0.05, mode=mode)
    assert abs(ad) > 0 and ad == pytest.approx(fd, rel=1e-3)


def _split_radiance(scene, o, d, eta, depth):
    """Reference for a scene of glass spheres (relative IOR ``eta``) in an environment:
    Whitted's recursion with *both* branches at every interface (F E(r) + (1 - F) E(t)),
    a deterministic expectation over the Fresnel choices, with up to ``depth`` delta
    bounces. The eta^2 radiance factors are omitted: every escaping path crosses the
    surface an even number of times, in and out, and they cancel."""
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering.lighting import reflect, refract
    si = scene.ray_intersect(mi.Ray3f(o, d))
    L = scene.environment().eval(si, ~si.is_valid())
    if depth == 0 or not dr.any(si.is_valid()):
        return L
    n = si.sh_frame.n
    t, F, valid_t = refract(d, n, eta)
    F = dr.select(valid_t, F, 1.0)
    r = reflect(d, n)
    hit = si.is_valid()
    L_r = _split_radiance(scene, si.spawn_ray(r).o, r, eta, depth - 1)
    L_t = _split_radiance(scene, si.spawn_ray(t).o, t, eta, depth - 1)
    return dr.select(hit, L + F * L_r + dr.select(valid_t, (1.0 - F) * L_t, 0.0), L)


def _smooth_env():
    """A lat-long envmap of a smooth function of the direction (32 x 64 texels): its
    derivative varies on the scale of a texel (~0.1 rad), far above the ~1e-3 rad by
    which the finite differences move the rays. (Real HDRIs have texel-scale detail and
    a sun 10^4 times brighter than the sky, so per-ray derivatives of +-500 that FD at
    h = 1e-3 does not resolve.)"""
    import mitsuba as mi
    v, u = np.meshgrid(np.linspace(0, 1, 32), np.linspace(0, 1, 64, endpoint=False), indexing="ij")
    img = np.stack([1.0 + 0.5 * np.sin(2 * np.pi * u) * np.sin(np.pi * v),
                    0.8 + 0.4 * np.cos(3 * np.pi * v),
                    0.6 + 0.3 * np.cos(4 * np.pi * u)], -1).astype(np.float32)
    return {"type": "envmap", "bitmap": mi.Bitmap(img)}


def _eta_rays():
    """A fan of 48 rays through a glass sphere of radius 0.6 at the origin, avoiding the
    silhouette (where visibility, not eta, decides) and the exact centre."""
    x = np.linspace(-0.5, 0.5, 48)
    o = np.stack([x, 0.13 * np.ones_like(x), np.full_like(x, 3.0)], 1)
    d = np.tile([0.0, 0.0, -1.0], (len(x), 1))
    return o, d


@pytest.mark.parametrize("mode", ["reverse", "forward"])
def test12_grad_glass_eta(variant_llvm_ad_rgb, mode):
    # d/deta of the mean radiance of a fan of rays through a glass sphere in a smooth
    # environment. Reference: central differences of the split (deterministic)
    # recursion, h = 1e-3 (smooth env: truncation error well below 1%). mirror's AD estimate is stochastic (Fresnel choice, weight
    # F / detach(F)): its standard error comes from 4 independent batches (reverse) or
    # from the per-sample derivatives (forward); |AD - FD| < 4 SE + 1% is required.
    import drjit as dr
    import mitsuba as mi
    depth = 6
    scene = _scene({"g": _sphere((0, 0, 0), 0.6, GLASS)}, env=_smooth_env(), res=8)
    o, d = _eta_rays()
    n, spp = len(o), 512 if mode == "reverse" else 2048
    ray_o = mi.Point3f(*[mi.Float(np.repeat(o[:, i], spp)) for i in range(3)])
    ray_d = mi.Vector3f(*[mi.Float(np.repeat(d[:, i], spp)) for i in range(3)])
    fd_o = mi.Point3f(*[mi.Float(o[:, i]) for i in range(3)])
    fd_d = mi.Vector3f(*[mi.Float(d[:, i]) for i in range(3)])

    def split_mean(eta):
        L = _split_radiance(scene, fd_o, fd_d, mi.Float(eta), depth)
        return float(dr.sum(L.x + L.y + L.z).array[0]) / n

    h = 1e-3
    fd = (split_mean(1.5 + h) - split_mean(1.5 - h)) / (2 * h)

    integ = mi.load_dict({"type": "mirror", "max_depth": depth})
    params = mi.traverse(scene)
    estimates = []
    for seed in range(4 if mode == "reverse" else 1):
        eta = mi.Float(1.5)
        dr.enable_grad(eta)
        params["g.bsdf.eta"] = eta
        params.update()
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(seed, n * spp)
        L, _, _ = integ.trace(scene, sampler, mi.Ray3f(ray_o, ray_d),
                              loop_mode="evaluated" if mode == "forward" else "symbolic")
        per_sample = L.x + L.y + L.z
        if mode == "reverse":
            dr.backward(dr.sum(per_sample) / (n * spp))
            estimates.append(float(dr.grad(eta).array[0]))
        else:
            # Forward mode gives every sample's derivative: the SE comes from their spread.
            dr.forward(eta)
            g = np.array(dr.grad(per_sample), dtype=np.float64).reshape(n, spp)
            estimates = list(g.mean(axis=0))      # spp estimates of the fan's mean
    ad, se = np.mean(estimates), np.std(estimates, ddof=1) / np.sqrt(len(estimates))
    assert abs(fd) > 0.02
    assert abs(ad - fd) < 4 * se + 0.01 * abs(fd), f"AD {ad:.4f} +- {se:.4f}, FD {fd:.4f}"


def test13_grad_glass_eta_through_render(variant_llvm_ad_rgb):
    # mi.render's reverse and forward passes with the same gradient seed trace the same
    # samples, so they estimate d(sum of pixels)/deta identically (float rounding).
    import drjit as dr
    import mitsuba as mi
    out = []
    for mode in ("reverse", "forward"):
        scene = _fd_scene()
        params = mi.traverse(scene)
        eta = mi.Float(1.5)
        dr.enable_grad(eta)
        params["g.bsdf.eta"] = eta
        params.update()
        img = mi.render(scene, params, spp=8, seed=3, seed_grad=4)
        if mode == "reverse":
            dr.backward(dr.sum(img, axis=None))
            out.append(float(dr.grad(eta).array[0]))
        else:
            dr.forward(eta)
            out.append(float(dr.sum(dr.grad(img), axis=None).array[0]))
    assert abs(out[0]) > 0 and out[0] == pytest.approx(out[1], rel=1e-3)


@pytest.mark.parametrize("integrator", ["mirror", "envmapping"])
def test14_forward_equals_reverse_with_several_emitters(variant_llvm_ad_rgb, integrator):
    # Environment + a point light + a diffuse floor (local shading reads the texels
    # through emitter sampling): forward and reverse mode, same gradient seed, must give
    # the same derivative of the image sum for a texel (mirror's forward pass then runs
    # its loop in evaluated mode, see MirrorIntegrator.sample).
    import drjit as dr
    import mitsuba as mi
    shapes = {"m": _sphere((-0.7, 0.6, 0), 0.6, MIRROR), "floor": _plane(),
              "light": {"type": "point", "position": [0, 3, 2]}}
    index = _visible_texel(_scene(shapes, res=16, integrator=integrator), spp=4)
    out = []
    for mode in ("reverse", "forward"):
        scene = _scene(shapes, res=16, integrator=integrator)
        params = mi.traverse(scene)
        value = mi.TensorXf(params["env.data"])
        dr.enable_grad(value)
        params["env.data"] = value
        params.update()
        img = mi.render(scene, params, spp=4, seed=8, seed_grad=7)
        if mode == "reverse":
            dr.backward(dr.sum(img, axis=None))
            out.append(float(np.array(dr.grad(value))[index]))
        else:
            one_hot = np.zeros(value.shape, np.float32)
            one_hot[index] = 1
            dr.set_grad(value, mi.TensorXf(one_hot))
            dr.enqueue(dr.ADMode.Forward, value)
            dr.traverse(dr.ADMode.Forward)
            out.append(float(np.array(dr.grad(img), dtype=np.float64).sum()))
    assert abs(out[0]) > 0 and out[0] == pytest.approx(out[1], rel=1e-3)


@pytest.mark.parametrize("emitter", ["cubemap", "spheremap"])
def test15_grad_project_environments(variant_llvm_ad_rgb, emitter):
    # Same linearity argument as test10 for the project's cube and sphere maps.
    import mirrorenv
    try:
        mirrorenv.rendering.registry.plugin_module("emitters", emitter)
    except KeyError:
        pytest.skip(f"{emitter} plugin not present")
    import mitsuba as mi
    rng = np.random.default_rng(3)
    shape = (6, 8, 8, 3) if emitter == "cubemap" else (16, 16, 3)
    env = {"type": emitter, "data": mi.TensorXf(rng.random(shape).astype(np.float32) + 0.1)}
    # One chain per camera ray (split_depth=0): the filtered lookups' gradients (the
    # pyramid rebuilt inside mi.render's AD scope, forward mode included) do not depend
    # on the tree, which test10/test13 differentiate; the tree's forward-mode kernels
    # through the pyramid's taps cost a minute of LLVM compilation on a cold cache.
    scene = _fd_scene(env, split_depth=0)
    index = _visible_texel(scene)
    for mode in ("reverse", "forward"):
        ad, fd = _ad_vs_fd(_fd_scene(env, split_depth=0), "env.data", index, h=0.05, mode=mode)
        assert abs(ad) > 0 and ad == pytest.approx(fd, rel=1e-3), mode


def test16_finite_at_grazing_angles_and_edges(variant_llvm_ad_rgb):
    # Rays grazing a sphere, exactly along a cube's edges and faces, and through a mirror
    # mesh with zero-area triangles (also with envmapping's per-vertex lookup, which
    # needs the triangle's normal and barycentrics): every radiance value is finite.
    import mitsuba as mi
    from mirrorenv.rendering.tracing import trace
    mesh_props = mi.Properties()
    mesh_props["bsdf"] = mi.load_dict(MIRROR)
    mesh = mi.Mesh("degenerate", 5, 3, mesh_props)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float([0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 0, 0, 2, 0, 0])
    params["faces"] = mi.UInt32([0, 1, 2, 0, 0, 0, 0, 1, 3])   # one good, two degenerate
    params.update()
    scene = {"type": "scene", "env": {"type": "envmap", "filename": HDRI},
             "cube": {"type": "cube", "bsdf": GLASS},
             "ball": {"type": "sphere", "center": [3, 0, 0], "radius": 1.0, "bsdf": MIRROR},
             "mesh": mesh,
             "plane": _plane(y=-2.0, scale=10.0)}
    n = 400
    t = np.linspace(-1.2, 1.2, n)
    origins = np.concatenate([
        np.stack([t, np.full(n, 1.0), np.full(n, 5.0)], 1),           # along the top edge
        np.stack([np.full(n, 1.0), t, np.full(n, 5.0)], 1),           # along a side face
        np.stack([np.full(n, 3.0) + t, np.full(n, 1.0), np.full(n, 5.0)], 1),   # grazing the ball
        np.stack([t * 0.5 + 0.5, np.full(n, 0.0), np.full(n, 5.0)], 1)])        # mesh edge y = 0
    directions = np.tile([[0.0, 0.0, -1.0]], (len(origins), 1))
    for integrator, props in (("mirror", {}), ("envmapping", {}),
                              ("envmapping", {"lookup": "vertex"})):
        L, bounces = trace(scene, origins, directions, integrator=integrator, spp=4, **props)
        assert np.all(np.isfinite(L)), (integrator, props)


# ---------------------------------------------------------------------------------------
# Whitted's ray tree (split_depth)
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("value, match", [
    (-1, r"split_depth: must be an integer in \[0, 12\], got -1"),
    (1.5, r"split_depth: must be an integer in \[0, 12\], got 1.5"),
    (13, r"split_depth: must be an integer in \[0, 12\], got 13 \(at most 2\^split_depth"),
    ("two", r"split_depth: must be an integer in \[0, 12\], got 'two'"),
    (True, r"split_depth: must be an integer")])
def test17_bad_split_depth(variant_llvm_ad_rgb, value, match):
    import mitsuba as mi
    with pytest.raises(Exception, match=match):
        mi.load_dict({"type": "mirror", "split_depth": value})


def test18_bad_split_depth_is_one_line_on_the_cli(tmp_path, cli):
    scene = tmp_path / "s.xml"
    scene.write_text('<scene version="3.0.0"><integrator type="mirror">'
                     '<integer name="split_depth" value="-3"/></integrator>'
                     '<shape type="sphere"/></scene>')
    out = tmp_path / "out.exr"
    r = cli("render", str(scene), "-o", str(out))
    assert r.returncode != 0 and not out.exists()
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "split_depth: must be an integer in [0, 12], got -3" in lines[0], r.stderr


def _glass_scene(floor=True, env=None, res=32):
    shapes = {"m": _sphere((-0.7, 0.6, 0), 0.6, MIRROR), "g": _sphere((0.7, 0.6, 0), 0.6, GLASS),
              "g2": _sphere((0.0, 1.4, -1.0), 0.4, GLASS)}
    if floor:
        shapes["floor"] = _plane()
    return _scene(shapes, env=env, res=res)


def test19_split_on_and_off_converge_to_the_same_image(variant_llvm_ad_rgb):
    # Same estimand: splitting replaces the Fresnel coin flip (weight F / F) by both
    # children (weights F and 1 - F): the expectation is unchanged. Block z-test as in
    # test04 (|z| < 5 per 4x4 block, K = 12 seeds each); the diffuse floor adds direct
    # lighting at chain ends, the glass balls chains of up to 16 bounces.
    scene = _glass_scene()
    a = _renders(scene, _integrator("mirror", split_depth=0))
    b = _renders(scene, _integrator("mirror", split_depth=3), seed0=100)
    z = _block_z(a, b)
    assert z.max() < 5.0, f"max block z = {z.max():.2f}"


def _pixel_centre_rays(scene):
    """Rays through the pixel centres of the scene's sensor (no antialiasing jitter)."""
    import mitsuba as mi
    sensor = scene.sensors()[0]
    w, h = sensor.film().crop_size()
    y, x = np.mgrid[0:h, 0:w]
    ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(((x + 0.5) / w).ravel(), ((y + 0.5) / h).ravel()),
                               mi.Point2f(0.5))
    o, d = np.array(ray.o).T, np.array(ray.d).T
    return o, d


def test20_split_glass_and_mirrors_have_zero_variance(variant_llvm_ad_rgb):
    # Mirrors and glass only, split_depth = max_depth: every Fresnel choice is replaced
    # by both children, nothing random is left but the pixel jitter, which pixel-centre
    # rays (mirrorenv.rendering.tracing) remove: two seeds give the same radiance to 1e-6
    # (relative; the same float operations in the same order, so in fact equal bits).
    # With split_depth = 0 the same rays vary with the seed (the control).
    from mirrorenv.rendering.tracing import trace
    scene = _glass_scene(floor=False, res=24)
    o, d = _pixel_centre_rays(scene)
    L0, _ = trace(scene, o, d, max_depth=8, split_depth=8, seed=0)
    L1, _ = trace(scene, o, d, max_depth=8, split_depth=8, seed=1)
    assert np.abs(L0 - L1).max() <= 1e-6 * np.abs(L0).max()
    C0, _ = trace(scene, o, d, max_depth=8, split_depth=0, seed=0)
    C1, _ = trace(scene, o, d, max_depth=8, split_depth=0, seed=1)
    assert np.abs(C0 - C1).max() > 1e-2 * np.abs(C0).max()


def test21_split_equals_whitted_recursion(variant_llvm_ad_rgb):
    # With split_depth = max_depth the tree *is* Whitted's recursion L = E (escaped) +
    # F L(r) + (1 - F) L(t) (eta^2 factors cancel on closed glass; see _split_radiance):
    # the wavefront and the reference recursion must agree to float rounding (1e-4
    # relative: a handful of grazing rays may take another branch).
    import mitsuba as mi
    depth = 6
    scene = _scene({"g": _sphere((0, 0, 0), 0.6, GLASS)}, env=_smooth_env(), res=8)
    o, d = _eta_rays()
    from mirrorenv.rendering.tracing import trace
    L, bounces = trace(scene, o, d, max_depth=depth, split_depth=depth)
    ref = _split_radiance(scene, mi.Point3f(*[mi.Float(o[:, i]) for i in range(3)]),
                          mi.Vector3f(*[mi.Float(d[:, i]) for i in range(3)]), mi.Float(1.5), depth)
    ref = np.array(ref).T
    assert np.allclose(L, ref, rtol=1e-4, atol=1e-6), np.abs(L - ref).max()
    assert bounces.max() == depth


def test22_split_matches_envmapping_single_interface(variant_llvm_ad_rgb):
    # Path sets compared. envmapping at a glass hit: F E(r) + (1 - F) E(t), both lobes
    # looked up in the environment as if unoccluded, E(t) without the 1/eta^2 radiance
    # compression. mirror with split_depth >= 1 and max_depth = 1: E S L_env with both
    # children of the first interface, each counted only if it escapes.
    # (a) A single glass sphere: the reflected child always escapes (convex), the
    #     refracted one meets the back of the sphere and is cut at max_depth = 1; so
    #     mirror = envmapping's reflection term F E(r) (envmapping with
    #     specular_transmittance = 0).
    # (b) A glass pane (one interface, the refracted child escapes behind it): mirror =
    #     F E(r) + (1 - F) E(t) / eta^2, i.e. envmapping's terms with the compression.
    # Both deterministic (no Fresnel coin): equal pixel samples, 1e-5 relative.
    import mitsuba as mi
    env = _smooth_env()
    sphere = _sphere((0, 0.5, 0), 0.8, {"type": "glass", "eta": 1.5, "specular_transmittance": 0.0})
    mirror = _integrator("mirror", max_depth=1, split_depth=1)
    a = np.array(mi.render(_scene({"g": sphere}, env=env, res=16), integrator=mirror, spp=2, seed=3))
    b = np.array(mi.render(_scene({"g": sphere}, env=env, res=16), integrator=_integrator("envmapping"),
                           spp=2, seed=3))
    assert np.allclose(a, b, rtol=1e-5, atol=1e-6), np.abs(a - b).max()
    # A sphere with transmission: mirror still shows F E(r) only (the cut refracted child).
    full = dict(sphere, bsdf={"type": "glass", "eta": 1.5})
    c = np.array(mi.render(_scene({"g": full}, env=env, res=16), integrator=mirror, spp=2, seed=3))
    assert np.allclose(c, a, rtol=1e-5, atol=1e-6)

    pane = {"type": "rectangle", "bsdf": {"type": "glass", "eta": 1.5},
            "to_world": mi.ScalarTransform4f().translate([0, 0.5, 0]).scale(3.0)}
    terms = []
    for refl, trans in ((1.0, 0.0), (0.0, 1.0)):
        p = dict(pane, bsdf={"type": "glass", "eta": 1.5, "specular_reflectance": refl,
                             "specular_transmittance": trans})
        terms.append(np.array(mi.render(_scene({"p": p}, env=env, res=16, origin=(0, 1.0, 5.0)),
                                        integrator=_integrator("envmapping"), spp=2, seed=3)))
    m = np.array(mi.render(_scene({"p": pane}, env=env, res=16), integrator=mirror, spp=2, seed=3))
    expected = terms[0] + terms[1] / 1.5 ** 2
    assert np.allclose(m, expected, rtol=1e-5, atol=1e-6), np.abs(m - expected).max()


DETERMINISM_CHILD = r"""
import sys, hashlib
import numpy as np
import drjit as dr
import mirrorenv, mitsuba as mi
dr.set_thread_count(int(sys.argv[1]))
sys.path.insert(0, sys.argv[2])
import test_mirror as t
scene = t._glass_scene(floor=True, res=24)
img = np.array(mi.render(scene, integrator=t._integrator("mirror", split_depth=3), spp=8, seed=5))
print(hashlib.sha256(img.tobytes()).hexdigest())
"""


def test23_same_seed_same_bits_across_processes_and_threads(variant_llvm_ad_rgb):
    # The ray tree adds radiance back up level by level with gathers at unique
    # positions (no colliding float scatter-adds whose order depends on threads): two
    # processes, 2 and 3 threads (other work partitions), box filter, same seed -> the
    # same image bits. (One thread is left out: dr.set_thread_count(1) made any
    # render hang here, also with split_depth=0; see issue 9's `-t 1`.)
    import subprocess
    import sys
    from conftest import REPO
    hashes = []
    for threads in (2, 3):
        r = subprocess.run([sys.executable, "-c", DETERMINISM_CHILD, str(threads), str(REPO / "tests")],
                           cwd=REPO, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        hashes.append(r.stdout.strip().splitlines()[-1])
    assert hashes[0] == hashes[1]


def test24_escape_chains_sum_to_the_render(variant_llvm_ad_rgb):
    # escape_chains lists the escaped leaves of each lane's delta chains with their
    # throughput; for an environment-only scene of mirrors and glass, sum over a lane's
    # entries of beta E(d) is mirror's radiance of that lane. With split_depth =
    # max_depth both are deterministic: equal to float rounding (1e-5 relative).
    import drjit as dr
    import mitsuba as mi
    env = _smooth_env()
    scene = _glass_scene(floor=False, env=env, res=16)
    o, d = _pixel_centre_rays(scene)
    ray = mi.Ray3f(mi.Point3f(*[mi.Float(o[:, i]) for i in range(3)]),
                   mi.Vector3f(*[mi.Float(d[:, i]) for i in range(3)]))
    n = len(o)
    integ = _integrator("mirror", max_depth=6, split_depth=6)
    with dr.suspend_grad():
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(0, n)
        index, dirs, beta = integ.escape_chains(scene, sampler, ray)
        si = dr.zeros(mi.SurfaceInteraction3f, dr.width(dirs))
        si.wi = -dirs
        si.t = dr.inf
        contrib = beta * scene.environment().eval(si)
        sampler.seed(0, n)
        L, _, _ = integ.trace(scene, sampler, ray, primal=True)
    idx = np.array(index)
    assert idx.shape[0] > n and np.all((idx >= 0) & (idx < n))   # glass: several leaves per lane
    assert np.allclose(np.linalg.norm(np.array(dirs).T, axis=1), 1.0, atol=1e-5)
    summed = np.zeros((n, 3))
    np.add.at(summed, idx, np.array(contrib).T)
    assert np.allclose(summed, np.array(L).T, rtol=1e-5, atol=1e-6), np.abs(summed - np.array(L).T).max()
    # Beyond split_depth the chains are single (one leaf per chain and choice), and
    # their mean is still the render's expectation: one entry per lane at most here.
    integ0 = _integrator("mirror", max_depth=6, split_depth=0)
    with dr.suspend_grad():
        sampler.seed(0, n)
        index0, _, _ = integ0.escape_chains(scene, sampler, ray)
    assert np.all(np.bincount(np.array(index0), minlength=n) <= 1)


def test25_escape_chains_refuses_smooth_surfaces(variant_llvm_ad_rgb):
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.runtime.errors import MirrorenvError
    scene = _glass_scene(floor=True, res=8)
    o, d = _pixel_centre_rays(scene)
    ray = mi.Ray3f(mi.Point3f(*[mi.Float(o[:, i]) for i in range(3)]),
                   mi.Vector3f(*[mi.Float(d[:, i]) for i in range(3)]))
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(0, len(o))
    with dr.suspend_grad(), pytest.raises(MirrorenvError, match="not a perfect mirror or smooth dielectric"):
        _integrator("mirror").escape_chains(scene, sampler, ray)


def test26_split_in_every_variant(variants_all):
    # rgb, mono and spectral: mi.Spectrum radiance, wavelengths carried on the child
    # rays. A mirror and a stock dielectric ball (the project's BSDFs are made spectral
    # elsewhere): splitting on and off agree within noise (image means, 6 SE), and the
    # split render of pixel-centre rays is seed-independent.
    import mitsuba as mi
    shapes = {"m": _sphere((-0.7, 0.6, 0), 0.6, MIRROR),
              "g": _sphere((0.7, 0.6, 0), 0.6, {"type": "dielectric", "int_ior": 1.5})}
    scene = _scene(shapes, res=16)
    a = _renders(scene, _integrator("mirror", split_depth=0), k=6, spp=16)
    b = _renders(scene, _integrator("mirror", split_depth=4, max_depth=8), k=6, spp=16, seed0=50)
    ma, mb = a.mean(axis=(1, 2, 3)), b.mean(axis=(1, 2, 3))
    se = np.sqrt(ma.var(ddof=1) / len(ma) + mb.var(ddof=1) / len(mb))
    assert abs(ma.mean() - mb.mean()) < 6 * se + 1e-3 * ma.mean(), (ma.mean(), mb.mean(), se)
    # (Rays traced through integrator.trace directly: mirrorenv.rendering.tracing is RGB-only.)
    import drjit as dr
    o, d = _pixel_centre_rays(scene)
    ray = mi.Ray3f(mi.Point3f(*[mi.Float(o[:, i]) for i in range(3)]),
                   mi.Vector3f(*[mi.Float(d[:, i]) for i in range(3)]))
    if dr.size_v(ray.wavelengths):
        ray.wavelengths = type(ray.wavelengths)(550.0)       # one fixed set of wavelengths
    integ = _integrator("mirror", max_depth=6, split_depth=6)
    out = []
    for seed in (0, 1):
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(seed, len(o))
        with dr.suspend_grad():
            L, _, _ = integ.trace(scene, sampler, ray, primal=True)
        out.append(np.array(L, dtype=np.float64))
    assert np.abs(out[0]).max() > 0
    assert np.abs(out[0] - out[1]).max() <= 1e-6 * np.abs(out[0]).max()


@pytest.mark.parametrize("split_depth", [1, 2])     # (2: the default, nested splits on the stack)
@pytest.mark.parametrize("key", ["m.bsdf.specular_reflectance.value", "g.bsdf.eta"])
def test27_split_forward_equals_reverse(variant_llvm_ad_rgb, split_depth, key):
    # With the same gradient seed both modes differentiate the same samples: the
    # derivative of the image sum w.r.t. the conductor's reflectance (first channel)
    # and glass eta must agree to float rounding (1e-4 relative) at every split depth
    # (each level's children carry their weight; a lost edge in the compaction shows
    # here: reverse mode once gave 0.15 for 120 at split_depth=1).
    import drjit as dr
    import mitsuba as mi
    out = []
    for mode in ("reverse", "forward"):
        scene = _fd_scene()
        params = mi.traverse(scene)
        v = type(params[key])(params[key])
        dr.enable_grad(v)
        params[key] = v
        params.update()
        img = mi.render(scene, params, integrator=_integrator("mirror", split_depth=split_depth),
                        spp=8, seed=8, seed_grad=7)
        if mode == "reverse":
            dr.backward(dr.sum(img, axis=None))
            out.append(float(np.array(dr.grad(v)).ravel()[0]))
        else:
            dr.set_grad(v, type(v)(1.0, 0.0, 0.0) if dr.size_v(v) == 3 else type(v)(1.0))
            dr.enqueue(dr.ADMode.Forward, v)
            dr.traverse(dr.ADMode.Forward)
            out.append(float(np.array(dr.grad(img), dtype=np.float64).sum()))
    assert abs(out[0]) > 0 and out[0] == pytest.approx(out[1], rel=1e-4)


# ----------------------------------------------------------------- dispersion (issue 19)

def _diamond_ball(env=None, res=24, split_depth=2, max_depth=64, eta="diamond"):
    import mitsuba as mi
    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": "mirror", "max_depth": max_depth, "split_depth": split_depth},
        "sensor": {"type": "perspective", "fov": 30,
                   "to_world": mi.ScalarTransform4f().look_at([0, 0, 4], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}}},
        "env": env or {"type": "constant"},
        "ball": {"type": "sphere", "radius": 0.8, "bsdf": {"type": "glass", "eta": eta}}})


@pytest.mark.parametrize("split_depth", [0, 2])
def test28_lane_state_white_furnace(variants_rgb_spectral, split_depth):
    # A closed diamond ball in a uniform white environment looks like the environment
    # in every lane. With the path state a chain keeps the lane of its first dispersive
    # refraction (no N^(1-k) survival). Without it (lane_state = False: a redraw at
    # every crossing, weight N^k on N^(1-k) of the paths, a lane's second moment ~N^k
    # for k crossings) the pixel spread is above 0.1. What is left with the state:
    # split_depth = 0, the first lane choice (second moment ~1 + (1 - F)(N - 1), i.e.
    # variance (N - 1)^(k-1) times less for the k ~ 2 crossings: std at least 1.5x
    # below); split_depth = 2, the lanes are split, not chosen, and only (spectral) the
    # wavelengths' RGB round trip of the white constant remains (~1e-2 per pixel,
    # Jakob & Hanika 2019 upsampling): at least 4x below. Both unbiased (5 standard
    # errors over the ball's pixels).
    import mitsuba as mi
    std = {}
    for state in (True, False):
        scene = _diamond_ball(split_depth=split_depth)
        scene.integrator().lane_state = state
        px = np.array(mi.render(scene, spp=64, seed=3))[6:18, 6:18].reshape(-1, 3)
        se = px.std(axis=0) / np.sqrt(len(px))
        assert np.all(np.abs(px.mean(axis=0) - 1.0) < 5 * se + 2e-3), (state, px.mean(axis=0))
        std[state] = px.std(axis=0)
    assert np.all(std[False] > 0.1), std
    assert np.all(std[True] < std[False] / (4 if split_depth else 1.5)), std
    if not mi.is_spectral and split_depth > 0:
        # RGB, the split channels: every chain carries one channel, and what is left is
        # the coin on the continuations past the levels (the escapes are taken out of
        # it, exact). The first coin vertex is the ball's front seen from inside at
        # depth 2, reached with beta <= F (1 - F) <= 1/4; its exit is exact and its
        # internal reflection continues with probability F, weight 1: a sample's
        # error has std <= beta sqrt(F (1 - F)) <= 1/8 (deeper coins: a factor F^2 each,
        # ~3% more), a pixel's over 64 spp <= 1/64: below 0.02 (measured ~0.008).
        assert np.all(std[True] < 0.02), std


def test29_spectral_tree_converges_to_stock_path(variants_rgb_spectral):
    # Same estimand: stock path (a lane redrawn at every dispersive crossing, no tree)
    # and mirror with the lane state and the spectral tree, on a dense flint ball (SF11,
    # 5x BK7's dispersion) in a real HDRI. Block z-test as in test04 (|z| < 5 per 4x4
    # block; path's fireflies make its SE large, mirror's small). Path over K = 24 seeds,
    # mirror over 8: the spread of 8 renders of a heavy-tailed estimator can miss its
    # fireflies and understate its SE (path's seeds 0-7 gave |z| = 6.5 in one block
    # against mirror with stratified pixels, seeds 1000-1007 3.1, K = 24: 2.5).
    scene = _scene({"g": _sphere((0, 0.5, 0), 0.9, {"type": "glass", "eta": "sf11"})}, res=16)
    a = _renders(scene, _integrator("path", max_depth=17), k=24, spp=32)
    b = _renders(scene, _integrator("mirror", max_depth=16, split_depth=2), k=8, spp=8, seed0=100)
    z = _block_z(a, b)
    assert z.max() < 5.0, f"max block z = {z.max():.2f}"


def test30_spectral_tree_same_seed_same_bits(variants_rgb_spectral):
    # The per-lane children are compacted like the others (prefix sums, gathers back
    # up): the same seed gives the same bits, another seed other bits.
    import mitsuba as mi
    scene = _scene({"g": _sphere((0, 0.5, 0), 0.9, {"type": "glass", "eta": "diamond"})}, res=16)
    integ = _integrator("mirror", max_depth=8, split_depth=3)
    a, b, c = (np.array(mi.render(scene, integrator=integ, spp=4, seed=s)) for s in (5, 5, 6))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize("key", ["g.bsdf.cauchy_b", "g.bsdf.cauchy_a", "g.bsdf.B1", "g.bsdf.C2"])
def test31_grad_dispersion_coefficients(variants_rgb_spectral, key):
    # The spectral tree is differentiable in the dispersion coefficients: d(image
    # sum)/d(Cauchy's A or B, Sellmeier's B1, C2) by reverse AD against central
    # differences with the same
    # samples (split_depth = max_depth: every Fresnel choice is both children, so the
    # render is a smooth function of the coefficient for fixed jitter and wavelengths).
    # Smooth environment (test12): Cauchy's B by h = 2e-3, A by 1e-3 change the indices
    # by ~1e-3, truncation error well below 1%; float32 rounding of the image sum
    # (~1e-7 x 1e3 / 1e-3 relative) is ~1e-4: 2% + 1e-3 absolute.
    # Sellmeier (SF11): B1 by 1e-3 (n by ~3e-4), C2 (0.062 um^2) by 1e-3 (n by ~1e-3).
    glass = {"type": "glass", "cauchy_a": 1.6, "cauchy_b": 0.05} if "cauchy" in key else \
        {"type": "glass", "eta": "sf11"}
    scene = _scene({"g": _sphere((0, 0.6, 0), 0.7, glass)},
                   env=_smooth_env(), res=12, integrator="mirror")
    scene.integrator().split_depth = scene.integrator().max_depth = 3
    h = 2e-3 if key.endswith("_b") else 1e-3
    # (reverse mode: the tree's loop runs symbolic; forward mode would run it evaluated)
    ad, fd = _ad_vs_fd(scene, key, 0, h, "reverse", spp=4)
    assert abs(fd) > 1e-2, fd
    assert ad == pytest.approx(fd, rel=0.02, abs=1e-3), (ad, fd)


RGB_SPECTRAL_CHILD = r'''
import sys, numpy as np, mirrorenv, mitsuba as mi
mirrorenv.set_variant(sys.argv[1])
# White above the horizon, dim below: the edge seen through the prism gets fringes.
v = np.linspace(0, 1, 64)[:, None, None] * np.ones((1, 128, 3))
img = ((v < 0.47) + 0.02).astype(np.float32)
scene = mi.load_dict({"type": "scene",
    "integrator": {"type": "mirror", "max_depth": 12, "split_depth": 3},
    "sensor": {"type": "perspective", "fov": 40,
               "to_world": mi.ScalarTransform4f().look_at([0, 0, 3.2], [0, 0, 0], [0, 1, 0]),
               "film": {"type": "hdrfilm", "width": 48, "height": 48, "rfilter": {"type": "box"}}},
    "env": {"type": "envmap", "bitmap": mi.Bitmap(img)},
    "prism": {"type": "ply", "filename": sys.argv[2], "face_normals": True,
              "to_world": mi.ScalarTransform4f().rotate([0, 1, 0], 90),
              "bsdf": {"type": "glass", "eta": "sf11", "dispersion": sys.argv[3]}}})
np.save(sys.argv[4], np.array(mi.render(scene, spp=64, seed=1)))
'''


@pytest.mark.slow
def test32_rgb_dispersion_agrees_with_spectral(tmp_path):
    # An SF11 prism in a white environment, mirror in llvm_ad_rgb (one index per
    # channel, split per channel) and in llvm_ad_spectral (hero wavelengths, split per
    # wavelength), the same paths (E S* L, max_depth 12, split_depth 3): the image mean
    # of each channel agrees to the issue's 2% (measured ~0.1%: the Fresnel terms of
    # the channel-averaged indices, the RGB round trip of white, the wavelength noise of
    # 48 x 48 x 64 samples). The RGB image shows coloured fringes that disappear with
    # dispersion="off" (so the channels really are refracted apart).
    import subprocess
    import sys
    from conftest import REPO, SCENES
    out = {}
    for variant, disp in (("llvm_ad_rgb", "on"), ("llvm_ad_spectral", "on"), ("llvm_ad_rgb", "off")):
        path = tmp_path / f"{variant}_{disp}.npy"
        r = subprocess.run([sys.executable, "-c", RGB_SPECTRAL_CHILD, variant,
                            str(SCENES / "meshes" / "prism.ply"), disp, str(path)],
                           cwd=REPO, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        out[variant, disp] = np.load(path).astype(np.float64)
    rgb, spectral = out["llvm_ad_rgb", "on"], out["llvm_ad_spectral", "on"]
    ratio = spectral.mean(axis=(0, 1)) / rgb.mean(axis=(0, 1))
    assert np.all(np.abs(ratio - 1.0) < 0.02), ratio
    # Channels apart: with dispersion="off" every channel follows one path (spread
    # < 1e-4); on, each its own (the tinted exits, per-channel Fresnel). (The count of
    # pixels spread > 0.05 that stood here counted the coin's per-channel noise, which
    # the spectral tree's escapes took out.)
    assert np.ptp(rgb, axis=2).max() > 0.02, np.ptp(rgb, axis=2).max()
    assert np.ptp(out["llvm_ad_rgb", "off"], axis=2).max() < 1e-4


def test33_pixel_strata_sampler(variant_llvm_ad_spectral):
    # mirrorenv.rendering.dispersion.PixelStrataSampler (mirror's camera samples where a
    # dispersive glass is in the scene): sample j of a pixel's spp lies in sub-pixel
    # stratum j and is uniform there; its wavelength sample is frac(r + j phi), r the
    # pixel's own uniform, so each is uniform on [0, 1) (unbiased) while a pixel's are
    # spread out (circular gaps of a golden-ratio lattice: at most 3 values, the largest
    # < 2.7 / spp; i.i.d. uniforms of 12 samples have a gap above that with probability
    # ~0.9 per pixel). Chi-square (15 dof) of the pooled values in 16 bins below 40
    # (P ~ 5e-4 for a uniform law; seeds fixed: deterministic).
    import mitsuba as mi
    from mirrorenv.rendering.dispersion import PixelStrataSampler
    from mirrorenv.rendering.footprint import strata
    spp, pixels = 12, 2000
    base = mi.load_dict({"type": "independent", "sample_count": spp})
    base.seed(4, pixels * spp)
    s = PixelStrataSampler(base, spp)
    pos, wl = s.next_2d(), s.next_1d()
    later = s.next_1d()                              # later dimensions: the base's own
    pos = np.array(pos).reshape(2, pixels, spp)
    wl = np.array(wl).reshape(pixels, spp)
    nx, ny = strata(spp)
    j = np.arange(spp)
    cell = np.stack([(pos[0] * nx).astype(int), (pos[1] * ny).astype(int)])
    assert np.all(cell[0] == j % nx) and np.all(cell[1] == j // nx)
    frac = np.stack([pos[0] * nx - j % nx, pos[1] * ny - j // nx]).ravel()
    for values in (frac, wl.ravel(), np.array(later)):
        counts = np.histogram(values, bins=16, range=(0, 1))[0]
        expected = len(values) / 16
        assert ((counts - expected) ** 2 / expected).sum() < 40
    gaps = np.diff(np.sort(wl, axis=1), axis=1, append=(np.sort(wl, axis=1)[:, :1] + 1))
    assert np.all(gaps.max(axis=1) < 2.7 / spp)
    assert np.all(wl >= 0) and np.all(wl < 1)


def test34_dispersive_scene_pixels_are_stratified(variant_llvm_ad_spectral):
    # mirror takes its camera samples through PixelStrataSampler where a dispersive
    # glass is in the scene (the hook in sample_rays): a BK7 ball in the courtyard
    # HDRI at 16 spp has a per-pixel variance over seeds of ~0.23x that of i.i.d.
    # samples (pixel_strata = False; measured 0.021 against 0.095): below 0.5 (the
    # variance is a mean over 768 pixel channels of 8 seeds each, its relative error
    # ~10%); and the two are the same image (block z < 5, as in test29: unbiased).
    scene = _scene({"g": _sphere((0, 0.5, 0), 0.9, {"type": "glass", "eta": "bk7"})}, res=16)
    integ = _integrator("mirror", max_depth=8, split_depth=2)
    out = {}
    for on in (True, False):
        integ.pixel_strata = on
        out[on] = _renders(scene, integ, k=8, spp=16, seed0=20)
    var = {on: out[on].var(axis=0, ddof=1).mean() for on in out}
    assert var[True] < 0.5 * var[False], var
    assert _block_z(out[True], out[False]).max() < 5.0


def test35_split_levels_count_forks(variant_llvm_ad_rgb):
    # The tree's levels are forks (vertices with two children), not depth: rays that
    # meet a mirror floor first (one child) and then a glass pane (two children, both
    # escaping) fork once, so split_depth = 1 splits that fork, and nothing random is
    # left: two seeds give the same radiance (1e-6 relative, the same operations). When
    # the levels counted depth the floor spent the one level and the pane was a coin
    # (the control, split_depth = 0, varies with the seed).
    import mitsuba as mi
    from mirrorenv.rendering.tracing import trace
    pane = {"type": "rectangle", "bsdf": GLASS,                  # the plane z = 0, |x|, |y| < 2
            "to_world": mi.ScalarTransform4f().scale(2.0)}
    scene = _scene({"floor": _plane(0.0, 3.0, MIRROR), "pane": pane}, res=8)
    x = np.linspace(-0.5, 0.5, 16)
    o = np.stack([x, np.full_like(x, 1.0), np.full_like(x, 3.0)], axis=1)
    d = np.stack([np.zeros_like(x), np.full_like(x, -1.0), np.full_like(x, -1.5)], axis=1)
    # (floor at z = 1.5, then the pane at y = 1: two bounces, the pane's children escape)
    L0, b0 = trace(scene, o, d, max_depth=4, split_depth=1, seed=0)
    L1, _ = trace(scene, o, d, max_depth=4, split_depth=1, seed=1)
    assert np.all(b0 == 2)
    assert np.abs(L0 - L1).max() <= 1e-6 * np.abs(L0).max()
    C = [trace(scene, o, d, max_depth=4, split_depth=0, seed=s)[0] for s in range(4)]
    assert max(np.abs(c - C[0]).max() for c in C[1:]) > 1e-2 * np.abs(C[0]).max()


def test36_main_branch_splits_below_the_levels(variant_llvm_ad_rgb):
    # Below split_depth the main branch (throughput >= MAIN_SPLIT_MIN) splits its forks
    # on: the lighter child is followed as a chain with the coin, the heavier waits and
    # splits again. Rays through a glass pane A (fork 1) meet a tilted pane B (fork 2)
    # whose two children escape: with split_depth = 1, fork 1 is the tree's level and
    # fork 2 the main branch's split, so nothing random is left. Two seeds agree, and
    # equal the tree that splits both forks in its levels (split_depth = 2: the same
    # weights, 1e-5 relative); without the main branch (the coin at fork 2) the seeds
    # differ.
    import drjit as dr
    import mitsuba as mi
    T = mi.ScalarTransform4f
    a = {"type": "rectangle", "bsdf": GLASS, "to_world": T().scale(2.0)}          # z = 0
    b = {"type": "rectangle", "bsdf": GLASS,                                       # normal (0, 1, 1)
         "to_world": T().translate([0, 0, -2.0]) @ T().rotate([1, 0, 0], -45) @ T().scale(2.0)}
    scene = _scene({"a": a, "b": b}, res=8)
    x = np.linspace(-0.5, 0.5, 16)
    n = len(x)
    ray = mi.Ray3f(mi.Point3f(mi.Float(x), mi.Float(np.full(n, 0.5)), mi.Float(np.full(n, 3.0))),
                   dr.normalize(mi.Vector3f(0.0, -0.2, -1.0)))

    def radiance(seed, split_depth, main=True):
        integ = _integrator("mirror", max_depth=6, split_depth=split_depth)
        integ.main_splits = main
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(seed, n)
        with dr.suspend_grad():
            L, _, bounces = integ.trace(scene, sampler, mi.Ray3f(ray), primal=True)
        return np.array(L).T, np.array(bounces)

    L0, bounces = radiance(0, 1)
    L1, _ = radiance(1, 1)
    assert np.all(bounces == 2)                     # A, then B, then the environment
    assert np.abs(L0 - L1).max() <= 1e-6 * np.abs(L0).max()
    tree, _ = radiance(0, 2)
    assert np.allclose(L0, tree, rtol=1e-5, atol=1e-6), np.abs(L0 - tree).max()
    C = [radiance(s, 1, main=False)[0] for s in range(4)]
    assert max(np.abs(c - C[0]).max() for c in C[1:]) > 1e-2 * np.abs(C[0]).max()
