"""Mip pyramids of every form, and lookups filtered over a pixel's footprint.

A :class:`Pyramid` holds the forms of one environment at every level (level ``l`` is
the same form at resolution ``r >> l``, so each level's lookup is the form's own
bilinear lookup at that resolution: the cube's seamless taps, the sphere's disk mask)
and builds the texels of every level from level 0 by a 2 x 2 box weighted by solid
angle (:meth:`mirrorenv.forms.base.Form.downsample_sources`), differentiably: the
pyramid is a Dr.Jit expression of the base texels, so derivatives of a filtered lookup
reach them. Levels are halved while the resolution is even (a cube of 48 has levels
48, 24, 12, 6, 3); the extra texels are below 1/3 of the base (a geometric series of
ratio 1/4).

Footprints (:func:`footprint`). The caller gives the direction ``d`` and its changes
``dd_dx``, ``dd_dy`` per pixel step (ray differentials, Igehy 1999). The form's
Jacobian turns them into the texel-space footprint ``J = [d(x,y)/dpx, d(x,y)/dpy]``
(level-0 texels per pixel). Its singular values ``s1 >= s2`` are the axes of the
ellipse the pixel covers. The level rule (not GL's ``max(|J_x|, |J_y|)``, which is at
least ``s1`` and blurs a stretched footprint along its short axis)::

    lambda = log2(max(s2 / M, s1 / N)) + LOD_BIAS    N = anisotropy, M = taps across

with ``N`` trilinear taps spread along the major axis over its length ``s1``, at
``d + t_k D``, ``t_k = (k + 1/2)/N - 1/2``, ``D`` the direction change along the
major axis (as GL_EXT_texture_filter_anisotropic does, but with the taps placed in
*direction* space, so that each picks its own cube face). ``LOD_BIAS`` matches the
widths: the pixel's box filter over ``s`` texels has standard deviation
``s / sqrt(12)``; a trilinear tap at level ``lambda`` (a ``2^lambda`` box of the
pyramid, then the bilinear tent of half-width ``2^lambda``) has about ``2^lambda / 2``;
equal at ``lambda = log2(s) - 0.79``. The measured optimum on a minified mirror ball is
the same (``bench/bench_footprint_filter.py``), see :data:`LOD_BIAS`.

Since issue 24's session 5 the taps are a grid (:func:`footprint_count`): up to
:data:`MINOR_TAPS` ``= 2`` across a minified minor axis, each tap at the grid's
spacing, which halves the error on the minified ball (:data:`MINOR_TAPS`); the rest
of this paragraph is the one-row rule before it, with ``M = 1``.

Tap count (:func:`footprint_count`): ``N = min(ceil(s1 / s2), anisotropy)`` per lane, as
GL_EXT_texture_filter_anisotropic's, and 1 where the major axis itself is magnified
(``s1 <= 2^-LOD_BIAS`` texels: level 0's tent is that wide already). ``lambda`` is the
rule above unchanged (with ``N`` taps over ``s1`` they are at most ``s2`` apart), so
``anisotropy`` is a cap. Against always ``anisotropy`` taps (bench_footprint_filter,
96 px ball): cube 0.110 -> 0.114, sphere 0.118 -> 0.115; bench_footprint's 1-spp RMSE
away from boundaries envmapping 0.2532 -> 0.2563, mirror 0.4738 -> 0.4777 (the
magnified-major rule's share: 0.2545 / 0.4767 without it, for 0.1 of envmapping's
cost ratio). Fewer taps for a nearly isotropic footprint (``ceil(s1 / (1.25 s2))``)
lost: sphere 0.115 -> 0.160.

Cost (:meth:`Pyramid.store_footprint_lookup`, lookups without derivatives): the taps
a symbolic loop of per-lane length (a SIMD packet runs its longest; unrolled masked
taps cost full price in LLVM), each tap mapped once for both levels, the coarser
level's fetch a symbolic branch taken only where its weight is non-zero (magnified
lanes skip it), and lanes with zero differentials served by the same loop (one tap at
level 0: the point lookup's bits, no second lookup). Render cost per sample against
``filter="none"`` (bench_footprint's scene, 128 x 96 x 16 spp, one thread, kernel
time, min of 9): envmapping 2.4 -> 1.5, mirror 2.1-2.3 -> 1.4 (anisotropy=1: 1.8 ->
1.4, 1.8 -> 1.3). What is left: ~0.15 the differentials themselves (measured with the
lookup made a point one that still reads them: ``mipmap=false`` does not measure
them, Dr.Jit drops the unused differentials from the kernel), ~0.2 the first tap
(footprint, ``log2``, loop: ~350 ops where the point lookup is ~130), ~0.1-0.15 the
further taps. Tried and lost: the padded store rearranged in 2 x 2 quads (16 floats,
one 64-byte packet gather per bilinear fetch): 2x faster on coherent lanes of a
128 cube, but in renders (256 cube) 1.70 / 1.50 against 1.55 / 1.40 with the padded
store, at 4x its memory. Since issue 24's session 5, lanes whose footprint is certainly
magnified (the form's cheap bound :meth:`~mirrorenv.forms.base.Form.footprint_bound_sq`,
the cube's so far) skip the footprint in a symbolic branch
(:meth:`Pyramid.store_lookup_magnified`, the same bits): envmapping 1.47 -> 1.33,
mirror 1.41 -> 1.37 in the same run (the bench's row: 1.21 / 1.37); the differentials
alone are ~1.03 / ~1.13 of it (before the tap grid; with it, :data:`ANISOTROPY`).

GL rules (:func:`gl_lod`) are here too, for the truth tests against a real OpenGL:
``textureGrad``'s ``rho = max(|J_x|, |J_y|)`` (the spec's exact form, eq. 8.7-8.9).
"""

