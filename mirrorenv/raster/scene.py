"""What the OpenGL pipeline draws, read from a loaded ``mi.Scene``: plain NumPy.

:func:`extract` turns a Mitsuba scene into a :class:`RasterScene`: the perspective
camera (:class:`Camera`), every triangle mesh and every sphere (tessellated) with
its material (:class:`Material`), the delta lights (:class:`Light`) and the
environment as a cube map or a sphere map (:class:`Environment`). Everything is
read through Mitsuba's own interfaces (``mi.traverse``, the shape, sensor, emitter
and BSDF objects), so any plugin that follows them is drawn; materials are
*probed* (their BSDF is evaluated and sampled at a few directions) rather than
recognized by name.

Conventions: world space is Mitsuba's (right-handed, +Y up in the scenes);
directions are unit ``float32`` ``(3,)`` arrays; radiance is linear RGB.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..forms.mapping import CUBE_FACE_FRAMES, cube_texel_solid_angle
from ..rendering.dispersion import encode_lane, lane_context, lane_count
from ..runtime.errors import MirrorenvError
from ..tools import convert

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: Rings and segments of a tessellated sphere (a UV sphere; 2 x rings x segments triangles).
SPHERE_RINGS = 64
SPHERE_SEGMENTS = 128
#: Texels per side of a textured albedo baked over uv.
ALBEDO_MAP_SIZE = 256
#: Entries of a material's reflectance table R(cos theta) over cos in [-1, 1].
TABLE_SIZE = 256


@dataclass
class Camera:
    """A pinhole camera. ``to_world``: ``(4, 4)`` Mitsuba camera-to-world (camera
    looks along its local +z, local +x points to the image's left); ``x_fov``:
    horizontal field of view in degrees; ``size``: ``(width, height)`` pixels;
    ``near``/``far``: clip distances (scene units)."""
    to_world: np.ndarray
    x_fov: float
    size: tuple
    near: float
    far: float

    @property
    def eye(self) -> np.ndarray:
        return self.to_world[:3, 3].astype(np.float32)

    def view(self) -> np.ndarray:
        """World -> OpenGL eye space (looking along -z, +x right, +y up): Mitsuba's
        camera frame with x and z negated (a rotation: windings are kept)."""
        flip = np.diag([-1.0, 1.0, -1.0, 1.0])
        return flip @ np.linalg.inv(self.to_world)

    def projection(self) -> np.ndarray:
        """Eye -> clip space, OpenGL's perspective matrix for this field of view."""
        w, h = self.size
        tx = math.tan(math.radians(self.x_fov) / 2.0)
        ty = tx * h / w
        n, f = self.near, self.far
        return np.array([[1.0 / tx, 0, 0, 0],
                         [0, 1.0 / ty, 0, 0],
                         [0, 0, -(f + n) / (f - n), -2.0 * f * n / (f - n)],
                         [0, 0, -1.0, 0]])

    def view_projection(self) -> np.ndarray:
        return self.projection() @ self.view()


@dataclass
class Material:
    """A BSDF as the shaders see it (see ``common.glsl``). ``kind``: ``"local"``
    (reflectance table + Blinn-Phong + irradiance; a mirror is local with black
    ``kd``/``ks``) or ``"glass"`` (``eta``: ``(3,)`` relative index per colour channel,
    equal unless the glass disperses; tints ``ks_glass``/``kt_glass``).
    ``table``: ``(TABLE_SIZE, 3)`` delta-reflection weight at ``cos`` from -1 to 1."""
    kind: str = "local"
    table: np.ndarray = field(default_factory=lambda: np.zeros((TABLE_SIZE, 3), np.float32))
    kd_front: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    kd_back: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    ks: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    shininess: float = 1.0
    emission: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    albedo_map: np.ndarray | None = None      # (K, K, 3) front kd over uv (row j: v), or None
    eta: np.ndarray = field(default_factory=lambda: np.full(3, 1.5, np.float32))
    ks_glass: np.ndarray = field(default_factory=lambda: np.ones(3, np.float32))
    kt_glass: np.ndarray = field(default_factory=lambda: np.ones(3, np.float32))
    description: str = ""


@dataclass
class Mesh:
    """Triangles in world space: ``positions``/``normals`` ``(V, 3)`` float32,
    ``texcoords`` ``(V, 2)`` (Mitsuba's uv; zeros if the mesh has none), ``indices``
    ``(F, 3)`` uint32 (Mitsuba's winding)."""
    name: str
    positions: np.ndarray
    normals: np.ndarray
    indices: np.ndarray
    material: Material
    texcoords: np.ndarray | None = None


@dataclass
class Light:
    """A delta light: ``kind`` ``"point"`` (``position``, ``power`` = intensity,
    W/sr) or ``"directional"`` (``position`` = unit direction *towards* the light,
    ``power`` = irradiance)."""
    kind: str
    position: np.ndarray
    power: np.ndarray


@dataclass
class Environment:
    """The environment as a texture. ``form``: ``"cube"`` (``data`` ``(6, N, N, 3)``,
    faces +x -x +y -y +z -z, OpenGL orientation, row j at t = (j + 0.5)/N) or
    ``"sphere"`` (``data`` ``(N, N, 3)``, row 0 at the top); ``to_world`` ``(3, 3)``
    emitter-to-world rotation; ``scale``; ``sphere_orientation``; ``source``: what it
    was made from (for messages)."""
    form: str
    data: np.ndarray
    to_world: np.ndarray
    scale: float = 1.0
    sphere_orientation: str = "opengl"
    source: str = ""


@dataclass
class RasterScene:
    camera: Camera
    meshes: list
    lights: list
    environment: Environment | None
    irradiance_sh: np.ndarray          # (9, 3), see irradiance_sh()
    skipped: list = field(default_factory=list)   # shapes that cannot be drawn


# ---------------------------------------------------------------------------------------
# Camera
# ---------------------------------------------------------------------------------------

def _camera(scene, sensor_index: int) -> Camera:
    import mitsuba as mi
    sensors = scene.sensors()
    if not 0 <= sensor_index < len(sensors):
        raise MirrorenvError(f"sensor: index {sensor_index} out of range (the scene has "
                             f"{len(sensors)} sensor{'s' if len(sensors) != 1 else ''})")
    sensor = sensors[sensor_index]
    params = mi.traverse(sensor)
    if "x_fov" not in params:
        raise MirrorenvError(f"sensor {sensor_index}: only perspective cameras can be "
                             f"rasterized, got {_class_name(sensor)}")
    to_world = np.array(params["to_world"].matrix, dtype=np.float64).reshape(4, 4)
    x_fov = float(np.array(params["x_fov"]).ravel()[0])
    size = tuple(int(v) for v in sensor.film().size())
    # Depth range from the scene's extent: a tight far plane keeps the depth buffer's
    # precision where the geometry is.
    bbox = scene.bbox()
    near, far = float(params["near_clip"]), float(params["far_clip"])
    if bbox.valid():
        lo, hi = np.array(bbox.min, dtype=np.float64), np.array(bbox.max, dtype=np.float64)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                            for z in (lo[2], hi[2])])
        reach = float(np.max(np.linalg.norm(corners - to_world[:3, 3], axis=1)))
        far = min(far, 1.01 * reach + 1e-3)
    # A 24-bit depth buffer resolves z^2 / (near 2^24): a near plane below far/1e4
    # would let surfaces 1 % of the scene apart fight (a mirror and its frame).
    near = max(near, far * 1e-4)
    offsets = [float(np.array(params[k]).ravel()[0]) for k in
               ("principal_point_offset_x", "principal_point_offset_y") if k in params]
    crop = tuple(int(v) for v in params["film.crop_size"]) if "film.crop_size" in params else size
    if any(offsets) or crop != size:
        warnings.warn(f"sensor {sensor_index}: principal point offsets and film crop windows "
                      f"are not rasterized; drawing the full film, centred", stacklevel=3)
    return Camera(to_world=to_world, x_fov=x_fov, size=size, near=near, far=far)


