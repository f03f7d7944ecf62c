"""``mirrorenv convert`` and ``mirrorenv capture`` as subprocesses (the ``cli`` fixture):
end-to-end results checked against analytic environments, and every bad input of
issue 3: a one-line message naming the file and the problem, exit status 1, and no
output file (nor a temporary one) left behind."""

from __future__ import annotations

import numpy as np
import pytest

from mirrorenv.io.cubelayouts import read_cube
from mirrorenv.io.images import read_image, write_image

from conftest import run_cli_cases


# ---- analytic environments ---------------------------------------------------------------

def env_function(d):
    """A smooth, strictly positive RGB environment of local direction ``d`` (..., 3)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([1.0 + 0.6 * x, 1.0 + 0.5 * y + 0.2 * z, 1.2 + 0.4 * x * y - 0.3 * z],
                    -1).astype(np.float32)


def latlong_of(f, h):
    """``f`` sampled on Mitsuba ``envmap``'s grid (columns at ``u = (x + 0.5)/W``, rows
    at ``v = y/(H - 1)``, ``d = (sin phi sin theta, cos theta, -cos phi sin theta)``)."""
    u = (np.arange(2 * h) + 0.5) / (2 * h)
    v = np.arange(h) / (h - 1)
    phi, theta = np.meshgrid(2 * np.pi * u, np.pi * v)
    return f(np.stack([np.sin(phi) * np.sin(theta), np.cos(theta), -np.cos(phi) * np.sin(theta)], -1))


def cube_local_directions(n):
    """Local (Mitsuba, +Y up) directions at the texel centres of OpenGL faces: the
    inverse of GL 4.5 table 8.19, then the cube-to-local mirror ``x -> -x`` that
    :mod:`mirrorenv.forms.mapping` documents (the +z face shows ``envmap``'s image centre)."""
    c = (np.arange(n) + 0.5) / n * 2 - 1
    tc, sc = np.meshgrid(c, c, indexing="ij")
    one = np.ones_like(sc)
    gl = np.stack([np.stack(v, -1) for v in [(one, -tc, -sc), (-one, -tc, sc), (sc, one, tc),
                                             (sc, -one, -tc), (sc, -tc, one), (-sc, -tc, -one)]])
    gl /= np.linalg.norm(gl, axis=-1, keepdims=True)
    return gl * np.array([-1.0, 1.0, 1.0])


def sphere_local_directions(n):
    """GL_SPHERE_MAP inverse at texel centres (row 0 at the top): ``r`` in the sphere
    frame, which is the local frame for the ``opengl`` orientation; and ``rho``."""
    s = (np.arange(n) + 0.5) / n
    S, T = np.meshgrid(s, 1 - s)
    nx, ny = 2 * S - 1, 2 * T - 1
    rho2 = nx * nx + ny * ny
    nz = np.sqrt(np.maximum(1 - rho2, 0))
    return np.stack([2 * nz * nx, 2 * nz * ny, 2 * nz * nz - 1], -1), np.sqrt(rho2)


def files(folder):
    return sorted(p.name for p in folder.iterdir())


def expect_errors(tmp_path, cases, cmd="convert"):
    """Run ``mirrorenv CMD ARGS`` for each ``(ARGS, match)`` of ``cases`` (in one process,
    :func:`conftest.run_cli_cases`): each exits 1 with one line ``mirrorenv CMD: error:
    ...`` that contains ``match`` (a regex), and no new file appears in ``tmp_path``."""
    import re
    before = files(tmp_path)
    results = run_cli_cases([[cmd, *args] for args, _ in cases])
    for (args, match), res in zip(cases, results):
        assert res.returncode == 1, (args, res.stdout, res.stderr)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"mirrorenv {cmd}: error: "), res.stderr
        assert re.search(match, lines[0]), lines[0]
    assert files(tmp_path) == before
    return [r.stderr.strip() for r in results]


def expect_error(cli, tmp_path, args, match, cmd="convert"):
    """:func:`expect_errors` of one case; returns its line."""
    return expect_errors(tmp_path, [(args, match)], cmd)[0]


