"""
Environment mapping: the primary-hit-only mirror shader (:monosp:`envmapping`)
-------------------------------------------------------------------------------

.. pluginparameters::

 * - lookup
   - |string|
   - Where the reflection vector is computed: ``"fragment"`` (per pixel sample, the
     correct method) or ``"vertex"`` (at the three vertices of the hit triangle, the
     three environment colours interpolated with the hit's barycentric coordinates: the
     lecture's rejected "solution 1", which shows the square-mirror artifact). Shapes
     that are not triangle meshes (``sphere``, ``rectangle`` is a mesh) have no
     vertices and fall back to ``"fragment"``. (Default: ``"fragment"``)
 * - shadows
   - |bool|
   - Cast shadow rays (and trace the BSDF sample) when shading non-mirror surfaces
     locally. |false| is the real-time pipeline's unshadowed local lighting: every
     emitter is taken as visible and no ray besides the camera ray is cast.
     (Default: |true|)
 * - hide_emitters
   - |bool|
   - Hide directly visible emitters (the environment behind the objects, area lights).
     (Default: |false|)
 * - filter
   - |string|
   - Environment lookups: ``"footprint"`` filters each over the area of the pixel
     sample's ray footprint (ray differentials, see below); ``"none"`` point-samples,
     the same bits as before footprints existed. (Default: ``"footprint"``)

The environment-mapping algorithm of Blinn and Newell (1976) as a Mitsuba integrator:
only the camera ray is traced. At its hit the BSDF is split as in ``mirror``:

* its delta lobes read the environment emitter ``E`` directly, *as if it were at
  infinity and nothing occluded it*: a mirror returns ``R E(reflect(d, n))``; a smooth
  dielectric returns ``F E(r) + (1 - F) E(t)`` with ``t`` the refraction at this single
  interface (Snell's law, :func:`mirrorenv.rendering.lighting.refract`), the way a real-time shader
  fakes glass. The transmitted lobe is queried in importance transport mode, whose weight
  is ``(1 - F) T`` without the ``1 / eta^2`` radiance compression of one interface: a ray
  through a closed object crosses a second interface that undoes it, and a shader that
  stops at the first interface should not darken the object;
* a *dispersive* ``glass`` (``plugins/bsdfs/glass.py``) gets the chromatic-dispersion
  shader of Fernando and Kilgard (The Cg Tutorial, 2003, ch. 7):
  ``F_k E_k(r) + (1 - F_k) E_k(t_k)`` per lane ``k``, one refracted lookup per colour
  channel (RGB: each channel's response-averaged index) or per hero wavelength
  (spectral), each with its own index, Fresnel term and direction; no noise;
* its smooth lobes are shaded locally with direct lighting, as in ``mirror`` (emitter
  sampling + BSDF sampling with MIS; ``shadows`` decides whether rays are cast).

Light paths counted: ``E L`` and ``E S L_env`` for one delta bounce with the environment
*assumed* unoccluded, plus ``E (D|G) L``. For a single convex mirror object in an
environment the reflected ray can never hit the object again, so this equals
``mirror``; with other objects nearby it differs wherever the reflected ray would hit
them (the environment-at-infinity assumption breaks).

With ``lookup="vertex"`` only the delta lobes are computed per vertex (the vertex's
position and normal, the direction from the camera to it, the BSDF's weights there);
local shading of smooth lobes stays per fragment. Degenerate (zero-area) triangles and
missing vertex normals fall back to the face or shading normal, never to NaN.

Footprints (``filter="footprint"``). The ``spp`` camera samples of a pixel sit at the
centres of a grid of ``spp`` sub-pixel strata (at 1 spp the pixel centre, as a
rasterizer samples; :func:`mirrorenv.rendering.footprint.sample_rays`), and each
one's differentials (``Sensor.sample_ray_differential``) are scaled to its stratum
(``1/sqrt(spp)`` of a pixel for square spp). They are carried through the delta lobe
at the hit with Igehy's (1999) transfer, reflection and refraction formulas
(:mod:`mirrorenv.rendering.footprint`; the normal's derivative is analytic on spheres,
from the interpolated vertex normals on meshes, zero on flat faces), and the emitter's
``eval_footprint`` filters the lookup over them. With ``lookup="vertex"`` each
vertex's lookup gets the footprint of the camera ray's differentials carried to that
vertex (its position, normal and normal derivative). Emitters without
``eval_footprint`` (stock ``envmap``) are point-sampled from jittered samples either
way. The bias: a pixel is the emitter's filter (trilinear taps, not a box) over each
stratum, read at the strata's centres: the mean of a region is kept, detail below a
stratum is smoothed, and the strata shrink as spp grows, so the estimate tends to the
unfiltered one. Geometry edges (silhouettes, total internal reflection boundaries)
and the local shading of smooth lobes are sampled on the strata's grid, not jittered:
aliased rather than noisy at low spp. Comparisons with stock ``path`` use
``filter="none"``. Measured (``bench/bench_footprint.py``, mirror and glass balls over
a mirror floor in a 256^2-face cube map, 128x96): a 1-spp image's RMSE away from
silhouettes is 0.95x that of 64 point samples (jittered samples with the same
footprints: 5.5x), its mean within 0.3%; a sample costs 1.2-1.3x a point one (kernel
time, one thread). Silhouettes and TIR boundaries (14% of the pixels) then hold ~90%
of the 1-spp squared error.

A scene without an environment emitter is an error (there is nothing to look up).
Differentiable like ``mirror`` (``mi.ad.common.ADIntegrator``; there is no loop).

Performance: the kernel is specialized on the scene at trace time (masked-off code
still costs its arithmetic): direct lighting only if some BSDF has a smooth lobe, the
transmitted lookup only if some BSDF transmits, area emitters only if present; the
background and the reflected direction share one environment lookup (a lane needs one
of them). In primal renders a lane's second lookup (the transmitted ray) is the second
iteration of a loop (:func:`_lookups`): Dr.Jit's LLVM backend runs masked-off code at
full cost but leaves a loop as soon as no lane of a SIMD packet continues, so packets
of background or mirror samples skip it (measured: the masked second lookup cost as
much as the first). The environment lookups dominate: on two analytic spheres (a mirror
and a glass ball, ``bench/bench_envmapping.py --cpu``, 256x256 x 16 spp, CPU time on a
shared 2-core machine) one bilinear lookup per ray costs 1.4-1.5x the bare casting
(stock ``envmap`` and mirrorenv's emitters alike); the shader, with its two BSDF
samples and up to two lookups, 2.0-2.3x (was 2.0-3.2x with both lookups masked).
Issue 25 (session 6), primal renders, same bits: the lobes' two one-lobe samples are
one virtual call (``dr.dispatch``, 50 operations fewer; 0.95-1.03x the time: within
noise), and the delta lobes are a symbolic branch on the hit (:func:`_hit_lobes`),
which SIMD packets of background rays skip (83% of the lanes on the two spheres;
0.94-0.96x). Together 0.79-0.96x the shader's time before them; two spheres 1.92x
raw casting with ``envmap`` and ``cubemap``, 2.13x with ``spheremap`` (18:18, load
5.6). What limits the 2x target: the first lookup
alone costs 0.5x the casting of two analytic spheres (its gathers, bound by memory),
the intersection's shading frame and the BSDF samples 0.25-0.35x, and the refracted
lookups of the glass, incoherent directions, miss the cache (``bench/bench_envmapping.py``
prints each change against the shader of before).

.. tabs::

    .. code-tab:: xml

        <integrator type="envmapping">
            <string name="lookup" value="vertex"/>
        </integrator>

    .. code-tab:: python

        {'type': 'envmapping', 'lookup': 'vertex', 'shadows': False}
"""

