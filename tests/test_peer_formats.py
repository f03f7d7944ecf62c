"""Peer formats: Debevec's angular map (the ``angular`` form and ``angularmap``
emitter), py360convert's and skylibs' layouts and orientations, Blender's Mirror Ball,
and the bad-input errors. Each peer's convention is implemented here independently
(from its documentation / formulas) to make a file from a known function of direction;
mirrorenv must load it back as that function. The real peers are used too when
installed (optional: ``pip install py360convert skylibs``)."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import DATA, assert_renders_like_envmap


def f_env(d):
    """A smooth, non-symmetric function of the Mitsuba-frame direction (3 channels)."""
    d = np.asarray(d, np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([1.5 + x + 0.3 * y, 1.5 + y - 0.4 * z, 1.5 + z + 0.5 * x], -1).astype(np.float32)


def _norm(d):
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _emitter(kind, img, **kw):
    import mitsuba as mi
    return mi.load_dict({"type": kind, "data": mi.TensorXf(np.asarray(img, np.float32)), **kw})


def _eval(em, d):
    import drjit as dr
    import mitsuba as mi
    d = np.asarray(d, np.float32).reshape(-1, 3)
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = -mi.Vector3f(d[:, 0], d[:, 1], d[:, 2])
    return np.array(em.eval(si)).T


def _dirs(n=4000, away_from=None, cos_max=0.8, seed=0):
    d = _norm(np.random.default_rng(seed).normal(size=(n, 3)))
    if away_from is not None:
        d = d[d @ np.asarray(away_from, float) < cos_max]
    return d


def _pixel_grid(n):
    """Texel-centre image coordinates: ``u`` right, ``v_row`` down, in (0, 1)."""
    c = (np.arange(n) + 0.5) / n
    v_row, u = np.meshgrid(c, c, indexing="ij")
    return u, v_row


# ---- Debevec's angular map -------------------------------------------------------------

def debevec_angular_image(n, f):
    """Debevec's law inverted: ``(u, v)``, ``v`` up, ``p = (2u - 1, 2v - 1)``,
    ``theta = pi |p|`` from +z, direction ``(sin theta p/|p|, cos theta)``; map frame =
    Mitsuba's (centre +Z, top +Y, right +X)."""
    u, v_row = _pixel_grid(n)
    px, py = 2 * u - 1, 2 * (1 - v_row) - 1
    rho = np.hypot(px, py)
    th = np.pi * np.minimum(rho, 1)
    k = np.sin(th) / np.maximum(rho, 1e-12)
    d = np.stack([k * px, k * py, np.cos(th)], -1)
    return np.where((rho <= 1)[..., None], f(d), 0).astype(np.float32)


def test01_angular_form(variant_llvm_ad_rgb):
    """Solid angles sum to 4 pi; texel directions satisfy Debevec's forward formula."""
    from mirrorenv import forms
    a = forms.get("angular", 64)
    assert a.plugin == "angularmap" and a.grid == (64, 64)
    assert abs(a.solid_angles().sum() / (4 * np.pi) - 1) < 1e-4
    d = a.directions()[a.valid() & (np.hypot(*np.meshgrid(np.arange(64) - 31.5, np.arange(64) - 31.5)) < 31)]
    r = np.arccos(np.clip(d[:, 2], -1, 1)) / (2 * np.pi * np.hypot(d[:, 0], d[:, 1]))
    u, v = 0.5 + d[:, 0] * r, 0.5 + d[:, 1] * r
    # texel centres sit at odd multiples of 1/(2N)
    assert np.abs((u * 64 - 0.5) - np.rint(u * 64 - 0.5)).max() < 1e-3
    assert np.abs((v * 64 - 0.5) - np.rint(v * 64 - 0.5)).max() < 1e-3


