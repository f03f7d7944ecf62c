"""mirrorenv.tools.convert: antialiased resampling between lat-long, cube and sphere maps."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import DATA


def _hdri(h=64, name="courtyard"):
    """A real HDRI box-downsampled to (h, 2h, 3), negative ringing clamped."""
    from mirrorenv.io.images import read_image
    a = np.maximum(read_image(DATA / "hdri" / f"{name}.exr"), 0)
    f = a.shape[0] // h
    return a.reshape(h, f, 2 * h, f, 3).mean(axis=(1, 3)).astype(np.float32)


def _weighted_rel_l1(a, b, omega):
    """Solid-angle weighted relative L1 error between two lat-long maps."""
    w = omega[..., None]
    return float(np.sum(w * np.abs(a - b)) / np.sum(w * np.abs(b)))


def test01_constant_maps_stay_constant(variant_llvm_ad_rgb):
    from mirrorenv.tools.convert import convert
    from mirrorenv.forms import mapping as M
    maps = {"latlong": np.full((8, 16, 3), 2.0, np.float32),
            "cube": np.full((6, 4, 4, 3), 2.0, np.float32),
            "sphere": np.where((M.sphere_texel_solid_angle(8) > 0)[..., None], 2.0, 0.0).astype(np.float32)}
    for src, env in maps.items():
        for dst in ("latlong", "cube", "sphere"):
            out = convert(env, src, dst, size=8, samples=2)
            if dst == "sphere":
                inside = M.sphere_texel_solid_angle(8) > 0
                np.testing.assert_allclose(out[inside], 2.0, rtol=1e-5)
                assert np.all(out[~inside] == 0)
            else:
                np.testing.assert_allclose(out, 2.0, rtol=1e-5)


def test02_shapes_and_defaults(variant_llvm_ad_rgb):
    from mirrorenv.tools.convert import convert, latlong_to_cube, cube_to_sphere
    ll = _hdri(32)
    assert latlong_to_cube(ll).shape == (6, 16, 16, 3)             # N = H/2
    assert convert(ll, "latlong", "sphere").shape == (32, 32, 3)     # N = H
    assert cube_to_sphere(np.ones((6, 4, 4, 1), np.float32), size=6).shape == (6, 6, 1)
    assert convert(ll, "latlong", "latlong", size=8).shape == (8, 16, 3)


def test03_energy_is_preserved(variant_llvm_ad_rgb):
    """The integral of radiance over the sphere, sum(L * omega), is the same in every
    form: a box filter over texels preserves it up to the bilinear source lookup
    (a fraction of a percent at these sizes)."""
    from mirrorenv.tools.convert import convert
    from mirrorenv.forms import mapping as M
    ll = _hdri(64)
    e_ll = np.sum(ll * M.latlong_texel_solid_angle(64, 128)[..., None])
    cube = convert(ll, "latlong", "cube", size=32)
    e_cube = np.sum(cube * M.cube_texel_solid_angle(32)[..., None])
    sph = convert(ll, "latlong", "sphere", size=64)
    e_sph = np.sum(sph * M.sphere_texel_solid_angle(64)[..., None])
    assert e_cube == pytest.approx(e_ll, rel=0.01)
    assert e_sph == pytest.approx(e_ll, rel=0.01)


def test04_round_trip_latlong_cube_latlong(variant_llvm_ad_rgb):
    """latlong -> cube -> latlong: the error is that of two box-filter resamplings,
    which for this image is about the error of shifting it by half a texel (the
    'resampling limit', measured on the image itself)."""
    from mirrorenv.tools.convert import convert
    from mirrorenv.forms import mapping as M
    ll = _hdri(64)
    om = M.latlong_texel_solid_angle(64, 128)
    back = convert(convert(ll, "latlong", "cube"), "cube", "latlong", size=64)
    err = _weighted_rel_l1(back, ll, om)
    # half a texel in u and in v (linear interpolation of neighbours)
    shifted = 0.25 * (ll + np.roll(ll, 1, 1) + np.roll(ll, 1, 0) + np.roll(np.roll(ll, 1, 0), 1, 1))
    limit = _weighted_rel_l1(shifted, ll, om)
    assert err < 1.5 * limit, (err, limit)


def test05_round_trip_latlong_sphere_latlong(variant_llvm_ad_rgb):
    """latlong -> sphere -> latlong: within the same limit away from the rim, and the
    error concentrates at the rim (directions near -Z, the singular point of the
    sphere map, where a texel spans a wide range of polar angles)."""
    import mitsuba as mi
    from mirrorenv.tools.convert import convert
    from mirrorenv.forms import mapping as M
    ll = _hdri(64)
    om = M.latlong_texel_solid_angle(64, 128)
    back = convert(convert(ll, "latlong", "sphere", size=96), "sphere", "latlong", size=64)
    # angle of each lat-long texel from -Z (the rim)
    y, x = np.mgrid[0:64, 0:128]
    d = np.array(M.latlong_direction(mi.Point2f(((x + 0.5) / 128).ravel(), (y / 63).ravel()))).T
    near_rim = (np.arccos(np.clip(-d[:, 2], -1, 1)) < np.radians(40)).reshape(64, 128)
    rel = np.abs(back - ll).sum(-1) / (np.abs(ll).sum(-1).mean())
    err_rim = float(np.sum(om[near_rim] * rel[near_rim]) / om[near_rim].sum())
    err_rest = float(np.sum(om[~near_rim] * rel[~near_rim]) / om[~near_rim].sum())
    shifted = 0.25 * (ll + np.roll(ll, 1, 1) + np.roll(ll, 1, 0) + np.roll(np.roll(ll, 1, 0), 1, 1))
    limit = _weighted_rel_l1(shifted, ll, om)
    assert err_rest < 1.5 * limit, (err_rest, limit)
    assert err_rim > 2 * err_rest, (err_rim, err_rest)


def test06_common_tool_orientation(variant_llvm_ad_rgb):
    """A panorama's centre ('front') lands on +z, the panorama right of it on +x (the
    cross's right neighbour of +z), its top row on +y; inside +z, right is right and up
    is up (row 0): the cube a common tool makes from this panorama."""
    from mirrorenv.tools.convert import convert
    h = 32
    ll = np.zeros((h, 2 * h, 1), np.float32)
    ll[h // 2 - 1:h // 2 + 1, h - 1:h + 1] = 1     # image centre: envmap's +Z
    ll[h // 2 - 1:h // 2 + 1, 3 * h // 2 - 1:3 * h // 2 + 1] = 2   # right of it (u = 0.75)
    ll[0:2, :] = 3                                   # the top
    ll[h // 2 - 6:h // 2 - 4, h + 4:h + 6] = 4       # up and right of the centre
    cube = convert(ll, "latlong", "cube", size=16)[..., 0]
    assert cube[4, 7:9, 7:9].min() > 0.2 and cube[4, 7:9, 7:9].max() <= 1.01
    assert cube[0, 7:9, 7:9].min() > 0.4
    assert cube[2, 7:9, 7:9].min() > 2.5
    r, c = np.unravel_index(np.argmax(np.where(cube[4] > 3.5, cube[4], 0) + (cube[4] > 3.5)), (16, 16))
    assert r < 8 and c > 8


def test07_bad_input(variant_llvm_ad_rgb):
    from mirrorenv import forms
    from mirrorenv.tools.convert import convert
    from mirrorenv.runtime.errors import MirrorenvError
    ll = np.ones((4, 8, 3), np.float32)
    with pytest.raises(MirrorenvError, match="src: unknown form 'equirect'"):
        convert(ll, "equirect", "cube")
    with pytest.raises(MirrorenvError, match="dst: unknown form"):
        convert(ll, "latlong", "box")
    with pytest.raises(MirrorenvError, match=r"lat-long map must have shape \(H, 2H, C\)"):
        convert(np.ones((4, 7, 3)), "latlong", "cube")
    with pytest.raises(MirrorenvError, match="six square faces"):
        convert(np.ones((5, 4, 4, 3)), "cube", "latlong")
    with pytest.raises(MirrorenvError, match="sphere map must be square"):
        convert(np.ones((4, 5, 3)), "sphere", "latlong")
    with pytest.raises(MirrorenvError, match="with NaN values"):
        convert(np.full((4, 8, 3), np.nan), "latlong", "cube")
    with pytest.raises(MirrorenvError, match="size: must be a positive integer"):
        convert(ll, "latlong", "cube", size=0)
    with pytest.raises(MirrorenvError, match="samples: must be a positive integer"):
        convert(ll, "latlong", "cube", samples=0)
    with pytest.raises(MirrorenvError, match="sphere_orientation: unknown"):
        convert(ll, "latlong", "sphere", sphere_orientation="z-up")
    with pytest.raises(MirrorenvError, match="empty cube map"):
        forms.validate("cube", np.ones((6, 0, 0, 3)), "data")
    with pytest.raises(MirrorenvError, match="data: wrong channel count 2"):
        forms.validate("cube", np.ones((6, 2, 2, 2)), "data")
    with pytest.raises(MirrorenvError, match="data: .*texels? with negative values"):
        forms.validate("cube", -np.ones((6, 2, 2, 3)), "data")
    # negative ringing of real HDRIs is clamped by convert, not rejected (the one
    # negative-texel policy, mirrorenv.io.texels.NEGATIVE_TOLERANCE); a map that is
    # negative throughout is not ringing
    ringing = np.zeros_like(ll)
    ringing[0] = 1.0
    ringing[3, 2] = -0.001
    out = convert(ringing, "latlong", "cube", size=2)
    assert out.min() == 0 and out.max() > 0
    with pytest.raises(MirrorenvError, match="negative values"):
        convert(-0.001 * ll, "latlong", "cube", size=2)
