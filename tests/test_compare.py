"""Tests of mirrorenv.tools.compare (difference statistics, the noise rule) and of the
``mirrorenv compare`` command."""

import json

import numpy as np
import pytest

from mirrorenv import MirrorenvError, read_image
from mirrorenv.tools import compare as cmp

from conftest import run_cli_cases

TINY_SCENE = """<scene version="3.0.0">
    <default name="spp" value="4"/>
    <default name="res" value="24"/>
    <integrator type="path"/>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm"><integer name="width" value="$res"/><integer name="height" value="$res"/></film>
    </sensor>
    <emitter type="constant"><rgb name="radiance" value="1.0"/></emitter>
    <shape type="sphere"><bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.4, 0.2"/></bsdf></shape>
</scene>
"""


def smooth_image(rng, h=64, w=80, c=3):
    y, x = np.mgrid[0:h, 0:w] / max(h, w)
    base = 0.5 + 0.4 * np.sin(6 * x + 3 * y)[..., None] * np.linspace(0.5, 1.0, c)
    return base + 0.05 * rng.random((1, 1, c))


def test01_identical_images():
    a = smooth_image(np.random.default_rng(1))
    s = cmp.compare_images(a, a)
    assert s["mean_diff"] == [0.0, 0.0, 0.0] and s["rmse"] == [0.0, 0.0, 0.0]
    assert s["rmse_all"] == 0.0 and s["max_abs_diff"] == 0.0 and s["frac_beyond_noise"] == 0.0
    assert not s["beyond_noise"].any() and s["beyond_noise"].shape == a.shape[:2]


