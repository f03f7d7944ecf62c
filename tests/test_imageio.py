"""Image reading and writing (``mirrorenv.io.images``): round trips per format with
tolerances from each format's precision, sRGB decoding against the standard's numbers,
and every bad-input error."""

from __future__ import annotations

import numpy as np
import pytest

from mirrorenv.runtime.errors import MirrorenvError
from mirrorenv.io.images import check_writable, linear_to_srgb, read_image, srgb_to_linear, write_image
from mirrorenv.io.texels import check_texels

RNG = np.random.default_rng(0)


def test01_srgb_curve():
    # IEC 61966-2-1: linear segment below 0.04045, 2.4 power above; 0.5 decodes to 0.2140.
    x = np.array([0.0, 0.04045, 0.5, 1.0], np.float32)
    assert np.allclose(srgb_to_linear(x), [0.0, 0.04045 / 12.92, 0.214041, 1.0], atol=1e-6)
    y = np.linspace(0, 1, 101, dtype=np.float32)
    assert np.allclose(linear_to_srgb(srgb_to_linear(y)), y, atol=1e-6)
    assert np.allclose(linear_to_srgb(np.array([-1.0, 7.0])), [0.0, 1.0], atol=1e-6)


@pytest.mark.parametrize("c", [1, 2, 3, 4, 5])
def test02_exr_round_trip(tmp_path, c):
    a = (RNG.random((5, 7, c)) * 100).astype(np.float32)
    write_image(tmp_path / "a.exr", a)
    b = read_image(tmp_path / "a.exr")
    assert b.dtype == np.float32 and np.array_equal(a, b)   # float32 channels: exact


def test03_exr_half_and_layers(tmp_path):
    import OpenEXR
    h = RNG.random((4, 6)).astype(np.float16)
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(hdr, {"R": h, "G": h * 2, "B": h * 3}) as f:
        f.write(str(tmp_path / "half.exr"))
    a = read_image(tmp_path / "half.exr")
    assert a.shape == (4, 6, 3) and np.array_equal(a[..., 2], (h * 3).astype(np.float32))
    with OpenEXR.File(hdr, {"diffuse.R": h, "diffuse.G": h, "diffuse.B": h, "depth.Z": h}) as f:
        f.write(str(tmp_path / "layer.exr"))
    assert read_image(tmp_path / "layer.exr").shape == (4, 6, 3)
    with OpenEXR.File(hdr, {"a.R": h, "a.G": h, "a.B": h, "b.Y": h}) as f:
        f.write(str(tmp_path / "two.exr"))
    with pytest.raises(MirrorenvError, match=r"image '.*two\.exr': ambiguous EXR layers a, b"):
        read_image(tmp_path / "two.exr")


def test04_hdr_round_trip(tmp_path):
    a = (RNG.random((6, 5, 3)) * 1000).astype(np.float32) + 1e-3
    write_image(tmp_path / "a.hdr", a)
    b = read_image(tmp_path / "a.hdr")
    # RGBE shares one exponent per texel and keeps 8 mantissa bits: the error is below
    # 2^-7 of the texel's largest channel (truncation) and below 1 ulp of that scale.
    assert b.shape == a.shape
    assert np.all(np.abs(a - b) <= a.max(axis=-1, keepdims=True) * 2 ** -7)
    write_image(tmp_path / "g.hdr", np.full((2, 3, 1), 0.5, np.float32))
    assert np.allclose(read_image(tmp_path / "g.hdr"), 0.5)          # grey -> 3 equal channels
    write_image(tmp_path / "n.hdr", np.full((2, 3, 3), -2.0, np.float32))
    assert np.all(read_image(tmp_path / "n.hdr") == 0.0)             # no sign bit: clipped
    with pytest.raises(MirrorenvError, match=r"cannot store 4 channels in '.*x\.hdr'"):
        write_image(tmp_path / "x.hdr", np.ones((2, 2, 4)))
    assert not list(tmp_path.glob("*x*"))