def test02_debevec_angular_loads_as_function(variant_llvm_ad_rgb):
    """A probe made with Debevec's law reads back as the function (bilinear error of a
    linear function through the angular warp: < 1 % away from the rim)."""
    img = debevec_angular_image(128, f_env)
    em = _emitter("angularmap", img)
    d = _dirs(away_from=[0, 0, -1], cos_max=0.9)
    np.testing.assert_allclose(_eval(em, d), f_env(d), rtol=0.01)


def test03_angular_convert_round_trip(variant_llvm_ad_rgb, cli, tmp_path):
    """latlong -> angular -> latlong through the CLI keeps the function."""
    from mirrorenv.io.images import read_image, write_image
    from mirrorenv import forms
    ll = forms.get("latlong", 64)
    write_image(tmp_path / "ll.exr", f_env(ll.directions()))
    res = cli("convert", tmp_path / "ll.exr", "-o", tmp_path / "a.exr", "--to", "angular", "--size", "128")
    assert res.returncode == 0, res.stderr
    a = read_image(tmp_path / "a.exr")
    ref = debevec_angular_image(128, f_env)
    inner = np.hypot(*np.meshgrid(np.arange(128) - 63.5, np.arange(128) - 63.5)) < 56
    assert np.abs(a - ref)[inner].max() < 0.03
    res = cli("convert", tmp_path / "a.exr", "-o", tmp_path / "b.exr", "--from", "angular",
              "--to", "latlong", "--size", "64")
    assert res.returncode == 0, res.stderr
    b = read_image(tmp_path / "b.exr")
    mid = np.abs(ll.directions()[..., 2]) < 0.9         # away from the rim's -Z
    assert np.abs(b - f_env(ll.directions()))[mid & (ll.directions()[..., 2] > -0.9)].max() < 0.05


@pytest.mark.parametrize("angle", [0, 25])
def test04_angularmap_chi2(variants_all, tmp_path, monkeypatch, angle):
    """Pearson's chi-square of the angularmap sampler against its pdf, with the rim
    (-z) on the chi-square grid's pole and off it. (A pdf 1.3x too high on a quarter
    of the sphere is rejected at chi^2 ~ 4500 for 819 d.o.f.; checked by hand.)"""
    import mitsuba as mi
    from mitsuba.chi2 import ChiSquareTest, EmitterAdapter, SphericalDomain
    monkeypatch.chdir(tmp_path)
    img = debevec_angular_image(24, lambda d: np.exp(3 * f_env(d)))
    props = {"type": "angularmap", "data": mi.TensorXf(img),
             "to_world": mi.ScalarTransform4f().rotate([0.6, 0.0, 0.8], angle)}
    sample, pdf = EmitterAdapter("angularmap", props)
    chi2 = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=2, res=41, ires=64, sample_count=400000)
    assert chi2.run(), chi2.messages


# ---- skylibs ------------------------------------------------------------------------------

def sky_to_mitsuba(d):
    """skylibs' frame (+X right, +Y up, +Z towards the camera, lat-long centred on -Z)
    is Mitsuba's turned 180 deg about +Y."""
    return d * np.array([-1, 1, -1])


def skylibs_image(n, f, law):
    """skylibs' ``angular2world`` / ``sphere2world`` (u right, v down, centre -Z)."""
    u, v = _pixel_grid(n)
    pu, pv = 2 * u - 1, 2 * v - 1
    r = np.hypot(pu, pv)
    if law == "angular":
        th, ph = np.arctan2(-pv, pu), np.pi * np.minimum(r, 1)
        d = np.stack([np.sin(ph) * np.cos(th), np.sin(ph) * np.sin(th), -np.cos(ph)], -1)
    else:
        th, ph = np.arctan2(pu, -pv), 2 * np.arcsin(np.minimum(r, 1))
        d = np.stack([np.sin(ph) * np.sin(th), np.sin(ph) * np.cos(th), -np.cos(ph)], -1)
    return np.where((r <= 1)[..., None], f(sky_to_mitsuba(d)), 0).astype(np.float32)


