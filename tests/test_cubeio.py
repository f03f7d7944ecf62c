"""Cube-map layouts on disk (``mirrorenv.io.cubelayouts``): truth tests of face placement and
orientation against OpenGL's table, file round trips, and every bad-input error."""

from __future__ import annotations

import os

import numpy as np
import pytest

from mirrorenv.forms import Sphere
from mirrorenv.forms.detect import detect_form
from mirrorenv.forms.rim import read_sphere_map
from mirrorenv.io.cubelayouts import FACE_NAMES, FACES, face_paths, join_layout, read_cube, split_layout, validate_faces, write_cube
from mirrorenv.runtime.errors import MirrorenvError
from mirrorenv.io.images import write_image

ONE_IMAGE = ("cross_h", "cross_v", "strip_h", "strip_v")


# ---- OpenGL's table, written out here independently of the library -------------------

def face_directions(n: int) -> np.ndarray:
    """Unit directions at the texel centres of an OpenGL cube map, ``(6, n, n, 3)``.

    Inverts GL 4.5 table 8.19 with |ma| = 1: ``sc = 2 s - 1`` along columns and
    ``tc = 2 t - 1`` along rows, texel centres at ``(i + 0.5)/n``."""
    c = (np.arange(n) + 0.5) / n * 2 - 1
    tc, sc = np.meshgrid(c, c, indexing="ij")
    one = np.ones_like(sc)
    d = np.stack([
        np.stack([one, -tc, -sc], -1),    # +x: sc = -rz, tc = -ry, ma = rx
        np.stack([-one, -tc, sc], -1),    # -x: sc = +rz, tc = -ry
        np.stack([sc, one, tc], -1),      # +y: sc = +rx, tc = +rz
        np.stack([sc, -one, -tc], -1),    # -y: sc = +rx, tc = -rz
        np.stack([sc, -tc, one], -1),     # +z: sc = +rx, tc = -ry
        np.stack([-sc, -tc, -one], -1),   # -z: sc = -rx, tc = -ry
    ])
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def gl_lookup(d: np.ndarray):
    """OpenGL's forward rule: face index, ``s``, ``t`` of directions ``(..., 3)``."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    face = np.where((ax >= ay) & (ax >= az), np.where(x > 0, 0, 1),
                    np.where(ay >= az, np.where(y > 0, 2, 3), np.where(z > 0, 4, 5)))
    table = [(-z, -y, ax), (z, -y, ax), (x, z, ay), (x, -z, ay), (x, -y, az), (-x, -y, az)]
    sc = np.choose(face, [t[0] for t in table])
    tc = np.choose(face, [t[1] for t in table])
    ma = np.choose(face, [t[2] for t in table])
    return face, (sc / ma + 1) / 2, (tc / ma + 1) / 2


def adjacent_angles(img: np.ndarray, occupied: np.ndarray, wrap_cols=False, wrap_rows=False):
    """Angles between the directions stored in 4-neighbouring occupied pixels."""
    out = []
    for axis, wrap in ((0, wrap_rows), (1, wrap_cols)):
        a, b = img, np.roll(img, -1, axis=axis)
        ok = occupied & np.roll(occupied, -1, axis=axis)
        if not wrap:   # drop the pair that np.roll wraps round the image
            sl = [slice(None)] * 2
            sl[axis] = -1
            ok = ok.copy()
            ok[tuple(sl)] = False
        cos = np.clip(np.sum(a * b, -1), -1, 1)
        out.append(np.arccos(cos)[ok])
    return np.concatenate(out)


# ---- layouts ---------------------------------------------------------------------------

def test01_table_is_self_consistent():
    # The test's own inverse and forward table agree: every texel centre looks up itself.
    n = 8
    d = face_directions(n)
    face, s, t = gl_lookup(d)
    f_idx, i_idx, j_idx = np.meshgrid(np.arange(6), np.arange(n), np.arange(n), indexing="ij")
    assert np.array_equal(face, f_idx)
    assert np.allclose(s, (j_idx + 0.5) / n) and np.allclose(t, (i_idx + 0.5) / n)


@pytest.mark.parametrize("layout,shape", [("cross_h", (24, 32)), ("cross_v", (32, 24)),
                                          ("strip_h", (8, 48)), ("strip_v", (48, 8))])
def test02_join_split_round_trip(layout, shape):
    faces = np.random.default_rng(1).random((6, 8, 8, 3), dtype=np.float32)
    img = join_layout(faces, layout)
    assert img.shape == shape + (3,)
    assert np.array_equal(split_layout(img, layout), faces)


def test03_strips_hold_faces_in_order_unrotated():
    faces = np.random.default_rng(2).random((6, 4, 4, 1), dtype=np.float32)
    h, v = join_layout(faces, "strip_h"), join_layout(faces, "strip_v")
    for k in range(6):
        assert np.array_equal(h[:, 4 * k:4 * k + 4], faces[k])
        assert np.array_equal(v[4 * k:4 * k + 4], faces[k])


@pytest.mark.parametrize("layout", ["cross_h", "cross_v"])
def test04_cross_seams_meet(layout):
    # Store in every texel its own direction (OpenGL's table), lay the faces out, and
    # check that every two neighbouring pixels of the cross, inside a face or across a
    # seam between cells, hold neighbouring directions. Bound: two adjacent texel
    # centres are 2/N apart on the unit cube (1/N on each side of an edge), at
    # distance >= 1 from the centre, so they subtend < 2/N radians; a misplaced or
    # misturned face puts directions tens of degrees apart.
    n = 16
    img = join_layout(face_directions(n), layout)
    occupied = np.linalg.norm(img, axis=-1) > 0.5
    # The side faces of cross_h form a closed panorama (-x's left edge meets -z's right
    # edge); in cross_v the turned -z's bottom edge meets +y's top edge round the back.
    ang = adjacent_angles(img, occupied, wrap_cols=layout == "cross_h",
                          wrap_rows=layout == "cross_v")
    # Pairs checked: n (n - 1) across and n (n - 1) down inside each of the 6 faces, and
    # n across each seam: 5 shared cell sides plus the wrap-around one (the cross cuts
    # the other 6 of the cube's 12 edges).
    assert ang.size == 12 * n * (n - 1) + 6 * n
    assert ang.max() < 2.0 / n


def test05_cross_layouts_face_positions():
    faces = np.arange(6, dtype=np.float32)[:, None, None, None] * np.ones((6, 2, 2, 1), np.float32)
    h = join_layout(faces + 1, "cross_h")[::2, ::2, 0] - 1
    v = join_layout(faces + 1, "cross_v")[::2, ::2, 0] - 1
    # -1 = empty; face indices 0..5 = +x -x +y -y +z -z
    assert h.tolist() == [[-1, 2, -1, -1], [1, 4, 0, 5], [-1, 3, -1, -1]]
    assert v.tolist() == [[-1, 2, -1], [1, 4, 0], [-1, 3, -1], [-1, 5, -1]]
    # cross_v's -z is turned by 180 degrees; everything else is as in cross_h.
    rnd = np.random.default_rng(3).random((6, 4, 4, 3), dtype=np.float32)
    cv = join_layout(rnd, "cross_v")
    assert np.array_equal(cv[12:16, 4:8], rnd[5, ::-1, ::-1])
    assert np.array_equal(join_layout(rnd, "cross_h")[:12, :12], cv[:12])


# ---- files -------------------------------------------------------------------------------

@pytest.mark.parametrize("layout", ONE_IMAGE)
@pytest.mark.parametrize("ext", [".exr", ".npy"])
def test06_write_read_one_image(tmp_path, layout, ext):
    faces = np.random.default_rng(4).random((6, 8, 8, 3), dtype=np.float32) * 50
    (path,) = write_cube(tmp_path / f"cube{ext}", faces, layout)
    assert path.is_file()
    if layout == "strip_h":      # 6:1 is also py360convert's horizon: never guessed
        with pytest.raises(MirrorenvError, match="unknown face order"):
            read_cube(path)
    else:
        assert np.array_equal(read_cube(path), faces)          # auto: from the aspect ratio
    assert np.array_equal(read_cube(path, layout), faces)


def test07_write_read_hdr_png(tmp_path):
    faces = np.random.default_rng(5).random((6, 8, 8, 3), dtype=np.float32)
    write_cube(tmp_path / "c.hdr", faces * 20, "cross_v")
    # RGBE: 8-bit mantissa per texel -> relative error below 2^-7 of the largest channel
    got = read_cube(tmp_path / "c.hdr")
    assert np.all(np.abs(got - faces * 20) <= 20 * 2 ** -7 + 1e-6)
    write_cube(tmp_path / "c.png", faces, "strip_h")
    # 8-bit sRGB: half a code value, <= 0.5/255 * max slope of the decoding (~ 3.2 at 1)
    assert np.abs(read_cube(tmp_path / "c.png", "strip_h") - faces).max() < 0.5 / 255 * 3.2


@pytest.mark.parametrize("names", list(FACE_NAMES))
@pytest.mark.parametrize("marker", ["{face}", "*"])
def test08_six_files(tmp_path, names, marker):
    faces = np.random.default_rng(6).random((6, 4, 4, 3), dtype=np.float32)
    paths = write_cube(str(tmp_path / f"sky_{marker}.exr"), faces, "faces", names=names)
    assert [p.name for p in paths] == [f"sky_{k}.exr" for k in FACE_NAMES[names]]
    assert np.array_equal(read_cube(str(tmp_path / f"sky_{marker}.exr")), faces)
    assert np.array_equal(read_cube(str(tmp_path / "sky_{face}.exr"), "faces"), faces)


def test09_npy_faces_array(tmp_path):
    faces = np.random.default_rng(7).random((6, 4, 4, 1), dtype=np.float32)
    np.save(tmp_path / "f.npy", faces)
    assert np.array_equal(read_cube(tmp_path / "f.npy"), faces)
    np.save(tmp_path / "g.npy", faces[:, :, :3])
    with pytest.raises(MirrorenvError, match=r"filename '.*g\.npy': non-square faces 3x4"):
        read_cube(tmp_path / "g.npy")


def test10_write_is_all_or_nothing(tmp_path, monkeypatch):
    faces = np.ones((6, 4, 4, 3), np.float32)
    old = write_cube(str(tmp_path / "s_{face}.exr"), faces * 2, "faces")
    # A failure while renaming the fourth new file: the three already moved in are
    # taken out again and the previous files come back.
    real, calls = os.replace, []

    def flaky(src, dst):
        calls.append(dst)
        if sum(not str(s).startswith(str(tmp_path / ".s_")) for s in calls) == 4:
            raise OSError("disk full")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", flaky)
    with pytest.raises(OSError, match="disk full"):
        write_cube(str(tmp_path / "s_{face}.exr"), faces * 3, "faces")
    monkeypatch.setattr(os, "replace", real)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in old)
    assert np.array_equal(read_cube(str(tmp_path / "s_{face}.exr")), faces * 2)
    # A failure while encoding (alpha cannot go into JPEG): nothing is written at all.
    with pytest.raises(MirrorenvError, match="alpha"):
        write_cube(str(tmp_path / "j_*.jpg"), np.ones((6, 4, 4, 4), np.float32), "faces")
    assert not list(tmp_path.glob("*j_*"))


# ---- errors ------------------------------------------------------------------------------

def test11_wrong_aspect_ratio(tmp_path):
    write_image(tmp_path / "a.exr", np.ones((30, 50, 3), np.float32))
    with pytest.raises(MirrorenvError, match=r"filename '.*a\.exr': wrong aspect ratio 5:3 "
                                             r"\(50x30\) for a cube map \(expected 4:3 cross_h"):
        read_cube(tmp_path / "a.exr")
    write_image(tmp_path / "b.exr", np.ones((24, 32, 3), np.float32))
    with pytest.raises(MirrorenvError, match=r"'.*b\.exr': wrong aspect ratio 4:3 \(32x24\) "
                                             r"for layout cross_v \(expected 3:4\)"):
        read_cube(tmp_path / "b.exr", "cross_v")


def test12_six_files_errors(tmp_path):
    rng = np.random.default_rng(8)
    for i, k in enumerate(FACE_NAMES["px"]):
        write_image(tmp_path / f"a_{k}.exr", rng.random((8 if i != 3 else 4,) * 2 + (3,)))
        write_image(tmp_path / f"b_{k}.exr", rng.random((8, 8 if i != 2 else 6, 3)))
        if k != "nz":
            write_image(tmp_path / f"c_{k}.exr", rng.random((8, 8, 3)))
        write_image(tmp_path / f"d_{k}.exr", rng.random((8, 8, 3 if i != 5 else 1)))
    with pytest.raises(MirrorenvError, match=r"'.*a_ny\.exr': faces of different sizes: face -y "
                                             r"is 4x4, face \+x \('.*a_px\.exr'\) is 8x8"):
        read_cube(str(tmp_path / "a_{face}.exr"))
    with pytest.raises(MirrorenvError, match=r"'.*b_py\.exr': non-square face \+y of 6x8"):
        read_cube(str(tmp_path / "b_*.exr"))
    with pytest.raises(MirrorenvError, match=r"'.*c_\{face\}\.exr': missing face file\(s\) "
                                             r"-z \('.*c_nz\.exr'\)"):
        read_cube(str(tmp_path / "c_{face}.exr"))
    with pytest.raises(MirrorenvError, match=r"'.*d_nz\.exr': faces with different channel"):
        read_cube(str(tmp_path / "d_{face}.exr"))
    with pytest.raises(MirrorenvError, match=r"'.*e_\{face\}\.exr': no face files found"):
        read_cube(str(tmp_path / "e_{face}.exr"))
    with pytest.raises(MirrorenvError, match=r"'.*a_\{face\}\.exr': a pattern names six face "
                                             r"files, but layout strip_h is one image"):
        read_cube(str(tmp_path / "a_{face}.exr"), "strip_h")


@pytest.mark.parametrize("bad,match", [
    (np.ones((24, 32, 2)), r"wrong channel count 2 \(expected 1, 3 or 4\)"),
    (np.ones((24, 32, 3)) * np.nan, r"768 texels with NaN values, first at row 0, column 0"),
    (np.pad(np.ones((24, 31, 3)), ((0, 0), (0, 1), (0, 0)), constant_values=np.inf),
     r"24 texels with Inf values, first at row 0, column 31"),
    (-np.ones((24, 32, 3)), r"768 texels with negative values \(min -1\), first at row 0, column 0"),
    (np.ones((0, 0, 3)), r"zero-sized image \(shape \(0, 0, 3\)\)"),
])
def test13_bad_texels(tmp_path, bad, match):
    np.save(tmp_path / "x.npy", bad.astype(np.float32))
    with pytest.raises(MirrorenvError, match=r"filename '.*x\.npy': " + match):
        read_cube(tmp_path / "x.npy")


def test14_missing_unreadable_unknown_layout(tmp_path):
    with pytest.raises(MirrorenvError, match=r"filename '.*nope\.exr': file not found"):
        read_cube(tmp_path / "nope.exr")
    (tmp_path / "junk.exr").write_bytes(b"not an exr at all")
    with pytest.raises(MirrorenvError, match=r"filename '.*junk\.exr': unreadable image"):
        read_cube(tmp_path / "junk.exr")
    with pytest.raises(MirrorenvError, match=r"layout: unknown layout 'diced' \(expected one of "
                                             r"auto, cross_h, cross_v, strip_h, strip_v, horizon, "
                                             r"faces, list, dice, skylibs\)"):
        read_cube(tmp_path / "junk.exr", "diced")
    with pytest.raises(MirrorenvError, match=r"layout: unknown layout 'diced'"):
        write_cube(tmp_path / "o.exr", np.ones((6, 2, 2, 3)), "diced")
    with pytest.raises(MirrorenvError, match=r"output '.*o\.exr': layout faces needs a pattern"):
        write_cube(tmp_path / "o.exr", np.ones((6, 2, 2, 3)), "faces")
    with pytest.raises(MirrorenvError, match=r"faces: expected cube faces of shape \(6, N, N, C\)"):
        write_cube(tmp_path / "o.exr", np.ones((5, 2, 2, 3)))
    assert not (tmp_path / "o.exr").exists()


def test15_validate_faces():
    ok = validate_faces(np.ones((6, 3, 3)))
    assert ok.shape == (6, 3, 3, 1) and ok.dtype == np.float32
    with pytest.raises(MirrorenvError, match=r"data: non-square faces 4x3"):
        validate_faces(np.ones((6, 3, 4, 3)))
    with pytest.raises(MirrorenvError, match=r"data: 1 texel with negative values.*first at face 2, "
                                             r"row 1, column 0"):
        f = np.ones((6, 3, 3, 3))
        f[2, 1, 0, 1] = -0.5
        validate_faces(f)


def test16_sphere_map_and_detect_form(tmp_path):
    write_image(tmp_path / "s.exr", np.ones((16, 16, 3), np.float32))
    assert read_sphere_map(tmp_path / "s.exr", Sphere).shape == (16, 16, 3)
    write_image(tmp_path / "r.exr", np.ones((16, 20, 3), np.float32))
    with pytest.raises(MirrorenvError, match=r"filename '.*r\.exr': non-square sphere map 20x16"):
        read_sphere_map(tmp_path / "r.exr", Sphere)
    assert detect_form((8, 16, 3)) == "latlong"
    assert detect_form((8, 8)) == "sphere"
    assert [detect_form(s) for s in [(6, 8), (8, 6), (2, 12), (12, 2), (6, 4, 4, 3)]] == ["cube"] * 5
    with pytest.raises(MirrorenvError, match=r"image: aspect ratio 5:3 \(10x6\) is not an "
                                             r"environment map"):
        detect_form((6, 10, 3))
    with pytest.raises(MirrorenvError, match=r"zero-sized"):
        detect_form((0, 0, 3))


def test17_face_names_documented():
    # The names the module docstring documents, in face order.
    assert FACES == ("+x", "-x", "+y", "-y", "+z", "-z")
    assert [p.name for p in face_paths("{face}.png", "right")] == [
        "right.png", "left.png", "top.png", "bottom.png", "front.png", "back.png"]
