"""Ray footprints (mirrorenv/rendering/footprint.py) against finite differences of real
rays: neighbouring rays are traced through Mitsuba's shapes and BSDFs (a mirror sphere,
a glass sphere, a flat mirror, a mesh with smooth vertex normals), and the differences
of their escaped directions are compared with the transferred differentials.

Step and tolerance: the neighbours are ``h = 1e-3`` (scene units / radians) away. The
central difference then differs from the derivative by O(h^2) relative to the
curvature scale (~1e-6 on unit spheres), and float32 directions (~1e-7 over 2h) add
~1e-4 relative; 1e-2 relative leaves room for both, and a wrong term of
Igehy's formulas (a missing ``dn/du``, a sign) is off by O(1)."""

from __future__ import annotations

import numpy as np
import pytest

H = 1e-3
RTOL = 1e-2


def _rays(n=24, seed=1, spread=0.35, origin=(0.0, 0.0, 4.0)):
    """``n`` rays from ``origin`` towards -z, directions jittered over ``spread``, and a
    random origin and direction change per axis (scaled by ``H`` at use)."""
    rng = np.random.default_rng(seed)
    o = np.tile(np.array(origin, np.float64), (n, 1))
    d = np.column_stack([rng.uniform(-spread, spread, (n, 2)), -np.ones(n)])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dirs = [rng.normal(size=(n, 3)) * 0.5 for _ in range(4)]    # dp_dx, dp_dy, dd_dx, dd_dy
    for k in (2, 3):        # a direction change is tangent to the unit sphere
        dirs[k] -= np.sum(dirs[k] * d, axis=1, keepdims=True) * d
    return o, d, dirs


def _vec(a):
    import mitsuba as mi
    return mi.Vector3f(*[np.ascontiguousarray(a[:, i], np.float32) for i in range(3)])


def _np(v):
    return np.stack([np.array(v[i]) for i in range(3)], axis=1).astype(np.float64)


def _chain(scene, o, d, lobe, steps, fp=None):
    """Follow ``steps`` delta vertices (``lobe``: 'r' reflection, 't' transmission)
    from rays ``o + t d`` with Mitsuba's intersection and BSDF sampling; carry ``fp``
    with footprint.through_vertex if given. Returns the escaped direction, the
    footprint and a mask of lanes that hit at every step and escaped after."""
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering import footprint as fpm
    flags = mi.BSDFFlags.DeltaReflection if lobe == "r" else mi.BSDFFlags.DeltaTransmission
    ctx = mi.BSDFContext(mi.TransportMode.Radiance, +flags)
    surfaces = fpm.Surfaces(scene)
    ray = mi.Ray3f(mi.Point3f(_vec(o)), _vec(d))
    ok = dr.full(mi.Bool, True, len(o))
    prims = []
    for _ in range(steps):
        si = scene.ray_intersect(ray)
        ok &= si.is_valid()
        bs, w = si.bsdf().sample(ctx, si, 0.5, mi.Point2f(0.5), ok)
        ok &= (bs.pdf > 0) & dr.any(w != 0)
        wo = si.to_world(bs.wo)
        if fp is not None:
            fp = fpm.through_vertex(surfaces, si, ray.d, fp, wo, bs.eta, ok)
        prims.append(np.array(si.prim_index))
        ray = si.spawn_ray(wo)
    ok &= ~scene.ray_intersect(ray).is_valid()
    return _np(ray.d), fp, np.array(ok), np.array(prims)


def _check(scene, lobe, steps, origin=(0.0, 0.0, 4.0), spread=0.35, min_lanes=8):
    """Finite differences of the escaped direction against the carried footprint, per
    image axis. Returns the number of lanes compared."""
    o, d, (dpx, dpy, ddx, ddy) = _rays(origin=origin, spread=spread)
    fp0 = tuple(_vec(a) for a in (dpx, dpy, ddx, ddy))
    d_out, fp, ok, prims = _chain(scene, o, d, lobe, steps, fp0)
    n_cmp = 0
    for axis, (dp, dd) in enumerate(((dpx, ddx), (dpy, ddy))):
        # Central differences: O(h^2) from the curvature.
        nb = []
        for sgn in (1.0, -1.0):
            d2 = d + sgn * H * dd
            d2 /= np.linalg.norm(d2, axis=1, keepdims=True)
            nb.append(_chain(scene, o + sgn * H * dp, d2, lobe, steps))
        # Same triangles (a mesh's normal derivative jumps across an edge).
        same = ok & nb[0][2] & nb[1][2] & np.all(prims == nb[0][3], axis=0) \
            & np.all(prims == nb[1][3], axis=0)
        fd = (nb[0][0] - nb[1][0]) / (2 * H)
        carried = _np(fp[2 + axis])
        err = np.linalg.norm(fd - carried, axis=1)
        scale = np.maximum(np.linalg.norm(fd, axis=1), 1e-3)
        assert same.sum() >= min_lanes, f"only {same.sum()} lanes to compare"
        bad = same & (err > RTOL * scale)
        assert not bad.any(), (f"axis {'xy'[axis]}: relative error up to "
                               f"{(err / scale)[same].max():.3g}")
        n_cmp += int(same.sum())
    return n_cmp


