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
   - Whitted's ray tree: at the first ``split_depth`` *forks* of a path (delta
     vertices with two children; a mirror or a total internal reflection is not
     one), a BSDF with two delta lobes (a smooth dielectric) spawns *both*
     children, the reflected ray with weight ``F`` and the refracted one with
     ``1 - F``; below them a branch of throughput at least ``MAIN_SPLIT_MIN``
     splits on along its heavier child, the lighter ones and the rest choose one
     lobe at random as with 0 (see below). 0 is a single chain per camera ray with the Fresnel coin, as stock
     ``path``. At most ``2^split_depth`` main paths per camera ray, each with one coin
     chain per fork below the levels. An integer in [0, 12].
     (Default: 2; ``bench/bench_tree.py --cpu``: 1.25-1.34x stock ``path``'s time at
     equal spp on a mirror and a glass ball, ~1.1x without the main branch below
     the levels; 1.44-1.56x ``split_depth=0``'s time per traced ray (target 1.4))
 * - hide_emitters
   - |bool|
   - Hide directly visible emitters (area lights and the environment seen by camera
     rays; emitters seen in mirrors stay). (Default: |false|)
 * - filter
   - |string|
   - Environment lookups of escaped rays: ``"footprint"`` filters each over the ray's
     footprint (ray differentials carried through every reflection and refraction, see
     below); ``"none"`` point-samples, the same bits as before footprints existed.
     (Default: ``"footprint"``)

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
does so at the first ``s`` forks of every path (tree levels ``0 .. s-1``; a fork is
a delta vertex with two children, so a mirror floor or a total internal reflection
before a glass spends no level); from fork ``s`` on, each of the tree's chains
continues alone, choosing one child at
random from the same two one-lobe samples: the reflected one with probability
``p = |w_r| / (|w_r| + eta^2 |w_t|)`` (channel sums of the two weights, ``eta`` the
refraction's relative index, which undoes the radiance scale ``1 / eta^2``: a
dielectric's ``p`` is its Fresnel ``F``; weight ``w / p``), so a glass vertex costs two
BSDF calls whether it splits or not. Below the levels, the *main branch* splits on (plain scenes, not with a
dispersive glass): a branch at level ``s`` whose throughput (channel mean) is at least
``MAIN_SPLIT_MIN`` (0.03) takes both children at each fork, follows the lighter one
(by ``p``) as a chain with the coin, and keeps the heavier one waiting in one more
stack slot; that one, still the main branch, does the same at its next fork. So each
leaf of the tree is a main path with one coin chain per fork off it: the chains grow
linearly with the forks, not as ``2^forks``, and the coin is left to the light
branches, where it weighs ``F`` or less (a glass seen through or in another has three
or four forks on its main path: the coin's noise there was most of ``mirror``'s 1-spp
error with footprints). ``main_splits = False`` (an attribute, for benchmarks)
restores the coin at every fork below the levels. ``split_depth = 0``
is today's single chain with the BSDF's own Fresnel coin (probability ``F``, weight
``F / F``), which also serves scenes without a two-lobe BSDF: a mirrors-only scene
traces no tree. Both estimate the same expectation (unbiased), and the loop is
bounded by ``max_depth``. With ``split_depth >= max_depth`` a scene of mirrors and
glass in an environment is deterministic apart from the pixel jitter.

* Ray budget per camera ray: at most ``2^s`` main paths of at most ``max_depth + 1``
  rays, each with at most one coin chain (``max_depth + 1`` rays) per fork.
* Why forks, not depth (since issue 24's session 6; before, only the spectral tree
  counted forks): on ``bench/bench_footprint.py``'s mirror and glass balls over a
  mirror floor, the floor's reflection spent a level, and a glass seen in it split
  once; counting forks took ``mirror``'s 1-spp RMSE (footprints, away from
  boundaries) from 3.4x to 1.5x that of 64 point samples, and its time to equal error
  from 0.24x to 0.09-0.10x stock ``path``'s, for ~1.15x the time per sample there;
  the main branch below the levels took the RMSE to 1.04x (the coin's variance 27x
  lower; time to equal error 0.08-0.09x), for ~1.2-1.4x the time per sample there and
  on ``bench_tree``'s mirror and glass balls (1.44x ``path``'s time at equal spp,
  1.15-1.27x without; :data:`MAIN_SPLIT_MIN`).
* One kernel (Dr.Jit): each camera ray's tree is traced depth first in one symbolic
  loop (:meth:`MirrorIntegrator._tree`). At a split the lane follows the reflected
  child and pushes the transmitted one (a :class:`TreeRay`: ray, throughput, depth)
  onto a stack of ``split_depth`` slots in its loop state (slot = the fork's level);
  a branch that ends pops
  the deepest waiting child. Each branch adds ``beta L`` (``beta`` the product of its
  delta weights), one ray per iteration, so a lane's work is exactly its tree's rays.
  Nothing is stored per level and no float is ever added across lanes: a lane's
  result depends on its own camera sample only, so a seed gives the same bits on
  every thread count and backend order. The same code runs on ``llvm_ad_*`` and
  ``cuda_ad_*``, at every lane count (one kernel, the same one at every size).
* Why (``bench/bench_tree.py --cpu``: Dr.Jit's kernel history, CPU time, 2-core LLVM,
  a mirror and a glass ball, 160x120 x 64 spp = 1.2M lanes): the earlier wavefront (a
  batch per level, compacted by prefix sums, children gathered back) launched 11
  kernels and 54 other operations per render; past 2^20 lanes it recomputed the camera
  rays' hits three times (masks, children, film) to save memory, and its wide-level
  kernels were different ones (compiled at the first wide call). Storing both children
  of every lane (~100 B) cost as much as the lane's intersection and BSDF samples
  together. It took 2.7x stock ``path``'s time, 3.3x ``split_depth=0``'s per traced
  ray, 0.19x raw ``ray_intersect``'s rays/s. The stack's loop is one kernel: ~1200
  operations (1390 while the coin below ``split_depth`` was a third BSDF call beside
  the two one-lobe samples: masked code costs its arithmetic in every iteration),
  1.10-1.15x ``path`` (was 1.2x), 1.3-1.4x the chain's time per ray (was 1.4-1.5x),
  0.35x raw rays/s on these balls and 0.57x on ``bench_integrators``' glass tree
  (was 0.49x; the chain reaches 0.55x: two BSDF calls, the environment lookup and
  the throughput bookkeeping per ray; the stack's selects, ``2 split_depth`` full
  :class:`TreeRay` selects per iteration, ~25 floats each, some 100 operations by a
  count of their fields), and no new
  kernel at any lane count. Across 2^16 to
  2^24 lanes (two mirror balls and a glass ball, 320x240 x 1-218 spp) the time per
  sample falls steadily (largest step 1.08x, was 1.22x at 2^20, where 5 new kernels
  appeared), and a first call at a new size costs 1.2x a warm one (was 1.8x with the
  kernel cache on disk warm, 10-13x without).
* What the body costs (ablations of a bare loop that intersects and reflects, same
  rays, CPU time): that loop alone casts 1.13x raw ``ray_intersect``'s rays/s (the
  loop is not the cost, its body is: time follows its operation count, ~0.04 ns per
  operation per ray). On top of it the in-loop environment lookup (stock ``envmap``,
  a symbolic branch) costs 1.0-1.1x the bare loop (322 operations), two one-lobe BSDF
  calls 0.36x, the stack's selects 0.03-0.05x. Tried and not kept: the escaped
  branches' lookups deferred to a loop after the tree (slots in the loop state: 1.7x
  ``path``'s time instead of 1.3x), one shared 1D sample for both (11 operations
  fewer: unused samples are dead code already).