# ---------------------------------------------------------------------------------------
# Materials: probed from the BSDF
# ---------------------------------------------------------------------------------------

def _class_name(obj) -> str:
    """Mitsuba's class name of a plugin object (``Sphere``, ``EnvironmentMapEmitter``)."""
    name = obj.class_name() if hasattr(obj, "class_name") else ""
    return name if name and name not in ("Shape", "Emitter", "Sensor") else \
        (str(obj).split("[", 1)[0].strip() or type(obj).__name__)


def _spectrum_rgb(value) -> np.ndarray:
    """A Mitsuba colour (``mi.Color3f``/``mi.Spectrum`` of any width, a texture
    parameter's tensor or a float) as ``(N, 3)`` float32."""
    import drjit as dr
    if isinstance(value, dr.ArrayBase) and not dr.is_tensor_v(value) and len(value) == 3 \
            and dr.depth_v(value) > 1:
        return np.stack([np.array(value[k], dtype=np.float32).ravel() for k in range(3)], 1)
    a = np.array(value, dtype=np.float32).ravel()
    return a.reshape(-1, 3) if a.size % 3 == 0 and a.size > 1 else \
        np.repeat(a.reshape(-1, 1), 3, axis=1)


def _vec3(value) -> np.ndarray:
    """A Mitsuba 3-vector of width 1 as ``(3,)`` float32."""
    return np.array([float(np.array(value[k]).ravel()[0]) for k in range(3)], np.float32)


