"""Camera views: look-at sensors, turntables and views sampled on a sphere, shared by
``mirrorenv render --sensor all / --turntable N`` and ``mirrorenv batch``.

Conventions. A view is a camera-to-world matrix ``to_world`` (``(4, 4)`` float64 NumPy)
in *Mitsuba's* camera frame, exactly what ``<lookat origin target up>`` builds: columns
``(left, up, forward, origin)``, the camera looks down its local ``+Z``, ``+Y`` is up in
the image and ``+X`` points to the image's *left*. :func:`to_opengl` turns it into the
OpenGL / NeRF / Blender camera frame (looks down ``-Z``, ``+Y`` up, ``+X`` right):
``M_gl = M_mitsuba @ diag(-1, 1, -1, 1)``.

Distributions of sampled views (:func:`sphere_directions`):

- ``"fibonacci"`` (default): the spherical Fibonacci lattice (Gonzalez 2010, "Measurement
  of areas on a sphere using Fibonacci and latitude-longitude lattices"): point ``i`` of
  ``n`` at height ``z_i = 1 - (2 i + 1) / n`` (sphere) or ``1 - (i + 1/2) / n``
  (hemisphere) along the up axis and azimuth ``phi_i = i * pi (3 - sqrt 5)`` (the golden
  angle) plus one azimuth offset drawn from the seed. Equal-area cells, nearly uniform
  spacing, no two views at the same height; deterministic for a seed.
- ``"uniform"``: independent uniform directions (``z`` uniform in ``[-1, 1]`` or
  ``[0, 1]``, ``phi`` uniform, Archimedes' hat-box theorem) from NumPy's PCG64 seeded
  with ``seed``: what random-view datasets such as the NeRF Blender set use.

Hemispheres are the half around ``+up`` (cameras above the target's horizon).
"""

from __future__ import annotations

import math
from pathlib import Path
import re

import numpy as np

from ..runtime.errors import MirrorenvError, shown

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

DISTRIBUTIONS = ("fibonacci", "uniform")


# ------------------------------------------------------------------------------------
# Look-at frames
# ------------------------------------------------------------------------------------