# ---- convert: results ----------------------------------------------------------------------

def test01_help(cli):
    res = cli("--help")
    assert res.returncode == 0 and "convert" in res.stdout and "capture" in res.stdout
    res = cli("convert", "--help")
    for opt in ("--to", "--from", "--size", "--layout", "--samples", "{face}"):
        assert opt in res.stdout
    res = cli("capture", "--help")
    for opt in ("--center", "--radius", "--size"):
        assert opt in res.stdout


def test02_latlong_to_cube_cross(cli, tmp_path):
    # Every texel of the written cross must hold the environment in its direction
    # (OpenGL table + the documented frame). Error budget (values ~1): the lat-long's
    # bilinear interpolation of a function this smooth (~(2 pi/128)^2/8 |f''| < 1e-3)
    # and the 4x4 box filter over a cube texel of up to 2/16 rad (~(1/16)^2/6 |f''| <
    # 1e-3): 0.01.
    write_image(tmp_path / "ll.exr", latlong_of(env_function, 64))
    res = cli("convert", tmp_path / "ll.exr", "-o", tmp_path / "cube.exr", "--to", "cube",
              "--size", "16")
    assert res.returncode == 0, res.stderr
    assert "cross_h" in res.stdout
    img = read_image(tmp_path / "cube.exr")
    assert img.shape == (48, 64, 3)
    faces = read_cube(tmp_path / "cube.exr")
    want = env_function(cube_local_directions(16))
    assert np.abs(faces - want).max() < 0.01
    # Layout change only (no resampling): the faces come back bit for bit.
    res = cli("convert", tmp_path / "cube.exr", "-o", tmp_path / "v.npy", "--to", "cube",
              "--layout", "cross_v")
    assert res.returncode == 0, res.stderr
    assert np.load(tmp_path / "v.npy").shape == (64, 48, 3)
    assert np.array_equal(read_cube(tmp_path / "v.npy"), faces)


def test03_six_files_and_back_to_latlong(cli, tmp_path):
    write_image(tmp_path / "ll.exr", latlong_of(env_function, 32))
    res = cli("convert", tmp_path / "ll.exr", "-o", tmp_path / "sky_{face}.exr", "--to", "cube",
              "--face-names", "posx")
    assert res.returncode == 0, res.stderr
    assert files(tmp_path) == sorted(["ll.exr"] + [f"sky_{k}.exr" for k in
                                                   ("posx", "negx", "posy", "negy", "posz", "negz")])
    res = cli("convert", tmp_path / "sky_*.exr", "-o", tmp_path / "back.exr", "--to", "latlong",
              "--size", "32")
    assert res.returncode == 0, res.stderr
    back = read_image(tmp_path / "back.exr")
    # Two box-filtered resamplings (16 px cube faces: texels of up to 0.125 rad), each
    # blurring f over about a texel: with |f''| <= 0.6 that is up to ~0.6 * 0.2^2 / 2
    # ~ 0.012 each, the most at the poles where every face texel is widest in angle.
    assert np.abs(back - latlong_of(env_function, 32)).max() < 0.03


def test04_latlong_to_sphere_orientations(cli, tmp_path):
    write_image(tmp_path / "ll.exr", latlong_of(env_function, 64))
    res = cli("convert", tmp_path / "ll.exr", "-o", tmp_path / "s.exr", "--to", "sphere",
              "--size", "32")
    assert res.returncode == 0, res.stderr
    s = read_image(tmp_path / "s.exr")
    r, rho = sphere_local_directions(32)
    inner = rho < 0.7            # away from the rim, where a texel spans few directions
    assert np.abs(s[inner] - env_function(r)[inner]).max() < 0.02
    assert np.all(s[rho > 1 + 2 ** 0.5 / 32] == 0)      # texels missing the disk are 0
    # Blender's Mirror Ball: the centre is Blender's -Y, which is Mitsuba's -X (upright:
    # Mitsuba's +Y up is Blender's +Z up).
    res = cli("convert", tmp_path / "ll.exr", "-o", tmp_path / "b.exr", "--to", "sphere",
              "--size", "32", "--sphere-orientation", "blender")
    assert res.returncode == 0, res.stderr
    b = read_image(tmp_path / "b.exr")
    centre = b[15:17, 15:17].mean(axis=(0, 1))
    assert np.abs(centre - env_function(np.array([-1.0, 0.0, 0.0]))).max() < 0.02