* Where the time goes (issue 25, session 6; ``bench/bench_tree.py --cpu balls``, its
  breakdown: the same rays in the scene without its environment, which the delta
  chains do not depend on, so the loop alone; 64 spp, 2 shared cores at load 5-6):
  the environment lookups are 0.32-0.38 of the tree's time and 0.32 of the chain's;
  the tree does 1.24x the chain's lookups (1.52 M vs 1.23 M), at 1.3-1.6x the cost
  each, because its extra ones are the glass's second children, incoherent directions
  whose texel gathers miss the cache (once, outside the bench: 2^20 random directions
  over the 1024x512 map, 27 ms of gathers against 1.8 ms of direction-to-texel
  arithmetic). Tried once and not kept, no measurable gain (0.96-1.01x): the lanes'
  last escaped branches read after the loop, where every lane is active (so the
  in-loop branch is not what costs), and the pops in a symbolic branch. The loop
  alone costs 1.2-1.27x the chain's per traced ray; SIMD divergence is not the cause
  (counted once with a temporary counter: a packet of 8 lanes runs as many iterations
  as its longest tree, and 0.95 of the lane-iterations run are traced rays, tree and
  chain alike: pixel-major samples share their paths). What remains is the second
  one-lobe sample, the coin and the stack's selects, per ray.
  Two changes, primal renders only, same bits: both one-lobe samples are one virtual
  call (``dr.dispatch``: an instance's lobes traced together, a dielectric's Fresnel
  term and the call's inputs once; 48 operations fewer, 0.97-0.98x the time at one
  thread, 0.95-1.01x in the 2-thread bench: small), and the delta lobes' code
  (children, coin, pushes) is a symbolic branch on the hit, which SIMD packets of
  background rays skip (0.92-0.96x). Together 0.88-0.93x the tree's time before them
  (four runs), 1.02-1.09x stock ``path`` (was 1.17), 1.20-1.39x the chain per traced
  ray (was 1.46 in the same bench that day), 0.41-0.45x raw ``ray_intersect``'s rays/s
  (was 0.36; the target 0.7 is not met: the lookups alone, at 0.3-0.38 of the time,
  and one vertex's BSDF samples cost more than raw casting of spheres does).
  ``one_call`` and ``skip_misses`` (attributes; False: the loop of before) are there
  for the benchmark. Forward-mode AD through ``dr.dispatch`` failed in the evaluated
  loop (``jit_var_schedule(): not permitted``), hence primal only.
  The stack (issue 25, session 6, after issue 24's main branch): the loop state and
  the slots keep only what varies between branches (:func:`_stored`): a ray's origin
  and direction (its ``maxt``, ``time`` and ``wavelengths`` are the camera ray's or
  the largest float: ``si.spawn_ray``), the lane only with a dispersive glass, no
  level in a slot (a slot's level is fixed), and a lane that ends keeps no select back
  to its old branch (the loop leaves a done lane's state alone). Same bits (balls,
  ``refraction.xml``, ``diamond.xml`` spectral, footprints and point lookups). The
  loop 1323 -> 1259 operations (1208 -> 1160 with ``main_splits = False``; 1251 with
  the main branch's children no longer swapped wholesale), but the time only
  0.95-1.00x (five same-run comparisons, load 2-5.5, ``compact_stack = False``: the
  stack of before): 1.25-1.34x ``path`` (was 1.30-1.37 in the same runs), 1.44-1.56x
  the chain per traced ray (was 1.50-1.60), 0.34-0.43x raw rays/s; the targets 1.4
  and 0.7 are not met. The stack's selects are not what costs. The main branch's
  1.17-1.21x time is the same without the environment (1.18-1.20x: not its lookups)
  and is its lane-iterations times its operations: per packet of 8 lanes (counted
  once) it runs 1.066x the iterations (2.43 M vs 2.28 M lane-iterations, 0.93 and
  0.945 of them traced rays: its 5% more rays and a little divergence), each of 1.08x
  the operations (its split test, the children's order, the extra slot: ~100), and
  time follows the operation count (above). A cheaper main branch needs fewer
  operations per iteration, not a cheaper stack.
* Memory: the loop state only (the stack: ``split_depth`` slots, one more for the
  main branch, of 10 values per lane, 22 with footprints, one more with a dispersive
  glass; 14 and 26 before ``compact_stack``), no level is stored.

Measured benefit (``bench/bench_integrators.py``, 2-core LLVM): on fixed rays through
a glass ball the tree (``split_depth = max_depth``) reaches 1% error 20-50x sooner
than the Fresnel coin (which needs ~800 samples; the tree's single sample is exact to
1e-7). In rendered images the pixel jitter over a detailed HDRI and the direct
lighting of diffuse surfaces remain: on ``scenes/refraction.xml`` the default is
~1.4-1.6x faster to equal error than stock ``path`` and ~1.2-1.35x than
``split_depth=0``; on mirror and glass balls over a mirror floor, where the jitter
dominates, about as fast as ``path`` with point lookups (0.9-1.2x its time to equal
error, ``bench_footprint``; 0.5-0.9x while the levels counted depth) and 11-17x faster
with footprints (below).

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
environment is read once after the loop for the rays that escaped (the chain) or in a
symbolic ``dr.if_stmt`` (the tree, whose branches escape one after another): the LLVM
backend skips a symbolic branch for a SIMD packet with no active lane, where masked
code costs its full arithmetic (measured: the tree's in-loop lookup as a branch took
its time from 1.2x to 1.1x stock ``path``'s). A value whose expression involves the
lane count (``dr.mean`` over channels computed ``x * N / (3 N)``) becomes a literal in
the kernel and a new kernel at every render size: channel sums instead. The chain's loop
state is the sampler, the ray, the throughput, the radiance, the depth and one
``UInt32`` state (1 tracing, 0 done, 2 escaped). :func:`mirrorenv.rendering.tracing.trace` traces
arbitrary ray batches with it; :meth:`MirrorIntegrator.escape_chains` lists the
escaped leaves of the delta chains (for the fitting's cached transport).

Footprints (``filter="footprint"``; Igehy 1999, "Tracing Ray Differentials"). Camera
samples sit at the centres of ``spp`` sub-pixel strata (the pixel centre at 1 spp;
:func:`mirrorenv.rendering.footprint.sample_rays`) and carry their differentials
(``Sensor.sample_ray_differential``, scaled to the stratum: ``1/sqrt(spp)`` of a pixel
for square spp), transferred through every delta vertex of every chain and of every
branch of the ray tree (:mod:`mirrorenv.rendering.footprint`; they ride in
:class:`TreeRay`; the normal's derivative is analytic on spheres, from the
interpolated vertex normals on meshes, zero on flat faces). An escaped ray's direction
differentials reach the environment emitter's ``eval_footprint``, which filters the
lookup over them; emitters without it (stock ``envmap``, jittered samples) and rays
given without differentials (:func:`mirrorenv.rendering.tracing.trace`) are
point-sampled, as is :meth:`escape_chains`. The bias: a pixel is the emitter's filter
over each stratum read at the strata's centres, which shrink as spp grows, so the
estimate tends to the unfiltered one; means are kept, detail below a stratum is
smoothed. Silhouettes and total internal reflection boundaries are sampled on the
strata's grid (a footprint is that of one side of them), and diffuse surfaces' direct
lighting is not filtered. Footprints are detached (no derivatives through the filter
width). Comparisons with stock ``path`` use ``filter="none"``. Measured
(``bench/bench_footprint.py``, mirror and glass balls over a mirror floor in a
cube-mapped HDRI, 256^2 faces, 128x96): a 1-spp image's RMSE away from silhouettes is
1.04-1.05x that of 64 point samples (jittered samples: 4.9x), its mean within 0.7%,
and the time to equal error 0.06-0.09x stock ``path``'s. What remains is the
filter's bias, in ~1% of the pixels (minified reflections in the mirror ball, the
glass's rim: eccentric footprints past the emitter's anisotropy cap, first-order
footprints through several curved surfaces; with no coin left, ``split_depth=6``, the
ratio is 1.00x at the emitter's cap of 2 and 0.85x at 4); silhouettes and TIR
boundaries, 14% of the pixels, hold ~90% of the whole image's 1-spp squared error. A
filtered sample costs 1.3-1.45x a point one (kernel time, one thread, loaded machine;
the emitter's tap grid ~0.12 of it, the trilinear second level ~0.03).

Variants: radiance and weights are ``mi.Spectrum`` and the child rays carry the
camera ray's wavelengths, so the same code serves ``*_rgb``, ``*_mono`` and
``*_spectral`` (a BSDF that terminates some wavelengths does so in its weight).

Dispersion (:mod:`mirrorenv.rendering.dispersion`). At a dispersive ``glass`` the
``N`` lanes of a path (hero wavelengths in spectral variants, ``N = 4``; colour
channels in RGB, ``N = 3``) refract apart. Each chain carries its *lane* (loop state
``lane``: ``N`` = all, else the one lane it still carries), the path state of pbrt-v4's
``TerminateSecondary``: the lane kept at the first dispersive refraction is the
chain's from then on, and the glass is told so (``LANE_STATE`` context) instead of
drawing a lane again, so a path through ``k`` crossings is no longer kept with
probability ``N^(1-k)``. In the tree's levels (the spectral ray tree) a dispersive
glass spawns, besides the reflected child, one refracted child *per lane* the path
carries, each with its own index and Fresnel weight ``(1 - F_k)`` on its lane alone;
those children carry one lane and split in two (reflected, refracted) further down.
Below the levels the coin's two one-lobe samples get the lane state too: its
transmitted child keeps the branch's lane, or, where the branch carries all, draws
lane ``j`` with probability ``(1 - F_j) / sum_k (1 - F_k)`` (weight ``sum_k (1 - F_k)``
on lane ``j``), so the coin refracts lane ``j`` with probability ``(1 - F_j) / N``,
weight ``N``, as the glass's own sampling does, and the lane kept is the branch's.
A change to the tree comes with the lane state (only where a dispersive glass is in
the scene: in plain scenes it cost 1.3x the time for 4% less RMSE, on
``bench_footprint``'s balls): below the levels the coin no longer decides the
*escapes* (the levels count forks in every tree; inside a gem most vertices are total
internal reflections with one child):
where both children exist, each one's ray is shadow-tested first, a child that leaves
the scene adds its environment radiance with its weight (no ``1 / p``), and the coin's
choice is followed only if it hits (weight ``w / p``). Unbiased (the escapes are
exact terms, the coin's expectation is the sum of the others' ``w L``), and a lamp
seen through a gem's exit facet is no longer a coin flip between the exit and the
internal reflection. (A uniform environment is then not exact any more: the internal
continuation is still a coin.)
Ray budget with a dispersive glass in the scene: a fork has at most ``N + 1``
children while its path carries all lanes, 2 once it carries one, so at most
``(N + 1)^s`` chains per camera ray (spectral, ``s = 2``: 25; RGB: 16), each of at
most ``max_depth + 1`` rays, at most two shadow tests per vertex below the levels, and
the stack has ``N + 1`` slots per level (the reflected child is followed, the others
wait). Camera samples in a scene with a dispersive glass: each pixel's film positions
are jittered in its ``spp`` strata and its wavelength samples are a randomly rotated
lattice over them (:class:`mirrorenv.rendering.dispersion.PixelStrataSampler`;
unbiased), since below the lanes' own noise a dispersive pixel is left with its
integral over the pixel and the wavelengths. Measured (``bench/bench_dispersion.py``,
spectral, 64 x 64 crops of the scenes at 200 x 200, marginal CPU time per sample,
against the redraw at every crossing at equal time): RMSE 0.28x on
``scenes/diamond.xml``'s brilliant (0.29x with i.i.d. pixel samples), 0.50x on its BK7
ball (0.68-0.77x), 0.08-0.10x on an SF11 prism (0.22-0.23x); the time per sample is 5-11x the
redraw's (whose chains die: 42 loop iterations per camera ray in the brilliant against
7, 16 in the ball against 6). ``lane_state = False`` (an attribute, for
benchmarks) restores the redraw at every crossing.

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

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import mitsuba.ad  # noqa: F401  (makes mi.ad.common available)

from mirrorenv.rendering import dispersion, footprint
from mirrorenv.rendering.lighting import (delta_context, direct_lighting, one_lobe_samples,
                                          scene_bsdf_flags)
from mirrorenv.rendering.props import props_bool, props_int
from mirrorenv.runtime.errors import MirrorenvError

DEFAULT_MAX_DEPTH = 16
DEFAULT_SPLIT_DEPTH = 2
#: Upper bound of ``split_depth``: up to 2^12 = 4096 main paths per camera ray.
MAX_SPLIT_DEPTH = 12
#: Below the tree's levels a branch with at least this throughput (channel mean) splits
#: its forks on, following the lighter child as a chain with the coin (see the
#: docstring). Measured on ``bench/bench_footprint.py``'s balls (1-spp RMSE vs 64 point
#: samples, time per sample vs stock ``path``): without the main branch 1.68x, 2.2x;
#: threshold 0.1: 1.15x, 2.4x; 0.03: 1.04x, 2.7x; 0: 1.01x, 3.4x. ``bench_tree``'s mirror
#: and glass balls, time vs ``path`` at equal spp: 1.15-1.27 without, 1.44 at 0.03.
MAIN_SPLIT_MIN = 0.03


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


@dataclass
class TreeRay:
    """The state of one branch of a camera ray's tree: what a child inherits from the
    delta vertex that spawned it, and what the integrator's stack holds for a child
    that waits (:meth:`MirrorIntegrator._tree`). Every field is pushed, popped and
    selected alike (``dr.select`` on the whole dataclass), so a field added here (ray
    differentials, a per-wavelength mask) rides along once :func:`_branch` sets it
    (and :func:`_stored` keeps it).

    ``ray``: ``mi.Ray3f`` to trace next; ``beta``: ``mi.Spectrum`` throughput from the
    camera (product of the delta weights of the branch); ``depth``: ``mi.UInt32``
    delta bounces so far; ``lane``: ``mi.UInt32``, the wavelength lane the branch
    carries (``N``: all; dispersion's path state, :mod:`mirrorenv.rendering.dispersion`);
    ``footprint``: ``()`` (point lookups) or the ray's
    :data:`mirrorenv.rendering.footprint.Footprint` (``filter="footprint"``)."""
    ray: mi.Ray3f
    beta: mi.Spectrum
    depth: mi.UInt32
    lane: mi.UInt32
    level: mi.UInt32
    footprint: tuple = ()


def _env_radiance(env, d_world, wavelengths, dd=()):
    """``env.eval`` for a ray leaving the scene along ``d_world`` (world frame);
    filtered over the direction differentials ``dd = (dd_dx, dd_dy)`` if given."""
    if dd:
        return footprint.environment_radiance(env, d_world, dd[0], dd[1], wavelengths, True)
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = -d_world
    si.t = dr.inf
    si.wavelengths = wavelengths
    return env.eval(si)



def _branch(parent, si, ray, weight, fp=(), lane=None, level=None):
    """The :class:`TreeRay` of a child of ``parent`` at ``si``, leaving along
    ``ray`` with ``weight`` relative to its parent, with footprint ``fp``, carrying
    ``lane`` and at tree level ``level`` (defaults: the parent's)."""
    return TreeRay(ray, parent.beta * weight, parent.depth + 1,
                   parent.lane if lane is None else mi.UInt32(lane),
                   parent.level if level is None else mi.UInt32(level), fp)


def _stored(b, compact, level=True, lane=True):
    """What the tree's loop state (``level``) or a stack slot (not ``level``: a slot's
    level is its own, :meth:`MirrorIntegrator._tree`) keeps of the branch ``b``
    (``compact``; else ``b`` itself): the ray's origin and direction, not its ``maxt``,
    ``time`` and ``wavelengths``, which every child has alike (``si.spawn_ray``: the
    largest float, the camera ray's time and wavelengths), and the lane only where a
    dispersive glass makes it vary (``lane``). Undone by :func:`_resumed`."""
    if not compact:
        return b
    return TreeRay((b.ray.o, b.ray.d), b.beta, b.depth, b.lane if lane else (),
                   b.level if level else (), b.footprint)


def _resumed(s, ray0, n_lanes):
    """The :class:`TreeRay` of the branch the tree's loop state keeps as :func:`_stored`
    did (``s``; a :class:`TreeRay` as is), with the camera ray ``ray0``'s time and
    wavelengths, its ``maxt`` at depth 0 (the camera ray itself) and the largest float
    below, and lane ``n_lanes`` (all) where none is kept."""
    if isinstance(s.ray, mi.Ray3f):
        return s
    maxt = dr.select(s.depth == 0, ray0.maxt, dr.largest(mi.Float))
    return TreeRay(mi.Ray3f(s.ray[0], s.ray[1], maxt, ray0.time, ray0.wavelengths), s.beta,
                   s.depth, mi.UInt32(n_lanes) if isinstance(s.lane, tuple) else s.lane, s.level,
                   s.footprint)


def _delta_children(si, bsdf, sampler, hit, with_eta=False, lane=None, one_call=False):
    """Both delta children at ``si`` (Whitted's split): ``[(ray, weight, ok), ...]`` for
    the reflected and the transmitted lobe, weight relative to the parent (Fresnel and
    the lobe's scale; ``mi.Spectrum``). A conductor has only the first, a null BSDF only
    the second, total internal reflection gives only the first (``with_eta``: each entry
    ends with the sample's relative index ``bs.eta``, for footprints). The 1D sample picks a
    ``blendbsdf``'s component (unbiased); one-lobe contexts of dielectrics, conductors
    and plastics ignore it. ``lane = (lane, on)``: dispersion's path state, the lane the
    branch carries (``mi.UInt32``) told to the dispersive glasses (``on``, ``mi.Bool``)
    through :func:`mirrorenv.rendering.dispersion.encode_lane`: the reflected child then
    weighs that lane alone, and the transmitted one keeps it, or draws one lane if the
    branch carries all. ``one_call``: both samples in one virtual call
    (:func:`mirrorenv.rendering.lighting.one_lobe_samples`; primal renders)."""
    ctxs, us = [], []
    for ctx in (_reflection_context(), _transmission_context()):
        u1 = sampler.next_1d(hit)
        if lane is not None:
            ctx = dispersion.lane_context(ctx.mode, ctx.type_mask)
            u1 = dr.select(lane[1], dispersion.encode_lane(lane[0], u1, dispersion.lane_count()), u1)
        ctxs.append(ctx)
        us.append((u1, sampler.next_2d(hit)))
    samples = one_lobe_samples(bsdf, ctxs, si, us, hit, one_call)
    out = []
    for bs, w in samples:
        ok = hit & (bs.pdf > 0.0) & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta) \
            & dr.any(w != 0.0)
        out.append((si.spawn_ray(si.to_world(bs.wo)), w, ok) + ((bs.eta,) if with_eta else ()))
    return out


def _unpolarized(w):
    """The intensity part of a weight (``mi.Spectrum``; a Mueller matrix's ``[0][0]``)."""
    return mi.unpolarized_spectrum(w) if mi.is_polarized else w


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
                                note=f"at most 2^split_depth main paths per camera ray")
        hide = props_bool(props, "hide_emitters", False)
        filter_ = footprint.read_filter(props)
        super().__init__(props)
        self.max_depth = max_depth
        self.split_depth = split_depth
        self.hide_emitters = hide
        self.filter = filter_
        #: Samples per pixel the camera footprints are scaled for and the pass's first
        #: sample; None, 0: the sampler's (set by mirrorenv.render in passes).
        self.footprint_spp, self.footprint_first = None, 0
        #: Primal renders sample both delta lobes in one virtual call (False: two;
        #: for benchmarks, bench/bench_tree.py, bench/bench_envmapping.py).
        self.one_call = True
        #: Primal renders skip the delta lobes' code for SIMD packets without a hit
        #: (False: masked, as before; for benchmarks, bench/bench_tree.py).
        self.skip_misses = True
        #: The tree's loop state and stack keep only what varies between branches
        #: (:func:`_stored`; False: whole :class:`TreeRay` s, as before; for benchmarks).
        self.compact_stack = True
        #: Count the rays the tree traces (one per loop iteration of a live lane) into
        #: ``rays_traced`` (an int) after each trace; for benchmarks (bench_tree.py).
        self.count_rays, self.rays_traced = False, None
        # Samplers of the wavefronts below the camera rays (one lane per chain).
        self._chain_sampler = mi.load_dict({"type": "independent"})
        #: Dispersion's path state (mirrorenv.rendering.dispersion); False: every
        #: dispersive crossing redraws its lane (before issue 19; for benchmarks).
        self.lane_state = True
        #: Below the levels the main branch splits on (:data:`MAIN_SPLIT_MIN`); False:
        #: the coin at every fork below the levels (before issue 24's session 6).
        self.main_splits = True

    def to_string(self):
        return (f"MirrorIntegrator[max_depth={self.max_depth}, split_depth={self.split_depth}, "
                f"hide_emitters={self.hide_emitters}, filter={self.filter}]")

    def sample_rays(self, scene, sensor, sampler):
        # filter="footprint": camera samples at sub-pixel strata centres; a dispersive
        # glass: positions and wavelengths stratified over the pixel (jittered)
        sampler = dispersion.pixel_strata(self, scene, sensor, sampler)
        return footprint.sample_rays(super().sample_rays, self, scene, sensor, sampler)

    def sample(self, mode, scene, sampler, ray, δL=None, state_in=None, active=True, **kwargs):
        # Forward-mode AD with an environment *and* other emitters runs the loop in
        # evaluated mode (more memory): in symbolic mode Dr.Jit 1.5 refused to
        # forward-propagate environment-texel derivatives read through the virtual call
        # of scene.eval_emitter_direction ("... edge ... lies outside of the current
        # dr.isolate_grad() scope"). With the environment alone it is called directly.
        # The ray tree's loop (a stack of children) in forward mode: Dr.Jit 1.5 refused
        # to forward-propagate the eta derivative of the pushed children in symbolic
        # mode (same message); evaluated mode is exact.
        mixed_lights = scene.environment() is not None and len(scene.emitters()) > 1
        forward_evaluated = mode == dr.ADMode.Forward and (mixed_lights or self._splits(scene))
        loop_mode = "evaluated" if forward_evaluated else "symbolic"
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
        disp = dispersion.dispersive_bsdfs(scene) if self.lane_state else []
        return dict(env=env, two_lobes=two_lobes, dispersive=disp,
                    area_emitters=any(shape.is_emitter() for shape in scene.shapes()),
                    any_smooth=bool(flags & int(mi.BSDFFlags.Smooth)),
                    max_depth=self.max_depth if flags & int(mi.BSDFFlags.Delta) else 0)

    def _splits(self, scene):
        """Whether :meth:`trace` builds a ray tree (``split_depth > 0`` and a BSDF with
        two delta lobes) rather than single chains."""
        cfg = self._configure(scene)
        return cfg["two_lobes"] and min(self.split_depth, cfg["max_depth"]) > 0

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
        # Footprints (filter="footprint"): None keeps the point path unchanged.
        fp = None
        if footprint.wants_footprint(self.filter, cfg["env"]):
            footprint.prepare(cfg["env"])
            fp = footprint.camera_footprint(ray, self.footprint_spp or sampler.sample_count())
            cfg["surfaces"] = footprint.Surfaces(scene) if fp is not None else None
        split = min(self.split_depth, cfg["max_depth"]) if cfg["two_lobes"] else 0
        if split == 0:
            # Today's single chain per camera ray (stochastic Fresnel choice).
            L, depth, escaped = self._chain(scene, sampler, ray, active, mi.UInt32(0), cfg,
                                            loop_mode, primal, fp)
            return L, mi.Bool(active) & ~(escaped & (depth == 0)), depth
        return self._tree(scene, sampler, ray, active, split, cfg, loop_mode, primal, fp)

    # ------------------------------------------------------------ the ray tree
    def _tree(self, scene, sampler, ray, active, split, cfg, loop_mode, primal, fp=None):
        """Whitted's ray tree of each camera ray, depth first, in one symbolic loop: at
        a fork (a delta vertex with two children) at level ``< split`` (the forks
        above it on its path) the lane follows the reflected child and pushes the
        transmitted one (a :class:`TreeRay`) onto its stack, slot = the fork's level
        (the slot is free: everything traced before that child is popped is deeper in
        the reflected subtree); at level ``split`` the main branch (throughput at
        least :data:`MAIN_SPLIT_MIN`) splits each fork, follows the lighter child
        (level ``split + 1``) and keeps the heavier one in slot ``split`` (one more,
        popped first: it is the deepest); otherwise a branch picks one of the same two one-lobe samples at random (probability
        ``F`` for a dielectric, weight ``w / p``: the Fresnel coin of :meth:`_chain`). A
        branch that ends (escaped, no delta lobe, ``max_depth``, zero throughput) pops
        the deepest waiting child; the lane is done when its stack is empty. Each
        branch adds ``beta L`` with ``beta`` the product of the delta weights along
        it, so the sum over a lane's branches is Whitted's ``F L(r) + (1 - F) L(t)``
        recursion. Every iteration traces one ray; the loop is bounded by the rays of
        one tree: ``2^s (max_depth + 1)``, times ``max_depth + 1`` with the main
        branches' coin chains.

        One kernel per render, whatever the width: no compaction, no child stored in
        memory, no per-level kernels, nothing that depends on the lane count, and a
        lane's result depends on its own camera sample only (same bits on every thread
        count). Masks in the loop state are ``UInt32`` (reverse mode). ``fp``: the
        camera rays' footprints (carried in :class:`TreeRay`) or None (point lookups)."""
        env, area_emitters, any_smooth = cfg["env"], cfg["area_emitters"], cfg["any_smooth"]
        max_depth, hide = cfg["max_depth"], self.hide_emitters
        one, zero = mi.UInt32(1), mi.UInt32(0)
        disp, n_lanes = cfg["dispersive"], dispersion.lane_count()
        # Children per split: reflected, transmitted (and, at a dispersive glass, one
        # refracted child per lane: the spectral tree). All but the followed one wait
        # on the stack: ``kinds - 1`` slots per level, bit ``j (kinds - 1) + i - 1`` of
        # ``pending`` for kind i >= 1 at depth j.
        kinds = 2 + (n_lanes if disp else 0)
        # The tree's levels count forks (vertices that spawned more than one child),
        # not depth: a mirror (a floor) before a glass, or a total internal reflection
        # in a gem, has one child and spent a level without splitting anything
        # (measured: diamond.xml's brilliant, the coin's variance 3x lower at
        # split_depth 2; bench_footprint's balls over a mirror floor, 1-spp RMSE 3.4x ->
        # 1.5x that of 64 point samples, time to equal error vs path 0.24 -> 0.09).
        # The escapes below only with the lane state: in plain scenes they took the
        # RMSE 4% lower for 1.3x the time.
        escape_tests = bool(disp)
        per_level = kinds - 1
        # Below the levels (plain tree): the main branch splits on (see body); its
        # heavier child waits in one slot more.
        main = not disp and self.main_splits
        n_channels = 3 if mi.is_polarized else dr.size_v(mi.Spectrum)
        n_slots = split * per_level + (1 if main else 0)
        Pending = mi.UInt32 if n_slots <= 32 else dr.uint64_array_t(mi.UInt32)

        # ------------------------------ Loop state ------------------------------
        # cur: the branch being traced; stack[j]: the transmitted child waiting from
        # the split at depth j (bit j of ``pending``); ``alive`` 1 while the lane has a
        # branch; ``valid`` 1 where the camera ray hit; ``bounces`` the deepest depth.
        # With ``compact_stack`` both keep only what varies (:func:`_stored`): a slot's
        # level is fixed (slot j (kinds - 1) + i - 1: level j + 1; the main branch's
        # slot: level ``split``), the lane varies only with a dispersive glass (``disp``)
        # and the ray's other fields are the camera ray's (``ray0``; bench_tree.py:
        # 1323 -> 1259 operations at split_depth 2, for 0.95-1.00x the time).
        compact, keep_lane = self.compact_stack, bool(disp)
        ray0 = mi.Ray3f(ray)
        alive0 = dr.select(mi.Bool(active), one, zero)
        cur = TreeRay(ray0, mi.Spectrum(1.0), mi.UInt32(0), mi.UInt32(n_lanes),
                      mi.UInt32(0), fp if fp is not None else ())
        n = max(dr.width(ray), dr.width(active))
        stack = tuple(_stored(TreeRay(dr.zeros(mi.Ray3f, n), dr.zeros(mi.Spectrum, n), dr.zeros(mi.UInt32, n),
                                      dr.zeros(mi.UInt32, n), dr.zeros(mi.UInt32, n),
                                      tuple(dr.zeros(mi.Vector3f, n) for _ in range(4)) if fp is not None else ()),
                              compact, level=False, lane=keep_lane)
                      for _ in range(n_slots))
        slot_level = [slot // per_level + 1 for slot in range(split * per_level)] \
            + [split] * (n_slots - split * per_level)
        cur = _stored(cur, compact, lane=keep_lane)
        state = (sampler, cur, stack, Pending(0), mi.Spectrum(0.0), alive0, mi.UInt32(0),
                 mi.UInt32(0))
        labels = ("sampler", "cur", "stack", "pending", "L", "alive", "valid", "bounces")
        if self.count_rays:
            # (``rays``: this lane's traced rays; only when counting: same bits without)
            state, labels = state + (mi.UInt32(0),), labels + ("rays",)

        def cond(sampler, cur, stack, pending, L, alive, valid, bounces, *rays):
            return alive == 1

        def body(sampler, cur_s, stack, pending, L, alive, valid, bounces, *rays):
            active = alive == 1
            cur = _resumed(cur_s, ray0, n_lanes)
            rays = tuple(r + dr.select(active, one, zero) for r in rays)
            depth, beta = cur.depth, cur.beta
            si = scene.ray_intersect(cur.ray, mi.RayFlags.All, depth == 0, active)
            escaped = active & ~si.is_valid()
            hit = active & si.is_valid()
            valid = dr.select(hit & (depth == 0), one, valid)
            bounces = dr.select(active, dr.maximum(bounces, depth), bounces)

            # ---------- Emitters seen along the branch (env, area lights) ----------
            # The previous vertex (if any) was a Dirac lobe: no MIS, weight 1.
            if env is not None:
                show = escaped & (depth > 0) if hide else escaped
                dd = cur.footprint[2:]                    # () for point lookups
                if primal:
                    # A symbolic branch: the LLVM backend skips it for a SIMD packet
                    # without an escaped lane (masked code would run at full cost).
                    L = dr.if_stmt((L, beta, si.wi, si.wavelengths, dd), show,
                                   lambda L, b, wi, wav, dd: (L + b * _env_radiance(env, -wi, wav, dd),),
                                   lambda L, b, wi, wav, dd: (L,), mode="symbolic")[0]
                elif dd:
                    L = L + beta * footprint.environment_radiance(env, cur.ray.d, dd[0], dd[1],
                                                                  si.wavelengths, show)
                else:
                    # (masked: stock `constant` returns its radiance on inactive lanes too)
                    L = L + beta * dr.select(show, env.eval(si, show), 0.0)
            if area_emitters:
                show = hit & (depth > 0) if hide else hit
                L = L + beta * si.emitter(scene, show).eval(si, show)
            bsdf = si.bsdf()

            # ------------- Local shading of the smooth part of the BSDF ----------
            if any_smooth:
                smooth = hit & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
                L = L + beta * direct_lighting(scene, sampler, si, bsdf, smooth)

            # -------- Delta lobes: both children (tree) or one (a coin) ------------
            # The same two one-lobe samples serve both: at a split the lane follows the
            # reflected child (else the transmitted one); below the splits it picks the
            # reflected one with probability p_r = |w_r| / (|w_r| + |w_t| eta^2)
            # (channel sums; eta^2 undoes the radiance scale 1 / eta^2 of the
            # transmitted weight, so that a dielectric's p_r is the Fresnel coin's F
            # and the weights in a closed glass stay 1). Weight w / p: unbiased for any
            # p (detached: a sampling decision). Two BSDF calls per iteration, not three.
            def delta_lobes(sampler, stack, pending, L):
                cont = hit & (depth < max_depth)
                splits = cur.level < split
                on = dispersion.is_one_of(bsdf, disp) if disp else None
                (ray_r, w_r, ok_r, eta_r), (ray_t, w_t, ok_t, eta_t) = _delta_children(
                    si, bsdf, sampler, cont, with_eta=True, lane=(cur.lane, on) if disp else None,
                    one_call=primal and self.one_call)
                # (Channel sums: dr.mean would bake the lane count into the kernel as a
                # literal, i.e. compile a new kernel at every render size.)
                m_r = dr.select(ok_r, dr.sum(dr.detach(_unpolarized(w_r)), axis=0), 0.0)
                m_t = dr.select(ok_t, dr.sum(dr.detach(_unpolarized(w_t)), axis=0)
                                * dr.square(dr.detach(eta_t)), 0.0)
                if escape_tests:
                    # Escapes taken out of the coin (the spectral tree): below the levels,
                    # where both children exist, each one's ray is tested first; one that
                    # leaves the scene adds its environment radiance with its weight (no
                    # 1 / p), and the coin's choice is followed only if it hits (weight
                    # w / p, as before). Unbiased: the escaping children's terms are exact,
                    # the coin's expectation is the sum of the others' w L. In a gem a lamp
                    # seen through an exit facet is then no longer a Fresnel coin flip
                    # between the exit and the internal reflection (what was left of the
                    # noise, bench/bench_dispersion.py), and the chains end as often as
                    # before (following every hitting child instead ran each chain to
                    # max_depth inside the gem: 2x the time). One shadow test per child.
                    both = cont & ~splits & ok_r & ok_t
                    escapes = []
                    for ray_k, w_k, eta_k, lobe in ((ray_r, w_r, eta_r, "r"), (ray_t, w_t, eta_t, "t")):
                        esc_k = both & ~scene.ray_test(ray_k, both)
                        escapes.append(esc_k)
                        if env is None:
                            continue
                        dd_k = () if fp is None else footprint.through_vertex(
                            cfg["surfaces"], si, cur.ray.d, cur.footprint, ray_k.d, eta_k, esc_k, lobe)[2:]
                        if primal:
                            L = dr.if_stmt((L, beta * w_k, ray_k.d, si.wavelengths, dd_k), esc_k,
                                           lambda L, b, d, wav, dd: (L + b * _env_radiance(env, d, wav, dd),),
                                           lambda L, b, d, wav, dd: (L,), mode="symbolic")[0]
                        else:
                            L = L + dr.select(esc_k, beta * w_k * _env_radiance(
                                env, ray_k.d, si.wavelengths, dd_k), 0.0)
                p_r = dr.select(ok_r & ok_t, m_r / (m_r + m_t), dr.select(ok_r, 1.0, 0.0))
                if main:
                    # (throughput: channel sums, as p_r's; detached, a sampling decision)
                    main_split = cont & (cur.level == split) & ok_r & ok_t & \
                        (dr.sum(dr.detach(_unpolarized(beta)), axis=0) >= MAIN_SPLIT_MIN * n_channels)
                    splits |= main_split
                u = sampler.next_1d(cont & ~splits)
                take_r = ok_r & (splits | (u < p_r))
                take_t = ok_t & (splits | ~take_r)
                p = dr.select(take_r, p_r, 1.0 - p_r)
                if escape_tests:
                    take_r, take_t = take_r & ~escapes[0], take_t & ~escapes[1]
                scale = dr.select(splits | (p <= 0.0), 1.0, dr.rcp(p))    # (finite: AD)
                lane_t = cur.lane
                if disp:
                    # Path state: the lane a dispersive refraction kept (the transmission-only
                    # sample draws it as the coin did: lane j with probability
                    # (1 - F_j) / sum_k (1 - F_k)) is the branch's from then on.
                    lane_t = dr.select(on & (cur.lane == n_lanes), dispersion.lane_of(w_t), cur.lane)
                children = []
                for ray_k, w_k, ok_k, eta_k, lane_k, lobe in ((ray_r, w_r, take_r, eta_r, cur.lane, "r"),
                                                              (ray_t, w_t, take_t, eta_t, lane_t, "t")):
                    # Each child's footprint, through its lobe at this vertex.
                    fp_k = () if fp is None else footprint.through_vertex(
                        cfg["surfaces"], si, cur.ray.d, cur.footprint, ray_k.d, eta_k, ok_k, lobe)
                    children.append((ray_k, w_k, ok_k, lane_k, fp_k))
                if disp:
                    # Spectral tree: at a split at a dispersive glass, one refracted child per
                    # lane instead of the one transmitted child (each with the footprint of
                    # that child: the lanes' indices differ by a few percent).
                    per_lane, on_split = dispersion.lane_children(si, bsdf, cont & splits, cur.lane, disp)
                    fp_t = children[1][4]
                    children[1] = children[1][:2] + (take_t & ~on_split,) + children[1][3:]
                    children += [c + (fp_t,) for c in per_lane]
                oks = [c[2] for c in children]
                if main:
                    # The main branch below the levels (level == split) splits every fork:
                    # the lighter child is followed, as a chain with the coin (level
                    # split + 1), the heavier one waits in the extra slot and splits on.
                    # (The children in swapped order: their masks swapped, the followed
                    # one and the waiting one each one select, not a swap of both.)
                    swap = main_split & (p_r > 0.5)
                    oks = [dr.select(swap, oks[1], oks[0]), dr.select(swap, oks[0], oks[1])]
                # Followed now: the first child that exists (below the splits, the coin's:
                # the only one), with the coin's 1 / p.
                followed = mi.Bool(False)
                first = []
                for ok_k in oks:
                    first.append(ok_k & ~followed)
                    followed |= ok_k
                if main:
                    sel = dr.select(first[0] ^ swap, children[0], children[1])
                    children[1] = dr.select(swap, children[0], children[1])
                else:
                    sel = children[-1]
                    for i in reversed(range(len(children) - 1)):
                        sel = dr.select(first[i], children[i], sel)
                ray_f, w_f, _, lane_f, fp_f = sel
                forked = mi.Bool(False)
                for i in range(1, kinds):
                    forked |= oks[i] & ~first[i]
                level = dr.select(forked, cur.level + 1, cur.level)
                level_wait = dr.select(main_split, cur.level, level) if main else level
                nxt = _branch(cur, si, ray_f, w_f * scale, fp_f, lane_f, level)
                go = followed & dr.any(nxt.beta != 0.0)
                # Pushed: every other child, to its slot (level j, kind i).
                stack = list(stack)
                for i in range(1, kinds):
                    ray_k, w_k, _, lane_k, fp_k = children[i]
                    push = oks[i] & ~first[i]
                    waiting = _stored(_branch(cur, si, ray_k, w_k, fp_k, lane_k, level_wait),
                                      compact, level=False, lane=keep_lane)
                    for j in range(split):
                        slot = j * per_level + i - 1
                        here = push & (cur.level == j)
                        stack[slot] = dr.select(here, waiting, stack[slot])
                        pending = dr.select(here, pending | Pending(1 << slot), pending)
                    if main:
                        slot = split * per_level
                        here = push & main_split
                        stack[slot] = dr.select(here, waiting, stack[slot])
                        pending = dr.select(here, pending | Pending(1 << slot), pending)

                return sampler, nxt, go, tuple(stack), pending, L

            if primal and self.skip_misses:
                # A symbolic branch: SIMD packets without a hit (the background) skip
                # the children, the coin and the pushes (masked code costs in full;
                # bench/bench_tree.py: 0.92-0.96x the tree's time on two balls, same bits).
                # Primal only, like the environment's branch (Bool state, reverse AD).
                sampler, nxt, go, stack, pending, L = dr.if_stmt(
                    (sampler, tuple(stack), pending, L), hit, delta_lobes,
                    lambda sampler, stack, pending, L: (sampler, cur, mi.Bool(False), stack, pending, L),
                    mode="symbolic")
            else:
                sampler, nxt, go, stack, pending, L = delta_lobes(sampler, stack, pending, L)

            # ------- Branch ended: pop the deepest waiting child, if any -------
            popped = mi.Bool(False)
            nxt = _stored(nxt, compact, lane=keep_lane)
            for slot in reversed(range(n_slots)):
                take = active & ~go & ~popped & ((pending & Pending(1 << slot)) != 0)
                waiting = stack[slot]
                if compact:
                    waiting = TreeRay(waiting.ray, waiting.beta, waiting.depth, waiting.lane,
                                      mi.UInt32(slot_level[slot]), waiting.footprint)
                nxt = dr.select(take, waiting, nxt)
                pending = dr.select(take, pending & ~Pending(1 << slot), pending)
                popped |= take
            # (A lane that neither goes on nor pops is done: the loop keeps its state as
            # it is from then on, whatever ``cur`` holds, so no select back to the old.)
            cur_s = dr.select(go | popped, nxt, cur_s) if not compact else nxt
            alive = dr.select(active & (go | popped), one, zero)
            return (sampler, cur_s, tuple(stack), pending, L, alive, valid, bounces) + rays

        b = kinds - 1 if disp else 2             # children per split, at most
        n_rays = b ** split * (max_depth + 1)       # (levels count forks: any depth)
        if main:
            n_rays *= max_depth + 1                  # (a chain per fork of a main branch)
        sampler, cur, stack, pending, L, alive, valid, bounces, *rays = dr.while_loop(
            state, cond, body, labels=labels,
            label="mirror_tree", mode=loop_mode, max_iterations=n_rays)
        if rays:
            self.rays_traced = int(dr.sum(mi.UInt64(rays[0])).array[0])
        return L, valid == 1, bounces

    # ----------------------------------------------------------- single chains
    def _chain(self, scene, sampler, ray, active, depth, cfg, loop_mode, primal, fp=None,
               lane=None):
        """One delta chain per lane from depth ``depth`` (``mi.UInt32``) on, choosing
        between a dielectric's lobes at random (probability F, weight F / F): the
        symbolic loop. ``fp``: the rays' footprints, carried in the loop state (None:
        point lookups, the loop state of before). ``lane``: the wavelength lane each
        chain carries (``mi.UInt32``; ``N`` or None: all; dispersion's path state).
        Returns ``(L, depth, escaped)``."""
        env, area_emitters, any_smooth = cfg["env"], cfg["area_emitters"], cfg["any_smooth"]
        max_depth = cfg["max_depth"]
        ctx = delta_context()
        hide = self.hide_emitters
        disp, n_lanes = cfg["dispersive"], dispersion.lane_count()
        if disp:
            ctx = dispersion.lane_context(mi.TransportMode.Radiance, mi.BSDFFlags.Delta)
        lane = mi.UInt32(n_lanes) if lane is None else mi.UInt32(lane)

        # ------------------------------ Loop state ------------------------------
        # ``alive``: 1 tracing, 0 done, 2 escaped to the environment (with ``primal``
        # its radiance is read once, after the loop). Masks are UInt32: a Bool in a
        # symbolic loop aborts reverse-mode AD (Dr.Jit 1.5).
        env_after_loop = primal and env is not None
        env_in_loop = not primal and env is not None
        state = (sampler, mi.Ray3f(ray), mi.Spectrum(1.0), mi.Spectrum(0.0), mi.UInt32(depth),
                 dr.select(mi.Bool(active), mi.UInt32(1), mi.UInt32(0)), lane)
        labels = ("sampler", "ray", "beta", "L", "depth", "alive", "lane")
        if fp is not None:
            state, labels = state + (fp,), labels + ("footprint",)

        def cond(sampler, ray, beta, L, depth, alive, lane, *fp):
            return alive == 1

        def body(sampler, ray, beta, L, depth, alive, lane, *fp):
            active = alive == 1
            si = scene.ray_intersect(ray, mi.RayFlags.All, depth == 0, active)
            escaped = active & ~si.is_valid()
            if env_in_loop:
                show = escaped & (depth > 0) if hide else escaped
                if fp:
                    L = L + beta * footprint.environment_radiance(
                        env, ray.d, fp[0][2], fp[0][3], ray.wavelengths, show)
                else:
                    # (masked: stock `constant` returns its radiance on inactive lanes too)
                    L = L + beta * dr.select(show, env.eval(si, show), 0.0)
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
            u1 = sampler.next_1d()
            if disp:
                # Path state: a dispersive glass is told the lane(s) the chain carries.
                on = dispersion.is_one_of(bsdf, disp)
                u1 = dr.select(on, dispersion.encode_lane(lane, u1, n_lanes), u1)
            bs, weight = bsdf.sample(ctx, si, u1, sampler.next_2d(), cont)
            cont &= (bs.pdf > 0.0) & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
            if disp:
                # ... and the lane its refraction kept is the chain's from then on.
                kept = cont & on & (lane == n_lanes) & \
                    mi.has_flag(bs.sampled_type, mi.BSDFFlags.DeltaTransmission)
                lane = dr.select(kept, dispersion.lane_of(weight), lane)
            beta = dr.select(cont, beta * weight, beta)
            cont &= dr.any(beta != 0.0)
            if fp:
                fp = (footprint.through_vertex(cfg["surfaces"], si, ray.d, fp[0],
                                               si.to_world(bs.wo), bs.eta, cont),)
            ray = dr.select(cont, si.spawn_ray(si.to_world(bs.wo)), ray)
            depth = dr.select(cont, depth + 1, depth)
            alive = dr.select(cont, mi.UInt32(1), dr.select(escaped, mi.UInt32(2), mi.UInt32(0)))
            return (sampler, ray, beta, L, depth, alive, lane) + fp

        sampler, ray, beta, L, depth, alive, lane, *fp = dr.while_loop(
            state, cond, body, labels=labels,
            label="mirror", mode=loop_mode, max_iterations=max_depth + 1)

        # -------------------- Escaped rays: the environment --------------------
        escaped = alive == 2
        if env_after_loop:
            show = escaped & (depth > 0) if hide else escaped
            si_env = dr.zeros(mi.SurfaceInteraction3f)
            si_env.wi = -ray.d
            si_env.t = dr.inf
            si_env.wavelengths = ray.wavelengths      # spectral variants
            if fp:
                L = L + dr.select(show, beta * footprint.environment_radiance(
                    env, ray.d, fp[0][2], fp[0][3], ray.wavelengths, show), 0.0)
            else:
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
        is an estimate of what ``mirror`` renders in an environment-only scene, with the
        same expectation (the render's tree counts its levels in forks and splits its
        main branch below them: the same leaves with ``split_depth >= max_depth``). Raises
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
