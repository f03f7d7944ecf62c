"""Capture: a photograph of a mirror ball -> a sphere map.

"Any image of a mirror sphere is an environment map": a small mirror ball photographed
from far away shows, at each point of its disk, the environment in the direction the
viewing ray is reflected to, which is exactly OpenGL's GL_SPHERE_MAP indexing
(texture-coordinate generation of the compatibility profile;
:func:`mirrorenv.forms.mapping.sphere_map_st`).
:func:`capture` finds the ball (or takes its centre and radius), crops the photo to the
ball's bounding square and resamples it to an ``N x N`` sphere map.

Coordinates
-----------
Photo positions are continuous pixel coordinates ``(x, y)``: ``x`` to the right, ``y``
down, ``(0, 0)`` the top-left corner of the photo, pixel (row ``i``, column ``j``)
centred at ``(j + 0.5, i + 0.5)``. The radius is in pixels. The sphere map keeps the
photo's orientation: its frame is the camera's, ``+z`` towards the camera (the image
centre), ``+y`` up (row 0 at the top) and ``+x`` to the right, which is the sphere frame
of the ``spheremap`` emitter's default ``"opengl"`` orientation: place the map in the
world with ``to_world`` (the camera-to-world rotation).

The orthographic assumption
---------------------------
A sphere map assumes a viewer infinitely far away (every viewing ray parallel). A real
camera at distance ``d`` from the ball's centre (radius ``R``) sees the ball under the
half-angle ``alpha = asin(R/d)``: viewing rays fan out by up to ``alpha``, and the
reflected direction recorded at a given image position is off by an angle that grows
from 0 at the centre to exactly ``alpha`` at the rim (the grazing ray continues
straight on instead of going exactly backwards), while a cone of half-angle ``alpha``
behind the ball is not seen in it at all. The error grows roughly in proportion to the
distance from the centre (normalized image radius ``rho``, 1 at the rim):

=======  ===========  ==========  ==========
``d/R``  rim (alpha)  rho = 0.9   rho = 0.5
=======  ===========  ==========  ==========
5        11.5°        9.5°        4.8°
10       5.7°         4.9°        2.6°
20       2.9°         2.5°        1.4°
50       1.1°         1.0°        0.6°
100      0.57°        0.51°       0.28°
=======  ===========  ==========  ==========

(:func:`orthographic_error` computes them.) For an error below one degree everywhere,
photograph the ball from at least 57 radii away (``asin(R/d) < 1°``) with a long lens:
a 5 cm ball from 1.5 m, which then spans only about 2° of the field of view.

The photo must be linear radiance (decode JPEG/PNG: :func:`mirrorenv.io.images.read_image`
does). A real ball reflects only part of the light (chrome: 60-70%): divide the result by
its reflectance if the absolute scale matters.

Detection
---------
:func:`detect_ball` looks for the ball's rim: the outer boundary of a disk, with an
edge at the same radius all round. Just inside the rim a mirror ball shows the whole
environment behind it squeezed into a thin ring, full of edges as strong as the rim's
own and of either sign (the rim is darker than what lies beside it at some places,
brighter at others), while outside lies the background. The detector works on log
luminance (a ratio of radiances is a step of fixed height, whatever the brightness),
proposes circles by gradient-direction voting over centre and radius on a reduced
image (a Hough transform whose votes are standardized per radius, so that small and
large circles compete fairly), refines each at full resolution by fitting a circle,
with outliers trimmed, to the *outermost* strong radial step along 360 rays (located to
a fraction of a pixel where the linear luminance crosses half-way between its levels on
either side: a step blurred by pixel coverage is symmetric in linear, not log, units),
and keeps the circle on which the most rays find their rim point. It fails with a clear error
when no circle scores :data:`MIN_SCORE` (a ball smaller than a few percent of the
photo, a textured background as sharp as the ball, an ideal mirror in a render whose
rim matches its background): give ``center`` and/or ``radius`` then (either restricts
the search to it).
"""

from __future__ import annotations

import math

import numpy as np
from tqdm.auto import tqdm

from .. import forms
from ..io.texels import check_texels
from ..runtime.errors import MirrorenvError, shown

#: Least rim score (:func:`_rim_score`) for a detection to be accepted.
MIN_SCORE = 0.5