def _probe_si(cos_theta: np.ndarray, uv: np.ndarray | None = None):
    """Surface interactions at the origin, normal +z, uv (0.5, 0.5) (or ``uv``
    ``(N, 2)``), with the incident direction ``wi`` (towards the viewer) at
    ``cos_theta`` in the xz plane."""
    import drjit as dr
    import mitsuba as mi
    cos_theta = np.clip(np.asarray(cos_theta, np.float64), -1.0, 1.0)
    sin_theta = np.sqrt(1.0 - cos_theta ** 2)
    if uv is not None and len(cos_theta) == 1:
        cos_theta = np.repeat(cos_theta, len(uv))
    si = dr.zeros(mi.SurfaceInteraction3f, len(cos_theta))
    si.n = mi.Normal3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    si.uv = mi.Point2f(0.5, 0.5) if uv is None else \
        mi.Point2f(mi.Float(uv[:, 0].astype(np.float32)), mi.Float(uv[:, 1].astype(np.float32)))
    si.wi = mi.Vector3f(mi.Float(sin_theta.astype(np.float32)), 0.0,
                        mi.Float(cos_theta.astype(np.float32)))
    si.wavelengths = dr.zeros(mi.Color0f) if hasattr(mi, "Color0f") else si.wavelengths
    return si, sin_theta


def _delta_weight(bsdf, si, lobe, transport, lane=None):
    """Weight, local ``wo`` and validity of the one-lobe sample of ``lobe``; ``lane``
    (channel index): that channel's own lobe at a dispersive glass (the lane state
    of :mod:`mirrorenv.rendering.dispersion`; other BSDFs ignore it)."""
    import mitsuba as mi
    ctx = mi.BSDFContext(transport, +lobe)
    u = mi.Float(0.5)
    if lane is not None:
        ctx = lane_context(transport, lobe)
        u = encode_lane(mi.UInt32(lane), u, lane_count())
    bs, weight = bsdf.sample(ctx, si, u, mi.Point2f(0.5), True)
    w = _spectrum_rgb(weight)
    ok = np.broadcast_to(np.array((bs.pdf > 0.0) & ((bs.sampled_type & mi.UInt32(+lobe)) != 0),
                                  dtype=bool).ravel(), (len(w),)).copy()
    w[~ok] = 0.0
    wo = np.stack([np.broadcast_to(np.array(c, np.float32).ravel(), (len(w),))
                   for c in (bs.wo.x, bs.wo.y, bs.wo.z)], axis=1)
    return w, wo, ok