# ---- convert: bad input ---------------------------------------------------------------------

BAD_ARRAYS = {
    "chan2.npy": (np.ones((16, 32, 2)), r"wrong channel count 2 \(expected 1, 3 or 4\)"),
    "nan.npy": (np.where(np.eye(16, 32)[..., None] > 0, np.nan, 1.0) * np.ones(3),
                r"16 texels with NaN values, first at row 0, column 0"),
    "inf.npy": (np.pad(np.ones((16, 31, 3)), ((0, 0), (0, 1), (0, 0)), constant_values=np.inf),
                r"16 texels with Inf values, first at row 0, column 31"),
    "neg.npy": (np.full((16, 32, 3), -1.0), r"512 texels with negative values \(min -1\)"),
    "empty.npy": (np.ones((0, 0, 3)), r"zero-sized image \(shape \(0, 0, 3\)\)"),
    "ratio.npy": (np.ones((30, 50, 3)), r"aspect ratio 5:3 \(50x30\) is not an environment map"),
}


@pytest.mark.parametrize("name", list(BAD_ARRAYS))
def test05_bad_texels_and_shapes(cli, tmp_path, name):
    a, match = BAD_ARRAYS[name]
    np.save(tmp_path / name, a.astype(np.float32))
    expect_error(cli, tmp_path, [tmp_path / name, "-o", tmp_path / "out.exr", "--to", "cube"],
                 rf"input '.*{name}': {match}")


