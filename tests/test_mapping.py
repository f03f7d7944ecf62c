"""mirrorenv.forms.mapping: the direction <-> image mappings, their Jacobians, the frames
and the seamless bilinear taps, against literal formulas and Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest


def _dirs(n, seed=0):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _v3(a):
    import mitsuba as mi
    a = np.asarray(a, np.float32)
    return mi.Vector3f(a[:, 0], a[:, 1], a[:, 2])


def test01_cube_face_uv_is_opengl_table(variant_llvm_ad_rgb):
    from mirrorenv.forms import mapping as M
    # OpenGL 4.5 table 8.19, written out: (direction, face, sc, tc, ma)
    r = np.array([0.2, -0.3, 0.1])
    rows = []
    for face, major in enumerate([(0, 1), (0, -1), (1, 1), (1, -1), (2, 1), (2, -1)]):
        d = r.copy()
        d[major[0]] = 0.9 * major[1]
        rx, ry, rz = d
        sc, tc, ma = [(-rz, -ry, rx), (rz, -ry, rx), (rx, rz, ry), (rx, -rz, ry),
                      (rx, -ry, rz), (-rx, -ry, rz)][face]
        rows.append((d, face, (sc / abs(ma) + 1) / 2, (tc / abs(ma) + 1) / 2))
    face, uv = M.cube_face_uv(_v3([row[0] for row in rows]))
    assert np.array(face).tolist() == [0, 1, 2, 3, 4, 5]
    np.testing.assert_allclose(np.array(uv.x), [row[2] for row in rows], atol=1e-6)
    np.testing.assert_allclose(np.array(uv.y), [row[3] for row in rows], atol=1e-6)


def test02_round_trips(variant_llvm_ad_rgb):
    from mirrorenv.forms import mapping as M
    d = _dirs(20000)
    v = _v3(d)
    face, uv = M.cube_face_uv(v)
    np.testing.assert_allclose(np.array(M.cube_direction(face, uv)).T, d, atol=2e-6)
    np.testing.assert_allclose(np.array(M.latlong_direction(M.latlong_uv(v))).T, d, atol=2e-5)
    r, valid = M.sphere_map_direction(M.sphere_map_st(v))
    assert bool(np.all(np.array(valid)))
    # float32 loses precision as r -> -z (the rim); 1e-3 covers the last 0.1 % of it
    np.testing.assert_allclose(np.array(r).T, d, atol=1e-3)
    for o in ("opengl", "blender"):
        back = M.sphere_to_local(M.local_to_sphere(v, o), o)
        np.testing.assert_allclose(np.array(back).T, d, atol=1e-7)
    np.testing.assert_allclose(np.array(M.cube_to_local(M.local_to_cube(v))).T, d, atol=0)


def test03_sphere_map_st_literal(variant_llvm_ad_rgb):
    import mitsuba as mi
    from mirrorenv.forms import mapping as M
    st = M.sphere_map_st(_v3([[0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 0, -1]]))
    # +z -> centre; +x at 90 deg -> radius sin(45 deg)/2 to the right; +y up
    q = np.sin(np.pi / 4) / 2
    np.testing.assert_allclose(np.array(st.x)[:3], [0.5, 0.5 + q, 0.5], atol=1e-6)
    np.testing.assert_allclose(np.array(st.y)[:3], [0.5, 0.5, 0.5 + q], atol=1e-6)
    assert abs(np.hypot(np.array(st.x)[3] - 0.5, np.array(st.y)[3] - 0.5) - 0.5) < 1e-6
    r, valid = M.sphere_map_direction(mi.Point2f([0.5, 0.02, 0.9], [0.5, 0.02, 0.9]))
    assert np.array(valid).tolist() == [True, False, False]


def test04_cube_texel_solid_angle(variant_llvm_ad_rgb):
    from mirrorenv.forms import mapping as M
    om = M.cube_texel_solid_angle(4)
    assert om.shape == (6, 4, 4)
    assert abs(om.sum() - 4 * np.pi) < 1e-12
    # Monte Carlo: the fraction of uniform directions in each texel is omega / 4 pi;
    # 4e5 directions give a binomial std of sqrt(p/n) ~ 1e-3 relative to p ~ 1/96
    n = 400000
    face, uv = M.cube_face_uv(_v3(_dirs(n, 1)))
    _, i, j = M.cube_texel_index(face, uv, 4)
    idx = (np.array(face) * 4 + np.array(j)) * 4 + np.array(i)
    hist = np.bincount(idx, minlength=96) / n
    p = om.ravel() / (4 * np.pi)
    assert np.all(np.abs(hist - p) < 5 * np.sqrt(p / n))
    # first order: the Jacobian at the texel centre times the texel area
    n8 = 8
    jj, ii = np.mgrid[0:n8, 0:n8]
    import mitsuba as mi
    J = np.array(M.cube_jacobian(mi.Point2f(((ii + 0.5) / n8).ravel(), ((jj + 0.5) / n8).ravel())))
    np.testing.assert_allclose(J.reshape(n8, n8) / n8**2, M.cube_texel_solid_angle(n8)[0], rtol=0.02)


def test05_sphere_texel_solid_angle(variant_llvm_ad_rgb):
    from mirrorenv.forms import mapping as M
    om8 = M.sphere_texel_solid_angle(8)   # corner texel [-1, -0.75]^2 misses the disk
    assert om8[0, 0] == 0 and om8[3, 3] == pytest.approx(16 / 64)
    om = M.sphere_texel_solid_angle(6)
    assert abs(om.sum() - 4 * np.pi) < 1e-9
    n = 400000
    st = M.sphere_map_st(_v3(_dirs(n, 2)))
    i = np.clip((np.array(st.x) * 6).astype(int), 0, 5)
    j = np.clip(((1 - np.array(st.y)) * 6).astype(int), 0, 5)
    hist = np.bincount(j * 6 + i, minlength=36) / n
    p = om.ravel() / (4 * np.pi)
    assert np.all(np.abs(hist - p) <= 5 * np.sqrt(p / n) + 1e-12)
    assert M.sphere_map_jacobian() * np.pi / 4 == pytest.approx(4 * np.pi)


def test06_latlong_matches_stock_envmap(variant_llvm_ad_rgb):
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.forms import mapping as M
    img = np.random.default_rng(3).random((6, 12, 3)).astype(np.float32) * 4
    env = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(img)})
    d = _v3(_dirs(5000, 4))
    si = dr.zeros(mi.SurfaceInteraction3f, 5000)
    si.wi = -d
    ref = np.array(env.eval(si))
    taps = M.latlong_bilinear_taps(M.latlong_uv(d), 12, 6)
    ours = np.array(M.gather_taps(mi.Color3f, mi.Float(img.ravel()), taps))
    np.testing.assert_allclose(ours, ref, rtol=1e-4, atol=1e-5)
    om = M.latlong_texel_solid_angle(6, 12)
    assert om.shape == (6, 12) and abs(om.sum() - 4 * np.pi) < 1e-12


def test07_horizontal_cross_is_seamless(variant_llvm_ad_rgb):
    """Faces in OpenGL orientation assembled as ``. +Y . . / -X +Z +X -Z / . -Y . .``:
    texels facing each other across every seam of the cross are one texel apart."""
    import mitsuba as mi
    from mirrorenv.forms import mapping as M
    n = 8
    c = (np.arange(n) + 0.5) / n

    def edge(face, which):
        s = {"left": np.full(n, c[0]), "right": np.full(n, c[-1]), "top": c, "bottom": c}[which]
        t = {"left": c, "right": c, "top": np.full(n, c[0]), "bottom": np.full(n, c[-1])}[which]
        return np.array(M.cube_direction(mi.UInt32(face), mi.Point2f(s, t))).T

    seams = [(2, "bottom", 4, "top"), (4, "bottom", 3, "top"), (1, "right", 4, "left"),
             (4, "right", 0, "left"), (0, "right", 5, "left")]
    texel = 2 * np.arctan(1 / n)          # angle between texel centres at a face edge
    for fa, ea, fb, eb in seams:
        ang = np.arccos(np.clip(np.sum(edge(fa, ea) * edge(fb, eb), axis=1), -1, 1))
        assert np.all(ang < 1.01 * texel), (fa, fb, ang)


def _smooth(d):
    return 1.0 + 0.5 * d[..., 0] - 0.3 * d[..., 1] * d[..., 2] + 0.2 * d[..., 2] ** 2


def test08_cube_bilinear_is_seamless(variant_llvm_ad_rgb):
    """A smooth function sampled into a cube map comes back smooth across every edge
    and corner: near edges and corners the lookup is as accurate as inside faces
    (bilinear error O(h^2)); a clamped lookup would be off by O(h) there."""
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.forms import mapping as M
    n = 16
    texel = dr.arange(mi.UInt32, 6 * n * n)
    face, rem = texel // (n * n), texel % (n * n)
    uv = mi.Point2f((mi.Float(rem % n) + 0.5) / n, (mi.Float(rem // n) + 0.5) / n)
    data = _smooth(np.array(M.cube_direction(face, uv)).T).astype(np.float32)
    d = _dirs(200000, 5)
    f, uvq = M.cube_face_uv(_v3(d))
    got = np.array(M.gather_taps(mi.Float, mi.Float(data), M.cube_bilinear_taps(f, uvq, n)))
    err = np.abs(got - _smooth(d))
    s, t = np.array(uvq.x), np.array(uvq.y)
    near_edge = (np.minimum(np.minimum(s, 1 - s), np.minimum(t, 1 - t)) < 0.5 / n)
    near_corner = (np.minimum(s, 1 - s) < 0.5 / n) & (np.minimum(t, 1 - t) < 0.5 / n)
    inner = err[~near_edge].max()
    assert near_corner.sum() > 50
    # The folded taps sit up to half a texel *along* the edge from where the extended
    # face grid would put them (as in ARB_seamless_cube_map), so the error there is
    # first order but of the size of the interior one; a clamped per-face lookup is
    # discontinuous instead (checked below).
    assert err[near_edge].max() < 5 * inner, (err[near_edge].max(), inner)
    assert err[near_corner].max() < 5 * inner

    def look(p):
        return np.array(M.gather_taps(mi.Float, mi.Float(data),
                                      M.cube_bilinear_taps(*M.cube_face_uv(_v3(p)), n)))
    # Continuity: pairs of points eps apart straddling random points of the 12 edges.
    # The lookup's slope is about |grad f| <~ 1 per radian times the texel-space
    # stretch (< 2), so pairs must agree to ~4 eps; a seam would show a jump of about
    # |grad f| * one texel = 2/n ~ 0.1.
    eps = 1e-4
    p = _dirs(20000, 6)
    order = np.argsort(-np.abs(p), axis=1)
    rows = np.arange(len(p))
    a1, a2 = order[:, 0], order[:, 1]
    p[rows, a2] = np.sign(p[rows, a2]) * np.abs(p[rows, a1])     # onto the edge
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    step = np.zeros_like(p)
    step[rows, a1] = np.sign(p[rows, a1])
    step[rows, a2] = -np.sign(p[rows, a2])
    assert np.abs(look(p + eps * step) - look(p - eps * step)).max() < 4 * 2 * eps * 1.5
    # ... and around the 8 corners: every point within eps of a corner agrees
    for corner in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T:
        q = corner / np.sqrt(3) + eps * _dirs(200, int(corner @ [1, 3, 9]) + 20)
        v = look(q)
        assert v.max() - v.min() < 8 * eps * 2, corner


def test09_taps_partition_of_unity(variant_llvm_ad_rgb):
    from mirrorenv.forms import mapping as M
    v = _v3(_dirs(20000, 8))
    for taps in (M.cube_bilinear_taps(*M.cube_face_uv(v), 5),
                 M.sphere_bilinear_taps(M.sphere_map_st(v), 7),
                 M.latlong_bilinear_taps(M.latlong_uv(v), 10, 5)):
        total = sum(np.array(w) for _, w in taps)
        np.testing.assert_allclose(total, 1.0, atol=1e-5)
        assert all(np.all(np.array(w) >= 0) for _, w in taps)


def test10_orientations(variant_llvm_ad_rgb):
    from mirrorenv.forms import mapping as M
    from mirrorenv.runtime.errors import MirrorenvError
    # Blender's Mirror Ball: the image centre is Blender's -Y, the top +Z, the right +X,
    # i.e. Mitsuba's -X, +Y, +Z (Mitsuba's axes x, y, z are Blender's y, z, x)
    st = M.sphere_map_st(M.local_to_sphere(_v3([[-1, 0, 0], [0, 1, 0], [0, 0, 1]]), "blender"))
    sx, sy = np.array(st.x), np.array(st.y)
    assert sx[0] == pytest.approx(0.5) and sy[0] == pytest.approx(0.5)
    assert sy[1] > 0.8 and sx[1] == pytest.approx(0.5)
    assert sx[2] > 0.8 and sy[2] == pytest.approx(0.5)
    # the cube frame is the local frame mirrored in x: local +Z -> face +z, local -X -> +x
    face, _ = M.cube_face_uv(M.local_to_cube(_v3([[0, 0, 1], [-1, 0, 0], [0, 1, 0]])))
    assert np.array(face).tolist() == [4, 0, 2]
    with pytest.raises(MirrorenvError, match="orientation: unknown sphere-map orientation 'up'"):
        M.local_to_sphere(_v3([[0, 0, 1]]), "up")


def test11_cube_edge_table(variant_llvm_ad_rgb):
    """Every tap beyond an edge lands on a neighbour texel whose centre is close to
    the virtual texel centre on the extended face plane (within 2/n rad, about one
    texel), and the numeric frame table is the one the Dr.Jit code uses."""
    import mitsuba as mi
    from mirrorenv.forms import mapping as M
    fr = M.cube_face_frame(mi.UInt32(np.arange(6)))
    np.testing.assert_array_equal(np.stack([np.array(x).T for x in fr], 1), M.CUBE_FACE_FRAMES)
    for n in (1, 2, 5, 16):
        table = M.cube_edge_table(n)
        c = (2.0 * np.arange(n) + 1.0) / n - 1.0
        for f in range(6):
            nf, ds, dt = M.CUBE_FACE_FRAMES[f]
            for side in range(4):
                f2, i0, di, j0, dj = table[f, side]
                beyond = [-1 - 1 / n, 1 + 1 / n][side % 2]
                a, b = (np.full(n, beyond), c) if side < 2 else (c, np.full(n, beyond))
                virtual = nf + a[:, None] * ds + b[:, None] * dt
                virtual /= np.linalg.norm(virtual, axis=1, keepdims=True)
                k = np.arange(n)
                uv = mi.Point2f((i0 + di * k + 0.5) / n, (j0 + dj * k + 0.5) / n)
                got = np.array(M.cube_direction(mi.UInt32(np.full(n, f2)), uv)).T
                ang = np.arccos(np.clip(np.sum(got * virtual, axis=1), -1, 1))
                assert f2 != f and np.all(ang < 2.0 / n), (n, f, side, ang)


def test12_lane_varying_width_zero_on_masked_lanes(variant_llvm_ad_rgb):
    """Lat-long and cylinder taps at lane-varying level sizes (``mi.Int32``): lanes a
    masked gather skipped read a width of 0 (the ray tree's symbolic branches do this),
    which must not divide by zero (SIGFPE on the LLVM backend, killing the process:
    every render of a glass in a ``latlongmap`` with mirror's tree crashed), and the
    live lanes' taps equal those at the integer size."""
    import mitsuba as mi
    from mirrorenv.forms import mapping as M
    v = _v3(_dirs(16, 12))
    uv = M.latlong_uv(v)
    width = mi.Int32(np.where(np.arange(16) % 2 == 0, 0, 16).astype(np.int32))
    height = mi.Int32(np.where(np.arange(16) % 2 == 0, 0, 8).astype(np.int32))
    for taps_of, uv_k in ((M.latlong_bilinear_taps, uv),
                          (M.cylinder_bilinear_taps, M.cylinder_uh(v))):
        lanes = taps_of(uv_k, width, height)
        fixed = taps_of(uv_k, 16, 8)
        for (i, w), (i0, w0) in zip(lanes, fixed):
            np.testing.assert_array_equal(np.array(i)[1::2], np.array(i0)[1::2])
            np.testing.assert_array_equal(np.array(w)[1::2], np.array(w0)[1::2])