@pytest.mark.parametrize("law,kind", [("angular", "angularmap"), ("sphere", "spheremap")])
def test05_skylibs_sphere_and_angular(variant_llvm_ad_rgb, law, kind):
    img = skylibs_image(128, f_env, law)
    em = _emitter(kind, img, orientation="skylibs")
    d = _dirs(away_from=[0, 0, -1], cos_max=0.8)
    np.testing.assert_allclose(_eval(em, d), f_env(d), rtol=0.01)
    # read as the OpenGL orientation it is mirrored: clearly wrong
    wrong = _eval(_emitter(kind, img), d)
    assert np.abs(wrong - f_env(d)).max() > 0.3


def skylibs_cube_image(n, f):
    """skylibs' vertical cross (its ``fromSkybox``): top, left front right, bottom, back
    rotated 180 deg; each face a camera looking along its axis in skylibs' frame."""
    c = 2 * (np.arange(n) + 0.5) / n - 1
    b, a = np.meshgrid(c, c, indexing="ij")            # a right, b down
    one = np.ones_like(a)
    faces = {"front": (a, -b, -one), "right": (one, -b, a), "left": (-one, -b, -a),
             "top": (a, one, -b) , "bottom": (a, -one, b), "back_rot": (a, b, one)}
    img = np.zeros((4 * n, 3 * n, 3), np.float32)
    cells = {"top": (0, 1), "left": (1, 0), "front": (1, 1), "right": (1, 2),
             "bottom": (2, 1), "back_rot": (3, 1)}
    for k, (r, col) in cells.items():
        d = _norm(np.stack(faces[k], -1))
        img[r * n:(r + 1) * n, col * n:(col + 1) * n] = f(sky_to_mitsuba(d))
    return img


def py360_faces(n, f):
    """py360convert's faces F R B L U D of a panorama read as Mitsuba's envmap (F at
    the image centre +Z, R at u = 0.75, i.e. -X; U's bottom edge meets F's top)."""
    c = 2 * (np.arange(n) + 0.5) / n - 1
    b, a = np.meshgrid(c, c, indexing="ij")
    one = np.ones_like(a)
    dirs = [(-a, -b, one), (-one, -b, -a), (a, -b, -one), (one, -b, a), (-a, one, b), (-a, -one, -b)]
    return [f(_norm(np.stack(d, -1))) for d in dirs]


def _cube_check(path, layout=None):
    import mitsuba as mi
    props = {"type": "cubemap", "filename": str(path)}
    if layout:
        props["layout"] = layout
    em = mi.load_dict(props)
    d = _dirs()
    np.testing.assert_allclose(_eval(em, d), f_env(d), rtol=0.01)


def test06_skylibs_cube(variant_llvm_ad_rgb, tmp_path):
    from mirrorenv.io.images import write_image
    write_image(tmp_path / "sky.exr", skylibs_cube_image(32, f_env))
    _cube_check(tmp_path / "sky.exr")                 # 3:4 is unambiguous
    _cube_check(tmp_path / "sky.exr", "skylibs")


def test07_py360_dice_horizon_list_dict(variant_llvm_ad_rgb, tmp_path):
    from mirrorenv.io import cubelayouts
    from mirrorenv.io.images import write_image
    F = py360_faces(32, f_env)
    n = 32
    dice = np.zeros((3 * n, 4 * n, 3), np.float32)
    for (sx, sy), face in zip([(1, 1), (2, 1), (3, 1), (0, 1), (1, 0), (1, 2)], F):
        dice[sy * n:(sy + 1) * n, sx * n:(sx + 1) * n] = face
    write_image(tmp_path / "dice.exr", dice)
    _cube_check(tmp_path / "dice.exr", "dice")
    write_image(tmp_path / "h.exr", np.concatenate(F, axis=1))
    _cube_check(tmp_path / "h.exr", "horizon")
    np.save(tmp_path / "list.npy", np.stack(F))
    faces = cubelayouts.read_cube(str(tmp_path / "list.npy"), "list")
    np.testing.assert_array_equal(faces, cubelayouts.faces_from_py360(F))
    np.testing.assert_array_equal(faces, cubelayouts.faces_from_py360(dict(zip("FRBLUD", F))))
    for k, face in zip("FRBLUD", F):
        write_image(tmp_path / f"c_{k}.exr", face)
    np.testing.assert_array_equal(cubelayouts.read_cube(str(tmp_path / "c_{face}.exr")), faces)