from __future__ import annotations


import drjit as dr
import mitsuba as mi
import mitsuba.ad  # noqa: F401  (makes mi.ad.common available)

from mirrorenv.rendering import dispersion, footprint
from mirrorenv.rendering.lighting import direct_lighting, one_lobe_samples, scene_bsdf_flags
from mirrorenv.runtime.errors import MirrorenvError
from mirrorenv.runtime.errors import MirrorenvError

LOOKUPS = ("fragment", "vertex")


def _bool(props, name, default):
    value = props.get(name, default)
    if not isinstance(value, bool):
        raise MirrorenvError(f"{name}: must be a boolean, got {value!r}")
    return value


def _env_radiance(env, d_world, wavelengths, active, dd=()):
    """Radiance ``E(d)`` of the environment emitter ``env`` arriving from world
    direction ``d_world`` (i.e. seen by a ray travelling along ``d_world``), at the
    path's ``wavelengths`` (spectral variants; ignored otherwise)."""
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = -d_world
    si.t = dr.inf
    si.wavelengths = wavelengths
    if dd:      # filtered over the direction differentials dd = (dd_dx, dd_dy)
        return footprint.environment_radiance(env, d_world, dd[0], dd[1], wavelengths, active)
    return env.eval(si, active)


def _delta_lobes(bsdf, si, sample1, active, scene_flags=None, dispersive=(), one_call=False):
    """The delta lobes at ``si`` as ``[(weight, d_world, ok, eta), ...]`` (reflection first,
    then transmission/null): the Fresnel-times-reflectance weight of the reflected
    direction, and ``(1 - F) T`` of the transmitted one (importance mode: no radiance
    compression, see the module docstring). Lobes no BSDF of the scene has
    (``scene_flags``) are left out. ``sample1`` (``mi.Float``, uniform) picks the
    component of a ``blendbsdf`` (with probability equal to its weight, so the
    estimate is unbiased); one-lobe contexts of dielectric/conductor/plastic ignore it.
    At a ``dispersive`` BSDF (a list, :func:`mirrorenv.rendering.dispersion.dispersive_bsdfs`)
    the transmitted lobe is one per lane (wavelength or channel), each refracted by
    its own index: the chromatic-dispersion shader. ``one_call``: the lobes' samples in one
    virtual call (:func:`mirrorenv.rendering.lighting.one_lobe_samples`; primal renders)."""
    out = []
    lobes = ((mi.TransportMode.Radiance, mi.BSDFFlags.DeltaReflection),
             (mi.TransportMode.Importance, mi.BSDFFlags.DeltaTransmission | mi.BSDFFlags.Null))
    lobes = [(t, lobe) for t, lobe in lobes if scene_flags is None or scene_flags & int(lobe)]
    # One lobe enabled: dielectric/conductor/plastic sample it deterministically.
    ctxs = [mi.BSDFContext(t, +lobe) for t, lobe in lobes]
    samples = one_lobe_samples(bsdf, ctxs, si, [(sample1, mi.Point2f(0.5))] * len(ctxs), active,
                               one_call and not dispersive)
    for (transport, lobe), (bs, weight) in zip(lobes, samples):
        ok = active & (bs.pdf > 0.0) & ((bs.sampled_type & mi.UInt32(+lobe)) != 0)
        if dispersive and transport == mi.TransportMode.Importance:
            # Fernando & Kilgard (2003, ch. 7): one refracted lookup per lane.
            lanes, on = dispersion.lane_refractions(si, bsdf, active, dispersive, transport)
            out.append((weight, si.to_world(bs.wo), ok & ~on, bs.eta))
            out += [(w_k, si.to_world(bs_k.wo), ok_k, bs_k.eta) for bs_k, w_k, ok_k in lanes]
            continue
        out.append((weight, si.to_world(bs.wo), ok, bs.eta))
    return out


