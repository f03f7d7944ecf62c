"""What the lecture notebooks share: small scene pieces, pixel masks and figures with
colour bars and legends. Part of the installed package, so a notebook copied out of
``notebooks/`` still imports it (``from mirrorenv import lecture``).

Conventions: images are ``(H, W, 3)`` linear radiance NumPy arrays; figures take a
Matplotlib ``Axes``; display is sRGB after an exposure factor (clipped), as
:func:`mirrorenv.io.images.linear_to_srgb`.
"""

from __future__ import annotations

import numpy as np

from ..io.images import LUMINANCE_709, linear_to_srgb

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: Rec. 709 luminance weights as an array: ``img @ LUM`` is ``(H, W)`` luminance.
LUM = np.array(LUMINANCE_709)
#: A perfect mirror (stock ``conductor`` with ``material="none"``: reflectance 1).
MIRROR = {"type": "conductor", "material": "none"}


def to_np(v) -> np.ndarray:
    """A Dr.Jit 3-vector of width ``n`` as an ``(n, 3)`` NumPy array."""
    return np.array(v).T


def interior(mask: np.ndarray) -> np.ndarray:
    """Pixels of ``mask`` (``(H, W)`` bool) whose whole 3 x 3 neighbourhood is in
    ``mask``: drops the partly covered pixels along an object's outline, where a pixel
    mixes two surfaces."""
    m = mask.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            m &= np.roll(np.roll(mask, dy, 0), dx, 1)
    return m


def sensor(origin, target, fov: float = 40.0, res: int = 64, spp: int | None = None,
           rfilter: str = "box", up=(0, 1, 0)) -> dict:
    """A perspective sensor dictionary looking from ``origin`` at ``target`` (``fov`` in
    degrees), ``res x res`` pixels, an ``independent`` sampler of ``spp`` samples when
    given, and a ``box`` reconstruction filter by default (each sample lands in one
    pixel, so pixels are independent: what noise estimates assume)."""
    import mitsuba as mi
    d = {"type": "perspective", "fov": float(fov),
         "to_world": mi.ScalarTransform4f().look_at(origin=list(origin), target=list(target),
                                                    up=list(up)),
         "film": {"type": "hdrfilm", "width": int(res), "height": int(res),
                  "rfilter": {"type": rfilter}}}
    if spp is not None:
        d["sampler"] = {"type": "independent", "sample_count": int(spp)}
    return d


def show(ax, img: np.ndarray, title: str = "", exposure: float = 1.0) -> None:
    """Show linear radiance ``img`` as sRGB after multiplying by ``exposure``, no axes."""
    ax.imshow(linear_to_srgb(exposure * np.asarray(img)[..., :3]))
    ax.set_title(title)
    ax.axis("off")


def error_map(ax, err: np.ndarray, title: str = "", label: str = "", cmap: str = "inferno",
              vmin: float | None = None, vmax: float | None = None, fig=None):
    """Show the ``(H, W)`` map ``err`` with a colour bar labelled ``label`` (its unit);
    ``vmax`` defaults to the 99.5th percentile (a few outliers, e.g. a sun texel, would
    otherwise wash the map out). Returns the image."""
    err = np.asarray(err, dtype=float)
    if vmax is None:
        finite = err[np.isfinite(err)]
        vmax = float(np.percentile(finite, 99.5)) if finite.size else 1.0
    h = ax.imshow(err, cmap=cmap, vmin=vmin, vmax=vmax)
    (fig or ax.figure).colorbar(h, ax=ax, fraction=0.046, pad=0.04, label=label)
    ax.set_title(title)
    ax.axis("off")
    return h


def id_legend(ax, palette: dict, shown=None, loc: str = "upper left", **kw) -> None:
    """A legend for an id map drawn with colours ``palette`` (``{label: rgb}``): one
    patch per label, only those in ``shown`` when given (the labels present)."""
    from matplotlib.patches import Patch    # slow import, only figures need it
    labels = [k for k in palette if shown is None or k in shown]
    handles = [Patch(facecolor=palette[k], edgecolor="black", linewidth=0.5, label=k or "(none)")
               for k in labels]
    ax.legend(handles=handles, loc=loc, fontsize=kw.pop("fontsize", 7), framealpha=0.85, **kw)