def _sphere(bsdf, radius=1.0, center=(0.0, 0.0, 0.0)):
    return {"type": "sphere", "center": list(center), "radius": radius, "bsdf": bsdf}


def _scene(**shapes):
    import mitsuba as mi
    return mi.load_dict({"type": "scene", **shapes})


MIRROR = {"type": "conductor"}
GLASS = {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0}


def test01_camera_footprint_is_one_pixel_and_scaled(variant_llvm_ad_rgb):
    """Mitsuba's neighbouring camera rays are one pixel away: the differences equal the
    change of ``sample_ray`` over one pixel (a perspective camera is smooth, so the
    difference and the derivative agree to O(pixel^2)); scaled per axis to the
    sample's stratum (1/sqrt(spp) for square spp, 1/4 x 1/2 for 8 strata of 4 x 2, no
    floor); a plain ray has none."""
    import mitsuba as mi
    from mirrorenv.rendering import footprint as fpm
    res = 64
    sensor = mi.load_dict({"type": "perspective", "fov": 40,
                           "film": {"type": "hdrfilm", "width": res, "height": res}})
    uv = mi.Point2f([0.3, 0.71], [0.52, 0.2])
    ray, _ = sensor.sample_ray_differential(0.0, 0.5, uv, mi.Point2f(0.5))
    fp = fpm.camera_footprint(ray, spp=1)
    ray_x, _ = sensor.sample_ray(0.0, 0.5, uv + mi.Point2f(1.0 / res, 0.0), mi.Point2f(0.5))
    ray_y, _ = sensor.sample_ray(0.0, 0.5, uv + mi.Point2f(0.0, 1.0 / res), mi.Point2f(0.5))
    # float32 directions: differences of ~1/64 rad are good to ~1e-5 absolute.
    assert np.allclose(_np(fp[2]), _np(ray_x.d) - _np(ray.d), atol=2e-5)
    assert np.allclose(_np(fp[3]), _np(ray_y.d) - _np(ray.d), atol=2e-5)
    assert np.abs(_np(fp[2])).max() > 1e-2            # a real pixel step (40 deg / 64)
    fp16 = fpm.camera_footprint(ray, spp=16)
    assert np.allclose(_np(fp16[2]), _np(fp[2]) / 4.0, rtol=1e-6)
    fp8 = fpm.camera_footprint(ray, spp=8)
    assert np.allclose(_np(fp8[2]), _np(fp[2]) / 4.0, rtol=1e-6)
    assert np.allclose(_np(fp8[3]), _np(fp[3]) / 2.0, rtol=1e-6)
    assert fpm.strata(8) == (4, 2) and fpm.strata(7) == (7, 1) and fpm.strata(1) == (1, 1)
    assert fpm.stratum_size(4096) == (1 / 64, 1 / 64) and fpm.stratum_size(1) == (1.0, 1.0)
    assert fpm.camera_footprint(mi.Ray3f(ray), spp=1) is None


def test02_mirror_sphere(variant_llvm_ad_rgb):
    """One reflection off a mirror sphere (analytic dn/dp = (I - n n^T) / R)."""
    _check(_scene(ball=_sphere(MIRROR, radius=1.3, center=(0.1, -0.1, 0.0))), "r", 1)


def test03_glass_sphere_two_refractions(variant_llvm_ad_rgb):
    """In through one interface and out of the other (Igehy's refraction twice, the
    second from inside with mu = 1.5 and the flipped normal)."""
    _check(_scene(ball=_sphere(GLASS)), "t", 2, spread=0.2)