def _probe_material(shape) -> Material:
    import drjit as dr
    import mitsuba as mi
    bsdf = shape.bsdf()
    name = shape.id() or type(shape).__name__
    mat = Material()
    emitter = shape.emitter()
    if emitter is not None:
        si, _ = _probe_si(np.array([1.0]))
        mat.emission = _spectrum_rgb(emitter.eval(si))[0]
    if bsdf is None:
        mat.description = "no BSDF"
        return mat
    flags = int(bsdf.flags())
    F = mi.BSDFFlags
    cos = np.linspace(-1.0, 1.0, TABLE_SIZE)
    with dr.suspend_grad():
        if flags & int(F.DeltaTransmission):
            # Glass: eta from Snell's law on a transmitted sample at 45 degrees, the
            # tints from the weights at normal incidence divided by the Fresnel terms;
            # per colour channel (a dispersive glass refracts each by its own index).
            si, sin_i = _probe_si(np.array([math.sqrt(0.5), 1.0]))
            w_r, _, _ = _delta_weight(bsdf, si, F.DeltaReflection, mi.TransportMode.Radiance)
            eta, ks, kt = np.zeros(3), np.zeros(3), np.zeros(3)
            for c in range(3):
                w_t, wo_t, ok_t = _delta_weight(bsdf, si, F.DeltaTransmission,
                                                mi.TransportMode.Importance, lane=c)
                sin_t = float(np.hypot(wo_t[0, 0], wo_t[0, 1]))
                if not ok_t[0] or sin_t <= 0.0:
                    raise MirrorenvError(f"shape '{name}': its BSDF transmits, but not by "
                                         f"refraction the rasterizer can draw")
                eta[c] = sin_i[0] / sin_t
                f0 = ((eta[c] - 1.0) / (eta[c] + 1.0)) ** 2
                ks[c] = w_r[1, c] / f0 if f0 > 0 else 1.0
                kt[c] = w_t[1, c] / (1.0 - f0)
            mat.kind = "glass"
            mat.eta = eta.astype(np.float32)
            mat.ks_glass = ks.astype(np.float32)
            mat.kt_glass = kt.astype(np.float32)
            mat.description = f"glass (eta {eta[1]:.4g})" if np.ptp(eta) == 0 else \
                f"dispersive glass (eta {eta[0]:.4g}, {eta[1]:.4g}, {eta[2]:.4g})"
            return mat
        if flags & int(F.DeltaReflection):
            si, _ = _probe_si(cos)
            w, _, _ = _delta_weight(bsdf, si, F.DeltaReflection, mi.TransportMode.Radiance)
            mat.table = w.astype(np.float32)
        if flags & int(F.Smooth):
            # Diffuse albedo: f * pi at wi = +-z, wo 60 degrees away (away from a
            # specular peak), divided by the cosine.
            ctx = mi.BSDFContext(mi.TransportMode.Radiance, +F.Smooth)
            si, _ = _probe_si(np.array([1.0, -1.0]))
            c = 0.5
            s = math.sqrt(1 - c * c)
            wo = mi.Vector3f(mi.Float([s, s]), 0.0, mi.Float([c, -c]))
            f = _spectrum_rgb(bsdf.eval(ctx, si, wo, True))
            kd = f * math.pi / c
            mat.kd_front, mat.kd_back = kd[0].astype(np.float32), kd[1].astype(np.float32)
            # A textured albedo (bitmap, checkerboard, ...) is baked over uv into a
            # 2D texture, the front side's kd at each texel centre.
            k = ALBEDO_MAP_SIZE
            g = (np.arange(k) + 0.5) / k
            uv = np.stack(np.meshgrid(g, g, indexing="xy"), -1).reshape(-1, 2)   # row j: v
            si, _ = _probe_si(np.array([1.0]), uv)
            wo = mi.Vector3f(s, 0.0, c)
            albedo = _spectrum_rgb(bsdf.eval(ctx, si, wo, True)) * (math.pi / c)
            if albedo.shape[0] == k * k and np.ptp(albedo, axis=0).max() > 1e-6:
                mat.albedo_map = albedo.reshape(k, k, 3).astype(np.float32)
            # Blinn-Phong's own parameters where the BSDF has them (mirrorenv's
            # blinnphong); other smooth BSDFs are drawn diffuse.
            params = mi.traverse(bsdf)
            keys = list(params.keys())
            if "shininess" in keys and any(k.startswith("ks") and k.endswith("value") for k in keys):
                ks_key = next(k for k in keys if k.startswith("ks") and k.endswith("value"))
                mat.ks = _spectrum_rgb(params[ks_key])[0]
                mat.shininess = float(np.array(params["shininess"]).ravel()[0])
                # the probe above contains the lobe's tail; take kd as given
                kd_key = next((k for k in keys if k.startswith("kd") and k.endswith("value")), None)
                if kd_key is not None and mat.albedo_map is None:
                    mat.kd_front = mat.kd_back = _spectrum_rgb(params[kd_key])[0]
    parts = []
    if mat.table.any():
        parts.append("mirror" if not (mat.kd_front.any() or mat.kd_back.any()) else "coated")
    if mat.kd_front.any() or mat.kd_back.any():
        parts.append(("Blinn-Phong" if mat.ks.any() else "diffuse")
                     + (" (textured)" if mat.albedo_map is not None else ""))
    mat.description = " + ".join(parts) or "black"
    return mat