# ------------------------------------------------------------------------------------
# The orthographic assumption, quantified
# ------------------------------------------------------------------------------------

def orthographic_error(distance_over_radius: float, rho) -> np.ndarray:
    """Angle (degrees) between the reflected direction a perspective camera at
    ``distance_over_radius`` ball radii records at normalized image radius ``rho``
    (0 = centre, 1 = rim of the ball's disk) and the direction the orthographic sphere
    map assigns to that position. 2-D cross-section, exact (NumPy)."""
    d = float(distance_over_radius)
    if d <= 1.0:
        raise ValueError("orthographic_error: the camera must be outside the ball (d/R > 1)")
    rho = np.clip(np.asarray(rho, dtype=np.float64), 0.0, 1.0)
    alpha = math.asin(1.0 / d)
    phi = np.arctan(rho * math.tan(alpha))          # ray angle off the axis
    # The ray from the eye (0, d) in direction (sin phi, -cos phi) hits the unit circle.
    b = d * np.cos(phi)
    t = b - np.sqrt(np.maximum(b * b - (d * d - 1.0), 0.0))
    px, pz = t * np.sin(phi), d - t * np.cos(phi)
    ux, uz = np.sin(phi), -np.cos(phi)
    dot = ux * px + uz * pz
    rx, rz = ux - 2 * dot * px, uz - 2 * dot * pz   # reflected direction
    psi = np.arctan2(rx, rz)                        # its angle from +z (towards the eye)
    ortho = 2.0 * np.arcsin(rho)                    # orthographic: normal at asin(rho)
    return np.degrees(np.abs(psi - ortho))


# ------------------------------------------------------------------------------------
# Small image helpers (NumPy)
# ------------------------------------------------------------------------------------

def _luminance(photo: np.ndarray) -> np.ndarray:
    c = photo.shape[2]
    if c >= 3:
        return photo[..., 0] * 0.2126 + photo[..., 1] * 0.7152 + photo[..., 2] * 0.0722
    return photo[..., 0]


def _log_luminance(photo: np.ndarray) -> np.ndarray:
    y = np.maximum(_luminance(photo).astype(np.float64), 0.0)
    pos = y[y > 0]
    # Offset well below the typical level so that dark noise does not dominate.
    eps = 1e-2 * float(np.median(pos)) if pos.size else 1.0
    return np.log(y + eps)