def test08_real_peers(variant_llvm_ad_rgb):
    """py360convert and skylibs themselves, when installed: their outputs from one
    lat-long read back as the lat-long's function (py360convert samples faces at
    i/(N-1), about 1.5 % off at N = 64: tolerance 4 %)."""
    from mirrorenv.io import cubelayouts
    from mirrorenv import forms
    ll = forms.get("latlong", 128)
    # peers sample texel-centred rows; Mitsuba's rows sit at y/(H-1)
    h = 128
    v, u = np.meshgrid((np.arange(h) + 0.5) / h, (np.arange(2 * h) + 0.5) / (2 * h), indexing="ij")
    th, ph = np.pi * v, 2 * np.pi * u
    pano = f_env(np.stack([np.sin(ph) * np.sin(th), np.cos(th), -np.cos(ph) * np.sin(th)], -1))
    d = _dirs(2000)
    tried = 0
    try:
        import py360convert
        tried += 1
        for fmt in ("dice", "horizon", "list", "dict"):
            cube = py360convert.e2c(pano, face_w=64, cube_format=fmt)
            em = _emitter("cubemap", cubelayouts.faces_from_py360(cube, fmt))
            np.testing.assert_allclose(_eval(em, d), f_env(d), rtol=0.04)
    except ImportError:
        pass
    try:
        from envmap import EnvironmentMap
        tried += 1
        for fmt, kind in (("angular", "angularmap"), ("sphere", "spheremap")):
            e = EnvironmentMap(pano.astype(np.float64), "latlong").convertTo(fmt, 256)
            em = _emitter(kind, np.asarray(e.data, np.float32), orientation="skylibs")
            dd = d[d[:, 2] > -0.7]        # away from the rim (skylibs' +Z = Mitsuba's -Z)
            np.testing.assert_allclose(_eval(em, dd), f_env(dd), rtol=0.04)
        e = EnvironmentMap(pano.astype(np.float64), "latlong").convertTo("cube", 256)
        em = _emitter("cubemap", cubelayouts.split_layout(np.asarray(e.data, np.float32), "skylibs"))
        np.testing.assert_allclose(_eval(em, d), f_env(d), rtol=0.04)
    except ImportError:
        pass
    if not tried:
        pytest.skip("neither py360convert nor skylibs is installed")


# ---- Blender ---------------------------------------------------------------------------