def test04_glass_sphere_internal_reflection(variant_llvm_ad_rgb):
    """Refraction in, one internal reflection, refraction out: transmission and
    reflection transfers chained, with transfer over the chord in between."""
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering import footprint as fpm
    scene = _scene(ball=_sphere(GLASS))
    o, d, dirs = _rays(spread=0.2)
    lobes = (mi.BSDFFlags.DeltaTransmission, mi.BSDFFlags.DeltaReflection,
             mi.BSDFFlags.DeltaTransmission)

    def run(o, d, fp):
        surfaces = fpm.Surfaces(scene)
        ray = mi.Ray3f(mi.Point3f(_vec(o)), _vec(d))
        ok = dr.full(mi.Bool, True, len(o))
        for lobe in lobes:
            si = scene.ray_intersect(ray)
            ctx = mi.BSDFContext(mi.TransportMode.Radiance, +lobe)
            bs, w = si.bsdf().sample(ctx, si, 0.5, mi.Point2f(0.5), ok & si.is_valid())
            ok &= si.is_valid() & (bs.pdf > 0) & dr.any(w != 0)
            wo = si.to_world(bs.wo)
            if fp is not None:
                fp = fpm.through_vertex(surfaces, si, ray.d, fp, wo, bs.eta, ok)
            ray = si.spawn_ray(wo)
        return _np(ray.d), fp, np.array(ok)

    d0, fp, ok = run(o, d, tuple(_vec(a) for a in dirs))
    for axis in range(2):
        nb = []
        for sgn in (1.0, -1.0):
            d2 = d + sgn * H * dirs[2 + axis]
            d2 /= np.linalg.norm(d2, axis=1, keepdims=True)
            nb.append(run(o + sgn * H * dirs[axis], d2, None))
        m = ok & nb[0][2] & nb[1][2]
        assert m.sum() >= 8
        fd, carried = (nb[0][0] - nb[1][0]) / (2 * H), _np(fp[2 + axis])
        err = np.linalg.norm(fd - carried, axis=1) / np.maximum(np.linalg.norm(fd, axis=1), 1e-3)
        assert err[m].max() < RTOL, err[m].max()


def test05_flat_mirror(variant_llvm_ad_rgb):
    """A flat mirror (rectangle): dn/dp = 0, so the reflected direction's change is the
    reflected direction change (an origin change does not turn the ray)."""
    import mitsuba as mi
    scene = _scene(plane={"type": "rectangle", "bsdf": MIRROR,
                          "to_world": mi.ScalarTransform4f().scale(3.0)
                          @ mi.ScalarTransform4f().rotate([1, 0, 0], 20.0)})
    _check(scene, "r", 1)


def test06_smooth_normal_mesh(variant_llvm_ad_rgb):
    """A coarse mesh sphere with interpolated vertex normals: the shading normal turns
    within each flat triangle, which only the differentiated interpolation (with the
    normalisation) captures; the geometric transfer uses the flat face."""
    import mitsuba as mi
    from mirrorenv.geometry.shapes import revolve
    a = np.linspace(-np.pi / 2, np.pi / 2, 9)
    mesh = revolve(np.column_stack([np.cos(a), np.sin(a)]), segments=12)
    m = mesh.to_mitsuba("ball", bsdf=mi.load_dict(MIRROR))
    scene = mi.load_dict({"type": "scene", "ball": m})
    n = _check(scene, "r", 1, min_lanes=6)
    # The normal's turn matters: without it (as on a flat face) the result is far off.
    assert n >= 12


def test07_normal_derivative_matters(variant_llvm_ad_rgb):
    """The test above can fail: on the mirror sphere, dropping dn/du (treating it as
    flat) misses the sphere's divergence by O(1)."""
    import mitsuba as mi
    from mirrorenv.rendering import footprint as fpm
    scene = _scene(ball=_sphere(MIRROR))
    o, d, dirs = _rays()
    fp0 = tuple(_vec(a) for a in dirs)
    _, fp, ok, _ = _chain(scene, o, d, "r", 1, fp0)
    flat = fpm.Surfaces(scene)
    flat.spheres = []
    si = scene.ray_intersect(mi.Ray3f(mi.Point3f(_vec(o)), _vec(d)))
    bs, _ = si.bsdf().sample(mi.BSDFContext(), si, 0.5, mi.Point2f(0.5))
    fp_flat = fpm.through_vertex(flat, si, _vec(d), fp0, si.to_world(bs.wo), bs.eta, si.is_valid())
    diff = np.linalg.norm(_np(fp[2]) - _np(fp_flat[2]), axis=1)[ok]
    assert np.median(diff / np.linalg.norm(_np(fp[2]), axis=1)[ok]) > 0.3