def test06_bad_files(cli, tmp_path):
    (tmp_path / "junk.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"not really" * 10)
    (tmp_path / "a.tga").write_bytes(b"x")
    expect_errors(tmp_path, [
        ([tmp_path / "nope.exr", "-o", tmp_path / "o.exr", "--to", "cube"],
         r"input '.*nope\.exr': file not found"),
        ([tmp_path / "junk.png", "-o", tmp_path / "o.exr", "--to", "cube"],
         r"input '.*junk\.png': unreadable image \("),
        ([tmp_path / "a.tga", "-o", tmp_path / "o.exr", "--to", "cube"],
         r"input '.*a\.tga': cannot read '\.tga' files")])


def test07_wrong_aspect_ratio_for_the_form(cli, tmp_path):
    write_image(tmp_path / "c.exr", np.ones((24, 32, 3), np.float32))        # a 4:3 cross
    expect_errors(tmp_path, [
        ([tmp_path / "c.exr", "-o", tmp_path / "o.exr", "--to", "cube", "--from", "latlong"],
         r"input '.*c\.exr': wrong aspect ratio 4:3 \(32x24\) for a lat-long map \(expected 2:1\)"),
        ([tmp_path / "c.exr", "-o", tmp_path / "o.exr", "--to", "latlong", "--from", "sphere"],
         r"input '.*c\.exr': non-square sphere map 32x24"),
        ([tmp_path / "c.exr", "-o", tmp_path / "o.exr", "--to", "latlong", "--in-layout", "strip_h"],
         r"input '.*c\.exr': wrong aspect ratio 4:3 \(32x24\) for layout strip_h \(expected 6:1\)")])


def test08_bad_face_files(cli, tmp_path):
    rng = np.random.default_rng(0)
    names = ("px", "nx", "py", "ny", "pz", "nz")
    for i, k in enumerate(names):
        write_image(tmp_path / f"a_{k}.exr", rng.random((8, 8, 3)) if k != "ny" else rng.random((4, 4, 3)))
        write_image(tmp_path / f"b_{k}.exr", rng.random((8, 8 if k != "pz" else 10, 3)))
        if k != "py":
            write_image(tmp_path / f"c_{k}.exr", rng.random((8, 8, 3)))
    expect_errors(tmp_path, [
        ([tmp_path / "a_{face}.exr", "-o", tmp_path / "o.exr", "--to", "latlong"],
         r"input '.*a_ny\.exr': faces of different sizes: face -y is 4x4, face \+x "
         r"\('.*a_px\.exr'\) is 8x8"),
        ([tmp_path / "b_*.exr", "-o", tmp_path / "o.exr", "--to", "latlong"],
         r"input '.*b_pz\.exr': non-square face \+z of 10x8"),
        ([tmp_path / "c_{face}.exr", "-o", tmp_path / "o.exr", "--to", "latlong"],
         r"input '.*c_\{face\}\.exr': missing face file\(s\) \+y \('.*c_py\.exr'\)"),
        ([tmp_path / "a_{face}.exr", "-o", tmp_path / "o.exr", "--to", "latlong", "--from", "sphere"],
         r"a pattern names six cube faces, not a sphere map")])


def test09_bad_output_and_options(cli, tmp_path):
    write_image(tmp_path / "ll.exr", latlong_of(env_function, 8))
    src = tmp_path / "ll.exr"
    cases = [
        (["-o", tmp_path / "o.tif", "--to", "cube"], r"-o '.*o\.tif': cannot write '\.tif' files"),
        (["-o", tmp_path / "no" / "o.exr", "--to", "cube"], r"folder '.*no' does not exist"),
        (["-o", tmp_path / "o_{face}.exr", "--to", "sphere"],
         r"-o '.*o_\{face\}\.exr': \{face\} and \* name the six files of a cube map, not a sphere map"),
        (["-o", tmp_path / "o.exr", "--to", "cube", "--layout", "faces"],
         r"--layout faces writes six files: put \{face\} or \* in the output name"),
        (["-o", tmp_path / "o_*.exr", "--to", "cube", "--layout", "strip_h"],
         r"a name with \{face\} or \* writes six files, but --layout strip_h is one image"),
        (["-o", tmp_path / "o.exr", "--to", "latlong", "--layout", "cross_v"],
         r"--layout: applies to --to cube only"),
        (["-o", tmp_path / "o.exr", "--to", "cube", "--size", "0"], r"--size: must be at least 1, got 0"),
        (["-o", tmp_path / "o.exr", "--to", "latlong", "--size", "1"], r"--size: must be at least 2"),
        (["-o", tmp_path / "o.exr", "--to", "cube", "--samples", "0"], r"--samples: must be at least 1"),
    ]
    expect_errors(tmp_path, [([src, *args], match) for args, match in cases])
    res = cli("convert", src, "-o", tmp_path / "o.exr", "--to", "dice")
    assert res.returncode == 2 and "invalid choice: 'dice'" in res.stderr     # argparse usage
    assert files(tmp_path) == ["ll.exr"]


# ---- capture ------------------------------------------------------------------------------------

@pytest.fixture
def ball_photo(tmp_path, variant_llvm_ad_rgb):
    """A real render of a mirror ball (reflectance 0.7) under the courtyard HDRI, camera
    20 radii away with a 14 degree fov, written as EXR; returns its path and the truth
    (centre and radius of the exact silhouette)."""
    import mitsuba as mi
    from conftest import DATA
    w, h, dist, fov, off = 160, 120, 20.0, 14.0, (0.3, -0.2)
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 3},
        "sensor": {"type": "perspective", "fov": fov, "fov_axis": "x",
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, dist], target=[0, 0, 0],
                                                              up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": 8}},
        "ball": {"type": "sphere", "center": [off[0], off[1], 0], "radius": 1.0,
                 "bsdf": {"type": "conductor", "material": "none",
                          "specular_reflectance": {"type": "rgb", "value": 0.7}}},
        "env": {"type": "envmap", "filename": str(DATA / "hdri" / "courtyard.exr")}})
    write_image(tmp_path / "ball.exr", np.array(mi.render(scene, seed=3)))
    # Projection of the sphere's centre and of its tangent cone (the silhouette's
    # ellipticity is < 0.05 px at this fov; see test_capture.silhouette_circle).
    f = (w / 2) / np.tan(np.radians(fov) / 2)
    d = np.sqrt(dist ** 2 + off[0] ** 2 + off[1] ** 2)
    truth = (w / 2 + f * off[0] / dist, h / 2 - f * off[1] / dist, f * np.tan(np.arcsin(1 / d)))
    return tmp_path / "ball.exr", truth