def test09_blender_mirror_ball_upright(variant_llvm_ad_rgb, cli, tmp_path):
    """``--sphere-orientation blender`` read with Cycles' Mirror Ball law equals the
    lat-long read with Cycles' equirectangular law (both implemented here from Cycles'
    formulas, in Blender's Z-up world). Cycles' equirectangular: ``u = 0.5 -
    atan2(y, x)/(2 pi)``, ``v = 0.5 + asin(z)/pi`` (v up); Mirror Ball: the ball seen
    from -Y, ``d = reflect((0, 1, 0), n)`` with ``n = (2u - 1, -sqrt(1 - ..), 2v - 1)``."""
    from mirrorenv.io.images import read_image, write_image

    def g(b):       # a function of Blender's world direction
        return np.stack([1.5 + b[..., 2], 1.5 + b[..., 0] - 0.3 * b[..., 1],
                         1.5 + 0.5 * b[..., 1]], -1).astype(np.float32)
    h = 128
    # a lat-long made with Cycles' equirectangular law (texel centres)
    v_row, u = np.meshgrid((np.arange(h) + 0.5) / h, (np.arange(2 * h) + 0.5) / (2 * h), indexing="ij")
    lon, lat = 2 * np.pi * (0.5 - u), np.pi * (0.5 - v_row)
    b = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], -1)
    write_image(tmp_path / "ll.exr", g(b))
    res = cli("convert", tmp_path / "ll.exr", "-o", tmp_path / "ball.exr", "--to", "sphere",
              "--size", "128", "--sphere-orientation", "blender")
    assert res.returncode == 0, res.stderr
    ball = read_image(tmp_path / "ball.exr")
    # Cycles' Mirror Ball at texel centres
    n = 128
    uu, vr = _pixel_grid(n)
    nx, nz = 2 * uu - 1, 2 * (1 - vr) - 1
    inside = nx ** 2 + nz ** 2 < 0.8 ** 2                 # away from the singular rim (+Y)
    ny = -np.sqrt(np.maximum(1 - nx ** 2 - nz ** 2, 0))
    nrm = np.stack([nx, ny, nz], -1)
    i = np.array([0.0, 1.0, 0.0])                         # camera at -Y looking +Y
    dref = i - 2 * (nrm @ i)[..., None] * nrm
    # Mitsuba's rows sit at y/(H-1) while Cycles' at (y+0.5)/H: < 1 % on this function
    np.testing.assert_allclose(ball[inside], g(dref)[inside], rtol=0.02)
    assert np.abs(ball[inside] - g(dref)[inside]).mean() < 0.005
    # and the other way, Cycles' lookup law (direction_to_mirrorball): w = b - (0, 1, 0),
    # w /= 2 sqrt(-w.y / 2), u = (w.x + 1)/2, v = (w.z + 1)/2 (v up), bilinear at texel
    # centres, for world directions away from the singular +Y
    bw = _norm(np.random.default_rng(3).normal(size=(3000, 3)))
    bw = bw[bw[:, 1] < 0.5]
    w = bw - np.array([0.0, 1.0, 0.0])
    w = w / (2 * np.sqrt(-0.5 * w[:, 1:2]))
    x, y = (w[:, 0] + 1) / 2 * n - 0.5, (1 - (w[:, 2] + 1) / 2) * n - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    look = ((1 - fx) * (1 - fy) * ball[y0, x0] + fx * (1 - fy) * ball[y0, x0 + 1]
            + (1 - fx) * fy * ball[y0 + 1, x0] + fx * fy * ball[y0 + 1, x0 + 1])
    np.testing.assert_allclose(look, g(bw), rtol=0.02)


# ---- box-filter-fair agreement with stock envmap on a real HDRI --------------------------

def _cells_mean(em_eval, k=16, s=48):
    """Mean radiance over 11.25-degree lat-long cells (k x 2k) by s x s stratified
    equal-solid-angle points per cell (a box filter over each cell)."""
    o = (np.arange(s) + 0.5) / s
    i, j, a, b = np.meshgrid(np.arange(k), np.arange(2 * k), o, o, indexing="ij")
    cos_t = 1 - 2 * (i + a) / k
    ph = 2 * np.pi * (j + b) / (2 * k)
    st = np.sqrt(1 - cos_t ** 2)
    d = np.stack([np.sin(ph) * st, cos_t, -np.cos(ph) * st], -1).reshape(-1, 3)
    return em_eval(d).reshape(k, 2 * k, s * s, 3).mean(axis=2)


@pytest.mark.parametrize("peer", ["debevec_angular", "skylibs_angular", "skylibs_sphere",
                                  "skylibs_cube", "py360_dice", "py360_horizon", "py360_list"])