def test08_environment_radiance_falls_back_to_point_eval(variant_llvm_ad_rgb):
    """Stock ``envmap`` has no eval_footprint: the point lookup, bit for bit."""
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering import footprint as fpm
    env = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(
        np.random.default_rng(0).uniform(size=(8, 16, 3)).astype(np.float32))})
    o, d, dirs = _rays()
    dv = _vec(d)
    a = fpm.environment_radiance(env, dv, _vec(dirs[2]), _vec(dirs[3]), mi.Ray3f().wavelengths, True)
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi, si.t = -dv, dr.inf
    b = env.eval(si)
    assert np.array_equal(np.array(a), np.array(b))
    assert not fpm.wants_footprint("footprint", env)


def test09_filter_property(variant_llvm_ad_rgb):
    """``filter`` is read once, with an error naming it."""
    import mitsuba as mi
    from mirrorenv.runtime.errors import MirrorenvError
    for name in ("mirror", "envmapping"):
        assert "filter=none" in str(mi.load_dict({"type": name, "filter": "none"}))
        with pytest.raises(Exception, match="filter: unknown value 'box'"):
            mi.load_dict({"type": name, "filter": "box"})
    assert MirrorenvError


# ------------------------------------------------------------------------------------
# Through the integrators: a probe environment whose lookups return directions
# ------------------------------------------------------------------------------------

def _register_probe():
    """``footprint_probe``: an environment emitter (mirrorenv's base) whose point eval
    returns the escaped direction ``d`` as RGB and whose ``eval_footprint`` returns the
    ``x`` (``axis=0``) or ``y`` (``axis=1``) direction differential it was handed, or
    (``one=True``) 1 for both, so that a render's radiance is the throughput. Linear in
    what the integrator hands it: ``L = beta * d`` and ``L = beta * dd_du``."""
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering import envemitter

    class Probe(envemitter.environment_emitter()):
        FORM = "cube"

        def __init__(self, props):
            self.axis = props.get("axis", 0)
            self.one = props.get("one", False)
            super().__init__(props)

        def eval(self, si, active=True):
            return dr.select(active, mi.Spectrum(1.0) if self.one else mi.Spectrum(-si.wi), 0.0)

        def eval_footprint(self, d_world, dd_dx, dd_dy, active=True, wavelengths=None):
            return mi.Spectrum(1.0) if self.one else mi.Spectrum((dd_dx, dd_dy)[self.axis])

    mi.register_emitter("footprint_probe", lambda props: Probe(props))
    return mi.TensorXf(np.zeros((6, 2, 2, 3), np.float32))


def _probe_scene(shapes, **probe):
    import mitsuba as mi
    data = _register_probe()
    return mi.load_dict({"type": "scene", "env": {"type": "footprint_probe", "data": data, **probe},
                         **shapes})


def _integrator_rays(o, d, dirs, h):
    """Rays with hand-made differentials: neighbours at ``h`` times the change."""
    import mitsuba as mi
    ray = mi.RayDifferential3f(mi.Ray3f(mi.Point3f(_vec(o)), _vec(d)))
    nx, ny = d + h * dirs[2], d + h * dirs[3]
    ray.o_x, ray.o_y = mi.Point3f(_vec(o + h * dirs[0])), mi.Point3f(_vec(o + h * dirs[1]))
    ray.d_x = _vec(nx / np.linalg.norm(nx, axis=1, keepdims=True))
    ray.d_y = _vec(ny / np.linalg.norm(ny, axis=1, keepdims=True))
    ray.has_differentials = True
    return ray


@pytest.mark.slow          # ~10-25 s each on 2 shared cores (seven renders' kernels)
@pytest.mark.parametrize("integrator, props, primal", [
    ("mirror", {}, False),                       # the ray tree, environment in the loop
    ("mirror", {"split_depth": 0}, True),        # single chains, environment after it
    ("envmapping", {}, False)], ids=["mirror-tree", "mirror-chain", "envmapping"])