def _unit(v, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-12:
        raise MirrorenvError(f"{what}: must be a non-zero finite vector, got {v.tolist()}")
    return v / n


def vec3(value, what: str) -> np.ndarray:
    """``value`` as a finite 3-vector, or a one-line :class:`MirrorenvError` naming ``what``."""
    try:
        v = np.asarray(value, dtype=np.float64).reshape(3)
    except (TypeError, ValueError):
        raise MirrorenvError(f"{what}: must be 3 numbers, got {shown(value)}") from None
    if not np.all(np.isfinite(v)):
        raise MirrorenvError(f"{what}: must be finite, got {v.tolist()}")
    return v


def look_at(origin, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Camera-to-world ``(4, 4)`` of a camera at ``origin`` looking at ``target``:
    Mitsuba's ``Transform4f.look_at`` (``forward = normalize(target - origin)``,
    ``left = normalize(up x forward)``, ``up' = forward x left``; columns
    ``(left, up', forward, origin)``). When ``up`` is parallel to the view direction, the
    world axis least aligned with it is used instead (a camera at the pole of an orbit)."""
    origin = vec3(origin, "origin")
    forward = _unit(vec3(target, "target") - origin, "target - origin")
    up = _unit(up, "up")
    left = np.cross(up, forward)
    if np.linalg.norm(left) < 1e-9:
        alt = np.eye(3)[int(np.argmin(np.abs(forward)))]
        left = np.cross(alt, forward)
    left /= np.linalg.norm(left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, np.cross(forward, left), forward, origin
    return m


def frame(to_world) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(origin, forward, up)`` of a Mitsuba camera-to-world matrix (unit vectors)."""
    m = np.asarray(to_world, dtype=np.float64).reshape(4, 4)
    return m[:3, 3].copy(), _unit(m[:3, 2], "forward"), _unit(m[:3, 1], "up")


def world_up(to_world) -> np.ndarray:
    """The world axis (``+-X``, ``+-Y``, ``+-Z``) nearest the camera's up vector: the orbit
    axis of a turntable (``+Y`` for the project's Y-up scenes, ``+Z`` for Blender's)."""
    _, _, up = frame(to_world)
    axis = np.zeros(3)
    k = int(np.argmax(np.abs(up)))
    axis[k] = math.copysign(1.0, up[k])
    return axis


def orbit_target(to_world, bbox_min, bbox_max) -> np.ndarray:
    """The point a turntable orbits: the point of the camera's view axis nearest the
    centre of the scene's bounding box (so the target stays where the camera looks),
    at least 1e-3 scene units in front of the camera."""
    origin, forward, _ = frame(to_world)
    centre = 0.5 * (vec3(bbox_min, "bbox min") + vec3(bbox_max, "bbox max"))
    t = max(float(np.dot(centre - origin, forward)), 1e-3)
    return origin + t * forward


def rotation(axis, angle_deg: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle_deg`` degrees about ``axis`` (right-handed,
    Rodrigues' formula; Mitsuba's ``<rotate>``)."""
    k = _unit(axis, "axis")
    a = math.radians(angle_deg)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * kx + (1 - math.cos(a)) * (kx @ kx)


def to_opengl(to_world) -> np.ndarray:
    """Mitsuba camera-to-world -> OpenGL/NeRF/Blender camera-to-world (the
    ``transform_matrix`` of ``transforms_*.json``): negate the camera's X (Mitsuba's
    points left, OpenGL's right) and Z (Mitsuba looks down +Z, OpenGL down -Z)."""
    return np.asarray(to_world, dtype=np.float64).reshape(4, 4) @ np.diag([-1.0, 1.0, -1.0, 1.0])


# ------------------------------------------------------------------------------------
# Turntables and sampled views
# ------------------------------------------------------------------------------------

def turntable(n: int, origin, target, up=(0.0, 1.0, 0.0), start_deg: float = 0.0) -> list[np.ndarray]:
    """``n`` cameras orbiting ``target`` about the axis ``up`` through it: frame ``i``
    is ``origin`` rotated by ``start_deg + 360 i / n`` degrees (counter-clockwise seen
    from above), looking at ``target``; height and distance stay those of ``origin``."""
    n = _count(n, "turntable")
    origin, target, up = vec3(origin, "origin"), vec3(target, "target"), _unit(up, "up")
    out = []
    for i in range(n):
        r = rotation(up, start_deg + 360.0 * i / n)
        out.append(look_at(target + r @ (origin - target), target, up))
    return out


def turntable_from(to_world, bbox_min, bbox_max, n: int) -> list[np.ndarray]:
    """A turntable of ``n`` frames starting at a sensor's pose: it orbits
    :func:`orbit_target` about :func:`world_up` (frame 0 looks where the sensor does,
    re-aimed at the target)."""
    origin, _, _ = frame(to_world)
    return turntable(n, origin, orbit_target(to_world, bbox_min, bbox_max), world_up(to_world))


#: The most views (turntable frames, sphere views) one call makes: more is a typo, not
#: a render plan (10^4 frames of even 64 x 64 pixels take hours).
MAX_VIEWS = 10000


def _count(n, what: str) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_VIEWS:
        raise MirrorenvError(f"{what}: must be an integer from 1 to {MAX_VIEWS}, got {shown(n)}")
    return int(n)


def _basis(up) -> np.ndarray:
    """Rows ``(t1, t2, up)``: an orthonormal frame with ``up`` as its third axis."""
    up = _unit(up, "up")
    a = np.eye(3)[int(np.argmin(np.abs(up)))]
    t1 = np.cross(a, up)
    t1 /= np.linalg.norm(t1)
    return np.stack([t1, np.cross(up, t1), up])


def sphere_directions(n: int, *, hemisphere: bool = False, seed: int = 0,
                      distribution: str = "fibonacci", up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """``(n, 3)`` unit directions on the sphere (or the hemisphere around ``+up``) in the
    world frame, ``distribution`` ``"fibonacci"`` or ``"uniform"`` (module docstring);
    the same ``seed`` gives the same directions."""
    n = _count(n, "views")
    if distribution not in DISTRIBUTIONS:
        raise MirrorenvError(f"distribution: must be one of {', '.join(DISTRIBUTIONS)}, "
                             f"got {shown(distribution)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2 ** 32:
        raise MirrorenvError(f"seed: must be an integer in [0, 2^32), got {shown(seed)}")
    rng = np.random.default_rng(int(seed))
    i = np.arange(n, dtype=np.float64)
    if distribution == "fibonacci":
        z = 1.0 - (i + 0.5) / n if hemisphere else 1.0 - (2.0 * i + 1.0) / n
        phi = i * math.pi * (3.0 - math.sqrt(5.0)) + rng.uniform(0.0, 2.0 * math.pi)
    else:
        z = rng.uniform(0.0 if hemisphere else -1.0, 1.0, n)
        phi = rng.uniform(0.0, 2.0 * math.pi, n)
    s = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    local = np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=-1)
    return local @ _basis(up)


def sphere_views(n: int, target, radius: float, *, up=(0.0, 1.0, 0.0), hemisphere: bool = False,
                 seed: int = 0, distribution: str = "fibonacci") -> list[np.ndarray]:
    """``n`` cameras at distance ``radius`` from ``target``, in the directions of
    :func:`sphere_directions`, each looking at ``target`` with ``up`` as up."""
    target = vec3(target, "target")
    if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius > 0):
        raise MirrorenvError(f"radius: must be a positive number, got {shown(radius)}")
    dirs = sphere_directions(n, hemisphere=hemisphere, seed=seed, distribution=distribution, up=up)
    return [look_at(target + radius * d, target, up) for d in dirs]


# ------------------------------------------------------------------------------------
# Mitsuba sensors
# ------------------------------------------------------------------------------------

def sensor_to_world(sensor) -> np.ndarray:
    """A sensor's camera-to-world as a ``(4, 4)`` float64 array."""
    return np.array(sensor.world_transform().matrix, dtype=np.float64).reshape(4, 4)


def set_sensor_to_world(sensor, to_world) -> None:
    """Move a loaded perspective-type sensor to ``to_world`` (through ``mi.traverse``)."""
    import mitsuba as mi
    params = mi.traverse(sensor)
    if "to_world" not in params:
        raise MirrorenvError(f"sensor '{sensor.id() or sensor.class_name()}': "
                             f"its pose cannot be changed (no to_world parameter)")
    params["to_world"] = mi.Transform4f(np.asarray(to_world, dtype=np.float64).reshape(4, 4).tolist())
    params.update()


def camera_angle_x(sensor) -> float:
    """Horizontal field of view in radians (NeRF's ``camera_angle_x``) of a perspective
    sensor with a centred principal point."""
    import mitsuba as mi
    params = mi.traverse(sensor)
    if "x_fov" not in params:
        raise MirrorenvError(f"sensor '{sensor.id() or sensor.class_name()}': not a "
                             f"perspective camera (no field of view)")
    for k in ("principal_point_offset_x", "principal_point_offset_y"):
        if k in params and abs(float(params[k][0] if hasattr(params[k], "__len__") else params[k])) > 1e-9:
            raise MirrorenvError(f"sensor: {k} is not 0; the NeRF convention has a centred "
                                 f"principal point")
    fov = params["x_fov"]
    return math.radians(float(fov[0] if hasattr(fov, "__len__") else fov))


def sensor_names(scene) -> list[str]:
    """One file-name-safe name per sensor of ``scene``: its XML ``id`` where it has one
    (and they are unique), otherwise ``sensor<index>``."""
    names = []
    for i, s in enumerate(scene.sensors()):
        sid = safe_name(s.id()) if s.id() and not s.id().startswith("_") else ""
        names.append(sid or f"sensor{i}")
    if len(set(names)) != len(names):
        names = [f"sensor{i}" for i in range(len(names))]
    return names


def safe_name(text: str) -> str:
    """``text`` with every character outside ``[A-Za-z0-9._-]`` replaced by ``_``."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(text)).strip("_")


# ------------------------------------------------------------------------------------
# mirrorenv render --sensor all / --turntable N
# ------------------------------------------------------------------------------------
