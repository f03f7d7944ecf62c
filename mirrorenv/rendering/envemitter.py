"""The one environment-emitter base of mirrorenv's Python emitters (``cubemap``,
``spheremap``, and any later form's emitter), and the one place that hands scene
bounds to them (:func:`attach_scene_bounds`).

A Mitsuba base class cannot take a Python mixin, but a Python subclass of
``mi.Emitter`` can itself be subclassed. :func:`environment_emitter` builds that class
for the active variant (``mi.Emitter`` of ``llvm_ad_rgb`` is not that of
``llvm_ad_spectral``) and caches it per variant; a plugin file, imported per variant
by :mod:`mirrorenv.rendering.registry`, subclasses it::

    class CubeMapEmitter(envemitter.environment_emitter()):
        FORM = "cube"                    # a mirrorenv.forms registry name

The base owns everything that does not depend on the form: the properties
(``filename``/``data``/``scale``/``to_world``, read through :mod:`mirrorenv.rendering.props`),
validation, the texel store per colour mode, the sampling distribution,
``traverse``/``parameters_changed(keys)`` (rebuilding only what the keys changed),
the scene's bounding sphere, and every query (``eval``, ``eval_direction``,
``sample_direction``, ``pdf_direction``, ``sample_ray``, ``sample_wavelengths``). The
form (:mod:`mirrorenv.forms`) supplies the lookup taps, the sampling cells and their
pdf; a plugin supplies only ``FORM``, its docstring and, where it has them, its own
file-reading options (:meth:`_read_options`, :meth:`_form_options`).

Colour modes. ``data`` is always RGB (``grid + (3,)``, the traversed, differentiable
parameter). What a lookup gathers follows stock ``envmap`` exactly: RGB variants the
RGB texels; monochrome variants their luminance (linear, so bilinear filtering
commutes with it); spectral variants, per texel, the coefficients of Jakob and
Hanika's sRGB spectral upsampling model [Jakob and Hanika 2019] of the colour scaled
so that its largest component is 1/2, and that scale: a lookup evaluates the model at
each of the four taps, interpolates the spectra and the scales separately, multiplies
them and the D65 illuminant (``envmap``'s ``eval_spectrum``). Spectral coefficients are
fitted on the host (Mitsuba's ``srgb_model_fetch``, as ``envmap`` does), so spectral
texels are not differentiable; RGB and monochrome ones are.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import forms
from ..forms import pyramid
from ..runtime.errors import MirrorenvError, shown
from .props import props_bool, props_float, props_int, props_string

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: Bounding-sphere radius assumed before :func:`attach_scene_bounds` is called.
FALLBACK_RADIUS = 1e5

_BASES: dict[str, type] = {}


# ------------------------------------------------------------------------------------
# Helpers (no variant state)
# ------------------------------------------------------------------------------------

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


def check_scale(value, param: str = "scale") -> float:
    """A positive, finite radiance scale; errors name ``param``."""
    try:
        s = float(value)
    except (TypeError, ValueError):
        raise MirrorenvError(f"{param}: must be a number, got {shown(value)}") from None
    if not np.isfinite(s) or s <= 0:
        raise MirrorenvError(f"{param}: must be positive and finite, got {s:g}")
    return s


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


def attach_scene_bounds(scene):
    """THE place that hands a scene's bounds to mirrorenv's environment emitters;
    returns ``scene``.

    Mitsuba calls ``set_scene`` only on C++ emitters, so Python environment emitters
    cannot learn the scene's bounding sphere by themselves (they need it for
    shadow-ray end points and ``sample_ray`` origins). Every scene loaded through
    :func:`mirrorenv.load_scene` gets this call (``mirrorenv.rendering.renderer.attach_scene_bounds``
    is this function); call it again after moving geometry. Scenes loaded with
    ``mi.load_*`` directly fall back to a sphere of radius 1e5 around the origin.
    Integrators never call it (they do not mutate the scene while rendering)."""
    for emitter in scene.emitters():
        if hasattr(emitter, "set_scene_bounds"):
            emitter.set_scene_bounds(scene)
    return scene


def environment_emitter() -> type:
    """The environment-emitter base class for the active variant (cached)."""
    import mitsuba as mi
    variant = mi.variant()
    if variant is None:
        raise RuntimeError("environment_emitter(): no Mitsuba variant is set")
    cls = _BASES.get(variant)
    if cls is None:
        cls = _BASES[variant] = _make_base()
    return cls


# ------------------------------------------------------------------------------------
# The base class, built per variant
# ------------------------------------------------------------------------------------

def _make_base() -> type:
    import drjit as dr
    import mitsuba as mi

    spectral, mono = mi.is_spectral, mi.is_monochromatic

    class EnvironmentEmitter(mi.Emitter):
        """Infinite emitter of the form ``FORM``; see :mod:`mirrorenv.rendering.envemitter`."""

        #: The form's registry name (:func:`mirrorenv.forms.get`), set by the plugin.
        FORM = ""
        #: The plugin's name where it is not the form's ``plugin`` (for messages).
        PLUGIN = ""

        def __init__(self, props):
            super().__init__(props)
            self.m_flags = mi.EmitterFlags.Infinite | mi.EmitterFlags.SpatiallyVarying
            form_type = forms.form_class(self.FORM)
            self._plugin = self.PLUGIN or form_type.plugin
            # (Scalar and polarized variants never get here: mirrorenv.rendering.registry refuses
            # them by the plugin's name, registry.unserved_reason.)
            has_file, has_data = "filename" in props, "data" in props
            if has_file == has_data:
                raise MirrorenvError(f"{self._plugin}: give exactly one of 'filename' or 'data'")
            options = self._read_options(props, has_file)
            if has_file:
                name = props_string(props, "filename", None)
                texels = form_type.read(resolve_filename(name), param="filename", **options)
                param = f"filename '{name}'"
            else:
                texels = tensor_array(props.get("data"), "data")
                param = "data"
            texels = as_rgb(form_type.validate(texels, param))
            self._form_kwargs = self._form_options(props)
            self.data = mi.TensorXf(texels)
            scale = props_float(props, "scale", 1.0)
            self.scale = mi.Float(check_scale(scale))
            self.to_world = self.world_transform()
            self._center = mi.ScalarPoint3f(0.0)
            self._radius = FALLBACK_RADIUS
            self._bounds_set = False
            self._d65 = mi.Texture.D65(1.0) if spectral else None
            # Filtered lookups (eval_footprint): the mip pyramid and its taps
            self._mipmap = props_bool(props, "mipmap", True)
            self._anisotropy = props_int(props, "anisotropy", pyramid.ANISOTROPY,
                                         minimum=1, maximum=64)
            self._pyramid = None
            self.form = None
            self._rebuild({"data", "scale", "to_world"})

        # ---------------------------------------------------------- plugin hooks

        def _read_options(self, props, has_file: bool) -> dict:
            """Keyword options of the form's ``read`` (from ``props``)."""
            return {}

        def _form_options(self, props) -> dict:
            """Keyword options of the form (``forms.get``) from ``props``."""
            return {}

        # ---------------------------------------------------------------- set-up

        def _rebuild(self, keys):
            """Validate and rebuild what ``keys`` (names among ``data``, ``scale``,
            ``to_world``) change; texels never leave the device unless they are bad
            (for the message) or the variant is spectral (model fit, as ``envmap``)."""
            if "scale" in keys:
                check_scale(dr.slice(self.scale) if dr.width(self.scale) == 1 else float("nan"))
            if "to_world" in keys:
                check_rotation(self.to_world)
                self._to_local = self.to_world.inverse()
                m = np.array(self.to_world.matrix, dtype=np.float64).reshape(4, 4)[:3, :3]
                self._identity = bool(np.array_equal(m, np.eye(3)))   # skip the transform
            if "data" in keys:
                self._rebuild_texels()

        def _rebuild_texels(self):
            shape = tuple(self.data.shape)
            form_type = forms.form_class(self.FORM)
            if len(shape) != form_type.rank or shape[-1] != 3 \
                    or form_type.resolution_of(shape) is None:
                raise MirrorenvError(f"data: {form_type.shape_error} with C = 3, got {shape}")
            ok, clamp = forms.base.texels_ok(self.data.array)
            if not ok:                       # bad texels: one host copy for the message
                forms.validate(self.FORM, np.array(dr.detach(self.data)), "data", channels=(3,))
            if self.form is None or self.form.grid != shape[:-1]:
                self.form = form_type(form_type.resolution_of(shape), **self._form_kwargs)
            rgb = self.data.array
            self._clamp = clamp                  # tolerated negatives: read as 0
            if clamp:
                rgb = dr.maximum(rgb, 0.0)
            if spectral:
                self._texels = self._spectral_texels(np.array(dr.detach(rgb)).reshape(-1, 3))
                store = self.form.texel_store(dr.detach(rgb), 3)
            elif mono:
                lum = mi.luminance(dr.unravel(mi.Color3f, dr.detach(rgb)))
                self._texels = self.form.texel_store(lum, 1)
                store = self.form.texel_store(dr.detach(rgb), 3)
            else:
                self._texels = store = self.form.texel_store(dr.detach(rgb), 3)
            if self._mipmap:
                self._build_pyramid(rgb)
            # The sampling distribution (detached, like envmap's), on the device.

            def luminance(d_local):
                v = self.form.store_lookup(store, d_local)
                return mi.luminance(mi.Color3f(v.x, v.y, v.z))
            self._distr = mi.DiscreteDistribution(self.form.sampling_pmf(luminance))

        def _build_pyramid(self, rgb):
            """Every mip level from ``rgb`` (the flat texels, not detached: the
            pyramid is a differentiable expression of ``data``); spectral variants
            fit the sRGB model to every texel of every level (as for level 0)."""
            if self._pyramid is None or self._pyramid.forms[0].grid != self.form.grid:
                self._pyramid = pyramid.Pyramid(self.form)
            pyr_rgb = self._pyramid.build(rgb, 3)
            self._pyr_store = None       # (the old store released before the new is built)
            # the fast layout for lookups without derivatives (as the point lookup's)
            self._pyr_store = self._pyramid.build_store(dr.detach(pyr_rgb)) \
                if not spectral else None
            if self._pyr_store is not None and not mono:
                # its level 0 is the point lookup's store, bit for bit: one copy
                self._texels = self._pyr_store
            if spectral:
                self._pyr_spec = self._spectral_texels(np.array(dr.detach(pyr_rgb)).reshape(-1, 3))
            # the RGB pyramid itself is kept only where lookups read it (derivatives,
            # forms without a padded store); pyramid_values() rebuilds it on demand
            keep = dr.grad_enabled(pyr_rgb) or (self._pyr_store is None and not spectral)
            self._pyr_rgb = pyr_rgb if keep else None

        def prepare_footprint(self):
            """Rebuild the pyramid from ``data`` itself when ``data`` carries
            gradients (:func:`mirrorenv.rendering.footprint.prepare`, called by the
            integrators before their loops): forward-mode derivatives then reach it."""
            if self._mipmap and dr.grad_enabled(self.data):
                self._build_pyramid(dr.maximum(self.data.array, 0.0) if self._clamp
                                    else self.data.array)

        def pyramid_values(self):
            """The flat RGB texels of every mip level (:class:`mirrorenv.forms.pyramid.Pyramid`
            layout), rebuilt from ``data`` when not kept."""
            if self._pyr_rgb is None:
                rgb = dr.maximum(self.data.array, 0.0) if self._clamp else self.data.array
                return self._pyramid.build(rgb, 3)
            return self._pyr_rgb

        @staticmethod
        def _spectral_texels(rgb: np.ndarray):
            """Per texel ``(c0, c1, c2, scale)``: ``envmap``'s spectral texel."""
            fetch, C3 = mi.srgb_model_fetch, mi.ScalarColor3f
            scale = np.max(rgb, axis=1) * 2.0
            norm = rgb / np.maximum(scale, 1e-8)[:, None]
            out = np.empty((rgb.shape[0], 4), np.float32)
            for k, c in enumerate(norm.tolist()):
                out[k, :3] = tuple(fetch(C3(*c)))
            out[:, 3] = scale
            return mi.Float(out.ravel())

        def set_scene_bounds(self, bounds):
            """The scene's extent (``mi.Scene``, ``ScalarBoundingBox3f`` or
            ``ScalarBoundingSphere3f``), as Mitsuba's ``set_scene`` gives C++ emitters:
            shadow rays end and ``sample_ray`` starts outside this sphere. Called by
            :func:`mirrorenv.rendering.envemitter.attach_scene_bounds`."""
            self._center, self._radius = bounding_sphere(bounds)
            self._bounds_set = True

        def traverse(self, callback):
            callback.put("data", self.data, mi.ParamFlags.Differentiable)
            callback.put("scale", self.scale, mi.ParamFlags.NonDifferentiable)
            callback.put("to_world", self.to_world, mi.ParamFlags.NonDifferentiable)

        def parameters_changed(self, keys):
            self._rebuild(set(keys) if keys else {"data", "scale", "to_world"})

        # ---------------------------------------------------------------- lookups

        def _local(self, d_world):
            return mi.Vector3f(d_world) if self._identity else self._to_local @ d_world

        @staticmethod
        def _srgb_taps(store, taps, wavelengths, active):
            """Spectral variants: the weighted sum over ``taps`` (``(index, weight)``
            pairs) of the spectra of ``store``'s 4-float texels (sRGB model
            coefficients and a scale, :meth:`_spectral_texels`), as ``(spectrum,
            scale)``."""
            s = dr.zeros(mi.UnpolarizedSpectrum)
            f = mi.Float(0.0)
            for idx, w in taps:
                c = dr.gather(mi.Vector4f, store, idx, active & (w > 0))
                s += w * mi.srgb_model_eval(mi.Vector3f(c.x, c.y, c.z), wavelengths)
                f += w * c.w
            return s, f

        def _radiance(self, d_world, wavelengths, active, whitepoint=True):
            """Radiance (``mi.UnpolarizedSpectrum``) arriving along ``-d_world``."""
            d_local = self._local(d_world)
            if spectral:
                s, f = self._srgb_taps(self._texels, self.form.lookup_taps(d_local),
                                       wavelengths, active)
                value = s * (f * self.scale)
                if whitepoint:
                    si = dr.zeros(mi.SurfaceInteraction3f)
                    si.wavelengths = wavelengths
                    value *= self._d65.eval(si, active)
            elif dr.grad_enabled(self.data):
                # Derivatives wanted: gather straight from the parameter (the same
                # taps). Texels derived from it (the store) lose gradients in Dr.Jit
                # 1.5's reverse mode through mirror's symbolic loop (an IOR fit
                # diverged), so the store serves only lookups without derivatives.
                rgb = dr.maximum(self.data.array, 0.0) if self._clamp else self.data.array
                value = mi.Color3f(0.0)
                for idx, w in self.form.lookup_taps(d_local):
                    value += w * dr.gather(mi.Color3f, rgb, idx, active & (w > 0))
                value = (mi.UnpolarizedSpectrum(mi.luminance(value)) if mono else value) * self.scale
            else:
                # RGB and mono: the form's texel store (the same bilinear lookup, its
                # four taps one 2 x 2 block of 4-float texels: one packet gather each)
                v = self.form.store_lookup(self._texels, d_local, active)
                if mono:
                    value = mi.UnpolarizedSpectrum(v.x * self.scale)
                else:
                    value = mi.Color3f(v.x, v.y, v.z) * self.scale
            return dr.select(active, value, 0.0)

        def eval_footprint(self, d_world, dd_dx, dd_dy, active=True, wavelengths=None):
            """The radiance ``eval`` gives for a ray leaving the scene along
            ``d_world`` (world frame, unit), filtered over the footprint spanned by the
            direction differentials ``dd_dx``, ``dd_dy`` (world frame, the change of
            the unit direction per pixel step, already scaled for spp):
            :mod:`mirrorenv.forms.pyramid`'s grid of trilinear taps (at most
            ``anisotropy`` along the footprint's major axis, 2 across a minified minor
            axis) at the level of its spacing (:func:`~mirrorenv.forms.pyramid.footprint_count`).
            Lanes with both differentials zero (and every lane with ``mipmap=false``)
            get exactly the point lookup of ``eval``. ``wavelengths``: spectral
            variants only (the ray's). Differentiable in ``data`` (through the
            pyramid) in RGB and monochrome variants. Returns ``mi.Spectrum``."""
            if spectral and wavelengths is None:
                raise MirrorenvError(f"{self._plugin}: eval_footprint needs the wavelengths "
                                     f"in spectral variants")
            if not self._mipmap:
                return self._radiance(d_world, wavelengths, active)
            dd_dx, dd_dy = mi.Vector3f(dd_dx), mi.Vector3f(dd_dy)
            zero = dr.all((dd_dx == 0) & (dd_dy == 0))
            if dr.grad_enabled(self.data) and (self._pyr_rgb is None
                                               or not dr.grad_enabled(self._pyr_rgb)):
                # gradients enabled after the last parameters_changed: rebuild from
                # the parameter itself (outside symbolic loops only)
                self._build_pyramid(dr.maximum(self.data.array, 0.0) if self._clamp
                                    else self.data.array)
            if self._pyr_store is not None and (self._pyr_rgb is None
                                                or not dr.grad_enabled(self._pyr_rgb)):
                taps = None              # the padded per-level store: 2 x 2 block reads
            else:                        # derivatives wanted: taps into the pyramid itself
                taps = self._pyramid.footprint_taps(self._local(d_world), self._local(dd_dx),
                                                    self._local(dd_dy), self._anisotropy)
            if taps is None and not mono:
                # RGB: the store's level 0 is the point lookup's store, and lanes with
                # zero differentials read it with one tap of weight 1: the point
                # lookup's bits without a second lookup (a fifth of the cost)
                rgb = self._pyramid.store_lookup_magnified(
                    self._pyr_store, self._local(d_world), self._local(dd_dx),
                    self._local(dd_dy), self._anisotropy, active=active)
                return dr.select(active, rgb * self.scale, 0.0)
            point = self._radiance(d_world, wavelengths, active)
            on = active & ~zero
            if spectral:
                s, f = self._srgb_taps(self._pyr_spec, taps, wavelengths, on)
                si = dr.zeros(mi.SurfaceInteraction3f)
                si.wavelengths = wavelengths
                value = s * (f * self.scale) * self._d65.eval(si, on)
            else:
                if taps is None:
                    rgb = self._pyramid.store_footprint_lookup(
                        self._pyr_store, self._local(d_world), self._local(dd_dx),
                        self._local(dd_dy), self._anisotropy, active=on)
                else:
                    rgb = mi.Color3f(0.0)
                    for idx, w in taps:
                        rgb += w * dr.gather(mi.Color3f, self._pyr_rgb, idx, on & (w > 0))
                value = (mi.UnpolarizedSpectrum(mi.luminance(rgb)) if mono else rgb) * self.scale
            return dr.select(zero, point, dr.select(active, value, 0.0))

        def eval(self, si, active=True):
            return self._radiance(-si.wi, si.wavelengths, active)

        def eval_direction(self, it, ds, active=True):
            return self._radiance(ds.d, it.wavelengths, active)

        def pdf_direction(self, it, ds, active=True):
            return self.form.pdf(self._distr, self._local(ds.d), active)

        def _sample_world(self, sample, active):
            """``(d_world, pdf_omega, active, uv)`` from the form's cells."""
            d_local, uv = self.form.sample(self._distr, sample, active)
            d_world = dr.normalize(d_local if self._identity else self.to_world @ d_local)
            # pdf from d_world by the very code of pdf_direction: a sample that
            # rounding puts across a cell edge stays consistent with eval/pdf.
            pdf = self.form.pdf(self._distr, self._local(d_world), active)
            return d_world, pdf, active & (pdf > 0), uv

        def sample_direction(self, it, sample, active=True):
            d, pdf, active, uv = self._sample_world(sample, active)
            value = self._radiance(d, it.wavelengths, active)
            # The end point lies beyond the bounding sphere (twice its radius, or
            # twice the reference point's distance from its centre).
            radius = dr.maximum(self._radius, dr.norm(it.p - self._center))
            dist = 2.0 * radius
            ds = dr.zeros(mi.DirectionSample3f)
            ds.p = dr.fma(d, dist, it.p)
            ds.n = -d
            ds.uv = uv
            ds.time = it.time
            ds.pdf = pdf
            ds.delta = False
            ds.emitter = mi.EmitterPtr(self)
            ds.d = d
            ds.dist = dist
            return ds, dr.select(active, value / dr.maximum(pdf, 1e-30), 0.0)

        def sample_wavelengths(self, si, sample, active=True):
            # Spectral: wavelengths from D65, weight = D65 weight x radiance without
            # the white point (envmap's). RGB/mono: no wavelengths.
            if spectral:
                wavelengths, weight = self._d65.sample_spectrum(si, mi.sample_shifted(sample),
                                                                active)
                return wavelengths, weight * self._radiance(-si.wi, wavelengths, active, False)
            return dr.zeros(mi.Color0f), self._radiance(-si.wi, si.wavelengths, active)

        def sample_ray(self, time, sample1, sample2, sample3, active=True):
            # As stock envmap: the direction from the distribution (sample3), the
            # origin uniform on the disk of the bounding sphere's radius facing it
            # (sample2); weight = radiance x disk area / pdf.
            d, pdf, active, uv = self._sample_world(sample3, active)
            d_in = -d
            offset = mi.warp.square_to_uniform_disk_concentric(sample2)
            r = self._radius
            origin = self._center + (mi.Frame3f(d_in).to_world(
                mi.Vector3f(offset.x, offset.y, 0.0)) - d_in) * r
            si = dr.zeros(mi.SurfaceInteraction3f)
            si.wi = d_in                      # radiance arriving along d_in: from -d_in
            si.time = time
            wavelengths, weight = self.sample_wavelengths(si, sample1, active)
            weight = dr.select(active, weight * (dr.pi * r * r) / dr.maximum(pdf, 1e-30), 0.0)
            return mi.Ray3f(origin, d_in, time, wavelengths), weight

        def sample_position(self, time, sample, active=True):
            # An environment has no position to sample (ptracer traces this masked off).
            return dr.zeros(mi.PositionSample3f), mi.Float(0.0)

        def pdf_position(self, ps, active=True):
            return mi.Float(0.0)

        def bbox(self):
            return mi.ScalarBoundingBox3f()

        def to_string(self):
            extra = "".join(f"  {k} = {v},\n" for k, v in self._form_kwargs.items())
            return (f"{type(self).__name__}[\n  form = {self.form.name},\n"
                    f"  resolution = {' x '.join(map(str, self.form.grid))},\n{extra}"
                    f"  scale = {dr.slice(self.scale)},\n"
                    f"  bounding sphere = {'set' if self._bounds_set else 'fallback'}"
                    f" (center {list(self._center)}, radius {self._radius:g})\n]")

    return EnvironmentEmitter