def test10_integrators_carry_footprints(variant_llvm_ad_rgb, integrator, props, primal):
    """What reaches the emitter's eval_footprint after ``mirror``'s chains and tree, and
    after ``envmapping``'s one bounce, equals the finite difference of the escaped
    directions of neighbouring rays traced by the same integrator (probe emitter above).
    A mirror sphere, a flat mirror and a glass sphere that only transmits
    (``specular_reflectance`` 0, so that every path is one chain: in through one
    interface, out of the other for ``mirror``; ``envmapping`` stops at the first).
    Weighted by the throughput ``beta``: dividing by the ``one`` probe's image leaves
    the direction. Same step and tolerance as above (the integrator's ray offsets,
    ~1e-4 scene units, are the same for the neighbours and cancel)."""
    import drjit as dr
    import mitsuba as mi
    shapes = {"mirror_ball": _sphere(MIRROR, radius=0.8, center=(-1.0, 0.0, 0.0)),
              "glass_ball": _sphere(dict(GLASS, specular_reflectance=0.0), radius=0.8,
                                    center=(1.0, 0.0, 0.0)),
              "floor": {"type": "rectangle", "bsdf": MIRROR,
                        "to_world": mi.ScalarTransform4f().translate([0, -1.0, 0])
                        @ mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(3.0)}}
    o, d, dirs = _rays(n=64, spread=0.45)

    def run(o, d, **probe):
        scene = _probe_scene(shapes, **probe)
        integ = mi.load_dict({"type": integrator, **props})
        integ.footprint_spp = 1
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(0, len(o))
        ray = _integrator_rays(o, d, dirs, H) if "axis" in probe else mi.Ray3f(
            mi.Point3f(_vec(o)), _vec(d))
        with dr.suspend_grad():
            L, valid, bounces = integ.trace(scene, sampler, ray, primal=primal)
        return _np(L), np.array(bounces)

    # The throughput is grey here (a perfect mirror's 1, a dielectric's scalar weight),
    # so with |d| = 1 it is the norm of the direction probe's radiance.
    L, bounces = run(o, d)
    beta = np.linalg.norm(L, axis=1)
    ok = beta > 1e-3
    assert (ok & (bounces > 0)).sum() >= 24        # most rays meet a mirror or the glass
    for axis in range(2):
        # (the neighbours are H away: the differences are H times the derivatives)
        carried = run(o, d, axis=axis)[0] / np.where(ok, beta, 1.0)[:, None] / H
        nb = []
        for sgn in (1.0, -1.0):
            d2 = d + sgn * H * dirs[2 + axis]
            d2 /= np.linalg.norm(d2, axis=1, keepdims=True)
            L2, b2 = run(o + sgn * H * dirs[axis], d2)
            w2 = np.linalg.norm(L2, axis=1)
            nb.append((L2 / np.where(w2 > 1e-3, w2, 1.0)[:, None], b2 == bounces, w2 > 1e-3))
        same = ok & nb[0][1] & nb[1][1] & nb[0][2] & nb[1][2]
        fd = (nb[0][0] - nb[1][0]) / (2 * H)
        err = np.linalg.norm(fd - carried, axis=1)
        assert same.sum() >= 40
        # Paths of several mirror bounces magnify ~50x: the neglected O(h^2) terms of
        # the central difference then grow like h |fd| (relative), hence the allowance.
        tol = RTOL * np.maximum(np.linalg.norm(fd, axis=1), 1e-3) + H * np.linalg.norm(fd, axis=1) ** 2
        assert np.all((err < tol)[same]), (axis, (err / tol)[same].max())


# ------------------------------------------------------------------------------------
# filter="none": the bits of before
# ------------------------------------------------------------------------------------

#: The integrators as last changed before footprints (h25's ray tree, merged): "today's
#: code path". Update it when a later change to the integrators' point path is merged.
#: The integrators just before footprints joined them: h19's (the ray tree with dispersion),
#: merged into main together with the footprints.
BASE_COMMIT = "84d05dcb5b26179b0dcff4f12efff002df416528"
#: The ray tree's point path as last changed (issue 24, session 6: the levels count
#: forks in every tree, not depth, and below them the main branch splits on; before,
#: issue 25's ee6759a: the coin below split_depth picks one of the two one-lobe
#: samples). Each a different sample stream, the same expectation: test_mirror checks
#: the tree against stock path (test04, test19), Whitted's recursion (test21) and a
#: tree that splits every fork (test34).
TREE_BASE_COMMIT = "c5b1f1e0bb8f6b6ba2825f34b80c95e37d302b0f"


