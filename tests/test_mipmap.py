"""Mip pyramids of every form and the emitters' filtered lookup ``eval_footprint``:
memory, conservation, the sphere map's rim, exact point lookups at zero footprints,
rebuilds, gradients through the pyramid (forward and reverse, against finite
differences), and the cube's pyramid and lookups against a real OpenGL (Mesa's
llvmpipe through EGL: ``textureLod`` at every level, ``glGenerateMipmap``,
``textureGrad``)."""

from __future__ import annotations

import numpy as np
import pytest

FORMS = ("cube", "sphere", "angular", "latlong", "cylinder")
PLUGINS = {"cube": ("cubemap", (6, 8, 8, 3)), "sphere": ("spheremap", (16, 16, 3)),
           "angular": ("angularmap", (16, 16, 3)), "latlong": ("latlongmap", (8, 16, 3)),
           "cylinder": ("cylindermap", (8, 24, 3))}


def _v3(a):
    import mitsuba as mi
    a = np.asarray(a, np.float32).reshape(-1, 3)
    return mi.Vector3f(a[:, 0], a[:, 1], a[:, 2])


def _dirs(m, seed=0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(m, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _footprints(d, seed=1, lo=-3.0, hi=-0.5):
    """Random tangent differentials of ``d`` with lengths 10^lo .. 10^hi rad and
    anisotropy up to 10."""
    rng = np.random.default_rng(seed)
    s = 10 ** rng.uniform(lo, hi, (len(d), 1))
    ex = rng.normal(size=d.shape) * s
    ey = rng.normal(size=d.shape) * s * rng.uniform(0.1, 1.0, (len(d), 1))
    ex -= (ex * d).sum(1, keepdims=True) * d
    ey -= (ey * d).sum(1, keepdims=True) * d
    return ex, ey


def _emitter(name, data, **kw):
    import mitsuba as mi
    plugin, _ = PLUGINS[name]
    return mi.load_dict({"type": plugin, "data": mi.TensorXf(np.asarray(data, np.float32)), **kw})


def _random_texels(name, seed=0):
    from mirrorenv import forms
    _, shape = PLUGINS[name]
    a = np.random.default_rng(seed).random(shape).astype(np.float32)
    return a, forms.of_array(name, a)


@pytest.mark.parametrize("name", FORMS)
def test01_pyramid_levels_and_memory(variant_llvm_ad_rgb, name):
    """Each level is the form at half the resolution down to an odd one (or the
    form's minimum), and all levels above the base add at most 1/3 of its texels (a
    geometric series of ratio 1/4)."""
    from mirrorenv import forms
    from mirrorenv.forms.pyramid import Pyramid
    for res in (16, 48, 64):
        f = forms.get(name, res)
        p = Pyramid(f)
        assert [g.resolution for g in p.forms] == [res >> k for k in range(p.levels)]
        last = p.forms[-1].resolution
        assert last % 2 == 1 or last // 2 < f.min_resolution
        assert 0 < p.extra_fraction <= 1.0 / 3.0


@pytest.mark.parametrize("name", FORMS)
def test02_pyramid_conserves_power(variant_llvm_ad_rgb, name):
    """Solid-angle weighting makes every level hold the same total power
    ``sum omega L`` (each coarse texel is the mean radiance over its solid angle).
    Exact up to float32 for forms with exact texel solid angles; the angular map's
    are integrated numerically (8 x 8 midpoints), 1 % there."""
    import mitsuba as mi
    from mirrorenv.forms.pyramid import Pyramid
    a, f = _random_texels(name)
    a = a * f.valid()[..., None]
    p = Pyramid(f)
    levels = p.host_levels(np.array(p.build(mi.Float(a.ravel()), 3)), 3)
    power = [float((g.solid_angles()[..., None] * x).sum()) for g, x in zip(p.forms, levels)]
    tol = 1e-2 if name == "angular" else 1e-5
    np.testing.assert_allclose(power, power[0], rtol=tol)
    # and the equal-weight 2 x 2 box would not conserve it where texels differ in size
    if name == "cube":
        box = a.reshape(6, 4, 2, 4, 2, 3).mean(axis=(2, 4))
        pw = float((p.forms[1].solid_angles()[..., None] * box).sum())
        assert abs(pw / power[0] - 1) > 1e-4


@pytest.mark.parametrize("name", ("sphere", "angular"))
def test03_sphere_rim_carries_no_weight(variant_llvm_ad_rgb, name):
    """Texels outside the disk stand for no direction: whatever they hold (here
    1e6) changes no level of the pyramid nor any filtered lookup."""
    a, f = _random_texels(name)
    inside = f.valid()[..., None]
    b = np.where(inside, a, 1e6).astype(np.float32)
    c = np.where(inside, a, 0.0).astype(np.float32)
    d = _dirs(2000)
    ex, ey = _footprints(d, lo=-2, hi=0)
    out = [np.array(_emitter(name, x).eval_footprint(_v3(d), _v3(ex), _v3(ey))) for x in (b, c)]
    np.testing.assert_array_equal(out[0], out[1])


@pytest.mark.parametrize("name", FORMS)
def test04_zero_footprint_is_the_point_lookup(variant_llvm_ad_rgb, name):
    """Contract 1: lanes with zero differentials get exactly ``eval``'s bits (mixed
    in one call with lanes that filter), and ``mipmap=false`` gives them everywhere."""
    import drjit as dr
    import mitsuba as mi
    a, _ = _random_texels(name)
    d = _dirs(3000)
    ex, ey = _footprints(d)
    ex[::2] = 0
    ey[::2] = 0
    em = _emitter(name, a)
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = -_v3(d)
    point = np.array(em.eval(si))
    filt = np.array(em.eval_footprint(_v3(d), _v3(ex), _v3(ey)))
    np.testing.assert_array_equal(filt[:, ::2], point[:, ::2])
    assert np.abs(filt[:, 1::2] - point[:, 1::2]).max() > 1e-3       # the others filter
    off = _emitter(name, a, mipmap=False)
    np.testing.assert_array_equal(np.array(off.eval_footprint(_v3(d), _v3(ex), _v3(ey))), point)


@pytest.mark.parametrize("name", FORMS)
def test05_weights_sum_to_one(variant_llvm_ad_rgb, name):
    """A constant environment stays constant under any footprint (the anisotropic
    taps, the trilinear mix and each level's bilinear weights each sum to 1, rim and
    seams included): float32 rounding of up to 64 weighted terms, 1e-5."""
    from mirrorenv import forms
    _, shape = PLUGINS[name]
    f = forms.of_array(name, np.zeros(shape))
    a = np.where(f.valid()[..., None], 0.7, 0.0) * np.ones(shape, np.float32)
    d = _dirs(3000)
    ex, ey = _footprints(d, lo=-3, hi=0.3)
    out = np.array(_emitter(name, a).eval_footprint(_v3(d), _v3(ex), _v3(ey)))
    np.testing.assert_allclose(out, 0.7, rtol=1e-5)


def test06_parameters_changed_rebuilds_the_pyramid(variant_llvm_ad_rgb):
    """New ``data`` through ``traverse`` rebuilds the pyramid (filtered lookups at
    coarse levels follow), ``scale`` alone does not need it."""
    import mitsuba as mi
    a, _ = _random_texels("cube")
    em = _emitter("cube", a)
    d = _dirs(500)
    ex, ey = _footprints(d, lo=-0.7, hi=-0.3)        # coarse levels
    before = np.array(em.eval_footprint(_v3(d), _v3(ex), _v3(ey)))
    params = mi.traverse(em)
    params["data"] = mi.TensorXf(np.ascontiguousarray(a[..., ::-1]))
    params.update()
    after = np.array(em.eval_footprint(_v3(d), _v3(ex), _v3(ey)))
    fresh = np.array(_emitter("cube", a[..., ::-1]).eval_footprint(_v3(d), _v3(ex), _v3(ey)))
    np.testing.assert_array_equal(after, fresh)
    assert np.abs(after - before).max() > 1e-2
    pyr = em._pyr_store
    params["scale"] = 2.0
    params.update()
    assert em._pyr_store is pyr
    np.testing.assert_allclose(np.array(em.eval_footprint(_v3(d), _v3(ex), _v3(ey))), 2 * after, rtol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("name", ("cube", "latlong"))
def test07_gradients_reach_base_texels(variant_llvm_ad_rgb, name):
    """Derivatives of filtered lookups reach ``data`` through every level, in reverse
    and forward mode, and equal central finite differences. The lookup is linear
    in the texels, so the differences are exact up to float32 rounding of the
    sums (step 0.5 on values ~1: about 1e-6 absolute per lookup sum, checked to 1e-3
    relative on the totals)."""
    import drjit as dr
    import mitsuba as mi
    a, _ = _random_texels(name)
    a = a + 0.5                      # steps below stay positive
    d = _dirs(400)
    ex, ey = _footprints(d, lo=-1.5, hi=-0.3)
    wts = np.random.default_rng(5).random((3, len(d))).astype(np.float32)

    def loss(em):
        v = em.eval_footprint(_v3(d), _v3(ex), _v3(ey))
        return dr.sum(mi.Float(wts[0]) * v.x + mi.Float(wts[1]) * v.y + mi.Float(wts[2]) * v.z)

    em = _emitter(name, a, anisotropy=1)
    params = mi.traverse(em)
    dr.enable_grad(params["data"])
    params.update()
    y = loss(em)
    dr.backward(y)
    g = np.array(dr.grad(params["data"])).reshape(a.shape)
    assert np.abs(g).sum() > 0
    rng = np.random.default_rng(3)
    for flat in rng.choice(a.size, 3, replace=False):
        k = np.unravel_index(flat, a.shape)
        fd = []
        for s in (0.5, -0.5):
            b = a.copy()
            b[k] += s
            fd.append(float(loss(_emitter(name, b, anisotropy=1))[0]))
        np.testing.assert_allclose(g[k], (fd[0] - fd[1]) / 1.0, rtol=1e-3, atol=1e-4)
    # forward mode along a random direction of all texels
    t = rng.uniform(-1, 1, size=a.shape).astype(np.float32)
    em = _emitter(name, a, anisotropy=1)
    params = mi.traverse(em)
    dr.enable_grad(params["data"])
    params.update()
    dr.set_grad(params["data"], mi.TensorXf(t))
    y = loss(em)
    dr.forward_to(y)
    fwd = float(dr.grad(y)[0])
    h = 0.25
    fd = (float(loss(_emitter(name, a + h * t, anisotropy=1))[0])
          - float(loss(_emitter(name, a - h * t, anisotropy=1))[0])) / (2 * h)
    assert fwd == pytest.approx(fd, rel=1e-3)
    assert fwd == pytest.approx(float((g * t).sum()), rel=1e-4)


# ------------------------------------------------------------------------------
# A real OpenGL (Mesa llvmpipe through EGL)
# ------------------------------------------------------------------------------

@pytest.fixture
def gl():
    moderngl = pytest.importorskip("moderngl")
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=450)
    except Exception as e:                      # no EGL / GL 4.5 on this machine
        pytest.skip(f"no OpenGL 4.5 context through EGL: {e}")
    ctx.enable_direct(0x884F)                    # GL_TEXTURE_CUBE_MAP_SEAMLESS
    yield ctx
    ctx.release()


_SHADER = """#version 450
layout(local_size_x = 64) in;
layout(std430, binding = 0) buffer D { vec4 v[]; };
layout(std430, binding = 1) buffer O { vec4 outv[]; };
uniform samplerCube env;
void main() { uint i = gl_GlobalInvocationID.x;
              outv[i] = %s; }"""


def _gl_run(ctx, tex, expr, rows, m):
    cs = ctx.compute_shader(_SHADER % expr)
    bd, bo = ctx.buffer(np.ascontiguousarray(rows, np.float32).tobytes()), ctx.buffer(reserve=m * 16)
    bd.bind_to_storage_buffer(0)
    bo.bind_to_storage_buffer(1)
    tex.use(0)
    cs["env"] = 0
    cs.run((m + 63) // 64)
    return np.frombuffer(bo.read(), np.float32).reshape(-1, 4)


_MIRROR = np.float32([-1, 1, 1])       # the cube frame is the local frame mirrored in x


def test08_cube_pyramid_and_texturelod_equal_opengl(variant_llvm_ad_rgb, gl):
    """Our pyramid uploaded level by level reads back bit for bit, and OpenGL's
    ``textureLod`` (seamless, GL_LINEAR_MIPMAP_LINEAR) at random directions and
    levels of detail from -0.5 to past the last level equals our trilinear taps:
    both are float32 bilinear-then-linear mixes of values in [0, 1), 1e-5 (measured
    2e-7); a wrong level, fraction, seam or corner rule gives errors of order 1e-2.
    Directions include cube edges and corners at every level."""
    import drjit as dr
    import mitsuba as mi
    from mirrorenv import forms
    from mirrorenv.forms.pyramid import Pyramid
    from mirrorenv.raster import mipmaps
    n = 16
    rng = np.random.default_rng(0)
    faces = rng.random((6, n, n, 3)).astype(np.float32)
    form = forms.get("cube", n)
    levels = mipmaps.pyramid_levels(form, faces)
    tex = gl.texture_cube((n, n), 3, faces.tobytes(), dtype="f4")
    mipmaps.upload_levels(tex, levels)
    for k, a in enumerate(levels):
        np.testing.assert_array_equal(mipmaps.read_level(tex, k, a.shape[1], 3), a)
    m = 6000
    d = _dirs(m)
    c = np.sign(rng.normal(size=(m // 3, 3))) * (1 - 0.1 * rng.random((m // 3, 3)))
    d[: m // 3] = c / np.linalg.norm(c, axis=1, keepdims=True)          # near corners
    lam = rng.uniform(-0.5, len(levels) - 0.5, m).astype(np.float32)
    lam[::5] = np.round(lam[::5])                                        # exact levels
    out = _gl_run(gl, tex, "textureLod(env, v[i].xyz, v[i].w)",
                  np.concatenate([d * _MIRROR, lam[:, None]], 1), m)[:, :3]
    pyr = Pyramid(form)
    P = pyr.build(mi.Float(faces.ravel()), 3)
    v = mi.Color3f(0.0)
    for i, w in pyr.trilinear_taps(_v3(d), mi.Float(lam)):
        v += w * dr.gather(mi.Color3f, P, i, w > 0)
    np.testing.assert_allclose(np.array(v).T, out, atol=1e-5, rtol=0)


def test09_pyramid_vs_glgeneratemipmap(variant_llvm_ad_rgb, gl):
    """OpenGL's ``glGenerateMipmap`` (Mesa) is the unweighted 2 x 2 box per face
    (1e-6); ours weighs the four children by solid angle, which differs from it by
    at most ``max |w_k - 1/4|`` times the children's spread (the bound is asserted;
    measured: at most 1.6 % of the texel range at N = 16, 0 where children are
    equal)."""
    from mirrorenv import forms
    from mirrorenv.forms.pyramid import Pyramid
    from mirrorenv.raster import mipmaps
    n = 16
    faces = np.random.default_rng(2).random((6, n, n, 3)).astype(np.float32)
    form = forms.get("cube", n)
    ours = mipmaps.pyramid_levels(form, faces)
    tex = gl.texture_cube((n, n), 3, faces.tobytes(), dtype="f4")
    mipmaps.generate_levels(tex, len(ours))
    pyr = Pyramid(form)
    prev_gl = faces
    for k in range(1, len(ours)):
        m = prev_gl.shape[1] // 2
        glk = mipmaps.read_level(tex, k, m, 3)
        # GL: the plain 2 x 2 mean of its own level below
        np.testing.assert_allclose(glk, prev_gl.reshape(6, m, 2, m, 2, 3).mean(axis=(2, 4)), atol=1e-6)
        prev_gl = glk
        # ours: the solid-angle weighted mean; against the plain mean of the same
        # children it differs by sum_k (w_k - 1/4) x_k, at most sum |w_k - 1/4| x spread
        idx, w = pyr.sources[k - 1]
        prev = ours[k - 1].reshape(-1, 3)
        box = prev[idx].mean(axis=0).reshape(ours[k].shape)
        spread = (prev[idx].max(axis=0) - prev[idx].min(axis=0)).reshape(ours[k].shape)
        bound = np.abs(w - 0.25).sum(axis=0).reshape(ours[k].shape[:-1])[..., None] * spread
        assert np.all(np.abs(ours[k] - box) <= bound + 1e-6)
    # the two chains differ by a few per cent of the texel range (centre vs corner texels)
    diff = np.abs(ours[1] - mipmaps.read_level(tex, 1, n // 2, 3)).max()
    assert 1e-4 < diff < 0.05, diff


def test10_texturegrad_within_the_spec(variant_llvm_ad_rgb, gl):
    """``textureGrad(samplerCube, P, dPdx, dPdy)``: OpenGL 4.6 §8.14.1 defines
    ``rho = max(|d(u,v)/dx|, |d(u,v)/dy|)`` (eq. 8.7-8.9) with the face derivatives
    of §8.13, and lets an implementation approximate it and choose its LOD
    precision. Ours (:func:`mirrorenv.forms.pyramid.gl_lod`) is the exact rho.
    Mesa's llvmpipe takes ``lambda = 1/2 log2(rho^2)`` with a piecewise-linear
    ``log2`` (exponent plus mantissa - 1), at most 0.0431 levels below the exact
    value. Measured here with a texture whose level k holds the value k (the lookup
    returns lambda itself): within [-0.0431, 0] of ours (clamped to the pyramid), and
    the filtered colour at GL's lambda equals our trilinear taps there (1e-5)."""
    import drjit as dr
    import mitsuba as mi
    from mirrorenv import forms
    from mirrorenv.forms.pyramid import Pyramid, gl_lod
    from mirrorenv.raster import mipmaps
    n = 32
    form = forms.get("cube", n)
    pyr = Pyramid(form)
    top = pyr.levels - 1
    m = 8000
    d = _dirs(m, 4)
    ex, ey = _footprints(d, 5, lo=-3.0, hi=-0.7)
    rows = np.zeros((m, 3, 4), np.float32)
    rows[:, 0, :3], rows[:, 1, :3], rows[:, 2, :3] = d * _MIRROR, ex * _MIRROR, ey * _MIRROR
    expr = "textureGrad(env, v[3 * i].xyz, v[3 * i + 1].xyz, v[3 * i + 2].xyz)"
    ramp = [np.full(f.grid + (3,), float(k), np.float32) for k, f in enumerate(pyr.forms)]
    tex = gl.texture_cube((n, n), 3, ramp[0].tobytes(), dtype="f4")
    mipmaps.upload_levels(tex, ramp)
    lam_gl = _gl_run(gl, tex, expr, rows.reshape(-1, 4), m)[:, 0]
    lam = np.clip(np.array(gl_lod(form, _v3(d), _v3(ex), _v3(ey))), 0, top)
    diff = lam_gl - lam
    assert diff.min() >= -0.0431 - 1e-4 and diff.max() <= 1e-4, (diff.min(), diff.max())
    assert diff.min() < -0.03                 # the approximation is really there
    # colours at GL's lambda
    faces = np.random.default_rng(6).random((6, n, n, 3)).astype(np.float32)
    tex2 = gl.texture_cube((n, n), 3, faces.tobytes(), dtype="f4")
    mipmaps.upload_levels(tex2, mipmaps.pyramid_levels(form, faces))
    out = _gl_run(gl, tex2, expr, rows.reshape(-1, 4), m)[:, :3]
    P = pyr.build(mi.Float(faces.ravel()), 3)
    v = mi.Color3f(0.0)
    for i, w in pyr.trilinear_taps(_v3(d), mi.Float(lam_gl)):
        v += w * dr.gather(mi.Color3f, P, i, w > 0)
    np.testing.assert_allclose(np.array(v).T, out, atol=1e-5, rtol=0)


def test11_footprint_rule_beats_opengl_on_a_minified_mirror_ball(variant_llvm_ad_rgb):
    """On a mirror ball minifying a detailed HDRI (the measurement of
    ``bench/bench_footprint_filter.py`` at a tiny size: 24 px, 8 x 8 reference), one
    filtered lookup per pixel with the default footprint rule has less than half the
    error of OpenGL's isotropic rule and of a point lookup (measured at 96 px:
    see the bench)."""
    import sys
    from conftest import REPO
    sys.path.insert(0, str(REPO / "bench"))
    import bench_footprint_filter as b
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.forms import pyramid
    from mirrorenv.tools import convert
    from mirrorenv.io.images import read_image
    from conftest import DATA
    lat = np.maximum(read_image(DATA / "hdri" / "courtyard.exr"), 0)
    lat = lat.reshape(128, 4, 256, 4, 3).mean(axis=(1, 3))
    em = _emitter("cube", convert.latlong_to_cube(lat, size=32))
    p, sub = 24, 8
    zero = dr.zeros(mi.Vector3f, 1)

    def lum(c):
        return np.array(c).T @ np.array([0.2126, 0.7152, 0.0722])
    ref = lum(em.eval_footprint(_v3(b.mirror_ball(p, sub)), zero, zero)).reshape(p, sub, p, sub).mean(axis=(1, 3))
    r, dx, dy, rho = b.differentials(p)
    mask = rho < 0.9

    def err(img):
        return np.sqrt(np.mean((img.reshape(p, p)[mask] - ref[mask]) ** 2)) / ref[mask].mean()
    point = err(lum(em.eval_footprint(_v3(r), zero, zero)))
    filt = err(lum(em.eval_footprint(_v3(r), _v3(dx), _v3(dy))))
    pyr = em._pyramid
    v = mi.Color3f(0.0)
    for i, w in pyr.trilinear_taps(_v3(r), pyramid.gl_lod(pyr.forms[0], _v3(r), _v3(dx), _v3(dy))):
        v += w * dr.gather(mi.Color3f, em.pyramid_values(), i, w > 0)
    glerr = err(lum(v))
    assert filt < 0.5 * glerr and filt < 0.5 * point, (filt, glerr, point)


def test12_every_colour_mode(variants_all):
    """RGB, monochrome and spectral variants: zero footprints give ``eval``'s bits
    (spectral: at the ray's wavelengths), and a constant map filters to ``eval``'s
    constant (spectral: every level's texels get the same sRGB-model fit; 1e-5).
    One call, half the lanes with zero differentials, one tap (small kernels)."""
    import drjit as dr
    import mitsuba as mi
    m = 500
    d = _dirs(m)
    ex, ey = _footprints(d, lo=-2, hi=-0.3)
    ex[::2] = 0
    ey[::2] = 0
    em = _emitter("cube", np.full((6, 8, 8, 3), [0.2, 0.5, 0.9], np.float32), anisotropy=1)
    si = dr.zeros(mi.SurfaceInteraction3f, m)
    si.wi = -_v3(d)
    wl = None
    if mi.is_spectral:
        si.wavelengths = mi.Spectrum(*[mi.Float(np.linspace(400 + 50 * k, 450 + 50 * k, m)
                                                .astype(np.float32)) for k in range(4)])
        wl = si.wavelengths
    point = np.array(em.eval(si))
    filt = np.array(em.eval_footprint(_v3(d), _v3(ex), _v3(ey), wavelengths=wl))
    np.testing.assert_array_equal(filt[..., ::2], point[..., ::2])
    np.testing.assert_allclose(filt, point, rtol=1e-5)
    if mi.is_spectral:
        from mirrorenv.runtime.errors import MirrorenvError
        with pytest.raises(MirrorenvError, match="wavelengths"):
            em.eval_footprint(_v3(d), _v3(ex), _v3(ey))


def test13_bad_properties(variant_llvm_ad_rgb):
    """``anisotropy`` outside 1..64 or not an integer, and a non-boolean ``mipmap``,
    are one-line errors naming the property (through ``mirrorenv.load_scene``)."""
    import mitsuba as mi
    import mirrorenv
    a = mi.TensorXf(np.ones((6, 4, 4, 3), np.float32))
    for kw in ({"anisotropy": 0}, {"anisotropy": 65}, {"anisotropy": 2.5}, {"mipmap": "maybe"}):
        with pytest.raises(mirrorenv.MirrorenvError) as e:
            mirrorenv.load_scene({"type": "scene", "env": {"type": "cubemap", "data": a, **kw}})
        msg = str(e.value)
        assert next(iter(kw)) in msg and "\n" not in msg.strip() and "Traceback" not in msg, msg


@pytest.mark.parametrize("name", ("cube", "sphere", "angular"))
def test14_padded_store_is_the_same_lookup(variant_llvm_ad_rgb, name):
    """Without derivatives the emitter reads its per-level padded stores (a bilinear
    lookup is one 2 x 2 block of 4-float texels, as its point lookup); with them, the
    taps into the pyramid itself. Both are the same filtered lookup: 1e-5 on values
    below 1 (float32 sums in another order)."""
    import drjit as dr
    import mitsuba as mi
    a, _ = _random_texels(name)
    em = _emitter(name, a)
    d = _dirs(2000)
    ex, ey = _footprints(d, lo=-3, hi=0)
    fast = np.array(em.eval_footprint(_v3(d), _v3(ex), _v3(ey)))
    v = mi.Color3f(0.0)
    for i, w in em._pyramid.footprint_taps(_v3(d), _v3(ex), _v3(ey)):
        v += w * dr.gather(mi.Color3f, em.pyramid_values(), i, w > 0)
    np.testing.assert_allclose(fast, np.array(v), atol=1e-5)


@pytest.mark.parametrize("name", ("cube", "sphere"))
def test15_direction_derivatives_through_the_fast_path(variant_llvm_ad_rgb, name):
    """Texels without derivatives, directions with them (a glass's ``eta`` moving the
    escaped rays): the padded-store path's symbolic tap loop differentiates in both
    modes (reverse needs the loop's bound), against central differences."""
    import drjit as dr
    import mitsuba as mi
    a, _ = _random_texels(name)
    em = _emitter(name, a)
    m = 200
    dx, dy = mi.Vector3f(0.03, 0.0, 0.0), mi.Vector3f(0.0, 0.01, 0.0)
    offs = dr.arange(mi.Float, m) * (0.5 / m)

    def loss(x):
        d = dr.normalize(mi.Vector3f(x + offs, 0.2, 1.0))
        return dr.sum(em.eval_footprint(d, dx, dy).y)
    x = mi.Float(0.1)
    dr.enable_grad(x)
    dr.backward(loss(x))
    rev = float(dr.grad(x)[0])
    x = mi.Float(0.1)
    dr.enable_grad(x)
    y = loss(x)
    dr.forward(x)
    fwd = float(dr.grad(y)[0])
    h = 1e-3
    fd = float((loss(mi.Float(0.1 + h)) - loss(mi.Float(0.1 - h)))[0]) / (2 * h)
    assert abs(rev - fwd) <= 1e-4 * abs(fwd) + 1e-6, (rev, fwd)
    assert abs(rev - fd) <= 0.02 * abs(fd) + 1e-3, (rev, fd)


def test16_magnified_fast_path_is_the_same_lookup(variant_llvm_ad_rgb):
    """The cube's bound on the footprint's major axis holds (``s1^2 <=``
    ``footprint_bound_sq``, ``s1`` from the SVD of ``texel_jacobian``, float32: 1e-4
    relative), and the lookup that serves the lanes under it with one level-0 tap has
    the bits of the full filtered lookup, on footprints from 1e-3 to 1 rad (both
    branches taken: asserted)."""
    a, _ = _random_texels("cube")
    em = _emitter("cube", a)
    pyr, store, form = em._pyramid, em._pyr_store, em._pyramid.forms[0]
    d = _dirs(4000)
    ex, ey = _footprints(d, lo=-3, hi=0)
    full = np.array(pyr.store_footprint_lookup(store, _v3(d), _v3(ex), _v3(ey)))
    fast = np.array(pyr.store_lookup_magnified(store, _v3(d), _v3(ex), _v3(ey)))
    np.testing.assert_array_equal(fast, full)
    bound = np.array(form.footprint_bound_sq(_v3(d), _v3(ex), _v3(ey)))
    jx, jy = form.texel_jacobian(_v3(d), _v3(ex), _v3(ey))
    s1 = np.linalg.svd(np.stack([np.array(jx).T, np.array(jy).T], -1), compute_uv=False)[:, 0]
    assert np.all(s1 ** 2 <= bound * (1 + 1e-4))
    magnified = bound <= (0.99 * 2.0 ** 0.79) ** 2
    assert 0.1 < magnified.mean() < 0.9


def test17_tap_grid_beats_one_tap_across(variant_llvm_ad_rgb):
    """The truth the tap grid is for: on isotropic minified footprints (2-6 texels
    across) of a detailed HDRI (the bundled courtyard as a 6 x 64^2 cube) the filtered
    lookup against the box average over the footprint's parallelogram (24 x 24 point
    lookups) has well under the error of one trilinear tap at the footprint's width
    (the rule before the grid: ``adaptive=False``, one tap); measured 0.51x, asserted
    below 0.7x (the same footprints, so the ratio is no Monte Carlo noise). On white
    noise texels the gain is smaller (0.9x: the grid trims the trilinear kernel's
    tails, which reach the HDRI's large-scale structure)."""
    import drjit as dr
    import mitsuba as mi
    from mirrorenv import data
    from mirrorenv.io.images import read_image
    from mirrorenv.tools.convert import convert
    faces = convert(read_image(str(data.hdri("courtyard"))), "latlong", "cube", size=64,
                    samples=2, progress=False)
    em = _emitter("cube", faces)
    rng = np.random.default_rng(4)
    n = 1000
    d = _dirs(n, seed=3)
    s = 10 ** rng.uniform(-1.15, -0.7, (n, 1))          # 64/2 texels/rad at a face centre
    ex = np.cross(d, rng.normal(size=(n, 3)))
    ex *= s / np.linalg.norm(ex, axis=1, keepdims=True)
    ey = np.cross(d, ex)
    ey *= s / np.linalg.norm(ey, axis=1, keepdims=True)
    k = 24
    ref = 0.0
    for i in range(k):
        for j in range(k):
            q = d + ((i + 0.5) / k - 0.5) * ex + ((j + 0.5) / k - 0.5) * ey
            si = dr.zeros(mi.SurfaceInteraction3f, n)
            si.wi = -_v3(q / np.linalg.norm(q, axis=1, keepdims=True))
            ref = ref + np.array(em.eval(si))
    ref = ref / k ** 2
    grid = np.array(em.eval_footprint(_v3(d), _v3(ex), _v3(ey)))
    one = mi.Color3f(0.0)
    for idx, w in em._pyramid.footprint_taps(_v3(d), _v3(ex), _v3(ey), 1, adaptive=False):
        one += w * dr.gather(mi.Color3f, em.pyramid_values(), idx, w > 0)
    e_grid = np.sqrt(np.mean((grid - ref) ** 2))
    e_one = np.sqrt(np.mean((np.array(one) - ref) ** 2))
    assert e_grid < 0.7 * e_one, (e_grid, e_one)
