"""Comparing two renders: difference statistics and "beyond noise" pixels.

Images are NumPy ``(H, W, C)`` float arrays of linear radiance (as returned by
``mirrorenv.render(..., numpy=True)`` or :func:`mirrorenv.read_image`).

**The noise rule.** A Monte Carlo render is its expectation plus noise. To tell a real
difference from noise, each image is rendered twice with different seeds, ``x1`` and
``x2``, and used as their average ``x = (x1 + x2) / 2``. If one render's per-pixel
standard deviation is ``s``, then ``E[(x1 - x2)^2] = 2 s^2`` and the average's variance
is ``s^2 / 2 = E[(x1 - x2)^2] / 4``. One pixel's ``(x1 - x2)^2`` is a one-sample
estimate (very noisy), so :func:`noise_from_pair` pools it, per channel, over a
``(2 radius + 1)^2`` pixel window (25 samples for the default ``radius = 2``). Channels
are not pooled: in a tinted image their noise differs severalfold, and a pooled
estimate under-states the brightest channel's.

    sigma_c^2(p) = mean over window(p) of (x1_c - x2_c)^2 / 4.

A pixel of ``a - b`` *differs beyond noise* when, in some channel,
``|a - b| > k sqrt(sigma_a^2 + sigma_b^2) + atol`` (``k = 4`` by default: with 25
pooled samples the statistic has Student-t tails, about 5e-4 per channel beyond 4, so
two renders of the same expectation give ~0.15 % such pixels). ``atol`` (a tiny
multiple of the images' mean level) keeps noise-free images from counting float
round-off. Without noise estimates every difference beyond ``atol`` counts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.images import atomic_output, linear_to_srgb, tonemap as tone
from ..runtime.errors import MirrorenvError

#: Default threshold, in noise standard deviations (see the module docstring).
DEFAULT_K = 4.0

NOISE_RULE = ("sigma^2 = window mean of (x1 - x2)^2 / 4 over 5x5 pixels, per channel "
              "(two renders per image, different seeds); a pixel differs beyond noise if "
              "|a - b| > k sqrt(sigma_a^2 + sigma_b^2) in some channel")


def _as_image(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.size == 0:
        raise MirrorenvError(f"{name}: expected an (H, W, C) image, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise MirrorenvError(f"{name}: contains NaN or Inf values")
    return a


def box_mean(x: np.ndarray, radius: int = 1) -> np.ndarray:
    """Mean of ``x`` (H, W, ...) over a ``(2 radius + 1)^2`` window, the window clipped
    at the image border (so border pixels average fewer samples)."""
    x = np.asarray(x, dtype=np.float64)
    if radius <= 0:
        return x.copy()
    pad = [(radius, radius), (radius, radius)] + [(0, 0)] * (x.ndim - 2)
    s = np.pad(x, pad)
    n = np.pad(np.ones(x.shape[:2]), pad[:2])
    # Summed-area tables give every window sum in O(1).
    cs = np.cumsum(np.cumsum(s, 0), 1)
    cn = np.cumsum(np.cumsum(n, 0), 1)
    cs = np.pad(cs, [(1, 0), (1, 0)] + [(0, 0)] * (x.ndim - 2))
    cn = np.pad(cn, [(1, 0), (1, 0)])
    w = 2 * radius + 1
    H, W = x.shape[:2]

    def window(c):
        return c[w:w + H, w:w + W] - c[:H, w:w + W] - c[w:w + H, :W] + c[:H, :W]

    cnt = window(cn)
    return window(cs) / cnt.reshape(cnt.shape + (1,) * (x.ndim - 2))


def noise_from_pair(x1, x2, radius: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Average of two renders of one image with different seeds and the standard
    deviation of that average per pixel (the module docstring's rule).

    Returns ``(mean (H, W, C), sigma (H, W, C))``.
    """
    a1, a2 = _as_image(x1, "x1"), _as_image(x2, "x2")
    if a1.shape != a2.shape:
        raise MirrorenvError(f"x2: shape {a2.shape} differs from x1's {a1.shape}")
    d2 = (a1 - a2) ** 2 / 4.0
    # The summed-area table leaves round-off of either sign where d2 is 0.
    return 0.5 * (a1 + a2), np.sqrt(np.maximum(box_mean(d2, radius), 0.0))