def _base_integrator(name, commit=BASE_COMMIT):
    """The ``name`` integrator class as of ``commit``, read from git (the test
    is skipped outside a git checkout that has it)."""
    import subprocess
    import types
    from pathlib import Path
    repo = Path(__file__).resolve().parents[1]
    try:
        src = subprocess.run(["git", "show", f"{commit}:plugins/integrators/{name}.py"],
                             cwd=repo, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip(f"git history with {commit[:7]} not available")
    import sys
    # lighting.prepare_environment (then an alias of scene.environment()) is gone since
    # issue 22: read the old source with its body inlined.
    src = src.replace(", prepare_environment,", ",").replace("prepare_environment(scene)",
                                                              "scene.environment()")
    module = types.ModuleType(f"base_{name}")
    sys.modules[module.__name__] = module      # (dataclass type hints resolve through it)
    exec(compile(src, f"{commit[:7]}:{name}.py", "exec"), module.__dict__)
    return module


@pytest.mark.parametrize("integrator, props", [
    ("mirror", {}), ("mirror", {"split_depth": 0}), ("envmapping", {}),
    ("envmapping", {"lookup": "vertex"})],
    ids=["mirror-tree", "mirror-chain", "envmapping", "envmapping-vertex"])
def test11_filter_none_is_the_old_code_path(variant_llvm_ad_rgb, integrator, props):
    """A seed-fixed render with ``filter="none"`` has the same bits as the same render
    by the integrator of before footprints (its source from git), on mirrors, glass, a
    smooth mesh and a diffuse floor in a mirrorenv cube map (an emitter footprints
    apply to once it has ``eval_footprint``). Also ``filter="footprint"`` on stock
    ``envmap`` (no ``eval_footprint``): the point path, bit for bit."""
    import mitsuba as mi
    from mirrorenv.geometry.shapes import revolve
    tree = integrator == "mirror" and props.get("split_depth", 1) > 0
    old = _base_integrator(integrator, TREE_BASE_COMMIT if tree else BASE_COMMIT)
    cls = old.MirrorIntegrator if integrator == "mirror" else old.EnvMappingIntegrator
    a = np.linspace(-np.pi / 2, np.pi / 2, 7)
    mesh = revolve(np.column_stack([0.5 * np.cos(a), 0.5 * np.sin(a)]), segments=10)
    rng = np.random.default_rng(3)
    cube = {"type": "cubemap", "data": mi.TensorXf(rng.uniform(0, 2, (6, 8, 8, 3)).astype(np.float32))}
    stock = {"type": "envmap", "bitmap": mi.Bitmap(rng.uniform(0, 2, (8, 16, 3)).astype(np.float32))}

    def scene(env):
        return mi.load_dict({
            "type": "scene", "env": env,
            "sensor": {"type": "perspective", "fov": 50, "to_world": mi.ScalarTransform4f().look_at(
                [0, 0.5, 4], [0, 0, 0], [0, 1, 0]),
                "film": {"type": "hdrfilm", "width": 16, "height": 12, "rfilter": {"type": "box"}}},
            "mirror": _sphere(MIRROR, radius=0.6, center=(-0.9, 0, 0)),
            "glass": _sphere(GLASS, radius=0.6, center=(0.5, 0, 0.3)),
            "ball": mesh.to_mitsuba("ball", bsdf=mi.load_dict(MIRROR)),
            "floor": {"type": "rectangle", "bsdf": {"type": "diffuse"},
                      "to_world": mi.ScalarTransform4f().translate([0, -0.6, 0])
                      @ mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(3.0)}})

    s = scene(cube)
    # (the tree's base has footprints: told filter="none" too)
    before = np.array(mi.render(s, integrator=cls(_props({**props, "filter": "none"} if tree else props)),
                                spp=3, seed=7))
    now = np.array(mi.render(s, integrator=mi.load_dict({"type": integrator, "filter": "none",
                                                         **props}), spp=3, seed=7))
    assert np.isfinite(before).all() and before.max() > 0.1
    assert np.array_equal(before, now)
    s = scene(stock)
    before = np.array(mi.render(s, integrator=cls(_props(props)), spp=3, seed=7))
    now = np.array(mi.render(s, integrator=mi.load_dict({"type": integrator, **props}), spp=3, seed=7))
    assert np.array_equal(before, now)


def _props(d):
    import mitsuba as mi
    p = mi.Properties()
    for k, v in d.items():
        p[k] = v
    return p


def test12_flat_meshes_skip_the_mesh_derivative(variant_llvm_ad_rgb):
    """Mitsuba's ``rectangle`` is a mesh whose faces have three equal vertex normals:
    :class:`~mirrorenv.rendering.footprint.Surfaces` leaves it out (its normal
    derivative is exactly zero; tracing it cost ~150 ops per pixel axis), and the
    footprint through it is the one of the mesh derivative itself (to signed zeros);
    a mesh with interpolated normals is kept."""
    import mitsuba as mi
    from mirrorenv.geometry.shapes import revolve
    from mirrorenv.rendering import footprint as fpm
    scene = _scene(plane={"type": "rectangle", "bsdf": MIRROR,
                          "to_world": mi.ScalarTransform4f().scale(3.0)
                          @ mi.ScalarTransform4f().rotate([1, 0, 0], 20.0)})
    plane = scene.shapes()[0]
    assert plane.is_mesh() and plane.has_vertex_normals()
    surfaces = fpm.Surfaces(scene)
    assert surfaces.meshes == []
    o, d, dirs = _rays()
    fp0 = tuple(_vec(a) for a in dirs)
    si = scene.ray_intersect(mi.Ray3f(mi.Point3f(_vec(o)), _vec(d)))
    bs, _ = si.bsdf().sample(mi.BSDFContext(), si, 0.5, mi.Point2f(0.5))
    args = (si, _vec(d), fp0, si.to_world(bs.wo), bs.eta, si.is_valid())
    full = fpm.Surfaces(scene)
    full.meshes = [plane]
    for a, b in zip(fpm.through_vertex(surfaces, *args), fpm.through_vertex(full, *args)):
        np.testing.assert_array_equal(_np(a), _np(b))
    a = np.linspace(-np.pi / 2, np.pi / 2, 9)
    ball = revolve(np.column_stack([np.cos(a), np.sin(a)]), segments=12)
    smooth = mi.load_dict({"type": "scene", "ball": ball.to_mitsuba("ball", bsdf=mi.load_dict(MIRROR))})
    assert len(fpm.Surfaces(smooth).meshes) == 1


@pytest.mark.parametrize("integrator", ["mirror", "envmapping"])
def test13_filtered_camera_samples_sit_at_strata_centres(variant_llvm_ad_rgb, integrator):
    """With ``filter="footprint"`` and an emitter that filters, sample ``j`` of a pixel
    at ``spp`` samples goes through the centre of stratum ``j`` of the ``nx x ny`` grid
    (``footprint.strata``; at 1 spp the pixel centre, as a rasterizer samples), and a
    render in passes continues the grid from ``footprint_first``; ``filter="none"``
    and stock ``envmap`` keep Mitsuba's jittered positions. The ray's direction is
    compared with ``sample_ray`` at the expected film point (float32 directions of a
    40-degree, 8-pixel camera: equal to ~1e-6)."""
    import mitsuba as mi
    from mirrorenv.rendering import footprint as fpm
    w, h = 8, 6
    cube = {"type": "cubemap", "data": mi.TensorXf(np.ones((6, 4, 4, 3), np.float32))}
    stock = {"type": "envmap", "bitmap": mi.Bitmap(np.ones((4, 8, 3), np.float32))}

    def rays(env, spp, first=0, **props):
        scene = mi.load_dict({"type": "scene", "env": env, "sensor": {
            "type": "perspective", "fov": 40,
            "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"}}}})
        integ = mi.load_dict({"type": integrator, **props})
        integ.footprint_spp, integ.footprint_first = (8, first) if first else (None, 0)
        sensor = scene.sensors()[0]
        sampler, spp = integ.prepare(sensor, 3, spp)
        ray, _, _ = integ.sample_rays(scene, sensor, sampler)
        return sensor, _np(ray.d)

    def expected(sensor, spp, total=None, first=0):
        total = total or spp
        nx, ny = fpm.strata(total)
        i = np.arange(w * h * spp)
        pix, j = i // spp, (i % spp + first) % total
        x = (pix % w + (j % nx + 0.5) / nx) / w
        y = (pix // w + (j // nx + 0.5) / ny) / h
        r, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(x.astype(np.float32), y.astype(np.float32)),
                                 mi.Point2f(0.5))
        return _np(r.d)

    for spp in (1, 4, 8):
        sensor, d = rays(cube, spp)
        np.testing.assert_allclose(d, expected(sensor, spp), atol=2e-6)
        # jittered: not at the centres
        for env, props in ((cube, {"filter": "none"}), (stock, {})):
            sensor, d = rays(env, spp, **props)
            assert np.abs(d - expected(sensor, spp)).max() > 1e-3
    # the second pass (4 samples) of an 8-spp render: strata 4..7 of 4 x 2
    sensor, d = rays(cube, 4, first=4)
    np.testing.assert_allclose(d, expected(sensor, 4, total=8, first=4), atol=2e-6)