def test02_known_offset():
    a = smooth_image(np.random.default_rng(2))
    offset = np.array([0.1, -0.2, 0.05])
    s = cmp.compare_images(a + offset, a)
    # A constant offset c: mean difference c, RMSE |c|, every pixel differs.
    assert np.allclose(s["mean_diff"], offset, atol=1e-12)
    assert np.allclose(s["rmse"], np.abs(offset), atol=1e-12)
    assert s["rmse_all"] == pytest.approx(np.sqrt((offset ** 2).mean()), abs=1e-12)
    assert s["frac_beyond_noise"] == 1.0
    # The same offset within k = 4 noise standard deviations (0.2 < 4 * 0.06) counts as noise.
    s = cmp.compare_images(a + offset, a, noise_a=np.full(a.shape[:2], 0.06))
    assert s["frac_beyond_noise"] == 0.0
    # Half the pixels shifted by 0.3 in one channel: half of them beyond noise.
    b = a.copy()
    b[:, : a.shape[1] // 2, 1] += 0.3
    s = cmp.compare_images(a, b, noise_a=0.01, noise_b=0.01)
    assert s["frac_beyond_noise"] == pytest.approx(0.5, abs=1e-12)
    assert s["mean_diff"][1] == pytest.approx(-0.15, abs=1e-12)


def test03_box_mean_brute_force():
    rng = np.random.default_rng(3)
    x = rng.random((7, 9, 2))
    r = 1
    ref = np.zeros_like(x)
    for i in range(7):
        for j in range(9):
            ref[i, j] = x[max(i - r, 0):i + r + 1, max(j - r, 0):j + r + 1].mean(axis=(0, 1))
    assert np.allclose(cmp.box_mean(x, r), ref, atol=1e-12)
    assert np.allclose(cmp.box_mean(x[..., 0], 2)[3, 4], x[1:6, 2:7, 0].mean())


def test04_noise_rule_is_calibrated():
    # Synthetic "renders": expectation plus Gaussian noise of a known, spatially
    # varying standard deviation s (one render); the average of two has s / sqrt(2).
    rng = np.random.default_rng(4)
    E = smooth_image(rng, 96, 96)
    s = 0.02 + 0.08 * np.linspace(0, 1, 96)[None, :, None] * np.ones((96, 1, 1))

    def render_pair():
        return E + s * rng.standard_normal(E.shape), E + s * rng.standard_normal(E.shape)

    a, sa = cmp.noise_from_pair(*render_pair())
    b, sb = cmp.noise_from_pair(*render_pair())
    # sigma^2 is unbiased for s^2 / 2: 25 pooled samples per pixel and channel, 27648
    # estimates, so the mean ratio is 1 to ~1 % (the window also mixes slightly different s).
    assert (sa ** 2 / (s ** 2 / 2)).mean() == pytest.approx(1.0, abs=0.05)
    # Same expectation: only the Student-t tail beyond k = 4 (~0.15 %) differs.
    same = cmp.compare_images(a, b, sa, sb)
    assert same["frac_beyond_noise"] < 0.01
    # A real difference of 10 noise standard deviations on a quarter of the image.
    b2 = b.copy()
    b2[:48, :48] += 10 * np.sqrt(sa[:48, :48] ** 2 + sb[:48, :48] ** 2)
    diff = cmp.compare_images(a, b2, sa, sb)
    assert diff["frac_beyond_noise"] == pytest.approx(0.25, abs=0.01)
    assert diff["beyond_noise"][:48, :48].mean() > 0.98


def test05_errors():
    a = np.zeros((4, 5, 3))
    with pytest.raises(MirrorenvError, match=r"b: shape \(4, 6, 3\) differs from a's \(4, 5, 3\)"):
        cmp.compare_images(a, np.zeros((4, 6, 3)))
    bad = a.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(MirrorenvError, match="a: contains NaN or Inf"):
        cmp.compare_images(bad, a)
    with pytest.raises(MirrorenvError, match="noise_b: shape"):
        cmp.compare_images(a, a, noise_b=np.ones((3, 3)))
    with pytest.raises(MirrorenvError, match="noise_a: standard deviations must be finite and >= 0"):
        cmp.compare_images(a, a, noise_a=-1.0)
    with pytest.raises(MirrorenvError, match="k: must be positive"):
        cmp.compare_images(a, a, k=0)


def test06_cli_writes_outputs(cli, tmp_path):
    scene = tmp_path / "tiny.xml"
    scene.write_text(TINY_SCENE)
    out = tmp_path / "cmp"
    r = cli("compare", scene, "--a", "path", "--b", "path", "-o", out, "-q")
    assert r.returncode == 0, r.stderr
    files = sorted(p.name for p in out.iterdir())
    assert files == ["a.exr", "b.exr", "compare.json", "diff.exr", "side_by_side.png"]
    a, b, d = (read_image(out / n) for n in ("a.exr", "b.exr", "diff.exr"))
    assert a.shape == b.shape == d.shape == (24, 24, 3)
    assert np.allclose(d, a - b, atol=1e-6)
    rec = json.loads((out / "compare.json").read_text())
    assert rec["spp_per_render"] == 4 and rec["a"] == "path"
    # The same integrator twice (independent seeds): mean difference within noise
    # (576 pixels, 3 x 8 spp; |mean| << per-pixel noise ~0.1) and almost no pixel
    # beyond 4 sigma.
    assert np.all(np.abs(rec["mean_diff"]) < 0.05)
    assert rec["frac_beyond_noise"] < 0.03
    assert "pixels beyond noise" in r.stdout and "RMSE" in r.stdout
    # -D and --spp reach the renders.
    out2 = tmp_path / "cmp2"
    r = cli("compare", scene, "--a", "path", "--b", "direct", "-o", out2, "-D", "res=8", "--spp", "2", "-q")
    assert r.returncode == 0, r.stderr
    assert read_image(out2 / "a.exr").shape == (8, 8, 3)
    assert json.loads((out2 / "compare.json").read_text())["spp_per_render"] == 2


def test07_cli_bad_input_writes_nothing(cli, tmp_path):
    scene = tmp_path / "tiny.xml"
    scene.write_text(TINY_SCENE)
    out = tmp_path / "cmp"
    cases = [
        (["--a", "path", "--b", "no_such_integrator"], "integrator 'no_such_integrator'"),
        (["--a", "path", "--b", "direct", "-D", "nope=1"], "unknown parameter"),
        (["--a", "path", "--b", "direct", "--spp", "0"], "--spp: must be a positive integer"),
    ]
    (tmp_path / "file").write_text("x")
    argvs = [["compare", scene, *extra, "-o", out, "-q"] for extra, _ in cases] + [
        ["compare", tmp_path / "missing.xml", "--a", "path", "--b", "direct", "-o", out],
        ["compare", scene, "--a", "path", "--b", "direct", "-o", tmp_path / "no" / "dir"],
        ["compare", scene, "--a", "path", "--b", "direct", "-o", tmp_path / "file"]]
    msgs = [m for _, m in cases] + ["file not found", "parent folder", "is not a folder"]
    for argv, msg, r in zip(argvs, msgs, run_cli_cases(argvs)):    # (one process)
        assert r.returncode == 1 and msg in r.stderr, (argv, r.stderr)
        assert r.stderr.startswith("mirrorenv compare: error:") and r.stderr.count("\n") == 1
    assert not out.exists() and not (tmp_path / "no").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "tiny.xml"]
