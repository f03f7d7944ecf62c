"""Ray footprints: ray differentials carried through mirror reflections and
refractions to the environment lookup (Igehy 1999, "Tracing Ray Differentials").

A ray ``x + t d`` carries, per image axis ``u`` in ``{x, y}``, the change of its origin
``dp_du`` and of its unit direction ``dd_du`` per *one-pixel* step (pbrt's convention),
scaled to the sample's sub-pixel stratum (:func:`stratum_size`, ``1 / sqrt(spp)``
for square ``spp``; camera samples sit at the strata's centres, :func:`sample_rays`).
Together they are a :data:`Footprint`, the tuple ``(dp_dx, dp_dy, dd_dx, dd_dy)`` of ``mi.Vector3f`` in the
world frame, one lane per ray. Where a ray escapes, ``(dd_dx, dd_dy)`` span the cone of
directions the pixel sample stands for; :func:`environment_radiance` hands them to the
emitter's ``eval_footprint`` (contract 1 of the team guide), which turns them into a
filter footprint in texel units of its form.

Per delta vertex (:func:`through_vertex`):

1. :func:`transfer`: the origin differentials move to the hit, on the tangent plane of
   the *geometric* normal (the surface the hit point slides on);
2. :func:`normal_derivative`: the change of the *shading* normal, ``dn/du = (dn/dp)
   dp/du``: analytic on spheres (``(I - n n^T) / R``), from the interpolated vertex
   normals on meshes (the normalisation differentiated), zero on every other shape
   (flat faces; a cylinder's or disk's curvature is not modelled);
3. :func:`reflect_differential` or :func:`refract_differential` (Igehy's eqs.).

Every function works on Dr.Jit arrays of any width and on any variant (resolved against
``mi.*`` at call time). Footprints are computed *detached*: they only choose how wide
a lookup is filtered, and their derivatives would cost reverse-mode memory for a
second-order effect.

Conventions as in :mod:`mirrorenv.rendering.lighting`: ``d`` is the incident unit
direction (towards the surface), ``n`` a unit normal; the transfer formulas here take
``n`` facing the incoming ray (``dot(d, n) < 0``), :func:`through_vertex` orients it.
"""

from __future__ import annotations

import math

import drjit as dr
import numpy as np
import mitsuba as mi

from ..runtime.errors import MirrorenvError

#: ``(dp_dx, dp_dy, dd_dx, dd_dy)``: ``mi.Vector3f`` each, world frame, per one-pixel
#: step already scaled for spp. A plain tuple so that it rides along in Dr.Jit loop
#: state and in ``dr.gather``/``dr.scatter`` of the ray tree.
Footprint = tuple


# ------------------------------------------------------------------------------------
# Camera rays
# ------------------------------------------------------------------------------------

def strata(spp: int) -> tuple:
    """The grid ``(nx, ny)`` of sub-pixel strata for ``spp`` samples per pixel:
    ``nx * ny == spp``, ``ny`` the largest divisor of ``spp`` at most ``sqrt(spp)``
    (16 -> 4 x 4, 8 -> 4 x 2, 7 -> 7 x 1)."""
    n = max(int(spp), 1)
    ny = math.isqrt(n)
    while n % ny:
        ny -= 1
    return n // ny, ny


def stratum_size(spp: int) -> tuple:
    """The size ``(1/nx, 1/ny)`` (pixels) of one of :func:`strata` ``(spp)``: the
    scale of the camera differentials per image axis. Like pbrt's ``1/sqrt(spp)``
    (``CameraBase::GenerateRayDifferential``, ``ScaleDifferentials``) for square
    ``spp``, without its ``1/8`` floor: each sample's footprint is its stratum, so
    the strata tile the pixel at every ``spp`` and the filtered estimate tends to the
    unfiltered one as ``spp`` grows."""
    nx, ny = strata(spp)
    return 1.0 / nx, 1.0 / ny


def camera_footprint(ray, spp: int = 1):
    """The :data:`Footprint` of camera rays ``ray`` (``mi.RayDifferential3f`` from
    ``Sensor.sample_ray_differential``), or ``None`` when ``ray`` carries no
    differentials (a plain ``mi.Ray3f``, ``has_differentials`` false).

    Mitsuba gives the *neighbouring rays* one pixel away (``o_x, d_x, o_y, d_y``), not
    derivatives: their differences are the derivatives times one pixel. Those along
    ``x`` and ``y`` are scaled by :func:`stratum_size` ``(spp)``. Returns world-frame
    ``mi.Vector3f`` (origin change in scene units per pixel, unit-direction change in
    radians per pixel)."""
    if not isinstance(ray, mi.RayDifferential3f) or not ray.has_differentials:
        return None
    sx, sy = stratum_size(spp)
    o, d = dr.detach(ray.o), dr.detach(ray.d)
    return (mi.Vector3f(dr.detach(ray.o_x) - o) * sx, mi.Vector3f(dr.detach(ray.o_y) - o) * sy,
            mi.Vector3f(dr.detach(ray.d_x) - d) * sx, mi.Vector3f(dr.detach(ray.d_y) - d) * sy)