def test10_capture_end_to_end(cli, tmp_path, ball_photo):
    from mirrorenv.tools.capture import capture
    photo, (cx, cy, r) = ball_photo
    res = cli("capture", photo, "-o", tmp_path / "sm.exr", "--size", "40")
    assert res.returncode == 0, res.stderr
    import re
    m = re.search(r"ball: centre ([\d.]+),([\d.]+) px, radius ([\d.]+) px \(detected center and "
                  r"radius, rim score ([\d.]+)\) -> .*sm\.exr \(40x40 sphere map\)", res.stdout)
    assert m, res.stdout
    x, y, rr = map(float, m.groups()[:3])
    assert abs(x - cx) < 1 and abs(y - cy) < 1 and abs(rr - r) < 1      # see test_capture
    # The file holds what the library computes for the printed circle (2-decimal print).
    want, _ = capture(read_image(photo), center=(x, y), radius=rr, size=40)
    got = read_image(tmp_path / "sm.exr")
    assert got.shape == (40, 40, 3)
    assert np.abs(got - want).mean() < 0.01 * want.mean()
    # Given centre and radius: used as they are.
    res = cli("capture", photo, "-o", tmp_path / "g.png", "--center", f"{cx},{cy}",
              "--radius", str(r), "--size", "16")
    assert res.returncode == 0 and "(as given)" in res.stdout, res.stderr
    assert read_image(tmp_path / "g.png").shape == (16, 16, 3)


def test11_capture_bad_input(cli, tmp_path):
    flat = tmp_path / "flat.exr"
    write_image(flat, np.ones((40, 50, 3), np.float32))
    nan = np.ones((40, 50, 3), np.float32)
    nan[5, 6] = np.nan
    np.save(tmp_path / "nan.npy", nan)
    np.save(tmp_path / "neg.npy", -np.ones((40, 50, 3), np.float32))
    np.save(tmp_path / "empty.npy", np.ones((0, 3, 3), np.float32))
    (tmp_path / "junk.exr").write_bytes(b"junk")
    o = tmp_path / "o.exr"
    cases = [
        ([tmp_path / "none.exr", "-o", o], r"photo '.*none\.exr': file not found"),
        ([tmp_path / "junk.exr", "-o", o], r"photo '.*junk\.exr': unreadable image"),
        ([tmp_path / "nan.npy", "-o", o], r"photo '.*nan\.npy': 1 texel with NaN values, first at row 5, column 6"),
        ([tmp_path / "neg.npy", "-o", o], r"photo '.*neg\.npy': 2000 texels with negative values"),
        ([tmp_path / "empty.npy", "-o", o], r"photo '.*empty\.npy': zero-sized image"),
        ([flat, "-o", o], r"photo '.*flat\.exr': no edges found .*give its centre and radius"),
        ([flat, "-o", o, "--center", "1;2"], r"--center: expected X,Y in pixels, got '1;2'"),
        ([flat, "-o", o, "--radius", "-3"], r"--radius: must be a positive number of pixels, got -3"),
        ([flat, "-o", o, "--center", "10,20", "--radius", "15"],
         r"photo '.*flat\.exr': the ball \(centre 10,20, radius 15\) extends past the 50x40 photo"),
        ([flat, "-o", o, "--size", "0"], r"--size: must be at least 1, got 0"),
        ([flat, "-o", tmp_path / "o_{face}.exr"], r"a sphere map is one image"),
        ([flat, "-o", tmp_path / "o.gif"], r"-o '.*o\.gif': cannot write '\.gif' files"),
    ]
    expect_errors(tmp_path, cases, cmd="capture")