def test10_hdri_round_trip_vs_envmap(variant_llvm_ad_rgb, tmp_path, peer):
    """A real HDRI laid out by each peer's convention (implemented above, sampling stock
    ``envmap`` at the peer's texel-centre directions), written to disk, loaded by
    mirrorenv, matches stock ``envmap`` on the same HDRI within 1 % in every 11-degree
    cell (48 x 48 stratified points per cell, the same for both: a box filter over
    the cell). Error per cell relative to the cell's value, or to the environment's
    mean for cells darker than it (a dark cell next to a bright one receives the
    bright one's reconstruction blur, ~1 texel in 11 degrees: relative to its own
    value that measures the neighbour, not the layout). For the disk forms the four
    cell columns around their singular rim direction -Z are left out."""
    import mitsuba as mi
    from mirrorenv.io import cubelayouts
    from mirrorenv.io.images import read_image, write_image
    ll = np.maximum(read_image(DATA / "hdri" / "courtyard.exr"), 0)[::2, ::2].copy()
    stock = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(ll)})
    ref = _cells_mean(lambda d: _eval(stock, d))

    def f(d):
        d = _norm(np.asarray(d, np.float64))
        return _eval(stock, d.reshape(-1, 3)).reshape(d.shape).astype(np.float32)
    n_disk, n_face = 1536, 384
    if peer == "debevec_angular":
        em = _emitter("angularmap", debevec_angular_image(n_disk, f))
    elif peer.startswith("skylibs_") and peer != "skylibs_cube":
        law = peer.split("_")[1]
        write_image(tmp_path / "m.exr", skylibs_image(n_disk, f, law))
        em = mi.load_dict({"type": "angularmap" if law == "angular" else "spheremap",
                           "filename": str(tmp_path / "m.exr"), "orientation": "skylibs"})
    elif peer == "skylibs_cube":
        write_image(tmp_path / "c.exr", skylibs_cube_image(n_face, f))
        em = mi.load_dict({"type": "cubemap", "filename": str(tmp_path / "c.exr")})
    else:
        F = py360_faces(n_face, f)
        if peer == "py360_dice":
            n = n_face
            img = np.zeros((3 * n, 4 * n, 3), np.float32)
            for (sx, sy), face in zip([(1, 1), (2, 1), (3, 1), (0, 1), (1, 0), (1, 2)], F):
                img[sy * n:(sy + 1) * n, sx * n:(sx + 1) * n] = face
            write_image(tmp_path / "c.exr", img)
            em = mi.load_dict({"type": "cubemap", "filename": str(tmp_path / "c.exr"), "layout": "dice"})
        elif peer == "py360_horizon":
            write_image(tmp_path / "c.exr", np.concatenate(F, axis=1))
            em = mi.load_dict({"type": "cubemap", "filename": str(tmp_path / "c.exr"), "layout": "horizon"})
        else:
            np.save(tmp_path / "c.npy", np.stack(F))
            em = _emitter("cubemap", cubelayouts.read_cube(str(tmp_path / "c.npy"), "list"))
    got = _cells_mean(lambda d: _eval(em, d))
    keep = np.ones(ref.shape[:2], bool)
    if not peer.endswith(("cube", "dice", "horizon", "list")):
        keep[:, [0, 1, 30, 31]] = False
    cell = ref.sum(-1)
    err = np.abs(got - ref).sum(-1)[keep] / np.maximum(cell, cell.mean())[keep]
    print(f"\n{peer}: max {err.max():.4f} median {np.median(err):.2e}")
    assert err.max() < 0.01, (peer, err.max(), np.median(err))


# ---- bad input ---------------------------------------------------------------------------

