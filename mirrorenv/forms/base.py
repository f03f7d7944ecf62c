"""The :class:`Form` base class.

A *form* is one way of storing an environment (the radiance arriving from every
direction) as an array of texels: lat-long, cube, sphere. A :class:`Form` instance is
bound to one resolution and answers everything that depends on the form: the texel
grid, texel-centre directions and solid angles, the emitter's bilinear lookup
(:meth:`Form.lookup_taps`), the texel sampling distribution of the emitter
(:meth:`Form.sampling_pmf`, :meth:`Form.sample`, :meth:`Form.pdf`), sub-texel points
for resampling (:meth:`Form.subtexel_directions`), reading and writing, and the name
of the emitter plugin that renders it. The formulas themselves (each mapping next to
its Jacobian) are in :mod:`mirrorenv.forms.mapping`; a form picks and combines them.

Arrays are NumPy, float32, linear radiance, channels last: ``grid + (C,)``. Dr.Jit
arguments and results are arrays of the active Mitsuba variant (resolved at call time).
Texel values are checked by :func:`mirrorenv.io.texels.check_texels`.

Adding a form (e.g. Debevec's angular map): subclass :class:`Form`, set ``name``,
``plugin``, ``rank``, ``label`` and ``shape_error``, implement ``_grid``, ``resolution_of``,
``directions``, ``solid_angles``, ``neighbours`` and the Dr.Jit hooks
``lookup_taps``, ``subtexel_directions`` and the sampling hooks, then decorate it with
:func:`mirrorenv.forms.register`. Every generic piece (validation, conversion, the
emitter base) then serves it unchanged. Its mip pyramid (:mod:`mirrorenv.forms.pyramid`)
needs ``level_taps`` (the lookup at a lane-varying resolution) and ``texel_xy`` (or
``texel_jacobian``); ``coarser`` and ``downsample_sources`` default to halving a
``(..., H, W)`` grid by 2 x 2 boxes weighted by solid angle.
"""

from __future__ import annotations

import numpy as np

from ..io.images import read_image, write_image
from ..io.texels import NEGATIVE_TOLERANCE, check_texels
from ..runtime.errors import MirrorenvError, one_line, shown, where

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

def texels_ok(flat, negative_tolerance: float = NEGATIVE_TOLERANCE) -> tuple[bool, bool]:
    """Device-side check of a flat Dr.Jit ``mi.Float`` of texel values, reading back
    only three scalars: ``(ok, clamp)``. ``ok``: finite and within the negative-texel
    policy; ``clamp``: some (tolerated) negatives must be clamped. Callers that get
    ``ok == False`` copy the texels to the host once and call :func:`check_texels` for
    the precise message."""
    import drjit as dr
    flat = dr.detach(flat)
    if not _scalar(dr.all(dr.isfinite(flat), axis=None)):
        return False, False
    lo = _scalar(dr.min(flat, axis=None))
    if lo >= 0:
        return True, False
    mean_abs = _scalar(dr.mean(dr.abs(flat), axis=None))
    return -lo <= negative_tolerance * mean_abs, True


def _scalar(v):
    """A width-1 Dr.Jit reduction result as a Python scalar."""
    import drjit as dr
    return v[0] if dr.is_array_v(v) else v


def total(x) -> float:
    """Sum of a flat Dr.Jit array, read back as one Python float."""
    import drjit as dr
    return float(_scalar(dr.sum(dr.detach(x), axis=None)))


def np3(v) -> np.ndarray:
    """``mi.Vector3f`` -> ``(M, 3)`` float64."""
    return np.stack([np.array(v.x), np.array(v.y), np.array(v.z)], -1).astype(np.float64)


def to_vector3f(d: np.ndarray):
    """``(..., 3)`` NumPy -> ``mi.Vector3f`` (float32)."""
    import mitsuba as mi
    d = np.asarray(d, np.float32).reshape(-1, 3)
    return mi.Vector3f(d[:, 0], d[:, 1], d[:, 2])


def _int_resolution(resolution) -> int:
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
        raise MirrorenvError(f"resolution: must be an integer, got {shown(resolution)}")
    return int(resolution)