# ---------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------

def _mesh(shape, material) -> Mesh:
    name = shape.id() or "mesh"
    p = np.array(shape.vertex_positions_buffer(), dtype=np.float32).reshape(-1, 3)
    f = np.array(shape.faces_buffer(), dtype=np.uint32).reshape(-1, 3)
    uv = np.array(shape.vertex_texcoords_buffer(), dtype=np.float32).reshape(-1, 2) \
        if shape.has_vertex_texcoords() else np.zeros((len(p), 2), np.float32)
    if shape.has_vertex_normals():
        n = np.array(shape.vertex_normals_buffer(), dtype=np.float32).reshape(-1, 3)
        return Mesh(name, p, n, f, material, uv)
    # No vertex normals: flat shading, each face its own vertices and the face normal
    # cross(p1 - p0, p2 - p0) (Mitsuba's geometric normal).
    tri = p[f]                                            # (F, 3, 3)
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
    return Mesh(name, tri.reshape(-1, 3), np.repeat(fn, 3, axis=0).astype(np.float32),
                np.arange(3 * len(f), dtype=np.uint32).reshape(-1, 3), material,
                uv[f].reshape(-1, 2))


def tessellate_sphere(to_world: np.ndarray, rings: int = SPHERE_RINGS,
                      segments: int = SPHERE_SEGMENTS):
    """A UV sphere in Mitsuba's sphere frame (pole on local +z, ``uv = (phi / 2 pi,
    theta / pi)``): the unit sphere's ``(rings + 1) x (segments + 1)`` grid of points
    mapped by ``to_world`` ``(4, 4)``, normals by its inverse transpose. Returns
    ``(positions (V, 3), normals (V, 3), texcoords (V, 2), indices (F, 3))``, normals
    outward as Mitsuba's sphere."""
    theta = np.linspace(0.0, math.pi, rings + 1)
    phi = np.linspace(0.0, 2.0 * math.pi, segments + 1)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    unit = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1).reshape(-1, 3)
    uv = np.stack([ph / (2.0 * math.pi), th / math.pi], -1).reshape(-1, 2)
    m = np.asarray(to_world, np.float64)
    pos = unit @ m[:3, :3].T + m[:3, 3]
    nrm = unit @ np.linalg.inv(m[:3, :3])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    i = np.arange(rings)[:, None] * (segments + 1) + np.arange(segments)[None, :]
    a, b, c, d = i, i + segments + 1, i + segments + 2, i + 1
    tris = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    return pos.astype(np.float32), nrm.astype(np.float32), uv.astype(np.float32), \
        tris.astype(np.uint32)