def test14_filtered_estimate_tends_to_the_unfiltered_one(variant_llvm_ad_rgb):
    """``envmapping`` on a mirror ball in a random (detailed) cube map: with the strata
    shrinking as spp grows, the filtered image's RMSE against a 4096-spp point
    reference falls at every step 1 -> 4 -> 16 -> 64 and at 256 spp reaches the
    reference's own noise (measured from its two halves; 3x allows for the float32
    sums and the filter's bias left at 1/16 px strata, ~0.005 vs 0.005 measured),
    below that of 256 point samples; image means within 0.5% (the filter keeps
    means; Monte Carlo error of the mean ~0.1% here)."""
    import mitsuba as mi
    rng = np.random.default_rng(5)
    faces = rng.uniform(0, 2, (6, 32, 32, 3)).astype(np.float32)
    sc = mi.load_dict({
        "type": "scene", "env": {"type": "cubemap", "data": mi.TensorXf(faces)},
        "sensor": {"type": "perspective", "fov": 30,
                   "to_world": mi.ScalarTransform4f().look_at([0, 0, 4], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 24, "height": 24, "rfilter": {"type": "box"}}},
        "ball": _sphere(MIRROR, radius=1.0, center=(0.0, 0.0, 0.0))})

    def render(filter_, spp, seed):
        integ = mi.load_dict({"type": "envmapping", "filter": filter_})
        return np.array(mi.render(sc, integrator=integ, spp=spp, seed=seed), np.float64)

    halves = [np.mean([render("none", 1024, s + 4 * h) for s in range(2)], axis=0) for h in range(2)]
    ref = (halves[0] + halves[1]) / 2
    noise = np.sqrt(np.mean((halves[0] - halves[1]) ** 2)) / 2

    def rmse(x):
        return np.sqrt(np.mean((x - ref) ** 2))
    err = []
    for spp in (1, 4, 16, 64, 256):
        img = render("footprint", spp, 1)
        err.append(rmse(img))
        assert abs(img.mean() / ref.mean() - 1.0) < 5e-3, spp
    assert all(a > b for a, b in zip(err, err[1:-1])), err
    assert err[-1] < 3.0 * noise, (err, noise)
    assert err[-1] < 0.5 * rmse(render("none", 256, 1)), err