def test11_bad_input(variant_llvm_ad_rgb, cli, tmp_path):
    from mirrorenv.io.images import write_image
    write_image(tmp_path / "strip.exr", np.ones((8, 48, 3), np.float32))
    res = cli("convert", tmp_path / "strip.exr", "-o", tmp_path / "o.exr", "--to", "latlong")
    assert res.returncode == 1
    msg = res.stderr.strip()
    assert len(msg.splitlines()) == 1 and "strip.exr" in msg and "unknown face order" in msg
    assert "strip_h" in msg and "horizon" in msg
    res = cli("convert", tmp_path / "strip.exr", "-o", tmp_path / "o.exr", "--to", "latlong",
              "--in-layout", "nonsense")
    assert res.returncode != 0 and "nonsense" in res.stderr
    probe = debevec_angular_image(64, f_env)
    write_image(tmp_path / "grace_probe.exr", probe)
    res = cli("convert", tmp_path / "grace_probe.exr", "-o", tmp_path / "o.exr", "--to", "latlong")
    assert res.returncode == 1 and len(res.stderr.strip().splitlines()) == 1
    assert "grace_probe.exr" in res.stderr and "angular" in res.stderr
    assert not (tmp_path / "o.exr").exists()
    res = cli("convert", tmp_path / "grace_probe.exr", "-o", tmp_path / "o.exr", "--to", "latlong",
              "--from", "angular")
    assert res.returncode == 0, res.stderr
    import mitsuba as mi
    from mirrorenv.runtime.errors import MirrorenvError
    from mirrorenv.io import cubelayouts
    with pytest.raises(Exception, match="angular"):
        mi.load_dict({"type": "spheremap", "filename": str(tmp_path / "grace_probe.exr")})
    with pytest.raises(MirrorenvError, match="layout: unknown layout 'diced'"):
        cubelayouts.read_cube(str(tmp_path / "strip.exr"), "diced")
    with pytest.raises(MirrorenvError, match=r"strip.exr.*unknown face order"):
        cubelayouts.read_cube(str(tmp_path / "strip.exr"))


# ---- capture and the CLI's peer options --------------------------------------------------

def test12_capture_to_angular(variant_llvm_ad_rgb, cli, tmp_path):
    """An orthographic photo of a mirror ball (the sphere-map law in a black frame)
    captured ``--to angular`` is Debevec's angular map of the same environment."""
    from mirrorenv.io.images import read_image, write_image
    n, pad = 96, 16
    u, v_row = _pixel_grid(n)
    nx, ny = 2 * u - 1, 2 * (1 - v_row) - 1
    nz = np.sqrt(np.maximum(1 - nx ** 2 - ny ** 2, 0))
    r = np.stack([2 * nz * nx, 2 * nz * ny, 2 * nz * nz - 1], -1)
    ball = np.where((nx ** 2 + ny ** 2 <= 1)[..., None], f_env(r), 0)
    write_image(tmp_path / "photo.exr", np.pad(ball, ((pad, pad), (pad, pad), (0, 0))))
    c = pad + n / 2
    res = cli("capture", tmp_path / "photo.exr", "-o", tmp_path / "probe.exr", "--to", "angular",
              "--center", f"{c},{c}", "--radius", str(n / 2), "--size", "64")
    assert res.returncode == 0, res.stderr
    got = read_image(tmp_path / "probe.exr")
    ref = debevec_angular_image(64, f_env)
    # away from the rim, where the ball photo has few pixels per direction
    inner = np.hypot(*np.meshgrid(np.arange(64) - 31.5, np.arange(64) - 31.5)) < 22
    assert np.abs(got - ref)[inner].max() < 0.05


def test13_cli_py360_outputs(variant_llvm_ad_rgb, cli, tmp_path):
    """``--layout horizon``/``list`` and ``--face-names R`` write py360convert's
    formats: reading them with py360convert's order gives back the faces."""
    from mirrorenv.io import cubelayouts
    from mirrorenv import forms
    from mirrorenv.io.images import read_image, write_image
    ll = forms.get("latlong", 32)
    write_image(tmp_path / "ll.exr", f_env(ll.directions()))
    faces = None
    for args in (["--layout", "horizon", "-o", tmp_path / "h.exr"],
                 ["--layout", "list", "-o", tmp_path / "l.npy"],
                 ["--face-names", "R", "-o", tmp_path / "c_{face}.exr"]):
        res = cli("convert", tmp_path / "ll.exr", "--to", "cube", "--size", "16", *args)
        assert res.returncode == 0, res.stderr
    h = read_image(tmp_path / "h.exr")
    F = np.split(h, 6, axis=1)                           # py360convert's cube_h2list
    faces = cubelayouts.faces_from_py360(F)
    np.testing.assert_array_equal(cubelayouts.faces_from_py360(list(np.load(tmp_path / "l.npy"))), faces)
    np.testing.assert_array_equal(
        cubelayouts.faces_from_py360({k: read_image(tmp_path / f"c_{k}.exr") for k in "FRBLUD"}), faces)
    np.testing.assert_allclose(faces, cubelayouts.read_cube(str(tmp_path / "h.exr"), "horizon"))