def tessellate_disk(to_world: np.ndarray, rings: int = 16, segments: int = SPHERE_SEGMENTS):
    """Mitsuba's disk (the unit disk in the local xy plane, normal +z, ``uv = (r,
    phi / 2 pi)``) as a fan of rings, mapped by ``to_world``. Returns ``(positions,
    normals, texcoords, indices)`` as :func:`tessellate_sphere`."""
    r = np.linspace(0.0, 1.0, rings + 1)
    phi = np.linspace(0.0, 2.0 * math.pi, segments + 1)
    rr, ph = np.meshgrid(r, phi, indexing="ij")
    local = np.stack([rr * np.cos(ph), rr * np.sin(ph), np.zeros_like(rr)], -1).reshape(-1, 3)
    uv = np.stack([rr, ph / (2.0 * math.pi)], -1).reshape(-1, 2)
    m = np.asarray(to_world, np.float64)
    pos = local @ m[:3, :3].T + m[:3, 3]
    n = np.linalg.inv(m[:3, :3]).T @ np.array([0.0, 0.0, 1.0])
    nrm = np.broadcast_to(n / np.linalg.norm(n), pos.shape)
    i = np.arange(rings)[:, None] * (segments + 1) + np.arange(segments)[None, :]
    a, b, c, d = i, i + segments + 1, i + segments + 2, i + 1
    tris = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    return pos.astype(np.float32), nrm.astype(np.float32), uv.astype(np.float32), \
        tris.astype(np.uint32)


def _is_disk(shape) -> bool:
    import mitsuba as mi
    return shape.shape_type() == int(mi.ShapeType.Disk)


def _is_sphere(shape) -> bool:
    import mitsuba as mi
    return shape.shape_type() == int(mi.ShapeType.Sphere)


# ---------------------------------------------------------------------------------------
# Lights and environment
# ---------------------------------------------------------------------------------------

def _lights(scene) -> list:
    import drjit as dr
    import mitsuba as mi
    out = []
    for emitter in scene.emitters():
        flags = int(emitter.flags())
        if flags & int(mi.EmitterFlags.DeltaPosition):
            # Sample from two reference points: position = ds.p, intensity = weight * dist^2.
            it = dr.zeros(mi.Interaction3f)
            it.p = mi.Point3f(0.0, 0.0, 0.0)
            ds, w = emitter.sample_direction(it, mi.Point2f(0.5), True)
            p = _vec3(ds.p)
            power = _spectrum_rgb(w)[0] * float(np.array(ds.dist).ravel()[0]) ** 2
            out.append(Light("point", p, power.astype(np.float32)))
        elif flags & int(mi.EmitterFlags.DeltaDirection):
            it = dr.zeros(mi.Interaction3f)
            ds, w = emitter.sample_direction(it, mi.Point2f(0.5), True)
            out.append(Light("directional", _vec3(ds.d),
                             _spectrum_rgb(w)[0].astype(np.float32)))
    return out


def _rotation(transform) -> np.ndarray:
    return np.array(transform.matrix, dtype=np.float64).reshape(4, 4)[:3, :3]