def test05_png_8bit_srgb(tmp_path):
    import mitsuba as mi
    codes = np.array([[[0, 128, 255]]], np.uint8)
    mi.Bitmap(codes, pixel_format=mi.Bitmap.PixelFormat.RGB).write(str(tmp_path / "c.png"))
    # 128/255 = 0.50196 decodes to 0.21586 (IEC 61966-2-1)
    assert np.allclose(read_image(tmp_path / "c.png")[0, 0], [0.0, 0.215861, 1.0], atol=1e-5)
    a = RNG.random((5, 4, 3)).astype(np.float32)
    write_image(tmp_path / "a.png", a)
    # Half a code value of 8-bit sRGB times the decoding's largest slope (2.4/1.055*... <= 3.2)
    assert np.abs(read_image(tmp_path / "a.png") - a).max() < 0.5 / 255 * 3.2
    rgba = np.concatenate([a, np.full((5, 4, 1), 0.5, np.float32)], -1)
    write_image(tmp_path / "rgba.png", rgba)
    # alpha is stored and read back linear: 0.5 -> code 128 -> 0.50196
    assert np.allclose(read_image(tmp_path / "rgba.png")[..., 3], 128 / 255)


def test06_png_16bit_grey_alpha_palette(tmp_path):
    import mitsuba as mi
    from PIL import Image
    codes = np.array([[0, 1000, 32768, 65535]], np.uint16)
    mi.Bitmap(codes, pixel_format=mi.Bitmap.PixelFormat.Y).write(str(tmp_path / "g16.png"))
    a = read_image(tmp_path / "g16.png")
    assert a.shape == (1, 4, 1)
    assert np.allclose(a[0, :, 0], srgb_to_linear(codes[0] / 65535.0), atol=1e-6)
    Image.fromarray(np.array([[[10, 200]]], np.uint8), "LA").save(tmp_path / "la.png")
    assert np.allclose(read_image(tmp_path / "la.png")[0, 0],
                       [srgb_to_linear(np.float32(10 / 255)), 200 / 255], atol=1e-6)
    Image.fromarray(np.array([[[255, 0, 0], [0, 0, 255]]], np.uint8)).convert("P").save(
        tmp_path / "p.png")
    assert np.allclose(read_image(tmp_path / "p.png")[0], [[1, 0, 0], [0, 0, 1]], atol=1e-6)


def test07_jpeg(tmp_path):
    a = np.full((8, 8, 3), [0.2, 0.5, 0.8], np.float32)
    write_image(tmp_path / "a.jpg", a)
    # A flat image survives JPEG's DCT up to chroma rounding: a few code values.
    assert np.abs(read_image(tmp_path / "a.jpg") - a).max() < 4 / 255 * 3.2
    write_image(tmp_path / "g.jpeg", np.full((8, 8), 0.5, np.float32))
    assert read_image(tmp_path / "g.jpeg").shape == (8, 8, 1)


def test08_npy(tmp_path):
    a = RNG.random((3, 4, 2)).astype(np.float32)
    write_image(tmp_path / "a.npy", a)
    assert np.array_equal(read_image(tmp_path / "a.npy"), a)
    np.save(tmp_path / "i.npy", np.arange(6, dtype=np.int16).reshape(2, 3))
    assert read_image(tmp_path / "i.npy").tolist() == [[[0], [1], [2]], [[3], [4], [5]]]
    np.save(tmp_path / "s.npy", np.array([["a"]]))
    with pytest.raises(MirrorenvError, match=r"image '.*s\.npy': holds a <U1 array, not numbers"):
        read_image(tmp_path / "s.npy")
    np.save(tmp_path / "f.npy", np.ones((6, 2, 2, 3)))
    with pytest.raises(MirrorenvError, match=r"'.*f\.npy': expected an \(H, W\) or \(H, W, C\) "
                                             r"image, got shape \(6, 2, 2, 3\)"):
        read_image(tmp_path / "f.npy")