class StratumSampler:
    """A sampler (``mi.Sampler``, every call forwarded) whose *first* ``next_2d``
    returns the centre of each sample's stratum (:func:`strata` of ``spp``) instead
    of a uniform point: Mitsuba 3.9's ``ADIntegrator.sample_rays`` draws the film
    position within the pixel first. Sample ``j`` of a pixel (Mitsuba's wavefronts
    are pixel-major: lane ``i`` is sample ``i % sample_count()`` of pixel
    ``i // sample_count()``) is sample ``first + j`` of the render's ``spp``
    (``first``: the pass's first sample, where a render goes in passes). The uniform
    point is still drawn, so every later dimension reads the same stream as with
    jitter."""

    def __init__(self, sampler, spp: int, first: int = 0):
        self._sampler, self._spp, self._first, self._done = sampler, int(spp), int(first), False

    def __getattr__(self, name):
        return getattr(self._sampler, name)

    def next_2d(self, *args, **kwargs):
        u = self._sampler.next_2d(*args, **kwargs)
        if self._done:
            return u
        self._done = True
        nx, ny = strata(self._spp)
        j = dr.arange(mi.UInt32, dr.width(u)) % self._sampler.sample_count() + self._first
        j = j % self._spp
        return mi.Point2f((mi.Float(j % nx) + 0.5) / nx, (mi.Float(j // nx) + 0.5) / ny)


def sample_rays(base, integrator, scene, sensor, sampler):
    """The integrators' ``sample_rays``: ``base`` (``ADIntegrator.sample_rays``,
    bound) with camera samples at the centres of sub-pixel strata where
    ``integrator`` filters its lookups (:func:`wants_footprint`), jittered otherwise
    (``filter="none"``: the same bits as before footprints existed).

    Why: a filtered lookup already averages its stratum, so jittering the sample in
    it only adds noise (the footprint's position varies) and blurs twice (the jitter's
    box convolved with the footprint's filter). A rasterizer samples pixel centres for
    the same reason. Measured (``bench/bench_footprint.py``'s scene, 1 spp, RMSE away
    from boundaries, before the emitters' tap grid): envmapping 0.256 jittered -> 0.051
    centred (64 spp point: 0.047); with a gaussian film (Mitsuba's default) 0.155 ->
    0.045 (64 spp point: 0.025). The footprint the size of the stratum is the best
    scale for both films (0.85x and 1.15x of it: 0.054 and 0.048 with the gaussian;
    0.75x and 1.25x: 0.082 and 0.076 with the box).

    The cost: geometry edges and surfaces that are not filtered (diffuse textures)
    are sampled on a regular grid, aliased at low spp rather than noisy; and renders
    of 1 spp averaged over seeds (a progressive viewer) repeat the pixel centres, so
    their mean is not an N-spp render (set ``footprint_strata = False`` there, or
    ``footprint_spp`` / ``footprint_first`` to the total and the pass).
    ``integrator.footprint_spp`` / ``footprint_first``: the render's spp and the
    pass's first sample (``mirrorenv.render`` in passes); by default the sampler's.
    ``integrator.footprint_strata = False`` (an attribute): jittered samples with
    their strata's footprints (the sampling before the strata, for benchmarks)."""
    if wants_footprint(integrator.filter, scene.environment()) and \
            getattr(integrator, "footprint_strata", True):
        spp = getattr(integrator, "footprint_spp", None) or sampler.sample_count()
        sampler = StratumSampler(sampler, spp, getattr(integrator, "footprint_first", 0) or 0)
    return base(scene, sensor, sampler)


# ------------------------------------------------------------------------------------
# Igehy's transfer, reflection and refraction
# ------------------------------------------------------------------------------------

def transfer(dp_du, dd_du, d, t, n):
    """Origin differential at the hit (Igehy 1999, eq. for transfer): the ray ``p + t d``
    meets the plane through the hit with normal ``n`` (unit, any side) at distance
    ``t``; ``dt/du = -((dp/du + t dd/du) . n) / (d . n)`` and
    ``dp'/du = dp/du + t dd/du + (dt/du) d``. ``mi.Vector3f`` in, out (world frame,
    scene units per pixel); ``t``: ``mi.Float``. The result lies in the plane."""
    q = dp_du + t * dd_du
    dn = dr.dot(d, n)
    dt = -dr.dot(q, n) / dr.select(dr.abs(dn) > 1e-8, dn, 1e-8)
    return q + dt * d


def reflect_differential(d, dd_du, n, dn_du):
    """Change of the reflected direction ``r = d - 2 (d . n) n`` (Igehy 1999):
    ``dr/du = dd/du - 2 [(d . n) dn/du + (dd/du . n + d . dn/du) n]``. ``d``, ``n``
    unit (either side), ``dd_du``, ``dn_du``: their changes per pixel. ``mi.Vector3f``."""
    dn = dr.dot(d, n)
    ddn = dr.dot(dd_du, n) + dr.dot(d, dn_du)
    return dd_du - 2.0 * (dn * dn_du + ddn * n)


def refract_differential(d, dd_du, n, dn_du, mu):
    """Change of the refracted direction ``t = mu d - (mu (d . n) + cos_t) n``,
    ``cos_t = sqrt(1 - mu^2 (1 - (d . n)^2))`` (Igehy 1999), with ``n`` facing the
    incoming ray (``d . n < 0``) and ``mu = eta_i / eta_t`` the ratio along the ray
    (1/1.5 entering glass from air; 1 for a null pass, giving ``dd/du``):
    ``dt/du = mu dd/du - (mu a' + mu^2 (d . n) a' / cos_t) n - (mu (d . n) + cos_t) dn/du``
    with ``a' = dd/du . n + d . dn/du``. Meaningless under total internal reflection
    (``cos_t`` clamped). ``mi.Vector3f`` in, out; ``mu``: ``mi.Float``."""
    a = dr.dot(d, n)
    da = dr.dot(dd_du, n) + dr.dot(d, dn_du)
    cos_t = dr.safe_sqrt(1.0 - dr.square(mu) * (1.0 - dr.square(a)))
    cos_t = dr.maximum(cos_t, 1e-6)
    return mu * dd_du - (mu * da + dr.square(mu) * a * da / cos_t) * n - (mu * a + cos_t) * dn_du


# ------------------------------------------------------------------------------------
# The normal's derivative, per shape
# ------------------------------------------------------------------------------------

def sphere_normal_derivative(n, p, dp_du, center):
    """``dn/du = (I - n n^T) dp/du / R`` on a sphere of centre ``center``
    (``mi.Point3f``) through the hit ``p`` with normal ``n`` (outward or flipped: the
    signed radius ``R = (p - c) . n`` takes care of it). ``mi.Vector3f``."""
    r = dr.dot(p - center, n)
    tangential = dp_du - dr.dot(n, dp_du) * n
    return tangential / dr.select(dr.abs(r) > 1e-12, r, 1e-12)


def mesh_normal_derivative(mesh, si, dp_du, active):
    """``dn/du`` of the interpolated, normalised vertex normal of ``mesh`` (an
    ``mi.Mesh`` with vertex normals) at hits ``si`` on its triangle ``si.prim_index``:
    the barycentric change ``(db1, db2)`` is solved from ``dp/du = e1 db1 + e2 db2``
    (``e1 = p1 - p0``, ``e2 = p2 - p0``, least squares on the plane), then with
    ``N = b0 n0 + b1 n1 + b2 n2`` and ``n = N / |N|``:
    ``dn = (dN - n (n . dN)) / |N|``, ``dN = (n1 - n0) db1 + (n2 - n0) db2``. Oriented
    like ``si.sh_frame.n``. ``mi.Vector3f`` (zero where not ``active``)."""
    face = mesh.face_indices(si.prim_index, active)
    p = [mesh.vertex_position(face[k], active) for k in range(3)]
    nv = [dr.gather(mi.Vector3f, mesh.vertex_normals_buffer(), face[k], active) for k in range(3)]
    e1, e2 = p[1] - p[0], p[2] - p[0]
    g11, g12, g22 = dr.dot(e1, e1), dr.dot(e1, e2), dr.dot(e2, e2)
    det = g11 * g22 - dr.square(g12)
    inv = dr.select(det > 1e-20, dr.rcp(dr.select(det > 1e-20, det, 1.0)), 0.0)

    def bary(v):
        r1, r2 = dr.dot(v, e1), dr.dot(v, e2)
        return (g22 * r1 - g12 * r2) * inv, (g11 * r2 - g12 * r1) * inv

    b1, b2 = bary(si.p - p[0])
    db1, db2 = bary(dp_du)
    N = (1.0 - b1 - b2) * nv[0] + b1 * nv[1] + b2 * nv[2]
    length = dr.maximum(dr.norm(N), 1e-12)
    n = N / length
    dN = (nv[1] - nv[0]) * db1 + (nv[2] - nv[0]) * db2
    dn = (dN - n * dr.dot(n, dN)) / length
    dn = dr.select(dr.dot(n, si.sh_frame.n) < 0.0, -dn, dn)
    return dr.select(active & dr.all(dr.isfinite(dn)), dn, 0.0)


#: ``(id(mesh), normals' index, faces' index) -> bool``: whether each face's three
#: vertex normals are equal (see :class:`Surfaces`); the indices change when the
#: buffers are updated.
_FLAT_MESHES: dict = {}


def _flat_normals(mesh) -> bool:
    """Whether every triangle of ``mesh`` has three equal vertex normals: its
    interpolated normal is then constant per face and
    :func:`mesh_normal_derivative` exactly zero (``dN = 0``)."""
    normals, faces = mesh.vertex_normals_buffer(), mesh.faces_buffer()
    key = (id(mesh), getattr(normals, "index", None), getattr(faces, "index", None))
    flat = _FLAT_MESHES.get(key)
    if flat is None:
        nv = np.array(dr.detach(normals)).reshape(-1, 3)
        f = np.array(faces).reshape(-1, 3)
        flat = bool(np.all(nv[f[:, 1]] == nv[f[:, 0]]) and np.all(nv[f[:, 2]] == nv[f[:, 0]]))
        if len(_FLAT_MESHES) > 256:
            _FLAT_MESHES.clear()
        _FLAT_MESHES[key] = flat
    return flat


class Surfaces:
    """What :func:`normal_derivative` needs to know of a scene's shapes, gathered once
    on the host per render (masked-off code still costs, so only the kinds present are
    traced): its spheres (``(ShapePtr, centre)``) and its meshes with vertex normals
    that vary over a face. Meshes whose faces have three equal vertex normals (Mitsuba
    3's ``rectangle`` is such a mesh) count as flat: their derivative is exactly zero,
    and tracing it cost ~150 ops per pixel axis (a third of a footprint's ops in
    ``bench_footprint``'s scene)."""

    def __init__(self, scene):
        self.spheres, self.meshes = [], []
        for shape in scene.shapes():
            kind = shape.shape_type()
            if kind == int(mi.ShapeType.Sphere):
                c = shape.bbox().center()
                self.spheres.append((mi.ShapePtr(shape), mi.Point3f(c)))
            elif shape.is_mesh() and shape.has_vertex_normals() and not _flat_normals(shape):
                self.meshes.append(shape)


def normal_derivative(surfaces, si, dp_du, active):
    """``dn/du`` of the shading normal ``si.sh_frame.n`` for the hit-point change
    ``dp_du`` (``mi.Vector3f``, world, in the tangent plane): analytic on the spheres of
    ``surfaces`` (:class:`Surfaces`), from interpolated vertex normals on its meshes,
    zero on every other shape (flat: rectangles, face-normal meshes; disks and
    cylinders are taken as flat). ``mi.Vector3f``."""
    dn = dr.zeros(mi.Vector3f, dr.width(dp_du))
    if surfaces.spheres:
        # The lane's sphere centre first, then one evaluation (not one per sphere).
        on_sphere, center = mi.Bool(False), mi.Point3f(0.0)
        for ptr, c in surfaces.spheres:
            sel = active & (si.shape == ptr)
            on_sphere |= sel
            center = dr.select(sel, c, center)
        dn = dr.select(on_sphere, sphere_normal_derivative(si.sh_frame.n, si.p, dp_du, center), dn)
    for mesh in surfaces.meshes:
        sel = active & (si.shape == mi.ShapePtr(mesh))
        dn = dr.select(sel, mesh_normal_derivative(mesh, si, dp_du, sel), dn)
    return dn


# ------------------------------------------------------------------------------------
# One delta vertex, and the lookup at the end
# ------------------------------------------------------------------------------------

def through_vertex(surfaces, si, d, fp, wo_world, eta, active, lobe=None):
    """The :data:`Footprint` ``fp`` of rays with direction ``d`` (unit, world) that hit
    ``si`` (``mi.SurfaceInteraction3f``, world frame) and continue as the delta child
    with unit world direction ``wo_world``: reflected where it leaves on the incoming
    side, refracted otherwise, with ``eta`` the BSDF sample's relative index along the
    ray (``BSDFSample3f.eta``: ``eta_t / eta_i``, 1 for reflection and null passes).
    ``lobe``: ``"r"`` or ``"t"`` where the caller knows the child is reflected or
    transmitted (only that formula is traced), ``None`` to tell by ``wo_world``.
    Lanes not ``active`` keep ``fp``. Detached."""
    with dr.suspend_grad():
        si = dr.detach(si)
        d, wo_world, eta = dr.detach(d), dr.detach(wo_world), dr.detach(mi.Float(eta))
        n_s = si.sh_frame.n
        side = dr.select(dr.dot(d, n_s) < 0.0, 1.0, -1.0)   # n facing the incoming ray
        n_f = side * n_s
        reflected = dr.dot(wo_world, n_f) > 0.0
        mu = dr.rcp(dr.select(eta > 0.0, eta, 1.0))
        out = []
        for dp_du, dd_du in ((fp[0], fp[2]), (fp[1], fp[3])):
            dp_hit = transfer(dp_du, dd_du, d, si.t, si.n)
            # (masked by the hit, not by ``active``: the children of one vertex then
            # share the transfer and the normal's derivative, Dr.Jit's value
            # numbering traces them once, only the lobe's formula per child)
            dn_du = side * normal_derivative(surfaces, si, dp_hit, si.is_valid())
            if lobe == "r":
                dd_new = reflect_differential(d, dd_du, n_f, dn_du)
            elif lobe == "t":
                dd_new = refract_differential(d, dd_du, n_f, dn_du, mu)
            else:
                dd_new = dr.select(reflected, reflect_differential(d, dd_du, n_f, dn_du),
                                   refract_differential(d, dd_du, n_f, dn_du, mu))
            out.append((dr.select(active, dp_hit, dp_du), dr.select(active, dd_new, dd_du)))
        return (out[0][0], out[1][0], out[0][1], out[1][1])


def environment_radiance(env, d_world, dd_dx, dd_dy, wavelengths, active):
    """Radiance of the environment emitter ``env`` for rays leaving the scene along
    ``d_world`` (unit, world), filtered over the footprint spanned by ``dd_dx``,
    ``dd_dy`` (world, change of the unit direction per pixel step, spp-scaled) where
    ``env`` has ``eval_footprint`` (contract 1; mirrorenv's emitters, which take the
    path's ``wavelengths`` as a keyword in spectral variants), else the point lookup
    ``env.eval`` (stock emitters). ``dd_dx = dd_dy = None`` is the point lookup, the
    same expression as before footprints existed. ``mi.Spectrum``."""
    if dd_dx is not None and hasattr(env, "eval_footprint"):
        kw = {"wavelengths": wavelengths} if mi.is_spectral else {}
        value = env.eval_footprint(d_world, dd_dx, dd_dy, active, **kw)
        # Inactive lanes read nothing (the integrators add the lookup unmasked).
        return dr.select(active, value, 0.0)
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = -d_world
    si.t = dr.inf
    si.wavelengths = wavelengths
    return env.eval(si, active)


def wants_footprint(filter_: str, env) -> bool:
    """Whether an integrator with ``filter=filter_`` should carry footprints for the
    environment emitter ``env``: only for ``"footprint"`` and an emitter that can use
    them (otherwise the point path runs unchanged, bit for bit)."""
    return filter_ == "footprint" and env is not None and hasattr(env, "eval_footprint")


def prepare(env) -> None:
    """Before an integrator's loops, inside the render's AD scope: lets ``env`` rebuild
    what its filtered lookups read from its parameters, so that forward-mode
    derivatives (which ``mi.render``'s op starts from ``data`` inside an isolated
    scope) reach them; a pyramid built earlier, in ``parameters_changed``, has its
    edges outside that scope."""
    if hasattr(env, "prepare_footprint"):
        env.prepare_footprint()


FILTERS = ("footprint", "none")


def read_filter(props) -> str:
    """The integrators' ``filter`` property (``"footprint"``, default, or ``"none"``)."""
    value = props.get("filter", "footprint")
    if value not in FILTERS:
        raise MirrorenvError(f"filter: unknown value {value!r} (expected one of: "
                             f"{', '.join(FILTERS)})")
    return value