from __future__ import annotations

import numpy as np

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: Level-of-detail bias of :func:`footprint` (levels): ``-log2(sqrt(3))`` from the
#: width match in the module docstring, confirmed by measurement: on a 96 px mirror
#: ball in a 6 x 128^2 cube map, RMSE against 16 x 16 supersampling 0.231 / 0.122 /
#: 0.110 / 0.123 at bias 0 / -0.5 / -0.79 / -1 (4 taps; ``bench_footprint_filter``).
LOD_BIAS = -0.79

#: Default cap on the taps along the footprint's major axis (:func:`footprint_count`).
#: Measured by ``bench/bench_footprint_filter.py`` with always ``N`` taps and one tap
#: across: relative RMSE on the minified ball (cube 6 x 128^2) point 0.434, OpenGL's
#: isotropic rule 0.399, 1 / 2 / 4 / 8 / 16 taps 0.173 / 0.114 / 0.110 / 0.112 / 0.113
#: (sphere map 256^2: point 0.369, GL 0.318, 0.160 / 0.115 / 0.118 / 0.121 / 0.122).
#: With :data:`MINOR_TAPS` (a tap grid) 2 since issue 24's session 5: on
#: ``bench_footprint``'s scene the 1-spp RMSE of envmapping away from boundaries
#: against 64 point samples' is 0.95x at a cap of 2, 0.82x at 3, 0.79x at 4, and a
#: filtered sample costs 1.37x / 1.49x / 1.52x a point one (one thread, loaded machine;
#: before the grid: 1.09x at 1.36x), so 2 buys the quality target at the old cost.
ANISOTROPY = 2

#: Taps across the minor axis of a minified footprint (:func:`footprint_count`): 2, a
#: 2 x 2 grid for an isotropic footprint, each tap at half its width (the pair's
#: spread ``s/4`` and the tap's kernel give the box's variance, ``s^2/12``, with less of
#: the trilinear kernel's tail), against 1 before (one tap at the minor axis' width).
#: Measured: the minified ball of ``bench_footprint_filter`` (``--quick``, cap 4)
#: 0.133 -> 0.069; ``bench_footprint``'s 1-spp RMSE of envmapping against 64 point
#: samples' 1.09x -> 0.79x (cap 4), 0.95x (cap 2, the default).
MINOR_TAPS = 2