def _hit_lobes(bsdf, si, sample1, valid, scene_flags, one_call):
    """:func:`_delta_lobes` (no dispersion) in a symbolic branch on ``valid``: SIMD
    packets without a hit (the background) skip the BSDF samples and the directions
    (masked code costs in full; ``bench/bench_envmapping.py``: 0.94-0.96x the time on two
    spheres, same bits). Primal renders."""
    kinds = [lobe for lobe in (mi.BSDFFlags.DeltaReflection,
                               mi.BSDFFlags.DeltaTransmission | mi.BSDFFlags.Null)
             if scene_flags & int(lobe)]

    def lobes(si, sample1, valid):
        return _delta_lobes(bsdf, si, sample1, valid, scene_flags, one_call=one_call)

    def none(si, sample1, valid):
        return [(mi.Spectrum(0.0), mi.Vector3f(0.0), mi.Bool(False), mi.Float(1.0))
                for _ in kinds]
    return list(dr.if_stmt((si, sample1, valid), valid, lobes, none, mode="symbolic"))


def _delta_environment(env, bsdf, si, sample1, active, scene_flags=None, fp=None, dispersive=()):
    """``sum over delta lobes of weight * E(direction)`` at ``si`` (``mi.Spectrum``);
    ``fp = (surfaces, d, footprint)``: filter each lookup over the footprint of rays
    along ``d`` carried through the lobe; ``dispersive``: as :func:`_delta_lobes`."""
    L = mi.Spectrum(0.0)
    for weight, d, ok, eta in _delta_lobes(bsdf, si, sample1, active, scene_flags, dispersive):
        dd = ()
        if fp is not None:
            dd = footprint.through_vertex(fp[0], si, fp[1], fp[2], d, eta, ok)[2:]
        L += dr.select(ok, weight * _env_radiance(env, d, si.wavelengths, ok, dd), 0.0)
    return L