def test14_rim_check(variant_llvm_ad_rgb, cli, tmp_path):
    """The statistical rim test in the regime its argument covers (an environment
    smooth across -z): rim slope ~1 for an angular map, ~1/2 for a sphere map; with
    ``--rim-check`` the CLI refuses the light probe read as a sphere map in one line."""
    from mirrorenv.forms.rim import rim_slope
    from mirrorenv.io.images import write_image
    n = 256
    probe = debevec_angular_image(n, f_env)
    u, v_row = _pixel_grid(n)
    nx, ny = 2 * u - 1, 2 * (1 - v_row) - 1
    nz = np.sqrt(np.maximum(1 - nx ** 2 - ny ** 2, 0))
    r = np.stack([2 * nz * nx, 2 * nz * ny, 2 * nz * nz - 1], -1)
    ball = np.where((nx ** 2 + ny ** 2 <= 1)[..., None], f_env(r), 0).astype(np.float32)
    assert abs(rim_slope(probe) - 1) < 0.1 and abs(rim_slope(ball) - 0.5) < 0.1
    assert rim_slope(np.ones((n, n, 3), np.float32)) is None      # uniform: cannot tell
    write_image(tmp_path / "p.exr", probe)
    write_image(tmp_path / "b.exr", ball)
    res = cli("convert", tmp_path / "p.exr", "-o", tmp_path / "o.exr", "--to", "latlong",
              "--size", "16", "--rim-check")
    assert res.returncode == 1 and len(res.stderr.strip().splitlines()) == 1
    assert "p.exr" in res.stderr and "angular" in res.stderr and not (tmp_path / "o.exr").exists()
    res = cli("convert", tmp_path / "b.exr", "-o", tmp_path / "o.exr", "--to", "latlong",
              "--size", "16", "--rim-check")
    assert res.returncode == 0, res.stderr


def test15_unknown_layout_one_line(variant_llvm_ad_rgb, cli, tmp_path):
    """An unknown layout is a one-line error naming the option (not argparse's usage),
    in the CLI and in the cubemap emitter's ``layout`` property."""
    import mitsuba as mi
    from mirrorenv.io.images import write_image
    write_image(tmp_path / "c.exr", np.ones((24, 32, 3), np.float32))
    for opt in ("--in-layout", "--layout"):
        res = cli("convert", tmp_path / "c.exr", "-o", tmp_path / "o.exr", "--to", "cube", opt, "dicey")
        assert res.returncode == 1 and len(res.stderr.strip().splitlines()) == 1, res.stderr
        assert f"{opt}: unknown layout 'dicey'" in res.stderr and "horizon" in res.stderr
    with pytest.raises(Exception, match="layout: unknown layout 'dicey'"):
        mi.load_dict({"type": "cubemap", "filename": str(tmp_path / "c.exr"), "layout": "dicey"})
    res = cli("convert", tmp_path / "c.exr", "-o", tmp_path / "o.exr", "--to", "cube", "--layout", "list")
    assert res.returncode == 1 and ".npy" in res.stderr and not (tmp_path / "o.exr").exists()


def test16_angularmap_renders_as_envmap(variant_llvm_ad_rgb):
    """The real HDRI as lat-long (stock envmap) and as an angular map (N = 512) under
    stock ``path`` around a diffuse and a mirror sphere (the scene and tolerance of
    test_spheremap.test08: two envmap renders' noise in 4x4 blocks, plus 3 % of the
    mean for the resampling blur)."""
    import mitsuba as mi
    from mirrorenv.tools.convert import convert
    from test_spheremap import _hdri, _scene
    ll = _hdri(512)
    ang = convert(ll, "latlong", "angular", size=512, progress=False)
    assert_renders_like_envmap(ll, {"type": "angularmap", "data": mi.TensorXf(ang)}, _scene)
