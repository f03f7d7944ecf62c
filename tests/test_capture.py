"""Capture of a sphere map from a mirror-ball photo (``mirrorenv.tools.capture``).

Truth comes from real Mitsuba renders of a mirror sphere: perspective photos under the
project's HDRIs for the detector (centre and radius known from the exact silhouette of
the sphere), and an orthographic photo under an analytic environment for the resampling
(each sphere-map texel must show the environment in the direction OpenGL's
GL_SPHERE_MAP assigns to it)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import DATA
from mirrorenv.tools.capture import capture, detect_ball, orthographic_error
from mirrorenv.runtime.errors import MirrorenvError


# ---- helpers ------------------------------------------------------------------------------

def render_ball(env: dict, width, height, sensor: dict, center=(0.0, 0.0), spp=16,
                reflectance=0.7):
    """Render a unit mirror sphere at ``(center, 0)`` lit by ``env``."""
    import mitsuba as mi
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 3},
        "sensor": {**sensor,
                   "film": {"type": "hdrfilm", "width": width, "height": height,
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "ball": {"type": "sphere", "center": [center[0], center[1], 0.0], "radius": 1.0,
                 "bsdf": {"type": "conductor", "material": "none",
                          "specular_reflectance": {"type": "rgb", "value": reflectance}}},
        "env": env,
    })
    return np.array(mi.render(scene, seed=3))


def perspective(distance, fov):
    import mitsuba as mi
    return {"type": "perspective", "fov": fov, "fov_axis": "x",
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, distance],
                                                       target=[0, 0, 0], up=[0, 1, 0])}


def silhouette_circle(width, height, distance, fov, center):
    """Least-squares circle through the exact perspective silhouette of the unit sphere
    at ``(center, 0)`` seen from ``(0, 0, distance)`` (image x = world +x, y = world -y,
    Mitsuba's pinhole with ``fov`` across the width). Off the optical axis the
    silhouette is an ellipse; the returned ``spread`` is its RMS distance to the circle."""
    c = np.array([center[0], center[1], -distance], float)
    dist = np.linalg.norm(c)
    c /= dist
    alpha = math.asin(1.0 / dist)                   # half-angle of the tangent cone
    e1 = np.cross(c, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(c, e1)
    ph = np.linspace(0, 2 * np.pi, 720, endpoint=False)[:, None]
    d = math.cos(alpha) * c + math.sin(alpha) * (np.cos(ph) * e1 + np.sin(ph) * e2)
    f = (width / 2) / math.tan(math.radians(fov) / 2)
    x = width / 2 + f * d[:, 0] / -d[:, 2]
    y = height / 2 - f * d[:, 1] / -d[:, 2]
    A = np.stack([x, y, np.ones_like(x)], 1)
    s = np.linalg.lstsq(A, x * x + y * y, rcond=None)[0]
    cx, cy = s[0] / 2, s[1] / 2
    r = math.sqrt(s[2] + cx * cx + cy * cy)
    return cx, cy, r, float(np.hypot(x - cx, y - cy).std())


def env_function(d):
    """A smooth, strictly positive RGB environment of direction ``d`` (..., 3)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([1.0 + 0.6 * x, 1.0 + 0.5 * y + 0.2 * z, 1.2 + 0.4 * x * y - 0.3 * z], -1)


def analytic_envmap(width=256):
    """``env_function`` sampled on Mitsuba ``envmap``'s lat-long grid: column ``x`` at
    ``u = (x + 0.5)/W``, row ``y`` at ``v = y/(H - 1)``, ``phi = 2 pi u``,
    ``theta = pi v``, ``d = (sin phi sin theta, cos theta, -cos phi sin theta)``."""
    import mitsuba as mi
    h = width // 2
    u = (np.arange(width) + 0.5) / width
    v = np.arange(h) / (h - 1)
    phi, theta = np.meshgrid(2 * np.pi * u, np.pi * v)
    d = np.stack([np.sin(phi) * np.sin(theta), np.cos(theta), -np.cos(phi) * np.sin(theta)], -1)
    return {"type": "envmap", "bitmap": mi.Bitmap(env_function(d).astype(np.float32))}


def sphere_map_directions(n):
    """OpenGL GL_SPHERE_MAP inverse at the texel centres of an ``n x n`` map (row 0 at the
    top, ``t`` upwards): ``n = (2s - 1, 2t - 1, nz)``, ``r = 2 (n . v) n - v`` with
    ``v = +z``. Returns ``(r, rho)``, ``rho`` the texel centre's distance from the centre
    in disk units."""
    s = (np.arange(n) + 0.5) / n
    S, T = np.meshgrid(s, 1 - s)
    nx, ny = 2 * S - 1, 2 * T - 1
    rho2 = nx * nx + ny * ny
    nz = np.sqrt(np.maximum(1 - rho2, 0))
    return np.stack([2 * nz * nx, 2 * nz * ny, 2 * nz * nz - 1], -1), np.sqrt(rho2)


# ---- the orthographic assumption --------------------------------------------------------

def test01_orthographic_error():
    # Centre: the ray along the axis reflects straight back, exactly as orthographic.
    assert orthographic_error(20, 0.0) == pytest.approx(0.0, abs=1e-9)
    # Rim: the grazing ray goes on at the tangent cone's half-angle asin(R/d) off the
    # axis, where the orthographic map puts the exact backward direction.
    for d in (5, 20, 100):
        assert orthographic_error(d, 1.0) == pytest.approx(math.degrees(math.asin(1 / d)), rel=1e-9)
    e = orthographic_error(20, np.linspace(0, 1, 101))
    assert np.all(np.diff(e) >= 0)                                 # grows towards the rim
    # The numbers the module docstring's table quotes.
    assert orthographic_error(10, 0.9) == pytest.approx(4.9, abs=0.05)
    assert orthographic_error(50, 0.5) == pytest.approx(0.6, abs=0.05)
    with pytest.raises(ValueError, match="outside the ball"):
        orthographic_error(1.0, 0.5)


# ---- detection ----------------------------------------------------------------------------

def synthetic_ball(w, h, cx, cy, r, inside, outside, ss=8):
    """A disk with exact pixel coverage (``ss x ss`` supersampled): ``inside(x, y)``
    within, ``outside(x, y)`` around (functions of pixel coordinates)."""
    o = (np.arange(ss) + 0.5) / ss
    x = (np.arange(w)[:, None] + o).reshape(-1)
    y = (np.arange(h)[:, None] + o).reshape(-1)
    X, Y = np.meshgrid(x, y)
    val = np.where(np.hypot(X - cx, Y - cy) <= r, inside(X, Y), outside(X, Y))
    return val.reshape(h, ss, w, ss).mean(axis=(1, 3))[..., None].astype(np.float32)


@pytest.mark.parametrize("inside_brighter", [False, True])
def test02_detect_synthetic_disk(inside_brighter):
    # Concentric-ish texture inside (as a mirror ball's squeezed rim shows), a smooth
    # gradient outside; exact coverage at the rim. A step blurred only by pixel coverage
    # is symmetric in linear units, and its half-way crossing is located to a few
    # hundredths of a pixel (measured <= 0.03): allow 0.1 px.
    cx, cy, r = 61.3, 47.8, 29.6

    def inside(X, Y):
        q = np.hypot(X - cx, Y - cy) / r
        return (3.0 if inside_brighter else 0.5) * (1 + 0.4 * np.sin(25 * q ** 3 + 3 * np.arctan2(Y - cy, X - cx)))

    def outside(X, Y):
        return 1.0 + 0.3 * X / 120
    det = detect_ball(synthetic_ball(120, 96, cx, cy, r, inside, outside))
    assert det["center"] == pytest.approx((cx, cy), abs=0.1)
    assert det["radius"] == pytest.approx(r, abs=0.1)
    assert det["score"] > 0.9


# (hdri, image size, camera distance in radii, fov in degrees, sphere offset, reflectance)
RENDERED = [
    ("courtyard", 160, 120, 20.0, 14.0, (0.3, -0.2), 0.7),
    ("sunset", 160, 120, 30.0, 10.0, (-1.2, 0.6), 0.6),
    ("night", 128, 128, 40.0, 9.0, (0.8, 0.9), 0.9),
    ("interior", 192, 128, 25.0, 16.0, (-1.5, -0.8), 0.8),
]


@pytest.mark.parametrize("case", RENDERED, ids=[c[0] for c in RENDERED])
def test03_detect_rendered_mirror_ball(variants_all_ad_rgb, case):
    # A real render: a perspective camera far away (d/R = 20-40) with a narrow fov
    # looks at a mirror ball under an HDRI. Truth: the circle through the exact
    # silhouette. Tolerance 1 px: the rim step itself is located to ~0.1 px (test02),
    # but just inside it the ball shows the environment behind it squeezed into a ring
    # of edges as strong as the rim's, which moves the fitted rim by up to ~1 px
    # (measured over 48 renders: median 0.3 px, 46 within 1 px).
    name, w, h, dist, fov, off, refl = case
    photo = render_ball({"type": "envmap", "filename": str(DATA / "hdri" / f"{name}.exr")},
                        w, h, perspective(dist, fov), off, spp=8, reflectance=refl)
    cx, cy, r, spread = silhouette_circle(w, h, dist, fov, off)
    assert spread < 0.1          # narrow fov: the silhouette is a circle to 0.1 px
    det = detect_ball(photo)
    assert abs(det["center"][0] - cx) < 1.0 and abs(det["center"][1] - cy) < 1.0
    assert abs(det["radius"] - r) < 1.0
    assert det["score"] > 0.6


def test04_detect_with_center_or_radius_given(variant_llvm_ad_rgb):
    w, h, dist, fov, off = 160, 120, 20.0, 14.0, (0.3, -0.2)
    photo = render_ball({"type": "envmap", "filename": str(DATA / "hdri" / "city.exr")},
                        w, h, perspective(dist, fov), off, spp=8)
    cx, cy, r, _ = silhouette_circle(w, h, dist, fov, off)
    a = detect_ball(photo, center=(cx, cy))
    assert a["center"] == (cx, cy) and abs(a["radius"] - r) < 1.0
    b = detect_ball(photo, radius=r)
    assert b["radius"] == r and np.hypot(b["center"][0] - cx, b["center"][1] - cy) < 1.0


def test05_detect_failures():
    with pytest.raises(MirrorenvError, match=r"photo: no edges found .*give its centre and radius"):
        detect_ball(np.ones((64, 64, 3), np.float32))
    noise = np.random.default_rng(0).random((64, 80, 3)).astype(np.float32)
    with pytest.raises(MirrorenvError, match=r"photo: could not detect the mirror ball \(best "
                                             r"circle: .* rim score 0\.\d\d < 0\.5\)"):
        detect_ball(noise)


# ---- resampling -----------------------------------------------------------------------------

def test06_capture_orthographic_render_is_the_sphere_map(variants_all_ad_rgb):
    # The sphere-map identity, from the capture side: an orthographic camera on +z looks
    # at a perfect mirror ball (reflectance 1) under a smooth analytic environment. The
    # captured map must hold at every texel the environment in the direction OpenGL's
    # GL_SPHERE_MAP assigns to the texel (frame = the camera's: +z towards it, +y up).
    import mitsuba as mi
    n_photo, scale = 80, 1.25       # the film spans [-1.25, 1.25]^2: 32 px per unit
    sensor = {"type": "orthographic",
              "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0],
                                                         up=[0, 1, 0])
              @ mi.ScalarTransform4f().scale([scale, scale, 1])}
    off = (0.1, -0.05)
    photo = render_ball(analytic_envmap(), n_photo, n_photo, sensor, off, spp=16, reflectance=1.0)
    px = n_photo / (2 * scale)
    center = (n_photo / 2 + off[0] * px, n_photo / 2 - off[1] * px)   # image y runs down
    smap, info = capture(photo, center=center, radius=px, size=32)
    assert smap.shape == (32, 32, 3) and info["samples"] == 2 and info["score"] is None
    r, rho = sphere_map_directions(32)
    want = env_function(r)
    # Error budget inside rho < 0.7 (values ~1): Monte Carlo noise of a 16-spp pixel
    # over which the environment varies by ~0.03 (< 0.01 after averaging 4 pixels), the
    # bilinear resampling of a function this smooth (~1e-3), the envmap's own texels
    # (~1e-3). 0.02 is far below what a flipped or shifted map gives (~0.3).
    inner = rho < 0.7
    assert np.abs(smap[inner] - want[inner]).max() < 0.02
    # Towards the rim a texel spans ever more directions; still close on average.
    ring = (rho > 0.7) & (rho < 0.95)
    assert np.abs(smap[ring] - want[ring]).mean() < 0.05
    # Detection: an ideal mirror seen orthographically shows at its rim exactly what lies
    # behind it, so there is no step there, only the end of the squeezed texture; it is
    # still found within a pixel.
    smap2, info2 = capture(photo, size=32)
    assert np.hypot(info2["center"][0] - center[0], info2["center"][1] - center[1]) < 1.0
    assert abs(info2["radius"] - px) < 1.0 and info2["detected"] == {"center": True, "radius": True}