def _lookups(env, lookups, wavelengths, loop=False):
    """``sum over lookups of weight * E(d)`` (``mi.Spectrum``) for ``lookups`` a list of
    ``(weight, d_world, ok, dd)`` (``dd``: ``()`` or the direction differentials
    ``(dd_dx, dd_dy)`` to filter over). With ``loop`` and two lookups, a lane's lookups are the
    iterations of a symbolic loop (as many as it needs: its ``ok`` count): Dr.Jit's
    LLVM backend runs masked-off code at full cost, but leaves a loop as soon as no
    lane of a packet continues, so packets without a second lookup (the background,
    the mirror) skip its arithmetic. Measured on two spheres (256x256 x 16 spp): the
    masked second lookup cost as much as the first."""
    if not loop or len(lookups) != 2:
        L = mi.Spectrum(0.0)
        for weight, d, ok, dd in lookups:
            L += dr.select(ok, weight * _env_radiance(env, d, wavelengths, ok, dd), 0.0)
        return L
    (w_0, d_0, ok_0, dd_0), (w_1, d_1, ok_1, dd_1) = lookups
    count = mi.UInt32(ok_0) + mi.UInt32(ok_1)

    def body(i, L):
        first = (i == 0) & ok_0           # the first lookup a lane does: entry 0 if ok
        d = dr.select(first, d_0, d_1)
        dd = dr.select(first, dd_0, dd_1)
        L += dr.select(first, w_0, w_1) * _env_radiance(env, d, wavelengths, True, dd)
        return i + 1, L

    _, L = dr.while_loop((mi.UInt32(0), mi.Spectrum(0.0)), lambda i, L: i < count, body,
                         labels=("i", "L"), label="envmapping_lookups", max_iterations=2)
    return L


def _barycentrics(p, v0, v1, v2):
    """Barycentric coordinates ``(b0, b1, b2)`` of ``p`` in triangle ``v0 v1 v2``
    (``mi.Float`` each); a degenerate (zero-area) triangle gets ``(1/3, 1/3, 1/3)``."""
    e1, e2, q = v1 - v0, v2 - v0, p - v0
    d00, d01, d11 = dr.dot(e1, e1), dr.dot(e1, e2), dr.dot(e2, e2)
    d20, d21 = dr.dot(q, e1), dr.dot(q, e2)
    denom = d00 * d11 - d01 * d01
    ok = denom > 1e-12 * dr.maximum(d00 * d11, 1e-30)
    inv = dr.select(ok, dr.rcp(dr.select(ok, denom, 1.0)), 0.0)
    b1 = dr.clip((d11 * d20 - d01 * d21) * inv, 0.0, 1.0)
    b2 = dr.clip((d00 * d21 - d01 * d20) * inv, 0.0, 1.0)
    third = 1.0 / 3.0
    b1, b2 = dr.select(ok, b1, third), dr.select(ok, b2, third)
    s = b1 + b2
    b1, b2 = dr.select(s > 1.0, b1 / s, b1), dr.select(s > 1.0, b2 / s, b2)
    return 1.0 - b1 - b2, b1, b2


