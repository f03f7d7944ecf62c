"""
Whitted-style mirror and refraction ray tracing (:monosp:`mirror`)
-------------------------------------------------------------------

.. pluginparameters::

 * - max_depth
   - |int|
   - Largest number of *delta* bounces (mirror reflections, refractions through smooth
     dielectrics, null-BSDF passes) followed along a camera ray. 0 shades the first hit
     locally and follows no mirror ray. A ray still on a delta chain after
     ``max_depth`` bounces is terminated and contributes nothing (two facing mirrors
     therefore stop after ``max_depth`` reflections). Must be an integer in [0, 1024]
     (``MAX_DEPTH``: the time a pass may take, see below).
     (Default: 16)
 * - split_depth
   - |int|
   - Whitted's ray tree: at the first ``split_depth`` delta vertices of a path, a
     BSDF with two delta lobes (a smooth dielectric) spawns *both* children, the
     reflected ray with weight ``F`` and the refracted one with ``1 - F`` (one child
     under total internal reflection); deeper vertices choose one lobe at random as
     with 0. 0 is a single chain per camera ray with the Fresnel coin, as stock
     ``path``. At most ``2^split_depth`` chains per camera ray. An integer in [0, 12].
     (Default: 2, measured ~1.7-1.8x the time per sample of 0 on
     ``scenes/refraction.xml``; 3 was 2.7x)
 * - hide_emitters
   - |bool|
   - Hide directly visible emitters (area lights and the environment seen by camera
     rays; emitters seen in mirrors stay). (Default: |false|)

The ray-tracing algorithm of Whitted (1980) restricted to the transport the lecture's
ray tracer handles, as a differentiable Dr.Jit integrator:

1. Cast the camera ray. An emitter it hits (area light, or the environment for an escaped
   ray) contributes its radiance, weighted by the throughput of the delta chain so far.
2. At a hit, the BSDF is split into its smooth part (diffuse/glossy lobes) and its delta
   part. The smooth part is shaded *locally* with direct lighting from every emitter,
   exactly as Mitsuba's stock ``direct`` integrator does: one emitter sample with a
   shadow ray plus one BSDF sample, combined with the power heuristic (Veach 1997).
   Its BSDF-sampled ray is traced only to find the emitter it hits; no further bounce.
3. The delta part is continued: the ray follows the reflected (or refracted) direction
   with the throughput multiplied by the lobe's weight (Fresnel times the specular
   reflectance). A BSDF without a delta part ends the path here.

So a mixed material (``plastic``, a ``blendbsdf`` of a diffuse and a conductor BSDF)
gets both its local shading and the continued mirror ray, weighted by its specular
weight (*splitting* of the smooth/delta decision, no noise from it).

Whitted's ray tree (``split_depth``). Between the two delta lobes of a smooth
dielectric (reflection and refraction), Whitted (1980) follows both and adds them with
the Fresnel weights: ``L = F L(r) + (1 - F) L(t)``, no noise. ``split_depth = s``
does so at the first ``s`` delta vertices of every path (tree levels ``0 .. s-1``);
from depth ``s`` on, each of the tree's chains continues alone, choosing reflection
with probability ``F`` (weight ``F / F``), as with ``split_depth = 0`` (exactly
today's single chain, which also serves scenes without a two-lobe BSDF: a mirrors-only
scene traces no tree). Both estimate the same expectation (unbiased), and the loop is
bounded by ``max_depth``. With ``split_depth >= max_depth`` a scene of mirrors and
glass in an environment is deterministic apart from the pixel jitter.

* Ray budget per camera ray: at most ``2^s`` chains; at most ``2^s - 1`` rays in the
  tree's levels ``0 .. s-1`` (level ``j`` has at most ``2^j``) and
  ``2^s (max_depth - s + 1)`` in the chains.
* Wavefront (Dr.Jit): one batch of rays per level. The children of a level are
  compacted (their slots are the exclusive prefix sum of the per-parent child
  counts, written with ``dr.scatter`` at unique indices, so dead lanes cost nothing
  below and the layout does not depend on threads); each child carries its weight
  relative to its parent and the seed of its own random stream. Radiance goes back up
  level by level: a parent *gathers* its children's weighted radiance from their
  slots. No float is ever scatter-added into a shared lane, so a seed gives the same
  bits on every thread count and backend order (the adjoint of each gather is a
  scatter-add with unique indices). The same code runs on ``llvm_ad_*`` and
  ``cuda_ad_*``.
* Memory: a level of up to 2^20 lanes is one kernel that stores its children per
  parent lane, then compacts them (``dr.compress``). A wider level stores only its
  child masks and its compacted children: the hit is recomputed by the kernel that
  writes the children (at prefix-sum slots), and level 0's shading is fused into the
  film's kernel (camera rays are never stored), at the cost of one or two extra
  intersections per lane. Measured peak Dr.Jit memory
  (``bench/bench_integrators.py``, mirror + glass balls over a diffuse floor,
  512x512 x 16 spp, reverse mode to the environment texels): 136 MiB with
  ``split_depth = 0``, 368 MiB with the default 2 (2.7x); primal 96 and 340 MiB. The
  tree's share grows with the lanes of one render call (632 MiB at 512x512 x 32 spp);
  :func:`mirrorenv.render` renders in passes of ~1M samples.

Measured benefit (``bench/bench_integrators.py``, 2-core LLVM): on fixed rays through
a glass ball the tree (``split_depth = max_depth``) reaches 1% error 20-50x sooner
than the Fresnel coin (which needs ~800 samples; the tree's single sample is exact to
1e-7). In rendered images the pixel jitter over a detailed HDRI and the direct
lighting of diffuse surfaces remain: on ``scenes/refraction.xml`` the default is
~1.4-1.6x faster to equal error than stock ``path`` and ~1.2-1.35x than
``split_depth=0``; on mirror and glass balls over a mirror floor, where the jitter
dominates (even ``split_depth=6`` lowers the error variance only 1.7x), it is not
faster (0.5-0.9x).

Counted light paths, in Heckbert's notation with ``S`` any delta lobe (also the delta
lobe of a mixed BSDF): ``E S* L`` (emitters seen directly or through mirrors and
dielectrics) and ``E S* (D|G) L`` (direct lighting at every smooth vertex reached by a
chain of delta bounces), whatever ``split_depth`` (it changes how the sum over the
delta lobes is estimated, not which paths are counted). Hence in a scene of only mirrors and dielectrics it equals
stock ``path`` (same paths), and in a scene without delta BSDFs it equals stock
``direct``.

Differentiable: the integrator derives from ``mi.ad.common.ADIntegrator`` and runs its
loop as one symbolic ``dr.while_loop`` with ``max_iterations = max_depth + 1`` (the
exact bound: Dr.Jit's reverse mode needs a hint that bounds the loop); masks in the loop
state are ``UInt32``. Gradients reach environment texels (``envmap``, ``cubemap``,
``spheremap`` ``data``), BSDF parameters (``specular_reflectance`` of a conductor,
``eta`` of ``glass``, which moves the refracted rays) and emitters. Visibility
discontinuities (silhouettes) are not handled, as in ``prb``. Forward mode in a scene
with an environment *and* other emitters runs the loop in evaluated mode (Dr.Jit 1.5
would not forward-propagate texel derivatives read through the virtual call of
emitter sampling inside a symbolic loop); it is correct but uses ~10x the memory.

Performance (the kernel is specialized on the scene at trace time, because masked-off
code in a Dr.Jit kernel still costs its arithmetic): direct lighting is left out when no
BSDF of the scene has a smooth lobe, the loop is one iteration when none has a delta
lobe, area emitters are evaluated only if the scene has some, and in primal renders the
environment is read once after the loop for the rays that escaped. The chain's loop
state is the sampler, the ray, the throughput, the radiance, the depth and one
``UInt32`` state (1 tracing, 0 done, 2 escaped). :func:`mirrorenv.rendering.tracing.trace` traces
arbitrary ray batches with it; :meth:`MirrorIntegrator.escape_chains` lists the
escaped leaves of the delta chains (for the fitting's cached transport).

Variants: radiance and weights are ``mi.Spectrum`` and the child rays carry the
camera ray's wavelengths, so the same code serves ``*_rgb``, ``*_mono`` and
``*_spectral`` (a BSDF that terminates some wavelengths does so in its weight).

.. tabs::

    .. code-tab:: xml

        <integrator type="mirror">
            <integer name="max_depth" value="16"/>
            <integer name="split_depth" value="2"/>
        </integrator>

    .. code-tab:: python

        {'type': 'mirror', 'max_depth': 16, 'split_depth': 2}
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import mitsuba.ad  # noqa: F401  (makes mi.ad.common available)

from mirrorenv.rendering.lighting import delta_context, direct_lighting, scene_bsdf_flags
from mirrorenv.rendering.props import props_int
from mirrorenv.rendering.props import props_bool, props_int
from mirrorenv.runtime.errors import MirrorenvError

DEFAULT_MAX_DEPTH = 16
DEFAULT_SPLIT_DEPTH = 2
#: Upper bound of ``split_depth``: up to 2^12 = 4096 chains per camera ray.
MAX_SPLIT_DEPTH = 12
#: Tree levels up to this many lanes store their children (one kernel per level);
#: wider ones recompute the hit to store only masks and compacted children (memory).
STORE_LANES = 1 << 20


#: Largest ``max_depth`` accepted. ``dr.while_loop`` takes at most 2^32 - 1 iterations,
#: and between two facing perfect mirrors every ray stays alive to the last bounce, so
#: the bound is set by time: measured ~70 ms per bounce for 1M rays (2 cores, facing
#: mirrors), so 1024 bounces bound a render pass of ~1M samples to ~75 s, where
#: 2^31 - 1 ran for about an hour on a small image. No real scene needs more: after
#: 1024 reflections off a 99% mirror 0.99^1024 = 3e-5 of the radiance is left.
MAX_DEPTH = 1024


def _read_max_depth(props, default):
    # Consumed: the base class reads its own max_depth otherwise.
    return props_int(props, "max_depth", default, minimum=0, maximum=MAX_DEPTH, consume=True,
                     note="mirror loops must end in reasonable time; see MAX_DEPTH")


def _reflection_context():
    """Radiance transport with only the delta reflection lobe enabled: a smooth
    dielectric then returns its reflected child deterministically with weight ``F``."""
    return mi.BSDFContext(mi.TransportMode.Radiance, +mi.BSDFFlags.DeltaReflection)


def _transmission_context():
    """Only delta transmission (and null passes): weight ``(1 - F) eta_ti^2``, zero
    under total internal reflection."""
    return mi.BSDFContext(mi.TransportMode.Radiance,
                          mi.BSDFFlags.DeltaTransmission | mi.BSDFFlags.Null)


def _delta_children(si, bsdf, sampler, hit):
    """Both delta children at ``si`` (Whitted's split): ``[(ray, weight, ok), ...]`` for
    the reflected and the transmitted lobe, weight relative to the parent (Fresnel and
    the lobe's scale; ``mi.Spectrum``). A conductor has only the first, a null BSDF only
    the second, total internal reflection gives only the first. The 1D sample picks a
    ``blendbsdf``'s component (unbiased); one-lobe contexts of dielectrics, conductors
    and plastics ignore it."""
    out = []
    for ctx in (_reflection_context(), _transmission_context()):
        bs, w = bsdf.sample(ctx, si, sampler.next_1d(hit), sampler.next_2d(hit), hit)
        ok = hit & (bs.pdf > 0.0) & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta) \
            & dr.any(w != 0.0)
        out.append((si.spawn_ray(si.to_world(bs.wo)), w, ok))
    return out


def _concat(values):
    """Concatenate Dr.Jit arrays of one type lane-wise (per component for vectors)."""
    nonempty = [v for v in values if dr.width(v)]
    if len(nonempty) <= 1:
        return nonempty[0] if nonempty else values[0]     # (Color0f: no components)
    values = nonempty
    tp = type(values[0])
    if dr.depth_v(tp) == 1:
        return dr.concat(values)
    return tp(*[dr.concat([v[i] for v in values]) for i in range(len(values[0]))])


def _compact(oks):
    """Layout of the next wavefront from the children of one level, ``oks`` = the masks
    ``[ok_r, ok_t]`` over the parent lanes (reflected and transmitted child exist).
    Children are compacted with ``dr.compress`` (reflected children first, then
    transmitted, each in parent order; the layout does not depend on thread counts).
    Returns ``(parent, is_t, pos)``: the parent lane of each child, whether it is a
    transmitted child, and per kind the position of a parent's child in the new
    wavefront (meaningful where ``ok``). ``parent`` is ``None`` when no child exists."""
    width = dr.width(oks[0])
    idx, pos, offset = [], [], 0
    for ok in oks:
        i = dr.compress(ok)
        n = dr.width(i)
        p = dr.zeros(mi.UInt32, width)
        if n:
            dr.scatter(p, dr.arange(mi.UInt32, n) + offset, i)   # unique indices: no collisions
        idx.append(i)
        pos.append(p)
        offset += n
    if offset == 0:
        return None, None, pos
    is_t = dr.arange(mi.UInt32, offset) >= dr.width(idx[0])
    return _concat(idx), is_t, pos


def _pick(tp, parent, is_t, a_r, a_t):
    """Per child: ``a_t[parent]`` for transmitted children, else ``a_r[parent]``."""
    return dr.select(is_t, dr.gather(tp, a_t, parent, is_t), dr.gather(tp, a_r, parent, ~is_t))


# mi.ad.common is the active variant's module: mirrorenv.rendering.registry refreshes it before
# importing plugin files (Mitsuba binds it to the first variant otherwise).
class MirrorIntegrator(mi.ad.common.ADIntegrator):
    def __init__(self, props):
        max_depth = _read_max_depth(props, DEFAULT_MAX_DEPTH)
        split_depth = props_int(props, "split_depth", DEFAULT_SPLIT_DEPTH, minimum=0,
                                maximum=MAX_SPLIT_DEPTH,
                                note=f"at most 2^split_depth chains per camera ray")
        hide = props_bool(props, "hide_emitters", False)
        super().__init__(props)
        self.max_depth = max_depth
        self.split_depth = split_depth
        self.hide_emitters = hide
        # Samplers of the wavefronts below the camera rays (one lane per chain).
        self._chain_sampler = mi.load_dict({"type": "independent"})

    def to_string(self):
        return (f"MirrorIntegrator[max_depth={self.max_depth}, split_depth={self.split_depth}, "
                f"hide_emitters={self.hide_emitters}]")

    def sample(self, mode, scene, sampler, ray, δL=None, state_in=None, active=True, **kwargs):
        # Forward-mode AD with an environment *and* other emitters runs the loop in
        # evaluated mode (more memory): in symbolic mode Dr.Jit 1.5 refused to
        # forward-propagate environment-texel derivatives read through the virtual call
        # of scene.eval_emitter_direction ("... edge ... lies outside of the current
        # dr.isolate_grad() scope"). With the environment alone it is called directly.
        mixed_lights = scene.environment() is not None and len(scene.emitters()) > 1
        loop_mode = "evaluated" if mode == dr.ADMode.Forward and mixed_lights else "symbolic"
        L, valid, _ = self.trace(scene, sampler, ray, active, loop_mode,
                                 primal=mode == dr.ADMode.Primal)
        return L, valid, [], None

    # ------------------------------------------------------------------ set-up
    def _configure(self, scene):
        """What the scene needs, decided on the host (masked code still costs)."""
        env = scene.environment()
        flags = scene_bsdf_flags(scene)
        # The tree differs from the chain only at a BSDF with two delta lobes (a
        # dielectric, a blend of a mirror and a null BSDF): without one, split levels
        # would trace the same single chain at more cost.
        two_lobes = False
        for shape in scene.shapes():
            f = int(shape.bsdf().flags()) if shape.bsdf() is not None else int(mi.BSDFFlags.All)
            two_lobes |= bool(f & int(mi.BSDFFlags.DeltaReflection)) and \
                bool(f & int(mi.BSDFFlags.DeltaTransmission | mi.BSDFFlags.Null))
        return dict(env=env, two_lobes=two_lobes,
                    area_emitters=any(shape.is_emitter() for shape in scene.shapes()),
                    any_smooth=bool(flags & int(mi.BSDFFlags.Smooth)),
                    max_depth=self.max_depth if flags & int(mi.BSDFFlags.Delta) else 0)

    def _seeded_sampler(self, seeds):
        """An ``independent`` sampler with one lane per entry of ``seeds`` (``mi.UInt32``),
        lane ``i`` seeded from ``seeds[i]`` and ``i``."""
        s = self._chain_sampler.clone()
        s.seed(seeds, dr.width(seeds))
        return s

    def trace(self, scene, sampler, ray, active=True, loop_mode="symbolic", primal=False):
        """Radiance along ``ray`` (``mi.Ray3f``, world space): returns ``(L, valid,
        bounces)``: ``mi.Spectrum`` radiance, ``mi.Bool`` the ray hit something, and
        ``mi.UInt32`` the number of delta bounces of the deepest chain followed.
        ``loop_mode``: Dr.Jit mode of the chain loop. ``primal=True`` (no derivatives
        wanted) reads the environment once after the loop for the rays that escaped,
        instead of inside every iteration: faster, but Dr.Jit 1.5 failed to
        differentiate it in reverse mode ("jit_var_schedule(): not permitted") when a
        loop output other than ``L`` carries derivatives."""
        cfg = self._configure(scene)
        split = min(self.split_depth, cfg["max_depth"]) if cfg["two_lobes"] else 0
        if split == 0:
            # Today's single chain per camera ray (stochastic Fresnel choice).
            L, depth, escaped = self._chain(scene, sampler, ray, active, mi.UInt32(0), cfg,
                                            loop_mode, primal)
            return L, mi.Bool(active) & ~(escaped & (depth == 0)), depth
        return self._tree(scene, sampler, ray, active, split, cfg, loop_mode, primal)

    # ------------------------------------------------------------ the ray tree
    def _tree(self, scene, sampler, ray, active, split, cfg, loop_mode, primal):
        """Whitted's ray tree as a wavefront: levels ``0 .. split - 1`` are traced one
        batch per level, every delta vertex spawning all its children (reflected and
        transmitted, with their Fresnel weights); the children alive at depth ``split``
        continue as single chains (:meth:`_chain`). Radiance then flows back up, level
        by level: every parent lane gathers its (at most two) children's weighted
        radiance from their known positions, so no two values are ever added into one
        lane by a scatter (bitwise deterministic on every backend; the adjoint of each
        gather is a scatter-add with unique indices).

        A level of at most ``STORE_LANES`` lanes is one kernel (hit, shading, both
        children per lane), compacted with ``dr.compress``. A wider level saves memory:
        three kernels read the same lazily built expressions, and only masks and the
        *compacted* children are stored: (1) the children masks,
        (2) the children written with ``dr.scatter`` to their exclusive prefix-sum
        positions (the hit is recomputed: one extra intersection per lane), (3) the
        local radiance, evaluated with the back-up (at level 0 fused into the film's
        kernel: the camera rays are never stored)."""
        env, hide = cfg["env"], self.hide_emitters
        ray, active = mi.Ray3f(ray), mi.Bool(active)
        # Per-lane seeds of the chain samplers, drawn from the camera sample's sampler.
        u = sampler.next_2d(active)
        seed = mi.sample_tea_32(mi.UInt32(u.x * 16777216.0), mi.UInt32(u.y * 16777216.0))[0]
        level_sampler, levels, leaves, valid = sampler, [], None, None

        for k in range(split):
            # --------------------- One level of the tree ----------------------
            si = scene.ray_intersect(ray, mi.RayFlags.All, k == 0, active)
            hit = active & si.is_valid()
            escaped = active & ~si.is_valid()
            if k == 0:
                valid = hit
            shown = not (hide and k == 0)
            L = mi.Spectrum(0.0)
            if env is not None and shown:
                L += env.eval(si, escaped)
            if cfg["area_emitters"] and shown:
                L += si.emitter(scene, hit).eval(si, hit)
            bsdf = si.bsdf()
            if cfg["any_smooth"]:
                smooth = hit & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
                L += direct_lighting(scene, level_sampler, si, bsdf, smooth)
            children = _delta_children(si, bsdf, level_sampler, hit)
            (ray_r, w_r, ok_r), (ray_t, w_t, ok_t) = children

            # --------- Compaction: children at prefix-sum positions -----------
            # Kernel 1: the masks. Children of one parent are adjacent (reflected
            # first), in parent order: a layout independent of the thread count.
            # Below level 0 the local radiance is evaluated with them (compacted
            # lanes, small); level 0's stays lazy (fused into the film's kernel).
            count = mi.UInt32(ok_r) + mi.UInt32(ok_t)
            if dr.width(ok_r) <= STORE_LANES:
                # Narrow level: hit, shading and both children per lane in one kernel;
                # the scatters below then only copy.
                dr.eval(L, ok_r, ok_t, count, ray_r, w_r, ray_t, w_t, seed, valid)
            elif k > 0:
                dr.eval(L, ok_r, ok_t, count)
            else:
                dr.eval(ok_r, ok_t, count)
            pos = dr.prefix_sum(count)
            n_children = int(dr.sum(count).array[0]) if dr.width(count) else 0
            pos = (pos, pos + mi.UInt32(ok_r))
            levels.append((L, ok_r, ok_t, pos))
            if n_children == 0:
                break
            # Kernel 2: the children, written to their slots (unique indices).
            slot = pos
            o, d = dr.zeros(mi.Point3f, n_children), dr.zeros(mi.Vector3f, n_children)
            maxt, time = dr.zeros(mi.Float, n_children), dr.zeros(mi.Float, n_children)
            wav = dr.zeros(type(ray.wavelengths), n_children)
            w, child_seed = dr.zeros(mi.Spectrum, n_children), dr.zeros(mi.UInt32, n_children)
            for kind, ((ray_c, w_c, ok_c), i) in enumerate(zip(children, slot)):
                dr.scatter(o, ray_c.o, i, ok_c)
                dr.scatter(d, ray_c.d, i, ok_c)
                dr.scatter(maxt, ray_c.maxt, i, ok_c)
                dr.scatter(time, ray_c.time, i, ok_c)
                if len(wav):
                    dr.scatter(wav, ray_c.wavelengths, i, ok_c)
                dr.scatter(w, w_c, i, ok_c)
                dr.scatter(child_seed, mi.sample_tea_32(seed, mi.UInt32(kind + 1))[0], i, ok_c)
            ray = mi.Ray3f(o, d, maxt, time, wav)
            dr.eval(ray, w, child_seed)
            levels[-1] += (w,)
            seed = child_seed
            level_sampler = self._seeded_sampler(seed)
            active = dr.full(mi.Bool, True, n_children)
        else:
            # --------- Leaves: single chains, stochastic Fresnel choice --------
            L, depth, _ = self._chain(scene, level_sampler, ray, active, mi.UInt32(split), cfg,
                                      loop_mode, primal)
            leaves = (L, depth)

        # ------------------- Radiance back up the tree -----------------------
        # Level k's children (level k + 1 lanes) carry their weight w relative to
        # their parent; a parent adds w L of each child it has.
        for k in reversed(range(len(levels))):
            L, ok_r, ok_t, pos = levels[k][:4]
            depth = mi.UInt32(k)
            if leaves is not None:
                w = levels[k][4]
                L_c, depth_c = leaves
                wL = w * L_c
                dr.eval(wL, depth_c)
                for ok, i in ((ok_r, pos[0]), (ok_t, pos[1])):
                    L += dr.gather(mi.Spectrum, wL, i, ok)
                    depth = dr.select(ok, dr.maximum(depth, dr.gather(mi.UInt32, depth_c, i, ok)),
                                      depth)
            leaves = (L, depth)
        L, depth = leaves
        return L, valid, depth

    # ----------------------------------------------------------- single chains
    def _chain(self, scene, sampler, ray, active, depth, cfg, loop_mode, primal):
        """One delta chain per lane from depth ``depth`` (``mi.UInt32``) on, choosing
        between a dielectric's lobes at random (probability F, weight F / F): the
        symbolic loop. Returns ``(L, depth, escaped)``."""
        env, area_emitters, any_smooth = cfg["env"], cfg["area_emitters"], cfg["any_smooth"]
        max_depth = cfg["max_depth"]
        ctx = delta_context()
        hide = self.hide_emitters

        # ------------------------------ Loop state ------------------------------
        # ``alive``: 1 tracing, 0 done, 2 escaped to the environment (with ``primal``
        # its radiance is read once, after the loop). Masks are UInt32: a Bool in a
        # symbolic loop aborts reverse-mode AD (Dr.Jit 1.5).
        env_after_loop = primal and env is not None
        env_in_loop = not primal and env is not None
        state = (sampler, mi.Ray3f(ray), mi.Spectrum(1.0), mi.Spectrum(0.0), mi.UInt32(depth),
                 dr.select(mi.Bool(active), mi.UInt32(1), mi.UInt32(0)))

        def cond(sampler, ray, beta, L, depth, alive):
            return alive == 1

        def body(sampler, ray, beta, L, depth, alive):
            active = alive == 1
            si = scene.ray_intersect(ray, mi.RayFlags.All, depth == 0, active)
            escaped = active & ~si.is_valid()
            if env_in_loop:
                show = escaped & (depth > 0) if hide else escaped
                L = L + beta * env.eval(si, show)
            active &= si.is_valid()

            # -------------- Area emitters hit by a camera ray or a chain ---------
            # The previous vertex (if any) was a Dirac lobe: no MIS, weight 1.
            if area_emitters:
                show = active & (depth > 0) if hide else active
                L = L + beta * si.emitter(scene, show).eval(si, show)

            bsdf = si.bsdf()

            # ------------- Local shading of the smooth part of the BSDF ----------
            if any_smooth:
                smooth = active & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
                L = L + beta * direct_lighting(scene, sampler, si, bsdf, smooth)

            # ----------------- Continue along the delta lobe(s) ------------------
            # (A BSDF without delta lobes returns an invalid sample in this context.)
            cont = active & (depth < max_depth)
            bs, weight = bsdf.sample(ctx, si, sampler.next_1d(), sampler.next_2d(), cont)
            cont &= (bs.pdf > 0.0) & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
            beta = dr.select(cont, beta * weight, beta)
            cont &= dr.any(beta != 0.0)
            ray = dr.select(cont, si.spawn_ray(si.to_world(bs.wo)), ray)
            depth = dr.select(cont, depth + 1, depth)
            alive = dr.select(cont, mi.UInt32(1), dr.select(escaped, mi.UInt32(2), mi.UInt32(0)))
            return sampler, ray, beta, L, depth, alive

        sampler, ray, beta, L, depth, alive = dr.while_loop(
            state, cond, body, labels=("sampler", "ray", "beta", "L", "depth", "alive"),
            label="mirror", mode=loop_mode, max_iterations=max_depth + 1)

        # -------------------- Escaped rays: the environment --------------------
        escaped = alive == 2
        if env_after_loop:
            show = escaped & (depth > 0) if hide else escaped
            si_env = dr.zeros(mi.SurfaceInteraction3f)
            si_env.wi = -ray.d
            si_env.t = dr.inf
            si_env.wavelengths = ray.wavelengths      # spectral variants
            L = L + dr.select(show, beta * env.eval(si_env, show), 0.0)
        return L, depth, escaped

    # ------------------------------------------------- delta chains (fitting)
    def escape_chains(self, scene, sampler, ray, active=True):
        """The delta chains of ``ray`` that escape to the environment, for a fitting's
        cached transport (call it inside ``dr.suspend_grad()``). One entry per chain leaf
        that escaped the scene: ``(index, d, beta)``, ``mi.UInt32`` lane of ``ray`` it
        came from, ``mi.Vector3f`` world direction of the escaped ray, ``mi.Spectrum``
        throughput of the chain (Fresnel weights included). The first ``split_depth``
        delta vertices of a chain spawn both children (two leaves from one glass
        interface), deeper ones choose one lobe at random (weight F / F); at most
        ``max_depth`` delta bounces. So that ``sum over entries of beta E(d)`` per lane
        is the ``mirror`` estimate of an environment-only scene. Raises
        :class:`MirrorenvError` if a chain meets a BSDF with a smooth lobe."""
        max_depth, split = self.max_depth, min(self.split_depth, self.max_depth)
        ray, active = mi.Ray3f(ray), mi.Bool(active)
        n = max(dr.width(ray), dr.width(active))
        root = dr.arange(mi.UInt32, n)
        beta = dr.full(mi.Spectrum, 1.0, n)
        u = sampler.next_2d(active)
        seed = mi.sample_tea_32(mi.UInt32(u.x * 16777216.0), mi.UInt32(u.y * 16777216.0))[0]
        level_sampler, out = sampler, []
        for depth in range(max_depth + 1):
            si = scene.ray_intersect(ray, mi.RayFlags.All, depth == 0, active)
            hit = active & si.is_valid()
            escaped = active & ~si.is_valid()
            bsdf = si.bsdf()
            smooth = hit & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
            if dr.any(smooth):
                raise MirrorenvError(
                    "escape_chains: a delta chain meets a surface that is not a perfect mirror "
                    "or smooth dielectric (its BSDF has a diffuse or glossy lobe); the "
                    "environment's transport is then not a set of delta chains")
            i = dr.compress(escaped)
            # (hide_emitters: camera rays that escape show nothing, as in the render)
            if dr.width(i) and not (self.hide_emitters and depth == 0):
                out.append((dr.gather(mi.UInt32, root, i), dr.gather(mi.Vector3f, ray.d, i),
                            dr.gather(mi.Spectrum, beta, i)))
            if depth == max_depth:
                break
            if depth < split:
                (ray_r, w_r, ok_r), (ray_t, w_t, ok_t) = _delta_children(si, bsdf, level_sampler, hit)
            else:
                bs, w_r = bsdf.sample(delta_context(), si, level_sampler.next_1d(hit),
                                      level_sampler.next_2d(hit), hit)
                ok_r = hit & (bs.pdf > 0.0) & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta) \
                    & dr.any(w_r != 0.0)
                ray_r = si.spawn_ray(si.to_world(bs.wo))
                ray_t, w_t, ok_t = ray_r, w_r, mi.Bool(False) & hit
            dr.eval(ray_r, w_r, ok_r, ray_t, w_t, ok_t, seed)
            parent, is_t, _ = _compact([ok_r, ok_t])
            if parent is None:
                break
            ray = _pick(mi.Ray3f, parent, is_t, ray_r, ray_t)
            beta = dr.gather(mi.Spectrum, beta, parent) * _pick(mi.Spectrum, parent, is_t, w_r, w_t)
            root = dr.gather(mi.UInt32, root, parent)
            seed = mi.sample_tea_32(dr.gather(mi.UInt32, seed, parent),
                                    dr.select(is_t, mi.UInt32(2), mi.UInt32(1)))[0]
            level_sampler = self._seeded_sampler(seed)
            active = dr.full(mi.Bool, True, dr.width(parent))
            dr.eval(ray, beta, root, seed)
        if not out:
            return mi.UInt32(), mi.Vector3f(), mi.Spectrum()
        return tuple(_concat([o[j] for o in out]) for j in range(3))


def register():
    mi.register_integrator("mirror", lambda props: MirrorIntegrator(props))