def _environment(scene, cube_size: int | None) -> Environment | None:
    import mitsuba as mi
    env = scene.environment()
    if env is None:
        return None
    params = mi.traverse(env)
    keys = set(params.keys())
    kind = _class_name(env)
    to_world = _rotation(params["to_world"]) if "to_world" in keys else np.eye(3)
    scale = float(np.array(params["scale"]).ravel()[0]) if "scale" in keys else 1.0
    pyname = type(env).__name__
    if pyname == "CubeMapEmitter":
        data = np.array(params["data"], dtype=np.float32)
        return Environment("cube", data, to_world, scale, source="cubemap")
    if pyname == "SphereMapEmitter":
        data = np.array(params["data"], dtype=np.float32)
        return Environment("sphere", data, to_world, scale,
                           getattr(env, "orientation", "opengl"), source="spheremap")
    form = getattr(env, "form", None)
    if form is not None and "data" in keys and form.name != "latlong":
        # any other mirrorenv form (angular, cylinder, ...): resampled onto a cube of
        # comparable resolution, as envmap's lat-long below
        data = np.array(params["data"], dtype=np.float32)
        size = cube_size or max(16, form.resolution * form.rows_per_resolution // 2)
        cube = convert.convert(data[..., :3], form.name, "cube", size=size, samples=1,
                               sphere_orientation=getattr(form, "orientation", "opengl"),
                               progress=False)
        return Environment("cube", cube, to_world, scale,
                           source=f"{form.plugin} {'x'.join(map(str, form.grid))} -> cube {size}")
    if "data" in keys:
        data = np.array(params["data"], dtype=np.float32)
        if data.ndim == 3 and data.shape[1] == 2 * data.shape[0] + 2:
            # Mitsuba's envmap pads one wrap-around column on each side.
            data = data[:, 1:-1]
        if data.ndim != 3 or data.shape[1] != 2 * data.shape[0]:
            raise MirrorenvError(f"environment ({kind}): data of shape {data.shape} is not "
                                 f"a lat-long image (H, 2H)")
        # Faces of H texels: twice the lat-long's density (H/2 texels per 90 degrees),
        # so the resampling adds little blur (on the quiz's mirror, 1.8 % mean relative
        # difference to the lat-long lookup, against 7.6 % with faces of H/2).
        size = cube_size or max(16, data.shape[0])
        cube = convert.convert(data[..., :3], "latlong", "cube", size=size, samples=1,
                               progress=False)
        return Environment("cube", cube, to_world, scale, source=f"envmap {data.shape[1]}x"
                                                                  f"{data.shape[0]} -> cube {size}")
    if "radiance.value" in keys:            # constant
        value = _spectrum_rgb(params["radiance.value"])[0]
        cube = np.broadcast_to(value, (6, 1, 1, 3)).astype(np.float32).copy()
        return Environment("cube", cube, np.eye(3), 1.0, source="constant")
    raise MirrorenvError(f"environment: cannot draw a '{kind}' emitter with OpenGL "
                         f"(supported: envmap, constant, and mirrorenv's environment emitters)")


def irradiance_sh(env: Environment | None) -> np.ndarray:
    """Nine spherical-harmonic coefficients ``(9, 3)`` of the environment's irradiance
    in *world* space, pre-multiplied so that ``E(n) = c0 + c1 y + c2 z + c3 x + c4 xy +
    c5 yz + c6 (3z^2 - 1) + c7 xz + c8 (x^2 - y^2)`` (Ramamoorthi and Hanrahan 2001:
    ``c = A_l K_lm^2 sum_texels L P_lm domega``, ``A = (pi, 2pi/3, pi/4)``)."""
    if env is None:
        return np.zeros((9, 3), np.float32)
    cube = env.data if env.form == "cube" else convert.convert(
        env.data, "sphere", "cube", size=32, samples=2,
        sphere_orientation=env.sphere_orientation, progress=False)
    n = cube.shape[1]
    w = cube_texel_solid_angle(n)                         # (6, n, n) sr
    L = cube[..., :3].astype(np.float64) * env.scale
    # Second-order harmonics are smooth: 2 x 2 blocks merged down to <= 64 texels per
    # side, keeping each block's integral (sum of L domega) and solid angle exact.
    while n > 64 and n % 2 == 0:
        Lw = (L * w[..., None]).reshape(6, n // 2, 2, n // 2, 2, 3).sum(axis=(2, 4))
        w = w.reshape(6, n // 2, 2, n // 2, 2).sum(axis=(2, 4))
        L, n = Lw / w[..., None], n // 2
    d_cube = cube_texel_directions(n)                     # (6, n, n, 3), OpenGL cube frame
    d_local = d_cube * np.array([-1.0, 1.0, 1.0])
    d = d_local.reshape(-1, 3) @ np.asarray(env.to_world).T
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    poly = np.stack([np.ones_like(x), y, z, x, x * y, y * z, 3 * z * z - 1, x * z, x * x - y * y], 1)
    k2 = np.array([0.282095, 0.488603, 0.488603, 0.488603, 1.092548, 1.092548, 0.315392,
                   1.092548, 0.546274]) ** 2
    a = np.array([math.pi] + [2 * math.pi / 3] * 3 + [math.pi / 4] * 5)
    w = w.reshape(-1)
    L = L.reshape(-1, 3)
    coeff = (poly * w[:, None]).T @ L                     # (9, 3)
    return (coeff * (a * k2)[:, None]).astype(np.float32)


def cube_texel_directions(n: int) -> np.ndarray:
    """Unit directions ``(6, n, n, 3)`` (OpenGL cube frame) of the texel centres of a
    cube map: face f, row j, column i at ``s = (i + 0.5)/n``, ``t = (j + 0.5)/n``
    (OpenGL's table 8.19 inverted; :func:`mirrorenv.forms.mapping.cube_direction`)."""
    s = 2.0 * (np.arange(n) + 0.5) / n - 1.0               # 2s - 1 (columns), 2t - 1 (rows)
    a, b = s[None, :, None], s[:, None, None]
    f = CUBE_FACE_FRAMES                                    # (6, 3 [n, ds, dt], 3)
    d = f[:, None, None, 0] + a[None] * f[:, None, None, 1] + b[None] * f[:, None, None, 2]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


# ---------------------------------------------------------------------------------------
# The whole scene
# ---------------------------------------------------------------------------------------

def extract(scene, sensor: int = 0, cube_size: int | None = None) -> RasterScene:
    """Read ``scene`` (a loaded ``mi.Scene``, RGB variant) into a :class:`RasterScene`.
    ``cube_size``: face resolution of the cube a lat-long ``envmap`` is converted to
    (default: its height H). Shapes other than triangle meshes, spheres and disks
    are skipped with a warning (listed in ``skipped``); empty meshes are left out."""
    import mitsuba as mi
    if not mi.is_rgb:
        raise MirrorenvError(f"variant {mi.variant()}: the OpenGL shaders work in RGB; "
                             f"use an RGB variant (llvm_ad_rgb, cuda_ad_rgb)")
    camera = _camera(scene, sensor)
    meshes, skipped = [], []
    for shape in scene.shapes():
        if shape.bsdf() is not None and int(shape.bsdf().flags()) == int(mi.BSDFFlags.Null):
            continue                                       # invisible (null BSDF)
        if shape.is_mesh():
            if shape.face_count() == 0:
                continue
            meshes.append(_mesh(shape, _probe_material(shape)))
        elif _is_sphere(shape):
            m = np.array(mi.traverse(shape)["to_world"].matrix, dtype=np.float64).reshape(4, 4)
            p, n, uv, f = tessellate_sphere(m)
            meshes.append(Mesh(shape.id() or "sphere", p, n, f, _probe_material(shape), uv))
        elif _is_disk(shape):
            m = np.array(mi.traverse(shape)["to_world"].matrix, dtype=np.float64).reshape(4, 4)
            p, n, uv, f = tessellate_disk(m)
            meshes.append(Mesh(shape.id() or "disk", p, n, f, _probe_material(shape), uv))
        else:
            skipped.append(f"{shape.id() or '?'} ({_class_name(shape)})")
    if skipped:
        warnings.warn(f"cannot draw {', '.join(skipped)}: only triangle meshes, spheres and "
                      f"disks are rasterized", stacklevel=2)
    env = _environment(scene, cube_size)
    return RasterScene(camera, meshes, _lights(scene), env, irradiance_sh(env), skipped)
