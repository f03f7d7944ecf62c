"""What mirrorenv's Python environment emitters (``cubemap``, ``spheremap``) share.

Plugin files cannot import each other, and a Mitsuba base class cannot take a Python
mixin, so the common parts live here as functions: property parsing (file lookup,
``scale``, tensors, ``to_world``), the scene's bounding sphere, and the queries whose
logic does not depend on the map's parameterization (``sample_direction``'s record,
``sample_ray``). Emitters call them with ``self``; an emitter using :func:`direction_sample`
and :func:`sample_ray` provides ``_sample_world(sample, active) -> (d_world, value,
pdf_omega, active, uv)`` and the attributes ``_center`` and ``_radius``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import MirrorenvError

#: Bounding-sphere radius assumed before ``set_scene_bounds`` is called.
FALLBACK_RADIUS = 1e5


def resolve_filename(filename: str) -> str:
    """``filename`` looked up like stock plugins' files: through Mitsuba's file
    resolver, whose first search path is the XML file's folder while a scene is
    parsed. Six-file patterns (``{face}``, ``*``) resolve by their folder. Returns the
    name unchanged when nothing matches (the reader then reports it missing)."""
    import mitsuba as mi
    p = Path(filename)
    if p.is_absolute():
        return filename
    fr = mi.file_resolver()
    for i in range(len(fr)):
        cand = Path(str(fr[i])) / p
        if "{face}" in cand.name or "*" in cand.name:
            if cand.parent.is_dir() and any(cand.parent.glob(cand.name.replace("{face}", "*"))):
                return str(cand)
        elif cand.is_file():
            return str(cand)
    return filename


def read_scale(value, param: str = "scale") -> float:
    """A positive, finite radiance scale; errors name ``param``."""
    try:
        s = float(value)
    except (TypeError, ValueError):
        raise MirrorenvError(f"{param}: must be a number, got {value!r}") from None
    if not np.isfinite(s) or s <= 0:
        raise MirrorenvError(f"{param}: must be positive and finite, got {s:g}")
    return s


def tensor_array(value, param: str) -> np.ndarray:
    """A tensor or bitmap given as a property, as float32 NumPy (channels last)."""
    import drjit as dr
    import mitsuba as mi
    if isinstance(value, mi.Bitmap):
        return np.array(value.convert(component_format=mi.Struct.Type.Float32,
                                      srgb_gamma=False), dtype=np.float32)
    if isinstance(value, dr.ArrayBase) and dr.is_tensor_v(value):
        return np.array(dr.detach(value), dtype=np.float32)
    raise MirrorenvError(f"{param}: expected an mi.TensorXf or mi.Bitmap, "
                         f"got {type(value).__name__}")


def check_rotation(transform, param: str = "to_world") -> None:
    """Environment maps turn with the world but have no position or size: only a
    rotation keeps the map's solid angles (and so its pdf) intact."""
    m = np.array(transform.matrix, dtype=np.float64).reshape(4, 4)[:3, :3]
    if not np.allclose(m @ m.T, np.eye(3), atol=1e-4) or np.linalg.det(m) < 0:
        raise MirrorenvError(f"{param}: must be a rotation (orthonormal, determinant +1); "
                             f"got the linear part {np.round(m, 4).tolist()}")


def as_rgb(a: np.ndarray) -> np.ndarray:
    """(..., C) with C in {1, 3, 4} -> (..., 3): grey broadcast, alpha dropped."""
    if a.shape[-1] == 1:
        return np.repeat(a, 3, axis=-1)
    return np.ascontiguousarray(a[..., :3])


def bounding_sphere(bounds):
    """``(center ScalarPoint3f, radius float)`` of ``bounds`` (``mi.Scene``,
    ``ScalarBoundingBox3f`` or ``ScalarBoundingSphere3f``; an empty scene gives the
    unit sphere), padded slightly so that end points lie strictly outside."""
    import drjit as dr
    import mitsuba as mi
    if isinstance(bounds, mi.Scene):
        bounds = bounds.bbox()
    if hasattr(bounds, "bounding_sphere"):
        bounds = bounds.bounding_sphere() if bounds.valid() else None
    if bounds is None:
        center, radius = mi.ScalarPoint3f(0.0), 1.0
    else:
        center, radius = mi.ScalarPoint3f(bounds.center), float(bounds.radius)
    return center, max(float(dr.epsilon(mi.Float)) * 1e3, radius * (1 + 1e-4))


def direction_sample(emitter, it, d, value, pdf, uv, active):
    """``sample_direction``'s ``(DirectionSample3f, weight)`` for a sampled world
    direction ``d`` with radiance ``value`` and solid-angle density ``pdf``: the end
    point lies beyond the bounding sphere (twice its radius, or twice the reference
    point's distance from its centre), where shadow rays towards it must end."""
    import drjit as dr
    import mitsuba as mi
    radius = dr.maximum(emitter._radius, dr.norm(it.p - emitter._center))
    dist = 2.0 * radius
    ds = dr.zeros(mi.DirectionSample3f)
    ds.p = dr.fma(d, dist, it.p)
    ds.n = -d
    ds.uv = uv
    ds.time = it.time
    ds.pdf = pdf
    ds.delta = False
    ds.emitter = mi.EmitterPtr(emitter)
    ds.d = d
    ds.dist = dist
    return ds, dr.select(active, value / dr.maximum(pdf, 1e-30), 0.0)


def sample_ray(emitter, time, sample2, sample3, active):
    """``sample_ray`` as stock ``envmap`` does it: the direction from the emitter's
    distribution (``sample3``), the origin uniform on the disk of the bounding
    sphere's radius facing it (``sample2``); weight = radiance x disk area / pdf."""
    import drjit as dr
    import mitsuba as mi
    d, value, pdf, active, _ = emitter._sample_world(sample3, active)
    offset = mi.warp.square_to_uniform_disk_concentric(sample2)
    d_in = -d
    frame = mi.Frame3f(d_in)
    r = emitter._radius
    origin = emitter._center + (frame.to_world(mi.Vector3f(offset.x, offset.y, 0.0)) - d_in) * r
    weight = dr.select(active, value * (dr.pi * r * r) / dr.maximum(pdf, 1e-30), 0.0)
    return mi.Ray3f(origin, d_in, time, dr.zeros(mi.Color0f)), weight