def test15_passes_continue_the_strata(variant_llvm_ad_rgb):
    """A render in passes (``renderer._render_passes``, told the pixel count of a large
    film so that 8 spp go in 3 passes of 3, 3, 2) covers the same 8 strata as one pass:
    ``envmapping``'s filtered render of mirrors and glass is deterministic given the
    camera samples (both lobes looked up), so the two images agree to float32 sums
    (1e-5 relative); the passes as independent 3-spp grids would not (asserted: the
    first pass alone is far off)."""
    import mitsuba as mi
    from mirrorenv.rendering import renderer
    rng = np.random.default_rng(2)
    sc = mi.load_dict({
        "type": "scene",
        "env": {"type": "cubemap", "data": mi.TensorXf(rng.uniform(0, 2, (6, 16, 16, 3)).astype(np.float32))},
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": mi.ScalarTransform4f().look_at([0, 0, 4], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 16, "height": 12, "rfilter": {"type": "box"}}},
        "mirror": _sphere(MIRROR, radius=0.6, center=(-0.7, 0.0, 0.0)),
        "glass": _sphere(GLASS, radius=0.6, center=(0.7, 0.0, 0.0))})
    integ = mi.load_dict({"type": "envmapping"})
    pixels = 3 << 17                   # 8 spp x 393216 px / 2^20 -> 3 passes
    assert renderer._passes(8, pixels, False) == 3
    passes = np.array(renderer._render_passes(sc, integ, 0, 8, 5, None, pixels, False))
    assert integ.footprint_spp is None and integ.footprint_first == 0
    one = np.array(mi.render(sc, integrator=integ, spp=8, seed=5))
    np.testing.assert_allclose(passes, one, rtol=1e-5, atol=1e-6)
    first = np.array(mi.render(sc, integrator=integ, spp=3, seed=5))
    assert np.abs(first - one).max() > 1e-2
