"""Display output (exposure, tone mapping operators) and Portable Float Maps (.pfm),
checked against the operators' published formulas and Mitsuba's own PFM reader/writer."""

import numpy as np
import pytest

import mirrorenv  # noqa: F401  (a variant for mi.Bitmap)
import mitsuba as mi
from mirrorenv.runtime.errors import MirrorenvError
from mirrorenv.io.images import linear_to_srgb, read_image, srgb_to_linear, tonemap, write_image
from conftest import SCENES


def _image(h=5, w=7, c=3, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.random((h, w, c)) * 4).astype(np.float32)


# ----------------------------------------------------------------------------------
# PFM
# ----------------------------------------------------------------------------------

def _parse_pfm(raw: bytes):
    """An independent reading of the bytes: header lines, then float32 rows."""
    magic, size, scale, data = raw.split(b"\n", 3)
    w, h = map(int, size.split())
    c = 3 if magic == b"PF" else 1
    return magic, w, h, float(scale), np.frombuffer(data, "<f4" if float(scale) < 0 else ">f4").reshape(h, w, c)


def test01_pfm_write_follows_the_convention(tmp_path):
    a = _image()
    a[0, 0] = [1, 2, 3]             # top-left
    write_image(tmp_path / "a.pfm", a)
    magic, w, h, scale, rows = _parse_pfm((tmp_path / "a.pfm").read_bytes())
    assert (magic, w, h, scale) == (b"PF", 7, 5, -1.0)     # little-endian, scale 1
    assert np.array_equal(rows[::-1], a)                     # bottom row first
    assert np.array_equal(rows[-1, 0], [1, 2, 3])
    g = _image(c=1)
    write_image(tmp_path / "g.pfm", g)
    assert _parse_pfm((tmp_path / "g.pfm").read_bytes())[0] == b"Pf"
    assert np.array_equal(read_image(tmp_path / "g.pfm"), g)


def test02_pfm_round_trip_and_mitsubas_reader_and_writer_agree(tmp_path):
    a = _image()
    write_image(tmp_path / "ours.pfm", a)
    assert np.array_equal(read_image(tmp_path / "ours.pfm"), a)          # bit exact
    assert np.array_equal(np.array(mi.Bitmap(str(tmp_path / "ours.pfm"))), a)   # Mitsuba reads ours
    mi.Bitmap(a).write(str(tmp_path / "mitsuba.pfm"))                    # Mitsuba's writer
    assert np.array_equal(read_image(tmp_path / "mitsuba.pfm"), a)
    assert (tmp_path / "mitsuba.pfm").read_bytes() == (tmp_path / "ours.pfm").read_bytes()


def test03_pfm_big_endian_and_scale_as_mitsuba_reads_them(tmp_path):
    a = _image()
    # Positive scale: big-endian; |scale| multiplies the values (Mitsuba and pbrt).
    path = tmp_path / "be.pfm"
    path.write_bytes(b"PF\n7 5\n2.5\n" + np.ascontiguousarray(a[::-1], ">f4").tobytes())
    ours = read_image(path)
    assert np.allclose(ours, 2.5 * a, rtol=1e-6)
    assert np.array_equal(ours, np.array(mi.Bitmap(str(path))))
    # Header tokens separated by any white space (one line, as some writers do).
    path.write_bytes(b"Pf 7 5 -1.0\n" + np.ascontiguousarray(a[::-1, :, :1], "<f4").tobytes())
    assert np.array_equal(read_image(path), a[..., :1])
    # Windows line ends (CR LF) after each header line.
    path.write_bytes(b"PF\r\n7 5\r\n-1\r\n" + np.ascontiguousarray(a[::-1], "<f4").tobytes())
    assert np.array_equal(read_image(path), a)


@pytest.mark.parametrize("content, says", [
    (b"P6\n7 5\n255\n" + bytes(105), "not a PFM file"),
    (b"PF\n7 5\n-1\n" + bytes(100), "truncated PFM data"),
    (b"PF\n70000 70000\n-1\n" + bytes(100), "truncated PFM data"),   # refused before allocating
    (b"PF\n7 5\n0\n" + bytes(420), "scale"),
    (b"PF\n7 x\n-1\n" + bytes(420), "malformed PFM header"),
    (b"PF\n0 5\n-1\n", "not positive"),
    (b"PF\n7", "header"),
])
def test04_bad_pfm_is_a_one_line_error(tmp_path, content, says):
    path = tmp_path / "bad.pfm"
    path.write_bytes(content)
    with pytest.raises(MirrorenvError, match=says) as e:
        read_image(path)
    assert "bad.pfm" in str(e.value) and "\n" not in str(e.value)


def test05_pfm_cannot_hold_alpha(tmp_path):
    with pytest.raises(MirrorenvError, match="PFM holds grey or RGB"):
        write_image(tmp_path / "a.pfm", _image(c=4))
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------------
# Tone mapping
# ----------------------------------------------------------------------------------