def compare_images(a, b, noise_a=None, noise_b=None, *, k: float = DEFAULT_K) -> dict:
    """Statistics of ``a - b``.

    ``a``, ``b``: (H, W, C) images of the same shape. ``noise_a``, ``noise_b``: per-pixel
    standard deviations of ``a`` and ``b`` (broadcastable to (H, W, C), e.g. the
    ``sigma`` of :func:`noise_from_pair`), or ``None`` for noise-free images.

    Returns a dict: ``mean_diff`` (per channel, mean of ``a - b``), ``mean_abs_diff``
    and ``rmse`` (per channel), ``rmse_all`` (all channels), ``max_abs_diff``,
    ``frac_beyond_noise`` (fraction of pixels that differ beyond noise, see the module
    docstring), ``beyond_noise`` (the (H, W) boolean mask), ``abs_diff`` (the (H, W)
    mean over channels of ``|a - b|``), ``k`` and ``noise_rule``.
    """
    A, B = _as_image(a, "a"), _as_image(b, "b")
    if A.shape != B.shape:
        raise MirrorenvError(f"b: shape {B.shape} differs from a's {A.shape}")
    if not k > 0:
        raise MirrorenvError(f"k: must be positive, got {k}")
    d = A - B
    var = np.zeros((1, 1, 1))
    for name, n in (("noise_a", noise_a), ("noise_b", noise_b)):
        if n is None:
            continue
        s = np.asarray(n, dtype=np.float64)
        if s.ndim == 2:
            s = s[..., None]
        try:
            np.broadcast_to(s, A.shape)
        except ValueError:
            raise MirrorenvError(f"{name}: shape {s.shape} does not broadcast to {A.shape}") from None
        if np.any(s < 0) or not np.all(np.isfinite(s)):
            raise MirrorenvError(f"{name}: standard deviations must be finite and >= 0")
        var = var + s ** 2
    # Float round-off floor, relative to the images' level.
    atol = 1e-6 * max(float(np.abs(A).mean()), float(np.abs(B).mean()), 1e-30)
    beyond = (np.abs(d) > k * np.sqrt(var) + atol).any(axis=2)
    return {
        "shape": tuple(A.shape),
        "mean_diff": d.mean(axis=(0, 1)).tolist(),
        "mean_abs_diff": np.abs(d).mean(axis=(0, 1)).tolist(),
        "rmse": np.sqrt((d ** 2).mean(axis=(0, 1))).tolist(),
        "rmse_all": float(np.sqrt((d ** 2).mean())),
        "max_abs_diff": float(np.abs(d).max()),
        "frac_beyond_noise": float(beyond.mean()),
        "beyond_noise": beyond,
        "abs_diff": np.abs(d).mean(axis=2),
        "k": float(k),
        "noise_rule": NOISE_RULE if (noise_a is not None or noise_b is not None)
        else "no noise estimates: every difference beyond float round-off counts",
    }


def channel_names(c: int) -> list[str]:
    """Names for ``c`` channels as printed by ``mirrorenv compare``."""
    return {1: ["Y"], 3: ["R", "G", "B"], 4: ["R", "G", "B", "A"]}.get(c, [f"C{i}" for i in range(c)])


def summary(stats: dict, label_a: str = "a", label_b: str = "b") -> str:
    """The lines ``mirrorenv compare`` prints for ``stats`` of :func:`compare_images`."""
    names = channel_names(stats["shape"][2])
    fmt = lambda xs: "  ".join(f"{n} {x:+.4g}" for n, x in zip(names, xs))  # noqa: E731
    fmt_u = lambda xs: "  ".join(f"{n} {x:.4g}" for n, x in zip(names, xs))  # noqa: E731
    return "\n".join([
        f"mean difference ({label_a} - {label_b}): {fmt(stats['mean_diff'])}",
        f"RMSE: {fmt_u(stats['rmse'])}  (all channels {stats['rmse_all']:.4g})",
        f"pixels beyond noise (k = {stats['k']:g}): {100 * stats['frac_beyond_noise']:.2f} %",
    ])


def side_by_side(path, a, b, stats: dict, label_a: str = "a", label_b: str = "b",
                 exposure: float = 0.0, tonemap: str = "clip") -> None:
    """Write a PNG figure: ``a | b | |a - b|`` heat map with a colour bar. ``a`` and ``b``
    are shown sRGB-encoded after ``exposure`` (stops) and the ``tonemap`` operator
    (:func:`mirrorenv.io.images.tonemap`); the heat map is the mean over
    channels of ``|a - b|`` on a linear scale up to its 99.5th percentile. The write is
    atomic (temporary file in the destination folder, then renamed)."""

    import matplotlib    # slow import, only figures need it
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt    # slow import, only figures need it

    path = Path(path)
    A, B = _as_image(a, "a"), _as_image(b, "b")
    show = lambda x: linear_to_srgb(tone(x[..., :3] if x.shape[2] >= 3  # noqa: E731
                                         else np.repeat(x[..., :1], 3, axis=2), exposure, tonemap))
    heat = stats["abs_diff"]
    vmax = float(np.percentile(heat, 99.5)) or float(heat.max()) or 1.0
    h, w = A.shape[:2]
    fig, axes = plt.subplots(1, 3, figsize=(3 * 3.2 + 0.6, 3.2 * h / w + 0.7), dpi=100,
                             layout="constrained")
    for ax, img, title in ((axes[0], show(A), label_a), (axes[1], show(B), label_b)):
        ax.imshow(img, interpolation="nearest")
        ax.set_title(title, fontsize=9)
    im = axes[2].imshow(heat, cmap="inferno", vmin=0, vmax=vmax, interpolation="nearest")
    axes[2].set_title(f"|a - b|, {100 * stats['frac_beyond_noise']:.1f} % of pixels\n"
                      f"beyond noise", fontsize=9)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.colorbar(im, ax=axes[2], fraction=0.046, pad=0.02, label="radiance")
    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, format="png", bbox_inches="tight")
    finally:
        plt.close(fig)