# mi.ad.common is the active variant's module: mirrorenv.rendering.registry refreshes it before
# importing plugin files (Mitsuba binds it to the first variant otherwise).
class EnvMappingIntegrator(mi.ad.common.ADIntegrator):
    def __init__(self, props):
        lookup = props.get("lookup", "fragment")
        if lookup not in LOOKUPS:
            raise MirrorenvError(f"lookup: unknown value {lookup!r} "
                                 f"(expected one of: {', '.join(LOOKUPS)})")
        shadows = _bool(props, "shadows", True)
        hide = _bool(props, "hide_emitters", False)
        filter_ = footprint.read_filter(props)
        if "max_depth" in props:
            raise MirrorenvError("max_depth: envmapping follows no ray beyond the primary "
                                 "hit; use the mirror integrator for multiple bounces")
        super().__init__(props)
        self.lookup = lookup
        self.shadows = shadows
        self.hide_emitters = hide
        self.filter = filter_
        #: Samples per pixel the camera footprints are scaled for and the pass's first
        #: sample; None, 0: the sampler's (set by mirrorenv.render in passes).
        self.footprint_spp, self.footprint_first = None, 0
        #: Primal renders sample both delta lobes in one virtual call (False: two;
        #: for benchmarks, bench/bench_tree.py, bench/bench_envmapping.py).
        self.one_call = True
        #: Primal renders skip the delta lobes for SIMD packets without a hit (False:
        #: masked, as before; for benchmarks, bench/bench_envmapping.py).
        self.skip_misses = True

    def to_string(self):
        return (f"EnvMappingIntegrator[lookup={self.lookup}, shadows={self.shadows}, "
                f"hide_emitters={self.hide_emitters}, filter={self.filter}]")

    def sample_rays(self, scene, sensor, sampler):
        # filter="footprint": camera samples at sub-pixel strata centres
        return footprint.sample_rays(super().sample_rays, self, scene, sensor, sampler)

    def sample(self, mode, scene, sampler, ray, δL=None, state_in=None, active=True, **kwargs):
        L, valid, _ = self.trace(scene, sampler, ray, active, primal=mode == dr.ADMode.Primal)
        return L, valid, [], None

    def trace(self, scene, sampler, ray, active=True, primal=False, **kwargs):
        """Radiance along a batch of rays ``ray`` (``mi.Ray3f``), the ray-batch entry
        point every mirrorenv integrator shares: ``(L, valid, bounces)``,
        ``mi.Spectrum`` radiance, ``mi.Bool`` (the ray hit something) and ``mi.UInt32``
        delta bounces (1 where the hit's delta lobes read the environment, else 0).
        ``primal=True`` (no derivatives wanted) makes a lane's second environment
        lookup (the transmitted ray of a dielectric) a second iteration of a loop, so
        that SIMD packets without such a lane skip it (see the module docstring).
        Extra keyword arguments (``mirror``'s ``loop_mode=``) are accepted and ignored."""
        env = scene.environment()
        if env is None:
            raise MirrorenvError("scene: envmapping needs an environment emitter "
                                 "(envmap, constant, cubemap or spheremap); the scene has none")
        active = mi.Bool(active)
        # Stages no BSDF of the scene needs are left out (masked code still runs).
        scene_flags = scene_bsdf_flags(scene)
        disp = dispersion.dispersive_bsdfs(scene)
        area_emitters = any(shape.is_emitter() for shape in scene.shapes())

        # ---------------- Footprint of the camera ray (filter="footprint") ----------
        fp = None
        if footprint.wants_footprint(self.filter, env):
            footprint.prepare(env)
            fp = footprint.camera_footprint(ray, self.footprint_spp or sampler.sample_count())
            surfaces = footprint.Surfaces(scene) if fp is not None else None

        # ------------------------------ Primary hit ------------------------------
        ray = mi.Ray3f(ray)
        si = scene.ray_intersect(ray, mi.RayFlags.All, True, active)
        valid = active & si.is_valid()
        background = active & ~si.is_valid() & (not self.hide_emitters)
        L = mi.Spectrum(0.0)
        if area_emitters and not self.hide_emitters:
            L += si.emitter(scene, valid).eval(si, valid)

        bsdf = si.bsdf()

        # ---------------- Smooth lobes: local direct lighting --------------------
        if scene_flags & int(mi.BSDFFlags.Smooth):
            smooth = valid & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
            L += direct_lighting(scene, sampler, si, bsdf, smooth, occlusion=self.shadows)

        # -------------- Delta lobes: environment lookups, no rays ----------------
        has_delta = bool(scene_flags & int(mi.BSDFFlags.Delta))
        # Drawn where `mirror` draws its first delta sample, so that both pick the same
        # blendbsdf component for the same pixel sample.
        sample1 = sampler.next_1d(valid) if has_delta else None
        if self.lookup == "vertex" and has_delta:
            delta = valid & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Delta)
            if fp is None:
                L += env.eval(si, background)
            else:
                L += _env_radiance(env, ray.d, ray.wavelengths, background, fp[2:])
            meshes = [m for m in scene.shapes() if m.is_mesh()]
            L += self._vertex_lookup(env, bsdf, si, ray, sample1, delta, scene_flags, meshes,
                                     None if fp is None else (surfaces, fp), disp)
        else:
            # One environment lookup serves the background and the reflected ray (a
            # lane needs one of them), a second the transmitted ray if any BSDF has it.
            # (A BSDF without delta lobes returns invalid samples in these contexts.)
            lobes = []
            if has_delta and primal and self.skip_misses and not disp:
                lobes = _hit_lobes(bsdf, si, sample1, valid, scene_flags, self.one_call)
            elif has_delta:
                lobes = _delta_lobes(bsdf, si, sample1, valid, scene_flags, disp,
                                     one_call=primal and self.one_call)
            delta = mi.Bool(False)
            for lobe in lobes:
                delta |= lobe[2]
            # Footprints: the camera ray's for the background, carried through the lobe
            # for a reflected or transmitted lookup ("r"/"t": the formula needed).
            def carried(d, eta, ok, kind):
                if fp is None:
                    return ()
                return footprint.through_vertex(surfaces, si, ray.d, fp, d, eta, ok, kind)[2:]
            w_1, d_1, ok_1 = mi.Spectrum(1.0), ray.d, background
            dd_1 = () if fp is None else fp[2:]
            if lobes and scene_flags & int(mi.BSDFFlags.DeltaReflection):
                w_r, d_r, ok_r, eta_r = lobes.pop(0)
                w_1, d_1, ok_1 = (dr.select(ok_r, w_r, w_1), dr.select(ok_r, d_r, d_1),
                                  ok_1 | ok_r)
                dd_1 = dr.select(ok_r, carried(d_r, eta_r, ok_r, "r"), dd_1)
            lobes = [(w, d, ok, carried(d, eta, ok, "t")) for w, d, ok, eta in lobes]
            L += _lookups(env, [(w_1, d_1, ok_1, dd_1)] + lobes, ray.wavelengths, loop=primal)
        return L, valid, dr.select(delta, mi.UInt32(1), mi.UInt32(0))

    def _vertex_lookup(self, env, bsdf, si, ray, sample1, active, scene_flags, scene_meshes,
                       fp=None, disp=()):
        """Gouraud-style environment mapping: the delta colour computed at each vertex
        of the hit triangle (that vertex's position, normal and direction from the
        camera), interpolated with the hit's barycentrics. Non-mesh shapes: fragment.
        ``fp = (surfaces, footprint)``: the camera ray's footprint, carried to each
        vertex (its distance, normal and normal derivative) to filter its lookup."""
        is_mesh = active & si.shape.is_mesh()
        mesh = mi.MeshPtr(si.shape)
        face = mesh.face_indices(si.prim_index, is_mesh)
        p = [mesh.vertex_position(face[k], is_mesh) for k in range(3)]
        # Vertex normals are read from each mesh's own buffer (host-side loop): the
        # virtual vertex_normal() would gather from the empty buffer of a mesh that has
        # none. Meshes without vertex normals use the face normal.
        with_normals = [m for m in scene_meshes if m.has_vertex_normals()]
        face_n = dr.normalize(dr.cross(p[1] - p[0], p[2] - p[0]))
        # Orient the face normal like the shading frame (the winding may be either way).
        face_n = dr.select(dr.dot(face_n, si.n) < 0.0, -face_n, face_n)
        b = _barycentrics(si.p, *p)
        L_vertex = mi.Spectrum(0.0)
        for k in range(3):
            n_k = face_n
            for m in with_normals:
                sel = is_mesh & (si.shape == mi.ShapePtr(m))
                n_m = dr.gather(mi.Vector3f, m.vertex_normals_buffer(), face[k], sel)
                n_k = dr.select(sel, dr.normalize(n_m), n_k)
            n_k = dr.select(dr.all(dr.isfinite(n_k)), n_k, si.sh_frame.n)
            d_k = dr.normalize(p[k] - ray.o)              # camera -> vertex
            d_k = dr.select(dr.all(dr.isfinite(d_k)), d_k, ray.d)
            si_k = mi.SurfaceInteraction3f(si)
            si_k.p = p[k]
            si_k.sh_frame = mi.Frame3f(n_k)
            si_k.wi = si_k.to_local(-d_k)
            fp_k = None
            if fp is not None:
                si_k.t = dr.norm(p[k] - ray.o)
                fp_k = (fp[0], d_k, fp[1])
            L_vertex += b[k] * _delta_environment(env, bsdf, si_k, sample1, is_mesh, scene_flags,
                                                  fp_k, disp)
        L_fragment = _delta_environment(env, bsdf, si, sample1, active & ~is_mesh, scene_flags,
                                        None if fp is None else (fp[0], ray.d, fp[1]), disp)
        return dr.select(is_mesh, L_vertex, L_fragment)


def register():
    mi.register_integrator("envmapping", lambda props: EnvMappingIntegrator(props))