def _grid_tap(d_local, major, minor, a, b, nf, mf, on=True):
    """The direction of tap ``(a, b)`` (``mi.Float``) of the ``nf x mf`` grid over a
    footprint (:func:`footprint_count`: ``a`` along ``major``, ``b`` across along
    ``minor``), at its cell's centre; ``d_local`` itself at the grid's centre and where
    ``on`` is false. The one formula of the fast lookup and of the unrolled taps."""
    import drjit as dr
    t = dr.select(on, (a + 0.5) / nf - 0.5, 0.0)
    u = dr.select(on, (b + 0.5) / mf - 0.5, 0.0)
    return dr.select((t == 0) & (u == 0), d_local, dr.normalize(d_local + t * major + u * minor))


class Pyramid:
    """The levels of ``form`` (a :class:`mirrorenv.forms.base.Form` instance).

    ``forms[l]``: the form at level ``l``; ``offsets[l]``: the flat index of level
    ``l``'s first texel in :meth:`build`'s array; ``texel_count``: all levels.
    """
    #: Its Dr.Jit arrays, for Dr.Jit's traversal (:class:`~mirrorenv.forms.base.Form`'s).
    DRJIT_STRUCT = {"forms": list, "_tables": tuple, "_store_table": object}
    _store_table = None

    def __init__(self, form):
        self.forms = [form]
        while True:
            coarse = self.forms[-1].coarser()
            if coarse is None:
                break
            self.forms.append(coarse)
        counts = [f.texel_count for f in self.forms]
        self.offsets = [int(x) for x in np.concatenate([[0], np.cumsum(counts)[:-1]])]
        self.texel_count = int(sum(counts))
        self.sources = [c.downsample_sources(f) for f, c in zip(self.forms, self.forms[1:])]
        self._tables = None

    @property
    def levels(self) -> int:
        return len(self.forms)

    @property
    def extra_fraction(self) -> float:
        """Texels above the base as a fraction of the base's (at most 1/3)."""
        return self.texel_count / self.forms[0].texel_count - 1.0

    def build(self, values, channels: int):
        """Every level's texels from level 0's: ``values`` is a flat ``mi.Float`` with
        ``channels`` (1 or 3) per texel of ``forms[0].grid``; returns the flat array of
        all levels (level 0 first, :attr:`offsets`). Differentiable: each coarse texel
        is a fixed linear combination of its children (solid-angle weights)."""
        import drjit as dr
        import mitsuba as mi
        dtype = mi.Float if channels == 1 else mi.Color3f
        levels = [values]
        for idx, w in self.sources:
            fine = levels[-1]
            out = dr.zeros(dtype, idx.shape[1])
            for k in range(idx.shape[0]):
                wk = mi.Float(w[k].astype(np.float32))
                out += wk * dr.gather(dtype, fine, mi.UInt32(idx[k].astype(np.uint32)), wk > 0)
            levels.append(out if channels == 1 else dr.ravel(out))
        return dr.concat(levels) if len(levels) > 1 else values

    def host_levels(self, flat: np.ndarray, channels: int) -> list:
        """``flat`` (all levels, as :meth:`build` returns) split into per-level NumPy
        arrays of shape ``forms[l].grid + (channels,)``."""
        flat = np.asarray(flat).ravel()
        out = []
        for f, o in zip(self.forms, self.offsets):
            out.append(flat[o * channels:(o + f.texel_count) * channels].reshape(f.grid + (channels,)))
        return out

    def _level_tables(self):
        import mitsuba as mi
        if self._tables is None:
            self._tables = (mi.Int32(np.array([f.resolution for f in self.forms], np.int32)),
                            mi.UInt32(np.array(self.offsets, np.uint32)))
        return self._tables

    def level_taps(self, d_local, level):
        """Bilinear taps ``[(index, weight)]`` at lane-varying ``level`` (``mi.Int32``,
        clamped to the pyramid), ``index`` into :meth:`build`'s array."""
        import drjit as dr
        import mitsuba as mi
        res_t, off_t = self._level_tables()
        level = mi.UInt32(dr.clip(level, 0, self.levels - 1))
        res = dr.gather(mi.Int32, res_t, level)
        off = dr.gather(mi.UInt32, off_t, level)
        return [(idx + off, w) for idx, w in self.forms[0].level_taps(d_local, res)]

    def trilinear_taps(self, d_local, lam):
        """GL_LINEAR_MIPMAP_LINEAR at level of detail ``lam`` (``mi.Float``): bilinear
        at ``floor(lam)`` and ``floor(lam) + 1`` mixed by ``frac(lam)``, ``lam`` clamped
        to ``[0, levels - 1]`` (OpenGL 4.6 §8.14.2)."""
        import drjit as dr
        import mitsuba as mi
        lam = dr.clip(lam, 0.0, float(self.levels - 1))
        l0f = dr.floor(lam)
        f = lam - l0f
        l0 = mi.Int32(l0f)
        taps = [(i, w * (1.0 - f)) for i, w in self.level_taps(d_local, l0)]
        if self.levels > 1:
            taps += [(i, w * f) for i, w in self.level_taps(d_local, dr.minimum(l0 + 1, self.levels - 1))]
        return taps

    # -- the fast layout: every level's padded texel store (forms that have one) --------
    def build_store(self, flat_rgb):
        """Every level's :meth:`~mirrorenv.forms.base.Form.texel_store` (4 floats per
        stored texel, padded so that a bilinear lookup reads one 2 x 2 block) from
        :meth:`build`'s array, one after the other; ``None`` where the form has no
        per-level store lookup. Sets :attr:`store_offsets` (in stored texels)."""
        import drjit as dr
        import mitsuba as mi
        if not self.forms[0].has_level_store():
            return None
        parts, offsets, o = [], [], 0
        for f, off in zip(self.forms, self.offsets):
            idx = dr.arange(mi.UInt32, 3 * f.texel_count) + 3 * off
            s = f.texel_store(dr.gather(mi.Float, flat_rgb, idx), 3)
            offsets.append(o)
            o += dr.width(s) // 4
            parts.append(s)
        self.store_offsets = offsets
        self._store_table = mi.UInt32(np.array(offsets, np.uint32))
        return dr.concat(parts) if len(parts) > 1 else parts[0]

    def store_footprint_lookup(self, store, d_local, dd_x, dd_y, anisotropy: int = ANISOTROPY,
                               lod_bias: float = LOD_BIAS, active=True):
        """:meth:`footprint_taps`' filtered value read from :meth:`build_store`'s
        layout (the same lookup to float rounding): ``mi.Color3f``. Lanes with both
        differentials zero read level 0 with one tap of weight 1: exactly the form's
        :meth:`~mirrorenv.forms.base.Form.store_lookup` on level 0's store.

        The taps run in a symbolic loop of per-lane length ``count x minor_count``
        (a packet of lanes costs its longest), each mapped once (:meth:`~mirrorenv.forms.base.Form.store_coords`)
        for both of its levels."""
        import drjit as dr
        import mitsuba as mi
        res_t, _ = self._level_tables()
        lam, major, count, minor, across = footprint_count(self.forms[0], d_local, dd_x, dd_y,
                                                           anisotropy, lod_bias)
        zero = dr.all((dd_x == 0) & (dd_y == 0))
        lam = dr.select(zero, 0.0, dr.clip(lam, 0.0, float(self.levels - 1)))
        count = dr.select(zero, 1, count)
        across = dr.select(zero, 1, across)
        l0f = dr.floor(lam)
        f = lam - l0f
        l0 = mi.UInt32(l0f)
        l1 = dr.minimum(l0 + 1, self.levels - 1)
        res0, base0 = dr.gather(mi.Int32, res_t, l0), dr.gather(mi.UInt32, self._store_table, l0)
        res1, base1 = dr.gather(mi.Int32, res_t, l1), dr.gather(mi.UInt32, self._store_table, l1)
        nf, mf = mi.Float(count), mi.Float(across)
        inv = 1.0 / (nf * mf)
        w0, w1 = (1.0 - f) * inv, f * inv
        total = count * across
        form = self.forms[0]
        m = MINOR_TAPS

        def direction(k, on=True):
            # tap k of the count x across grid (row-major, across the minor axis fastest)
            grid = across > 1
            a = dr.select(grid, k // m, k)
            b = dr.select(grid, k % m, 0)
            return _grid_tap(d_local, major, minor, mi.Float(a), mi.Float(b), nf, mf, on)

        def second(out, c, w1, res1, base1):
            v = form.level_store_fetch(store, c, res1, base1)
            return (out + w1 * mi.Color3f(v.x, v.y, v.z),)

        def body(k, out):
            c = form.store_coords(direction(k))
            v = form.level_store_fetch(store, c, res0, base0)
            out += w0 * mi.Color3f(v.x, v.y, v.z)
            # The coarser level only where it has weight (exact: its weight is 0
            # elsewhere), as a symbolic branch: the LLVM backend skips it for a SIMD
            # packet of magnified lanes (at lam <= 0, most of a render's at 16 spp).
            out = dr.if_stmt((out, c, w1, res1, base1), f > 0, second,
                             lambda out, c, w1, res1, base1: (out,), mode="symbolic")[0]
            return k + 1, out

        if dr.grad_enabled(d_local, dd_x, dd_y):
            # Directions with derivatives (a glass's eta moving the rays): the taps
            # unrolled, those beyond a lane's count of weight 0 at the centre (the same
            # values; Dr.Jit 1.5's reverse mode fails on the loop with its branch)
            out = mi.Color3f(0.0)
            for k in range(int(anisotropy) * m):
                on = active & (mi.UInt32(k) < total)
                c = form.store_coords(direction(mi.UInt32(k), on))
                v = form.level_store_fetch(store, c, res0, base0)
                out += dr.select(on, w0, 0.0) * mi.Color3f(v.x, v.y, v.z)
                v = form.level_store_fetch(store, c, res1, base1)
                out += dr.select(on, w1, 0.0) * mi.Color3f(v.x, v.y, v.z)
            return out
        _, out = dr.while_loop((mi.UInt32(0), mi.Color3f(0.0)),
                               lambda k, out: active & (k < total), body,
                               labels=("k", "out"), label="footprint taps")
        return out

    def store_lookup_magnified(self, store, d_local, dd_x, dd_y, anisotropy: int = ANISOTROPY,
                               lod_bias: float = LOD_BIAS, active=True):
        """:meth:`store_footprint_lookup`, with lanes whose footprint is certainly
        magnified (the form's :meth:`~mirrorenv.forms.base.Form.footprint_bound_sq`
        below ``(0.99 * 2^-lod_bias)^2``) read by the one level-0 tap that lookup gives
        them (the same bits), in a symbolic branch: a SIMD packet of such lanes skips
        the footprint (Jacobian, singular values, ``log2``, the tap loop), about
        two thirds of a filtered lookup's ops. Forms without a bound: the filtered
        lookup for every lane. ``mi.Color3f``."""
        import drjit as dr
        import mitsuba as mi
        form = self.forms[0]
        bound_sq = form.footprint_bound_sq(d_local, dd_x, dd_y)
        if bound_sq is None or dr.grad_enabled(d_local, dd_x, dd_y):
            return self.store_footprint_lookup(store, d_local, dd_x, dd_y, anisotropy,
                                               lod_bias, active)
        # 0.99: lambda of such a lane is below -0.014 (clipped to level 0, no second
        # level), and s1 below the one-tap limit, whatever the rounding
        magnified = bound_sq <= (0.99 * 2.0 ** -lod_bias) ** 2

        def point(d_local, dd_x, dd_y, active):
            v = form.level_store_fetch(store, form.store_coords(d_local),
                                       mi.Int32(form.resolution), mi.UInt32(0))
            return dr.select(active, mi.Color3f(v.x, v.y, v.z), 0.0)

        def filtered(d_local, dd_x, dd_y, active):
            return self.store_footprint_lookup(store, d_local, dd_x, dd_y, anisotropy,
                                               lod_bias, active)

        return dr.if_stmt((d_local, dd_x, dd_y, active), magnified, point, filtered,
                          mode="symbolic", label="magnified footprint")

    def footprint_taps(self, d_local, dd_x, dd_y, anisotropy: int = ANISOTROPY,
                       lod_bias: float = LOD_BIAS, adaptive: bool = True):
        """All taps of the filtered lookup (:func:`footprint_count`): a grid of
        ``count x minor_count`` (per lane, at most ``anisotropy x`` :data:`MINOR_TAPS`)
        trilinear lookups, each weighted ``1/(count minor_count)``; unrolled, the taps
        beyond the lane's grid of weight 0 (at the centre, masked off).
        ``adaptive=False``: always ``anisotropy`` taps along the major axis, one across
        (the fixed-count rule measured before, kept for the benchmark's comparison).
        Directions and differentials in the form's local frame."""
        import drjit as dr
        import mitsuba as mi
        n = int(anisotropy)
        if not adaptive:
            lam, major = footprint(self.forms[0], d_local, dd_x, dd_y, n, lod_bias)
            taps = []
            for k in range(n):
                t, wk = (k + 0.5) / n - 0.5, mi.Float(1.0 / n)
                d = d_local if n == 1 else dr.normalize(d_local + t * major)
                taps += [(i, w * wk) for i, w in self.trilinear_taps(d, lam)]
            return taps
        lam, major, count, minor, across = footprint_count(self.forms[0], d_local, dd_x, dd_y,
                                                           n, lod_bias)
        nf, mf = mi.Float(count), mi.Float(across)
        taps = []
        for a in range(n):
            for b in range(MINOR_TAPS):
                on = (mi.Float(a) < nf) & (mi.Float(b) < mf)
                wk = dr.select(on, 1.0 / (nf * mf), 0.0)
                d = _grid_tap(d_local, major, minor, mi.Float(a), mi.Float(b), nf, mf, on)
                taps += [(i, w * wk) for i, w in self.trilinear_taps(d, lam)]
        return taps


def singular_axes(jx, jy):
    """Singular values ``s1 >= s2`` of ``J = [jx jy]`` (``mi.Vector2f`` columns) and
    the unit right singular vector ``(vx, vy)`` of ``s1`` (``J v`` is the ellipse's
    major axis); an isotropic ``J`` gives ``(1, 0)``."""
    import drjit as dr
    a, b, c = dr.dot(jx, jx), dr.dot(jx, jy), dr.dot(jy, jy)
    det = jx.x * jy.y - jx.y * jy.x
    tr = a + c
    disc = dr.safe_sqrt(dr.square(a - c) + 4.0 * b * b)
    s1sq = 0.5 * (tr + disc)
    s1 = dr.safe_sqrt(s1sq)
    s2 = dr.select(s1 > 0, dr.abs(det) / dr.maximum(s1, 1e-30), 0.0)
    # eigenvector of J^T J for s1^2: (b, s1^2 - a) or (s1^2 - c, b), the longer one
    p = (b, s1sq - a)
    q = (s1sq - c, b)
    use_q = (q[0] * q[0] + q[1] * q[1]) > (p[0] * p[0] + p[1] * p[1])
    vx = dr.select(use_q, q[0], p[0])
    vy = dr.select(use_q, q[1], p[1])
    m = dr.sqrt(vx * vx + vy * vy)
    ok = m > 1e-20 * dr.maximum(s1sq, 1e-30)
    vx = dr.select(ok, vx / dr.maximum(m, 1e-30), 1.0)
    vy = dr.select(ok, vy / dr.maximum(m, 1e-30), 0.0)
    return s1, s2, vx, vy


def footprint(form, d_local, dd_x, dd_y, anisotropy: int = ANISOTROPY, lod_bias: float = LOD_BIAS):
    """The level of detail and the major axis of the footprint (module docstring):
    ``(lam mi.Float, major mi.Vector3f)``; ``major`` is the change of the direction
    over the footprint's long axis (``J major`` has length ``s1`` texels)."""
    import drjit as dr
    jx, jy = form.texel_jacobian(d_local, dd_x, dd_y)
    s1, s2, vx, vy = singular_axes(jx, jy)
    width = dr.maximum(s2, s1 * (1.0 / int(anisotropy)))
    lam = dr.log2(dr.maximum(width, 1e-30)) + lod_bias
    return lam, dd_x * vx + dd_y * vy


def footprint_count(form, d_local, dd_x, dd_y, anisotropy: int = ANISOTROPY,
                    lod_bias: float = LOD_BIAS, minor_taps: int = MINOR_TAPS):
    """The emitters' tap grid over the footprint: ``(lam, major, count, minor,
    minor_count)``. ``count`` (``mi.UInt32``) taps along the major axis (direction
    change ``major`` over its length ``s1``) times ``minor_count`` across it
    (``minor``, over ``s2``), spaced about the width ``w = max(s2 / minor_taps,
    s1 / anisotropy)`` of each, at ``lam = log2(w) + lod_bias``: ``count = min(ceil(s1 /
    w), anisotropy)`` as GL_EXT_texture_filter_anisotropic's ``N``, ``minor_count =
    min(ceil(s2 / w), minor_taps)`` where the minor axis is minified (``s2`` above
    ``2^-lod_bias`` texels), else 1. An isotropic minified footprint gets 2 x 2 taps at
    half its width (module docstring: the box's variance, with less of the trilinear
    kernel's tail), an eccentric one its anisotropic row; a magnified one one tap."""
    import drjit as dr
    import mitsuba as mi
    jx, jy = form.texel_jacobian(d_local, dd_x, dd_y)
    s1, s2, vx, vy = singular_axes(jx, jy)
    n, m = int(anisotropy), int(minor_taps)
    limit = 2.0 ** -lod_bias
    # taps across the minor axis where it is minified, as many as the grid's spacing
    # (each tap's width) needs; then that width from the taps chosen
    grid = dr.maximum(s2 * (1.0 / m), s1 * (1.0 / n))
    across = dr.select(s2 <= limit, 1.0,
                       dr.ceil(s2 / dr.maximum(grid, 1e-30)))
    across = dr.clip(across, 1.0, float(m))
    width = dr.maximum(s2 / across, s1 * (1.0 / n))
    lam = dr.log2(dr.maximum(width, 1e-30)) + lod_bias
    # One tap where even the major axis is magnified: level 0's bilinear tent is as
    # wide as a box of 2^-lod_bias texels (module docstring), spread taps would only
    # widen it
    ratio = dr.select(s1 <= limit, 1.0, s1 / dr.maximum(width, 1e-30))
    count = mi.UInt32(dr.clip(dr.ceil(ratio), 1.0, float(n)))
    minor_count = mi.UInt32(across)
    return lam, dd_x * vx + dd_y * vy, count, dd_x * (-vy) + dd_y * vx, minor_count


def gl_lod(form, d_local, dd_x, dd_y):
    """OpenGL's ``textureGrad`` level of detail, ``log2(max(|J_x|, |J_y|))`` (OpenGL
    4.6 §8.14.1, eq. 8.7-8.9, the exact ``rho``), ``J`` in level-0 texels."""
    import drjit as dr
    jx, jy = form.texel_jacobian(d_local, dd_x, dd_y)
    rho = dr.maximum(dr.norm(jx), dr.norm(jy))
    return dr.log2(dr.maximum(rho, 1e-30))


def max_levels(resolution: int) -> int:
    """How many levels halving an even resolution gives (``1`` for an odd one)."""
    n, k = int(resolution), 1
    while n % 2 == 0 and n > 1:
        n //= 2
        k += 1
    return k


__all__ = ["Pyramid", "footprint", "footprint_count", "singular_axes", "gl_lod", "LOD_BIAS", "ANISOTROPY",
           "MINOR_TAPS",
           "max_levels"]