def test09_read_errors(tmp_path):
    with pytest.raises(MirrorenvError, match=r"^env '.*missing\.exr': file not found$"):
        read_image(tmp_path / "missing.exr", "env")
    with pytest.raises(MirrorenvError, match=r"image '.*': is a folder"):
        read_image(tmp_path)
    (tmp_path / "a.tiff").write_bytes(b"II*\0")
    with pytest.raises(MirrorenvError, match=r"'.*a\.tiff': cannot read '\.tiff' files"):
        read_image(tmp_path / "a.tiff")
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(MirrorenvError, match=r"'.*empty\.png': unreadable image \(the file is empty\)"):
        read_image(tmp_path / "empty.png")
    for ext, junk in [(".png", b"\x89PNG\r\n\x1a\n" + b"garbage" * 9), (".jpg", b"\xff\xd8\xffjunk" * 9),
                      (".exr", b"v/1\x01" + b"junk" * 9), (".hdr", b"#?RADIANCE\njunk"),
                      (".npy", b"\x93NUMPY junk")]:
        (tmp_path / f"bad{ext}").write_bytes(junk)
        with pytest.raises(MirrorenvError) as e:
            read_image(tmp_path / f"bad{ext}", "photo")
        msg = str(e.value)
        assert msg.startswith(f"photo '{tmp_path / f'bad{ext}'}': unreadable image (") and "\n" not in msg
    np.save(tmp_path / "z.npy", np.zeros((0, 4, 3), np.float32))
    with pytest.raises(MirrorenvError, match=r"'.*z\.npy': zero-sized image \(shape \(0, 4, 3\)\)"):
        read_image(tmp_path / "z.npy")
    nan = np.ones((3, 4, 3), np.float32)
    nan[1, 2, 0], nan[2, 3, 1] = np.nan, np.inf
    write_image(tmp_path / "nan.exr", nan)
    with pytest.raises(MirrorenvError, match=r"'.*nan\.exr': 2 texels with NaN/Inf values, "
                                             r"first at row 1, column 2"):
        read_image(tmp_path / "nan.exr")


def test10_check_texels():
    a = check_texels(np.ones((2, 3)), "data")
    assert a.shape == (2, 3, 1) and a.dtype == np.float32 and a.flags.c_contiguous
    with pytest.raises(MirrorenvError, match=r"^data: wrong channel count 2 \(expected 1, 3 or 4\)$"):
        check_texels(np.ones((2, 3, 2)), "data")
    with pytest.raises(MirrorenvError, match=r"^filename 'e\.exr': wrong channel count 4 \(expected 3\)$"):
        check_texels(np.ones((2, 3, 4)), "filename", "e.exr", channels=(3,))
    b = np.ones((2, 3, 3))
    b[1, 0, 2] = -0.5
    with pytest.raises(MirrorenvError, match=r"^x 'p': 1 texel with negative values \(min -0\.5\), "
                                             r"first at row 1, column 0; radiance must be >= 0$"):
        check_texels(b, "x", "p")
    # Compression ringing (Poly Haven's HDRIs go down to -1.4% of their mean) is clamped.
    b[1, 0, 2] = -0.04
    assert check_texels(b).min() == 0.0
    with pytest.raises(MirrorenvError, match=r"negative values \(min -0\.04\)"):
        check_texels(b, negative_tolerance=0)
    with pytest.raises(MirrorenvError, match=r"zero-sized image \(shape \(2, 0, 3\)\)"):
        check_texels(np.ones((2, 0, 3)))
    with pytest.raises(MirrorenvError, match=r"not a numeric image"):
        check_texels([["a"]])


def test11_write_errors_leave_nothing(tmp_path):
    with pytest.raises(MirrorenvError, match=r"cannot store 5 channels in '.*a\.png'"):
        write_image(tmp_path / "a.png", np.ones((2, 2, 5)))
    with pytest.raises(MirrorenvError, match=r"cannot store an alpha channel in '.*a\.jpg'"):
        write_image(tmp_path / "a.jpg", np.ones((2, 2, 4)))
    with pytest.raises(MirrorenvError, match=r"image: expected shape \(H, W, C\)"):
        write_image(tmp_path / "a.exr", np.ones((0, 2, 3)))
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(MirrorenvError, match=r"^-o '.*a\.tif': cannot write '\.tif' files"):
        check_writable(tmp_path / "a.tif", "-o")
    with pytest.raises(MirrorenvError, match=r"folder '.*nodir' does not exist"):
        check_writable(tmp_path / "nodir" / "a.exr")
    (tmp_path / "d.exr").mkdir()
    with pytest.raises(MirrorenvError, match=r"'.*d\.exr': is a folder"):
        check_writable(tmp_path / "d.exr")
    (tmp_path / "afile").write_text("")
    with pytest.raises(MirrorenvError, match=r"'.*afile' is not a folder"):
        check_writable(tmp_path / "afile" / "a.exr")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "d.exr"]   # probe removed


def test12_project_hdris_are_valid_environments():
    # The shipped HDRIs hold the ringing of lossy HDR compression (down to -1.4% of the
    # mean): they must load as valid environments, clamped to >= 0.
    from conftest import DATA
    for path in sorted((DATA / "hdri").glob("*.exr")):
        a = check_texels(read_image(path, "filename"), "filename", path, channels=(3,))
        assert a.shape == (512, 1024, 3) and a.min() >= 0