def _box_reduce(a: np.ndarray, k: int) -> np.ndarray:
    if k <= 1:
        return a
    h, w = (a.shape[0] // k) * k, (a.shape[1] // k) * k
    return a[:h, :w].reshape(h // k, k, w // k, k).mean(axis=(1, 3))


def _gradient(g: np.ndarray):
    """Sobel gradient (per pixel, /8 so that a unit ramp has slope 1)."""
    p = np.pad(g, 1, mode="edge")
    right = p[:-2, 2:] + 2 * p[1:-1, 2:] + p[2:, 2:]
    left = p[:-2, :-2] + 2 * p[1:-1, :-2] + p[2:, :-2]
    below = p[2:, :-2] + 2 * p[2:, 1:-1] + p[2:, 2:]
    above = p[:-2, :-2] + 2 * p[:-2, 1:-1] + p[:-2, 2:]
    gx, gy = (right - left) / 8, (below - above) / 8
    return gx, gy


def _thin(mag: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """Non-maximum suppression along the gradient direction (4 quantized directions)."""
    p = np.pad(mag, 1)
    h, w = mag.shape
    ang = (np.round(np.arctan2(gy, gx) / (np.pi / 4)).astype(int)) % 4
    keep = np.zeros_like(mag, dtype=bool)
    for k, (dy, dx) in enumerate(((0, 1), (1, 1), (1, 0), (1, -1))):
        a = p[1 + dy:h + 1 + dy, 1 + dx:w + 1 + dx]
        b = p[1 - dy:h + 1 - dy, 1 - dx:w + 1 - dx]
        keep |= (ang == k) & (mag >= a) & (mag >= b)
    return keep


def bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear lookup of ``img`` (``(H, W)`` or ``(H, W, C)``) at continuous pixel
    coordinates ``x``, ``y`` (pixel centres at ``+0.5``), clamped to the edge."""
    h, w = img.shape[:2]
    fx = np.clip(np.asarray(x, dtype=np.float64) - 0.5, 0.0, w - 1.0)
    fy = np.clip(np.asarray(y, dtype=np.float64) - 0.5, 0.0, h - 1.0)
    x0 = np.minimum(np.floor(fx).astype(np.int64), max(w - 2, 0))
    y0 = np.minimum(np.floor(fy).astype(np.int64), max(h - 2, 0))
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    tx, ty = fx - x0, fy - y0
    if img.ndim == 3:
        tx, ty = tx[..., None], ty[..., None]
    return ((img[y0, x0] * (1 - tx) + img[y0, x1] * tx) * (1 - ty)
            + (img[y1, x0] * (1 - tx) + img[y1, x1] * tx) * ty)


# ------------------------------------------------------------------------------------
# Detection
# ------------------------------------------------------------------------------------

def _hough(g: np.ndarray, center=None, radius=None, r_min=None, n_best: int = 10):
    """Coarse circles ``[(z, cx, cy, r)]`` in the pixel coordinates of ``g``, best first.

    Gradient-direction voting: each thinned edge pixel at ``p`` with unit gradient ``u``
    votes for centres ``p +- r u`` (either polarity: the rim of a mirror ball is darker
    than what lies beside it at some places and brighter at others), for every radius
    ``r``; a vote weighs the edge's strength, saturated at the 90th percentile so that
    one bright edge cannot win alone. Scores are standardized per radius (``z``: votes
    minus the mean over all centres, over their standard deviation), which puts small and
    large circles on one scale: a small ring of texture collects few votes, and few
    votes fluctuate. ``center``/``radius``/``r_min`` restrict the search."""
    h, w = g.shape
    gx, gy = _gradient(g)
    mag = np.hypot(gx, gy)
    edge = _thin(mag, gx, gy) & (mag > 0)
    if edge.sum() < 8:
        return []
    ref = np.percentile(mag[edge], 90)
    edge &= mag >= 0.1 * ref
    ys, xs = np.nonzero(edge)
    wts = np.minimum(mag[ys, xs] / ref, 1.0)
    ux, uy = gx[ys, xs] / mag[ys, xs], gy[ys, xs] / mag[ys, xs]
    px, py = xs + 0.5, ys + 0.5
    if radius is not None:
        radii = np.arange(max(2.0, radius - 2.0), radius + 2.01, 0.5)
    else:
        lo = max(3.0, 0.03 * min(h, w)) if r_min is None else max(2.0, r_min)
        radii = np.arange(lo, 0.5 * min(h, w) + 1.5, 1.0)
    nr = len(radii)
    if nr == 0:
        return []
    acc = np.zeros(nr * h * w)
    for sgn in (1.0, -1.0):
        for k, r in enumerate(radii):
            cx = np.floor(px - sgn * r * ux).astype(np.int64)
            cy = np.floor(py - sgn * r * uy).astype(np.int64)
            ok = (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
            acc += np.bincount((k * h + cy[ok]) * w + cx[ok], weights=wts[ok],
                               minlength=nr * h * w)
    acc = acc.reshape(nr, h, w)
    # Votes of one circle spread over neighbouring cells: sum 3x3 spatially, 3 radii.
    sp = np.pad(acc, 1)
    acc = sum(sp[1 + a:nr + 1 + a, 1 + b:h + 1 + b, 1 + c:w + 1 + c]
              for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1))
    flat = acc.reshape(nr, -1)
    z = (acc - flat.mean(1)[:, None, None]) / (flat.std(1)[:, None, None] + 1e-12)
    yy, xx = np.mgrid[0:h, 0:w] + 0.5
    if center is not None:
        near = np.hypot(xx - center[0], yy - center[1]) <= 2.0
        z = np.where(near[None], z, -np.inf)
    out = []
    for _ in range(n_best):   # best circles, each suppressing its near duplicates
        k, iy, ix = np.unravel_index(np.argmax(z), z.shape)
        if not np.isfinite(z[k, iy, ix]) or z[k, iy, ix] <= 0:
            break
        r = float(radii[k])
        out.append((float(z[k, iy, ix]), ix + 0.5, iy + 0.5, r))
        same_c = np.hypot(xx - ix - 0.5, yy - iy - 0.5) <= max(2.0, 0.25 * r)
        same_r = np.abs(radii - r) <= max(2.0, 0.25 * r)
        z[np.ix_(same_r, np.arange(h), np.arange(w))] = np.where(same_c[None], -np.inf,
                                                                 z[same_r])
    return out


def _profiles(g, cx, cy, r, band, n_rays=360, step=0.25):
    """Radial derivative of ``g`` along ``n_rays`` rays at radii ``r +- band``."""
    theta = (np.arange(n_rays) + 0.5) * (2 * np.pi / n_rays)
    rr = np.arange(max(r - band, 0.5), r + band + step / 2, step)
    xs = cx + np.cos(theta)[:, None] * rr[None]
    ys = cy + np.sin(theta)[:, None] * rr[None]
    d = np.diff(bilinear(g, xs, ys), axis=1) / step
    return theta, rr[:-1] + step / 2, d


def _rim_points(g: np.ndarray, cx: float, cy: float, r: float, band: float, n_rays: int = 360,
                lin=None):
    """Along ``n_rays`` rays from ``(cx, cy)``, the radius of the rim within
    ``r +- band``, to sub-pixel precision: the *outermost* local maximum of the radial
    step ``|dg/drho|`` that reaches 30% of the ray's largest step. (Just inside its rim a
    mirror ball shows the whole environment behind it squeezed into a thin ring, full of
    steps as strong as the rim's own; outside lies what the camera sees behind the
    ball.) Returns ``(angles, radii)``."""
    theta, rm, d = _profiles(g, cx, cy, r, band, n_rays)
    d = np.abs(d)
    n = d.shape[1]
    rows = np.arange(n_rays)
    if n < 3:
        return theta, rm[np.argmax(d, axis=1)]
    peak = np.zeros_like(d, dtype=bool)
    peak[:, 1:-1] = (d[:, 1:-1] >= d[:, :-2]) & (d[:, 1:-1] > d[:, 2:])
    peak &= d >= 0.3 * d.max(axis=1, keepdims=True)
    peak[:, 0] |= ~peak.any(axis=1)     # no interior peak: fall back to the first sample
    k = n - 1 - np.argmax(peak[:, ::-1], axis=1)
    k = np.clip(k, 1, n - 2)
    a, b, c = d[rows, k - 1], d[rows, k], d[rows, k + 1]
    den = a - 2 * b + c
    off = np.where(den < -1e-12, 0.5 * (a - c) / np.where(den < -1e-12, den, -1.0), 0.0)
    rad = rm[k] + np.clip(off, -0.5, 0.5) * (rm[1] - rm[0])
    if lin is None:
        return theta, rad
    # Sub-pixel: where the linear profile crosses half-way between its levels 1.5 px
    # either side (a blurred step is symmetric in linear units, not in log units).
    dd = 1.5
    q = np.linspace(-dd, dd, 25)
    xs = cx + np.cos(theta)[:, None] * (rad[:, None] + q[None])
    ys = cy + np.sin(theta)[:, None] * (rad[:, None] + q[None])
    L = bilinear(lin, xs, ys)
    mid = 0.5 * (L[:, :1] + L[:, -1:])
    sgn = np.sign(L - mid)
    cross = (sgn[:, :-1] * sgn[:, 1:] <= 0) & (sgn[:, :-1] != sgn[:, 1:])
    ok = cross.sum(axis=1) == 1
    j = np.argmax(cross, axis=1)
    l0, l1 = L[rows, j], L[rows, j + 1]
    frac = np.where(np.abs(l1 - l0) > 1e-12, (mid[:, 0] - l0) / np.where(l1 == l0, 1, l1 - l0), 0.5)
    pos = q[j] + np.clip(frac, 0, 1) * (q[1] - q[0])
    return theta, np.where(ok, rad + pos, rad)


def _rim_score(g, cx, cy, r):
    """The fraction of 360 rays on which the rim point found in a wide band
    (:func:`_rim_points` over ``r +- max(6, r/4)``) lies within ``max(1, r/50)`` px of
    the circle. The ball's rim scores near 1; a circle drawn through texture scores
    about tolerance/band, as its outermost strong step falls anywhere in the band."""
    theta, rad = _rim_points(g, cx, cy, r, max(6.0, 0.25 * r))
    return float(np.mean(np.abs(rad - r) <= max(1.0, 0.02 * r)))


def _fit_circle(x: np.ndarray, y: np.ndarray):
    """Least-squares circle (Kasa's algebraic fit, then Gauss-Newton on the geometric
    distance) through points ``x, y``; returns ``(cx, cy, r)``."""
    A = np.stack([x, y, np.ones_like(x)], 1)
    sol = np.linalg.lstsq(A, x * x + y * y, rcond=None)[0]
    cx, cy = sol[0] / 2, sol[1] / 2
    r = math.sqrt(max(sol[2] + cx * cx + cy * cy, 1e-12))
    for _ in range(10):
        dx, dy = x - cx, y - cy
        dist = np.maximum(np.hypot(dx, dy), 1e-12)
        J = np.stack([-dx / dist, -dy / dist, -np.ones_like(dist)], 1)
        delta = np.linalg.lstsq(J, -(dist - r), rcond=None)[0]
        cx, cy, r = cx + delta[0], cy + delta[1], r + delta[2]
        if np.abs(delta).max() < 1e-6:
            break
    return float(cx), float(cy), float(r)


def _refine(g, cx, cy, r, band, fix_center, fix_radius, lin=None):
    """Refit a circle to the rim points near it (:func:`_rim_points`), trimming
    outliers beyond 3 robust sigmas; the band halves each round, down to 1.5 px."""
    for _ in range(5):
        theta, rad = _rim_points(g, cx, cy, r, band, lin=lin if band <= 1.5 else None)
        px, py = cx + rad * np.cos(theta), cy + rad * np.sin(theta)
        res = rad - r
        keep = np.ones_like(res, dtype=bool)
        for _ in range(3):
            med = np.median(res[keep])
            mad = 1.4826 * np.median(np.abs(res[keep] - med)) + 0.1
            keep = np.abs(res - med) <= 3 * mad
        if keep.sum() < 12:
            break
        if not fix_center and not fix_radius:
            cx, cy, r = _fit_circle(px[keep], py[keep])
        elif not fix_center:      # radius fixed: move the centre only
            for _ in range(10):
                dx, dy = px[keep] - cx, py[keep] - cy
                dist = np.maximum(np.hypot(dx, dy), 1e-12)
                J = np.stack([-dx / dist, -dy / dist], 1)
                delta = np.linalg.lstsq(J, -(dist - r), rcond=None)[0]
                cx, cy = cx + delta[0], cy + delta[1]
        elif not fix_radius:      # centre fixed: the radius is the mean distance
            r = float(np.mean(np.hypot(px[keep] - cx, py[keep] - cy)))
        band = max(1.5, band / 2)
        if not (r > 1.0 and math.isfinite(cx) and math.isfinite(cy)):
            break
    return float(cx), float(cy), float(r)


def detect_ball(photo: np.ndarray, center=None, radius=None, param: str = "photo") -> dict:
    """Find a mirror ball's disk in ``photo`` (``(H, W, C)`` linear).

    ``center`` ``(x, y)`` and ``radius`` (pixels, see the module docstring for the
    coordinates) may be given to fix either. Returns a dict with ``center`` ``(x, y)``,
    ``radius`` and ``score`` (:func:`_rim_score`: the fraction of 360 rays whose rim
    point lies on the circle, 0..1). Raises :class:`MirrorenvError` when no circle
    scores at least :data:`MIN_SCORE`; messages start with ``param``.

    Steps: log luminance; on a copy reduced to at most 160 px, a Hough transform over
    centre and radius (:func:`_hough`) proposes the 10 best circles; each is refined at
    full resolution by fitting a circle to the rim points of 360 rays (:func:`_refine`)
    and scored (:func:`_rim_score`); the best score wins. Measured on renders of a
    mirror ball under each of the eight HDRIs of ``mirrorenv/data/hdri`` (balls of 6 to
    70 px radius, random positions, reflectance 0.55-0.95): 45 of 48 accepted, 44 of
    them within 1 px (median error 0.28 px) and one 1.5 px off; two small balls (6 and
    13 px radius) rejected. Of 32 crops of the HDRIs holding no ball, 28 were rejected;
    of the 4 accepted, 3 were lamps or the sun, which are disks too.
    """
    g = _log_luminance(photo)
    lin = _luminance(photo).astype(np.float64)
    h, w = g.shape
    # Coarse search on an image of at most ~160 px: the Hough cost grows with the cube.
    k = max(1, int(math.ceil(max(h, w) / 160)))
    gs = _box_reduce(g, k)
    c_s = None if center is None else (center[0] / k, center[1] / k)
    r_s = None if radius is None else radius / k
    best = None
    for z, cx, cy, r in _hough(gs, c_s, r_s):
        cx, cy, r = cx * k, cy * k, r * k
        if center is not None:
            cx, cy = float(center[0]), float(center[1])
        if radius is not None:
            r = float(radius)
        cx, cy, r = _refine(g, cx, cy, r, 2.0 * k + 2.0, center is not None,
                            radius is not None, lin)
        if not (r > 1.0 and math.isfinite(cx) and math.isfinite(cy)):
            continue
        score = _rim_score(g, cx, cy, r)
        if best is None or score > best["score"]:
            best = dict(center=(cx, cy), radius=r, score=score, hough_z=z)
    if best is None:
        raise MirrorenvError(f"{param}: no edges found (a flat image?): cannot detect the "
                             f"mirror ball; give its centre and radius")
    if best["score"] < MIN_SCORE:
        (cx, cy), r = best["center"], best["radius"]
        raise MirrorenvError(f"{param}: could not detect the mirror ball (best circle: centre "
                             f"{cx:.1f},{cy:.1f}, radius {r:.1f}, rim score "
                             f"{best['score']:.2f} < {MIN_SCORE}); give its centre and radius")
    return best


# ------------------------------------------------------------------------------------
# Capture
# ------------------------------------------------------------------------------------

def _check_circle(shape, center, radius, where: str = "photo") -> None:
    h, w = shape[:2]
    cx, cy = center
    if not (math.isfinite(cx) and math.isfinite(cy) and math.isfinite(radius)):
        raise MirrorenvError(f"{where}: centre and radius must be finite numbers")
    if radius <= 0:
        raise MirrorenvError(f"{where}: radius must be positive, got {radius:g}")
    # Half a pixel of slack: a detected rim may sit on the photo's border pixels.
    if cx - radius < -0.5 or cy - radius < -0.5 or cx + radius > w + 0.5 or cy + radius > h + 0.5:
        raise MirrorenvError(f"{where}: the ball (centre {cx:g},{cy:g}, radius {radius:g}) "
                             f"extends past the {w}x{h} photo")


def capture(photo: np.ndarray, center=None, radius=None, size=None, samples=None,
            param: str = "photo", progress: bool = False):
    """Turn a photograph of a mirror ball into a sphere map.

    ``photo``: ``(H, W, C)`` (or ``(H, W)``) linear radiance. ``center``: ``(x, y)`` of
    the ball's centre in pixel coordinates (origin at the photo's top-left corner, ``y``
    down, pixel centres at ``+0.5``); ``radius``: the ball's radius in pixels; either or
    both are detected (:func:`detect_ball`) when ``None``. ``size``: the sphere map's
    ``N`` (default: the ball's diameter in pixels, rounded up). ``samples``: per-axis
    supersampling ``S`` (``S x S`` bilinear photo lookups per texel; default enough to
    cover the texel's footprint, ``max(2, ceil(2 radius / N))``).

    The ball's bounding square ``[cx - r, cx + r] x [cy - r, cy + r]`` is mapped onto the
    ``N x N`` map (row 0 at the top, as in the photo). A texel is the mean of its
    supersamples that lie inside the disk; a texel that overlaps the disk but has no
    supersample inside it takes the photo at its point nearest the disk's centre; texels
    not overlapping the disk are 0. The map is orthographic: see the module docstring
    for the error this makes at a finite distance.

    Errors are :class:`MirrorenvError`; those about the photo start with ``param``
    (e.g. ``"photo 'ball.exr'"``). ``progress`` shows a tqdm bar for large maps.

    Returns ``(sphere_map, info)``: ``(N, N, C)`` float32, and a dict with ``center``,
    ``radius``, ``detected`` (which of them were detected), ``score`` (of the detection,
    see :func:`detect_ball`; ``None`` when both were given), ``size`` and ``samples``.
    """
    a = check_texels(photo, param, channels=None)
    if a.ndim != 3:
        raise MirrorenvError(f"{param}: expected an (H, W, C) image, got shape {a.shape}")
    h, w = a.shape[:2]
    if center is not None:
        try:
            center = (float(center[0]), float(center[1]))
        except (TypeError, ValueError, IndexError):
            raise MirrorenvError(f"center: expected (x, y), got {shown(center)}") from None
    if radius is not None:
        radius = float(radius)
    if radius is not None and not radius > 0:
        raise MirrorenvError(f"radius: must be positive, got {radius:g}")
    if center is not None and radius is not None:
        _check_circle(a.shape, center, radius, param)
        det = {"center": center, "radius": radius, "score": None}
    else:
        if center is not None and not (0 <= center[0] <= w and 0 <= center[1] <= h):
            raise MirrorenvError(f"center: {center[0]:g},{center[1]:g} is outside the "
                                 f"{w}x{h} photo")
        det = detect_ball(a, center, radius, param)
        _check_circle(a.shape, det["center"], det["radius"], param)
    (cx, cy), r = det["center"], det["radius"]
    if size is None:
        size = int(math.ceil(2 * r))
    if int(size) != size or size < 1:
        raise MirrorenvError(f"size: must be a positive integer, got {size}")
    size = int(size)
    if samples is None:
        samples = max(2, int(math.ceil(2 * r / size)))
    if int(samples) != samples or samples < 1:
        raise MirrorenvError(f"samples: must be a positive integer, got {samples}")
    samples = int(samples)
    out = _resample_disk(a, cx, cy, r, size, samples, progress)
    info = {"center": (cx, cy), "radius": r,
            "detected": {"center": center is None, "radius": radius is None},
            "score": det["score"], "size": size, "samples": samples}
    return out, info


def _resample_disk(a, cx, cy, r, n, s, progress=False):
    """``n x n`` texels over the ball's bounding square, ``s x s`` supersamples each."""
    c = a.shape[2]
    out = np.zeros((n, n, c), np.float32)
    hits = np.zeros((n, n), np.int64)
    sub = (np.arange(s) + 0.5) / s                       # stratified offsets in a texel
    # Disk coordinates u = 2 (j + sub)/n - 1 (right), v = 2 (i + sub)/n - 1 (down).
    rows = max(1, (1 << 20) // max(1, n * s * s))        # bound the working memory
    jj = (np.arange(n)[:, None] + sub[None]).reshape(-1)  # column positions, n*s
    u = 2 * jj / n - 1
    starts = range(0, n, rows)
    for i0 in tqdm(starts, desc="capture", unit="chunk", delay=1.0, leave=False,
                   disable=not progress or len(starts) < 2):
        i1 = min(n, i0 + rows)
        ii = (np.arange(i0, i1)[:, None] + sub[None]).reshape(-1)
        v = 2 * ii / n - 1
        U, V = np.meshgrid(u, v)                          # (rows*s, n*s)
        inside = U * U + V * V <= 1.0
        val = bilinear(a, cx + r * U, cy + r * V) * inside[..., None]
        shp = (i1 - i0, s, n, s)
        tot = val.reshape(shp + (c,)).sum(axis=(1, 3))
        cnt = inside.reshape(shp).sum(axis=(1, 3))
        out[i0:i1] = np.where(cnt[..., None] > 0, tot / np.maximum(cnt, 1)[..., None], 0.0)
        hits[i0:i1] = cnt
    # Rim texels that overlap the disk but caught no supersample: nearest inside point.
    overlaps = forms.get("sphere", n).valid()
    h = 1.0 / n
    xc = (2 * np.arange(n) + 1) * h - 1
    XC, YC = np.meshgrid(xc, xc)
    dx, dy = np.maximum(np.abs(XC) - h, 0), np.maximum(np.abs(YC) - h, 0)
    empty = overlaps & (hits == 0)
    if empty.any():
        q = np.hypot(np.sign(XC) * dx, np.sign(YC) * dy)
        # the texel's point nearest the centre, pulled just inside the disk
        scale = np.where(q > 0, np.minimum(1.0, (1 - 1e-6) / np.maximum(q, 1e-12)), 1.0)
        px = cx + r * np.sign(XC) * dx * scale
        py = cy + r * np.sign(YC) * dy * scale
        out[empty] = bilinear(a, px[empty], py[empty])
    return out