def test06_operators_follow_their_formulas():
    x = np.linspace(0, 20, 401, dtype=np.float32)
    grey = np.repeat(x[:, None], 3, axis=1)[None]                     # (1, N, 3), L = x
    clip, rein, aces = (tonemap(grey, 0, op)[0, :, 0] for op in ("clip", "reinhard", "aces"))
    assert np.allclose(clip, np.minimum(x, 1))
    assert np.allclose(rein, x / (1 + x), atol=1e-6)                 # Reinhard eq. 3
    assert rein[20] == pytest.approx(0.5, abs=1e-6)                  # x = 1 -> 1/2
    # Narkowicz: "1 on input maps to ~0.8" (2.54 / 3.16 = 0.8038); 0 -> 0; saturates.
    assert aces[20] == pytest.approx(2.54 / 3.16, abs=1e-6)
    assert aces[0] == 0 and aces[-1] == 1
    for y in (rein, aces):
        assert np.all(np.diff(y) >= -1e-7) and y.max() <= 1          # monotonic, in range
    # Exposure is a factor 2^EV before the operator.
    assert np.allclose(tonemap(grey, 1.5, "reinhard"), tonemap(grey * 2 ** 1.5, 0, "reinhard"))


def test07_reinhard_keeps_hue():
    c = np.array([[[2.0, 1.0, 0.25]]], np.float32)
    out = tonemap(c, 0, "reinhard")[0, 0]
    L = c[0, 0] @ [0.2126, 0.7152, 0.0722]
    assert np.allclose(out, c[0, 0] / (1 + L), atol=1e-6)
    assert np.allclose(out / out[0], c[0, 0] / c[0, 0, 0], atol=1e-6)  # ratios unchanged


def test08_png_write_applies_exposure_and_operator(tmp_path):
    a = _image()
    a[..., :] *= np.linspace(0.01, 1, 7, dtype=np.float32)[None, :, None]
    for ev, op in ((0, "clip"), (-1, "clip"), (1, "reinhard"), (0.5, "aces")):
        path = tmp_path / f"x_{op}_{ev}.png"
        write_image(path, a, exposure=ev, tonemap=op)
        got = np.round(linear_to_srgb(read_image(path)) * 255)
        want = np.round(linear_to_srgb(tonemap(a, ev, op)) * 255)
        assert np.abs(got - want).max() <= 1                        # 8-bit round trip
    # Default: what a PNG write always did (clip and sRGB-encode).
    write_image(tmp_path / "d.png", a)
    assert np.array_equal(read_image(tmp_path / "d.png"), read_image(tmp_path / "x_clip_0.png"))


def test09_exposure_and_tonemap_refused_for_linear_outputs(tmp_path):
    for ext in (".exr", ".pfm", ".npy", ".hdr"):
        with pytest.raises(MirrorenvError, match="stores linear radiance"):
            write_image(tmp_path / f"x{ext}", _image(), exposure=1)
    with pytest.raises(MirrorenvError, match="tonemap: must be one of"):
        write_image(tmp_path / "x.png", _image(), tonemap="filmic")
    with pytest.raises(MirrorenvError, match="exposure"):
        write_image(tmp_path / "x.png", _image(), exposure=float("nan"))
    assert not list(tmp_path.iterdir())


def test10_render_command_tonemaps_png(cli, tmp_path):
    common = ["-D", "res=24", "--spp", "2", "-q", "--seed", "3"]
    assert cli("render", SCENES / "demo.xml", "-o", tmp_path / "lin.npy", *common).returncode == 0
    r = cli("render", "demo", "-o", tmp_path / "t.png", "--exposure", "1.5", "--tonemap", "aces", *common)
    assert r.returncode == 0, r.stderr
    lin = np.load(tmp_path / "lin.npy")
    got = np.round(linear_to_srgb(read_image(tmp_path / "t.png")) * 255)
    want = np.round(linear_to_srgb(tonemap(lin, 1.5, "aces")) * 255)
    # Same seed: the same image up to the film's atomic splats (float rounding), then
    # 8-bit quantization: within one code value.
    assert np.abs(got - want).max() <= 1
    # A PFM render is the linear image.
    assert cli("render", "demo", "-o", tmp_path / "lin.pfm", *common).returncode == 0
    assert np.allclose(read_image(tmp_path / "lin.pfm"), lin, rtol=1e-5, atol=1e-6)
    # Exposure on a linear output: one line before rendering, no file.
    r = cli("render", "demo", "-o", tmp_path / "x.exr", "--exposure", "1", *common)
    assert r.returncode == 1 and "stores linear radiance" in r.stderr
    assert r.stderr.strip().count("\n") == 0 and not (tmp_path / "x.exr").exists()
