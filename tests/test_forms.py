"""The environment-map forms (:mod:`mirrorenv.forms`): the registry, the contract every
form offers (grid, directions, solid angles, neighbours, lookup taps), the one
negative-texel policy, and the emitters' texel store against the plain taps."""

from __future__ import annotations

import numpy as np
import pytest

from mirrorenv.runtime.errors import MirrorenvError


def _directions(m=20000, seed=0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(m, 3))
    # a quarter of them near the sphere map's rim (-z) and near cube edges
    d[: m // 4, 2] = -np.abs(d[: m // 4, 2]) * 20
    d[m // 4: m // 2] /= np.abs(d[m // 4: m // 2]).max(axis=1, keepdims=True)
    d[m // 4: m // 2, 0] = np.sign(d[m // 4: m // 2, 0])
    return (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)


def test01_registry(variant_llvm_ad_rgb):
    from mirrorenv import forms
    assert forms.names()[:3] == ("latlong", "cube", "sphere")
    for name, plugin, grid in (("latlong", "envmap", (4, 8)), ("cube", "cubemap", (6, 4, 4)),
                               ("sphere", "spheremap", (4, 4))):
        f = forms.get(name, 4)
        assert f.name == name and f.plugin == plugin and f.grid == grid and f.resolution == 4
        assert f.describe().startswith(name)
    assert forms.get("sphere", 4, orientation="blender").orientation == "blender"
    with pytest.raises(MirrorenvError, match="form: unknown form 'box'"):
        forms.get("box", 4)
    with pytest.raises(MirrorenvError, match="resolution: must be an integer"):
        forms.get("cube", 4.5)
    with pytest.raises(MirrorenvError, match="resolution: latlong needs at least 2"):
        forms.get("latlong", 1)
    with pytest.raises(MirrorenvError, match="colour: not an option"):
        forms.get("cube", 4, colour="red")


@pytest.mark.parametrize("name", ["latlong", "cube", "sphere"])
def test02_geometry_contract(variant_llvm_ad_rgb, name):
    """Texel-centre directions are unit vectors, solid angles sum to 4 pi over the
    valid texels, neighbour pairs are distinct valid texels, and the bilinear taps of
    any direction are valid texels whose weights sum to 1."""
    import mitsuba as mi
    from mirrorenv import forms
    f = forms.get(name, 8)
    d = f.directions()
    assert d.shape == f.grid + (3,)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1)[f.valid()], 1.0, atol=1e-6)
    omega = f.solid_angles()
    assert omega.shape == f.grid and abs(omega[f.valid()].sum() - 4 * np.pi) < 1e-9
    pairs = f.neighbours()
    v = f.valid().ravel()
    assert pairs.ndim == 2 and pairs.shape[1] == 2 and np.all(pairs[:, 0] != pairs[:, 1])
    assert np.all(v[pairs]) and pairs.max() < f.texel_count
    dirs = _directions(4000)
    taps = f.lookup_taps(mi.Vector3f(dirs[:, 0], dirs[:, 1], dirs[:, 2]))
    w = sum(np.array(t[1]) for t in taps)
    np.testing.assert_allclose(w, 1.0, atol=1e-5)
    for idx, wk in taps:
        idx, wk = np.array(idx), np.array(wk)
        assert np.all(v[idx[wk > 0]])


def test03_validate_one_negative_texel_policy(variant_llvm_ad_rgb):
    """Ringing (negatives within 5 % of the mean |value|) is clamped, anything more
    negative is an error, the same for every form and every reader."""
    from mirrorenv import forms
    a = np.ones((6, 2, 2, 3), np.float32)
    a[0, 0, 0, 0] = -0.01
    out = forms.validate("cube", a)
    assert out.min() == 0 and out.shape == (6, 2, 2, 3)
    a[0, 0, 0, 0] = -1.0
    with pytest.raises(MirrorenvError, match=r"data: 1 texel with negative values \(min -1\)"):
        forms.validate("cube", a)
    with pytest.raises(MirrorenvError, match="six square faces"):
        forms.validate("cube", np.ones((5, 2, 2, 3)))
    with pytest.raises(MirrorenvError, match="sphere map must be square"):
        forms.validate("sphere", np.ones((4, 5, 3)))
    assert forms.validate("latlong", np.ones((2, 4))).shape == (2, 4, 1)


@pytest.mark.parametrize("name", ["cube", "sphere"])
def test04_texel_store_is_the_same_lookup(variant_llvm_ad_rgb, name):
    """The emitters read a padded 4-float store (2 x 2 blocks, no fold or mask logic
    per lookup); it returns the plain seamless / disk-masked taps' values to float
    rounding (2 ulp of values in [0, 1)), at the rim and cube edges too."""
    import mitsuba as mi
    from mirrorenv import forms
    from mirrorenv.forms import mapping
    f = forms.get(name, 10)
    rng = np.random.default_rng(2)
    tex = rng.random(f.grid + (3,)).astype(np.float32)
    values = mi.Float(tex.ravel())
    dirs = _directions()
    d = mi.Vector3f(dirs[:, 0], dirs[:, 1], dirs[:, 2])
    plain = np.array(mapping.gather_taps(mi.Color3f, values, f.lookup_taps(d))).T
    v = f.store_lookup(f.texel_store(values, 3), d)
    stored = np.stack([np.array(v.x), np.array(v.y), np.array(v.z)], axis=1)
    np.testing.assert_allclose(stored, plain, atol=2.4e-7, rtol=0)