def test07_capture_supersampling_and_mask():
    # A photo that is an analytic function of the disk coordinates (u, v) in [-1, 1]^2;
    # the capture must give each texel the mean of the function over the texel's part
    # inside the disk (supersampled: at S = 4 the midpoint rule's error is below
    # ~(h/S)^2/24 |f''| ~ 1e-5 here), and 0 where the texel misses the disk.
    cx, cy, r, n = 50.25, 40.5, 30.0, 12

    def f(u, v):
        return 3.0 + 0.5 * u - 0.25 * v + 0.3 * u * v

    ys, xs = np.mgrid[0:90, 0:110] + 0.5
    photo = f((xs - cx) / r, (ys - cy) / r)[..., None].astype(np.float32)
    smap, info = capture(photo, center=(cx, cy), radius=r, size=n, samples=4)
    assert info["size"] == n and info["samples"] == 4
    # Reference: a 64 x 64 midpoint rule of f over each texel, inside the disk only.
    o = (np.arange(64) + 0.5) / 64
    uu = 2 * (np.arange(n)[:, None] + o).reshape(-1) / n - 1
    U, V = np.meshgrid(uu, uu)
    inside = U * U + V * V <= 1
    tot = (f(U, V) * inside).reshape(n, 64, n, 64).sum(axis=(1, 3))
    cnt = inside.reshape(n, 64, n, 64).sum(axis=(1, 3))
    full = cnt == 64 * 64
    want = tot / np.maximum(cnt, 1)
    # Fully inside texels: bilinear interpolation of a bilinear function is exact and
    # the 4x4 stratified mean differs from the 64x64 one by the midpoint rule's error.
    assert np.abs(smap[full, 0] - want[full]).max() < 1e-3
    # Partly covered rim texels hold the mean over their inside part (4x4 samples are
    # a coarse estimate of that part: allow 5% of f's range).
    part = (cnt > 0) & ~full
    assert np.abs(smap[part, 0] - want[part]).max() < 0.05
    # Texels that miss the disk are black; every texel overlapping it is not.
    centres = 2 * (np.arange(n) + 0.5) / n - 1
    XC, YC = np.meshgrid(centres, centres)
    dx, dy = np.maximum(np.abs(XC) - 1 / n, 0), np.maximum(np.abs(YC) - 1 / n, 0)
    overlaps = dx * dx + dy * dy < 1
    assert np.all(smap[~overlaps] == 0) and np.all(smap[overlaps] > 0)
    # Default size: the ball's diameter in pixels; default samples: at least 2.
    assert capture(photo, center=(cx, cy), radius=r)[1]["size"] == 60


def test08_capture_errors():
    photo = np.ones((40, 50, 3), np.float32)
    with pytest.raises(MirrorenvError, match=r"photo: the ball \(centre 10,20, radius 15\) "
                                             r"extends past the 50x40 photo"):
        capture(photo, center=(10, 20), radius=15)
    with pytest.raises(MirrorenvError, match=r"radius: must be positive, got -1"):
        capture(photo, center=(25, 20), radius=-1)
    with pytest.raises(MirrorenvError, match=r"center: 60,20 is outside the 50x40 photo"):
        capture(photo, center=(60, 20))
    with pytest.raises(MirrorenvError, match=r"size: must be a positive integer, got 0"):
        capture(photo, center=(25, 20), radius=10, size=0)
    bad = photo.copy()
    bad[3, 4, 1] = np.nan
    with pytest.raises(MirrorenvError, match=r"photo: 1 texel with NaN values, first at row 3, column 4"):
        capture(bad, center=(25, 20), radius=10)
    with pytest.raises(MirrorenvError, match=r"photo: zero-sized image"):
        capture(np.ones((0, 5, 3)), center=(2, 2), radius=1)