class Form:
    """One environment-map form at one resolution.

    Class attributes: ``name`` (the registry name), ``plugin`` (the emitter plugin
    type), ``rank`` (array rank with channels), ``label`` and ``shape_error`` (for messages),
    ``min_resolution``, ``partial_texels`` (texels may overlap the domain only in
    part: conversion then averages only the sub-points inside). Instance:
    ``resolution`` (lat-long: H; cube and sphere: N) and ``grid`` (the texel grid
    shape without channels).
    """
    name = ""
    plugin = ""
    rank = 3
    #: The form in prose ("lat-long") and the sentence naming its shape, for messages.
    label = ""
    shape_error = ""
    min_resolution = 1
    partial_texels = False
    #: Keyword options of ``__init__`` besides the resolution (``forms.get`` passes them).
    option_names: tuple = ()
    #: Texel rows spanning 180 degrees per unit of resolution (lat-long 1: H rows; cube
    #: 2: two faces of N; sphere 1: N across): conversions keep this comparable.
    rows_per_resolution = 1
    #: The aspect ratio(s) ``W:H`` of the form stored as one image, for messages.
    image_ratio = ""
    #: Stored on disk in one of several *layouts* (cube: crosses, strips, six files).
    has_layouts = False
    #: A square image of this form is checked for being an angular map in disguise
    #: (:func:`mirrorenv.forms.rim.check_sphere_rim`).
    rim_checked = False
    #: The Dr.Jit arrays a form uploads on first use, declared so that Dr.Jit traverses
    #: them: a frozen render (``dr.freeze``) must find every array an emitter's lookup
    #: reads, and it sees no attribute of a plain Python object.
    DRJIT_STRUCT = {"_omega": object, "_cos_tables": tuple, "_pad_index": object}
    _omega = _cos_tables = _pad_index = None

    @classmethod
    def image_ratios(cls) -> str:
        """:data:`image_ratio` (computed where the form has several)."""
        return cls.image_ratio

    @classmethod
    def matches_image(cls, height: int, width: int) -> bool:
        """Whether one ``height x width`` image can hold this form (by its shape)."""
        raise NotImplementedError

    def __init__(self, resolution: int):
        res = _int_resolution(resolution)
        if res < self.min_resolution:
            raise MirrorenvError(f"resolution: {self.name} needs at least {self.min_resolution} "
                                 f"texels, got {resolution}")
        self.resolution = res
        self.grid = self._grid()

    # -- shapes ------------------------------------------------------------------
    def _grid(self) -> tuple:
        raise NotImplementedError

    @property
    def texel_count(self) -> int:
        return int(np.prod(self.grid))

    def shape(self, channels: int = 3) -> tuple:
        """Array shape with ``channels``."""
        return self.grid + (channels,)

    @classmethod
    def resolution_of(cls, shape) -> int | None:
        """The resolution of an array of ``shape`` (channels included, ``rank``
        entries), or ``None`` when the shape is not this form's."""
        raise NotImplementedError

    @classmethod
    def validate(cls, a, param: str = "data", path=None, channels=(1, 3, 4),
                 negative_tolerance: float = NEGATIVE_TOLERANCE) -> np.ndarray:
        """``a`` checked as this form's texels: shape (``shape_error``), then values
        by :func:`check_texels` (the one negative-texel policy). Returns float32 with
        a channel axis. Raises :class:`MirrorenvError` naming ``param``/``path``."""
        subject = where(param, path)
        try:
            arr = np.asarray(a, dtype=np.float32)
        except (TypeError, ValueError) as e:
            raise MirrorenvError(f"{subject}: not a numeric array ({one_line(e)})") from None
        if arr.ndim == cls.rank - 1:
            arr = arr[..., None]
        if arr.ndim != cls.rank:
            raise MirrorenvError(f"{subject}: {cls.shape_error}, got {arr.shape}")
        if arr.size == 0:
            raise MirrorenvError(f"{subject}: empty {cls.label} map (shape {arr.shape})")
        if cls.resolution_of(arr.shape) is None:
            raise MirrorenvError(f"{subject}: {cls.shape_error}, got {arr.shape}")
        return check_texels(arr, param, path, channels, negative_tolerance)

    @classmethod
    def of_array(cls, a, **options) -> "Form":
        """The form instance matching array ``a``'s shape (validated)."""
        res = cls.resolution_of(np.shape(a))
        if res is None:
            raise MirrorenvError(f"data: {cls.shape_error}, got {np.shape(a)}")
        return cls(res, **options)

    # -- emitter -------------------------------------------------------------------
    def emitter_dict(self, texels) -> dict:
        """Plugin dictionary of the emitter that renders ``texels`` (``grid + (3,)``)."""
        import mitsuba as mi
        return {"type": self.plugin, "data": mi.TensorXf(np.ascontiguousarray(texels, np.float32))}

    def to_data(self, texels):
        """The emitter's ``data`` tensor from the texel tensor (``mi.TensorXf``, grid +
        (3,)); differentiable. Identity unless the emitter stores padding."""
        return texels

    # -- geometry (NumPy) ------------------------------------------------------------
    def directions(self) -> np.ndarray:
        """Unit direction of every texel centre in the emitter's local frame,
        ``grid + (3,)`` float64."""
        raise NotImplementedError

    def solid_angles(self) -> np.ndarray:
        """Solid angle of every texel in steradians, ``grid``; sums to ``4 pi``."""
        raise NotImplementedError

    def valid(self) -> np.ndarray:
        """Texels that stand for a direction at all (``grid``, bool)."""
        return np.ones(self.grid, bool)

    def neighbours(self) -> np.ndarray:
        """Pairs of adjacent valid texels, ``(E, 2)`` flat indices into ``grid``."""
        raise NotImplementedError

    # -- Dr.Jit: lookups and resampling -------------------------------------------------
    def lookup_taps(self, d_local):
        """The emitter's bilinear lookup at local directions ``d_local``
        (``mi.Vector3f``, identity ``to_world``): ``[(mi.UInt32 index, mi.Float
        weight), ...]``, index into the flat texel grid."""
        raise NotImplementedError

    def subtexel_directions(self, texel0: int, count: int, samples: int):
        """Local directions of ``samples^2`` stratified sub-points (equal solid angle)
        in each of texels ``texel0 .. texel0 + count - 1`` (flat order), texel-major:
        ``(d_local mi.Vector3f, valid mi.Bool)``; ``valid`` is false for sub-points
        outside the form's domain."""
        raise NotImplementedError

    def texel_in_domain(self, texel):
        """``mi.Bool``: whether flat texel ``texel`` overlaps the domain (only
        consulted when ``partial_texels``)."""
        import mitsuba as mi
        return mi.Bool(True)

    def fallback_direction(self):
        """Local direction whose value a texel takes when it overlaps the domain but
        none of its sub-points does (``partial_texels`` forms)."""
        raise NotImplementedError

    # -- mip levels (:mod:`mirrorenv.forms.pyramid`) ---------------------------------
    def options(self) -> dict:
        """The keyword options this instance was made with (:data:`option_names`)."""
        return {k: getattr(self, k) for k in self.option_names}

    def coarser(self):
        """The same form at half the resolution (the next mip level), or ``None``
        where the resolution is odd or would fall below :data:`min_resolution`."""
        r = self.resolution
        if r % 2 or r // 2 < self.min_resolution:
            return None
        return type(self)(r // 2, **self.options())

    def downsample_sources(self, fine) -> tuple:
        """How this (coarse) level's texels come from ``fine``'s (the level below):
        ``(index, weight)`` NumPy arrays of shape ``(K, texel_count)``, flat indices
        into ``fine``'s grid and weights summing to 1 per texel (0 for a texel that
        stands for no direction). This default: grids ``(..., H, W)`` over
        ``(..., 2H, 2W)``, each texel the 2 x 2 box of its children weighted by their
        solid angles (exactly the mean radiance over the coarse texel); children of
        zero solid angle carry no weight (the sphere map's rim)."""
        fg = fine.grid
        lead, (h, w) = fg[:-2], fg[-2:]
        flat = np.arange(int(np.prod(fg))).reshape(fg)
        omega = fine.solid_angles() * fine.valid()
        kids = [flat[..., dy::2, dx::2].ravel() for dy in (0, 1) for dx in (0, 1)]
        idx = np.stack(kids)
        wt = omega.ravel()[idx]
        tot = wt.sum(axis=0)
        # a texel touching the domain at one point only: its valid children, equally
        val = fine.valid().ravel()[idx].astype(np.float64)
        wt = np.where(tot > 0, wt / np.where(tot > 0, tot, 1.0),
                      val / np.maximum(val.sum(axis=0), 1.0))
        assert idx.shape[1] == self.texel_count and lead + (h // 2, w // 2) == self.grid
        return idx, wt

    def level_taps(self, d_local, resolution):
        """The bilinear lookup (:meth:`lookup_taps`) at a lane-varying resolution
        (``mi.Int32``: a mip level per lane), indices into that level's grid."""
        raise NotImplementedError

    #: Whether the form has a padded per-level store (:meth:`store_coords`).
    def has_level_store(self) -> bool:
        return type(self).store_coords is not Form.store_coords

    #: Whether :meth:`level_store_fetch` divides by the interpolated validity (forms
    #: whose store masks texels outside the domain: the sphere's disk).
    store_renormalize = False

    def store_coords(self, d_local):
        """Where ``d_local`` falls in the padded per-level store: ``(plane, s, t)``,
        ``plane`` a ``mi.Int32`` (the cube's face; ``None`` for one plane) and ``s``,
        ``t`` in ``[0, 1]`` across it. The same at every level: a filtered lookup maps
        a tap once and fetches both of its levels from it."""
        raise NotImplementedError

    def level_store_fetch(self, store, coords, resolution, base):
        """The bilinear lookup at :meth:`store_coords`' ``coords`` of the level of
        ``resolution`` (``mi.Int32``) whose padded ``(planes, n + 2, n + 2, 4)`` store
        (:meth:`texel_store`) starts at texel ``base`` (``mi.UInt32``) of ``store``:
        ``mi.Vector4f`` (``mi.Vector3f``, the values only, where the form does not
        renormalize), the arithmetic of :meth:`store_lookup` on the same texels (the
        same bits)."""
        import drjit as dr
        import mitsuba as mi
        plane, s, t = coords
        n = resolution
        m = n + 2
        nf = mi.Float(n)
        x, y = s * nf - 0.5, t * nf - 0.5
        x0f, y0f = dr.floor(x), dr.floor(y)
        fx, fy = x - x0f, y - y0f
        x0 = dr.clip(mi.Int32(x0f) + 1, 0, n)
        y0 = dr.clip(mi.Int32(y0f) + 1, 0, n)
        cell = (plane * m + y0) * m + x0 if plane is not None else y0 * m + x0
        idx = base + mi.UInt32(cell)
        mu = mi.UInt32(m)
        # (the validity weight is read only where the form renormalizes by it)
        if self.store_renormalize:
            def tap(i):
                return dr.gather(mi.Vector4f, store, i)
        else:
            def tap(i):
                v = dr.gather(mi.Vector4f, store, i)
                return mi.Vector3f(v.x, v.y, v.z)
        v = (1.0 - fx) * (1.0 - fy) * tap(idx)
        v += fx * (1.0 - fy) * tap(idx + 1)
        v += (1.0 - fx) * fy * tap(idx + mu)
        v += fx * fy * tap(idx + mu + 1)
        if self.store_renormalize:
            inv = dr.select(v.w > 0, dr.rcp(dr.maximum(v.w, 1e-30)), 0.0)
            v = mi.Vector4f(v.x * inv, v.y * inv, v.z * inv, v.w)
        return v

    def level_store_lookup(self, store, d_local, resolution, base):
        """:meth:`store_lookup` at a lane-varying level (``resolution`` ``mi.Int32``,
        ``base`` ``mi.UInt32``: the level's first stored texel in ``store``, the
        per-level :meth:`texel_store` layouts one after the other)."""
        return self.level_store_fetch(store, self.store_coords(d_local), resolution, base)

    def texel_xy(self, d_local):
        """Continuous level-0 texel coordinates ``mi.Point2f`` of ``d_local`` (unit) in
        the chart the lookup reads (column, row), for :meth:`texel_jacobian`."""
        raise NotImplementedError

    def texel_period(self):
        """Period of :meth:`texel_xy`'s x in texels (``None``: none); a difference
        across the seam is wrapped."""
        return None

    def footprint_bound_sq(self, d_local, dd_x, dd_y):
        """An upper bound of the square of the footprint's major axis ``s1`` (level-0
        texels; :func:`mirrorenv.forms.pyramid.footprint`) that is cheaper than
        :meth:`texel_jacobian`, for the filtered lookups' magnified fast path
        (:meth:`mirrorenv.forms.pyramid.Pyramid.store_lookup_magnified`); ``None``
        (this default): the form has none."""
        return None

    def texel_jacobian(self, d_local, dd_x, dd_y):
        """The footprint in level-0 texels: ``(J_x, J_y)``, ``mi.Vector2f`` each, the
        change of :meth:`texel_xy` along the direction differentials ``dd_x``,
        ``dd_y`` (``mi.Vector3f``, local frame, per pixel). This default: central
        differences over 1e-3 rad along each differential (the chart is smooth
        there; truncation O(1e-6) relative, float32 rounding about 1e-4), then
        scaled back; zero differentials give exactly zero."""
        import drjit as dr
        import mitsuba as mi
        period = self.texel_period()
        out = []
        for dd in (dd_x, dd_y):
            m = dr.norm(dd)
            h = dr.select(m > 0, 1e-3 / dr.maximum(m, 1e-30), 0.0)
            p = self.texel_xy(dr.normalize(d_local + h * dd))
            q = self.texel_xy(dr.normalize(d_local - h * dd))
            dx, dy = p.x - q.x, p.y - q.y
            if period is not None:
                dx = dx - period * dr.round(dx / period)
            s = dr.select(m > 0, 0.5 / dr.maximum(h, 1e-30), 0.0)
            out.append(mi.Vector2f(dx * s, dy * s))
        return out[0], out[1]

    # -- Dr.Jit: the emitter's texel store (a faster layout of the same lookup) ----------
    def texel_store(self, values, channels: int):
        """The texels laid out for :meth:`store_lookup`: a flat ``mi.Float`` with 4
        floats per stored texel, ``(v_0 .. v_{channels-1}, 0.., w)`` where ``w`` is 1 for a
        texel that stands for a direction and 0 otherwise (the values premultiplied by
        it). ``values``: flat ``mi.Float``, ``channels`` per texel of ``grid``
        (``channels <= 3``); differentiable. This default stores the grid itself;
        forms override it with a padded layout whose four bilinear taps are always a
        2 x 2 block (no fold or mask logic per lookup)."""
        import drjit as dr
        import mitsuba as mi
        t = self.texel_count
        texel = dr.arange(mi.UInt32, t)
        w = mi.Float(self.valid().ravel().astype(np.float32))
        cols = [dr.gather(mi.Float, values, texel * channels + c) * w for c in range(channels)]
        cols += [mi.Float(0.0) + dr.zeros(mi.Float, t)] * (3 - channels) + [w]
        return dr.ravel(mi.Vector4f(*cols))

    def store_lookup(self, store, d_local, active=True):
        """The emitter's bilinear lookup (:meth:`lookup_taps`, identical values) read
        from :meth:`texel_store`'s layout: ``mi.Vector4f`` whose first components are
        the interpolated values (normalized by the interpolated validity weight where
        ``partial_texels``) and whose last is that weight."""
        import drjit as dr
        import mitsuba as mi
        v = dr.zeros(mi.Vector4f)
        for idx, w in self.lookup_taps(d_local):
            v += w * dr.gather(mi.Vector4f, store, idx, active & (w > 0))
        return v

    # -- Dr.Jit: the emitter's sampling distribution ----------------------------------------
    def sampling_pmf(self, lookup_luminance):
        """Unnormalized probability of every sampling cell (flat ``mi.Float``, one per
        cell of :meth:`sample`'s grid), from ``lookup_luminance(d_local) -> mi.Float``
        (the emitter's own bilinear lookup, so every direction where ``eval`` is
        positive gets a positive pdf). Detached."""
        raise NotImplementedError

    def sample(self, distr, sample, active):
        """A local direction from the cell distribution ``distr``
        (``mi.DiscreteDistribution`` over :meth:`sampling_pmf`): ``(d_local, uv)``."""
        raise NotImplementedError

    def pdf(self, distr, d_local, active):
        """Solid-angle density of :meth:`sample` at local direction ``d_local``."""
        raise NotImplementedError

    # -- storage ------------------------------------------------------------------------
    @classmethod
    def read(cls, path, param: str = "filename", **options) -> np.ndarray:
        """Texels read from ``path`` (float32 linear, validated)."""
        return cls.validate(read_image(path, param), param, path)

    def write(self, path, rgba: np.ndarray):
        """Write ``rgba`` (``grid + (C,)``) to ``path``; returns the path written."""
        return write_image(path, rgba)

    def describe(self) -> str:
        return f"{self.name} {'x'.join(map(str, self.grid))}"

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.resolution})"
