"""The disk of sphere and angular maps on disk: reading a square image as one
(:func:`read_sphere_map`) and refusing an angular map (light probe) given as a sphere
map (:func:`check_sphere_rim`, :func:`rim_slope`).

Both are square images whose inscribed disk holds the whole sphere of directions; an
angular map is only taken for one when declared (``Angular``, ``--from angular``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.cubelayouts import aspect_ratio
from ..io.images import read_image
from ..io.texels import check_texels
from ..runtime.errors import MirrorenvError, where


def read_sphere_map(path, form, param: str = "filename", channels=(1, 3, 4),
                    check_rim: bool = True) -> np.ndarray:
    """Read a sphere map (square image; the mirror ball is the inscribed disk) as
    ``(N, N, C)`` float32 linear; ``form`` is the form class (:class:`Sphere`, or
    :class:`Angular` for an angular map: a light probe, same disk). Raises :class:`MirrorenvError` naming ``param`` and the
    file when it is missing, unreadable, zero-sized, not square, has a channel count
    not in ``channels``, or holds NaN/Inf or negative texels; a sphere map also when
    it is recognisably an angular map (:func:`check_sphere_rim`, unless
    ``check_rim=False``)."""
    a = check_texels(read_image(path, param), param, path, channels)
    h, w = a.shape[:2]
    if h != w:
        label = f"{form.label} map"
        raise MirrorenvError(f"{param} '{path}': non-square {label} {w}x{h} (aspect ratio "
                             f"{aspect_ratio(w, h)}; a {label} is N x N)")
    if form.rim_checked and check_rim:
        check_sphere_rim(a, param, path)
    return a


#: :func:`rim_slope` above which a square map is taken for an angular map.
ANGULAR_RIM_SLOPE = 0.75


def rim_slope(a: np.ndarray) -> float | None:
    """How the variation around the disk's rim grows with the distance from it: the
    least-squares slope of ``log sigma(d)`` against ``log d``, where ``sigma(d)`` is the
    standard deviation of the luminance (bilinear) along the circle ``d`` texels inside
    the rim, ``d`` from 1.5 to ``N/16`` texels. ``None`` when it cannot tell (a map under
    32 texels, or a rim region too uniform to measure).

    Why it tells the forms apart. Both laws send the rim to the one direction ``-z``;
    a circle ``d`` texels inside it is a small circle of angular radius ``beta`` around
    ``-z``, ``beta = pi d / N`` for an angular map (radius linear in angle) but
    ``beta ~ 2 sqrt(2 d / N)`` for a sphere map (``rho = sin(alpha/2)``). For an
    environment that is smooth across ``-z`` at that scale (a gradient there),
    ``sigma ~ beta``: slope 1 for an angular map, 1/2 for a sphere map; a sphere map's
    rim circles also lie 7 to 30 degrees from ``-z`` already (N = 256 .. 4096), where
    real scenes have texture rather than a gradient, which lowers its slope further."""
    n = a.shape[0]
    if n < 32:
        return None
    lum = a[..., :3].mean(-1) if a.shape[-1] >= 3 else a[..., 0]
    lum = lum.astype(np.float64)
    ds = np.geomspace(1.5, max(n / 16, 3.0), 8)
    phi = (np.arange(720) + 0.5) * (2 * np.pi / 720)
    sig = []
    for d in ds:
        rad = n / 2 - d                       # in texels from the centre
        x = n / 2 + rad * np.cos(phi) - 0.5
        y = n / 2 - rad * np.sin(phi) - 0.5
        x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
        fx, fy = x - x0, y - y0
        x0, y0 = np.clip(x0, 0, n - 2), np.clip(y0, 0, n - 2)
        v = ((1 - fx) * (1 - fy) * lum[y0, x0] + fx * (1 - fy) * lum[y0, x0 + 1]
             + (1 - fx) * fy * lum[y0 + 1, x0] + fx * fy * lum[y0 + 1, x0 + 1])
        sig.append(v.std())
    sig = np.asarray(sig)
    scale = float(np.abs(lum).mean())
    if not scale > 0 or sig.min() <= 1e-4 * scale:
        return None
    return float(np.polyfit(np.log(ds), np.log(sig), 1)[0])


def check_sphere_rim(a: np.ndarray, param: str = "filename", path=None,
                     statistical: bool = False) -> None:
    """Refuse an angular map (light probe) given as a sphere map, when detectable:
    raises a one-line :class:`MirrorenvError` naming ``param``/``path`` and the way out.

    What is detected. (1) The name: Debevec's light probes are published as
    ``NAME_probe.hdr`` (``grace_probe``, ``stpeters_probe``, ...); a file whose stem
    ends in ``_probe`` or ``_angular`` is refused as a sphere map. (2) With
    ``statistical=True`` (``--rim-check``), the rim: :func:`rim_slope` above
    :data:`ANGULAR_RIM_SLOPE`. Limits, measured on the eight bundled HDRIs converted
    to both forms at N = 64 and 256 in two orientations: angular maps gave slopes
    -1.0 .. 4.8, sphere maps -2.2 .. 11.6, because a sphere map's rim circles lie 7 to
    30 degrees from ``-z``, where real scenes have texture, not the smooth gradient the
    argument assumes. The statistic is therefore opt-in and a hint, not a proof: the
    two laws are both bijections of the disk onto the sphere, so no test on the pixels
    alone can be certain."""
    stem = Path(str(path)).stem.lower() if path is not None else ""
    if stem.endswith(("_probe", "_angular")):
        raise MirrorenvError(
            f"{where(param, path)}: named like an angular map (light probe, Debevec's "
            f"NAME_probe), not a sphere map; read it as angular (--from angular, emitter "
            f"angularmap), or rename it if it is a sphere map")
    if not statistical:
        return
    slope = rim_slope(a)
    if slope is not None and slope > ANGULAR_RIM_SLOPE:
        raise MirrorenvError(
            f"{where(param, path)}: looks like an angular map (light probe), not a sphere "
            f"map: its rim varies as an angular map's (rim slope {slope:.2f} > "
            f"{ANGULAR_RIM_SLOPE}); read it as angular (--from angular, emitter "
            f"angularmap), or leave out --rim-check if it is a sphere map")
