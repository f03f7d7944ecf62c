"""Registration of the plugins under ``plugins/`` with Mitsuba.

Plugin classes derive from variant-specific Mitsuba base classes (``mi.Emitter`` of
``llvm_ad_rgb`` is not that of ``cuda_ad_rgb``), so each plugin file is imported once
*per variant*, after that variant is set, under a module name that contains the
variant. Every plugin file defines ``register()``, which calls
``mi.register_emitter``/``register_integrator``/``register_bsdf`` for its classes.
"""

from __future__ import annotations

import importlib.util
import sys
import threading
import warnings
from contextlib import contextmanager
from pathlib import Path
import importlib

import mirrorenv.plugins
from ..data import add_search_paths
from ..runtime.errors import MirrorenvError, one_line
from ..runtime.llvm import check_llvm

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

DEFAULT_VARIANT = "llvm_ad_rgb"
KINDS = ("emitters", "bsdfs", "integrators")

_registered: dict[str, dict[str, object]] = {}   # variant -> {"kind/stem": module}
_ad_base_of: dict[str, type] = {}   # variant -> the ADIntegrator its integrator plugins derive from
#: Plugin files that failed to import or register, per variant: {"kind/stem": error}.
failed: dict[str, dict[str, str]] = {}
#: Plugins that do not serve a variant, per variant: {"kind/stem": reason}; their
#: names are registered to raise a one-line ``MirrorenvError`` (:func:`unserved_reason`).
refused: dict[str, dict[str, str]] = {}


def plugins_dir() -> Path:
    """Folder holding the plugin files (the repository's ``plugins/``)."""
    return Path(next(iter(mirrorenv.plugins.__path__)))


def plugin_files() -> list[Path]:
    """Every plugin file, grouped by kind in the order emitters, bsdfs, integrators."""
    root = plugins_dir()
    return [p for kind in KINDS for p in sorted((root / kind).glob("*.py")) if p.name != "__init__.py"]


def set_variant(variant: str | None = None) -> str:
    """Set ``variant`` (default: keep the active one, else ``llvm_ad_rgb``) after the
    LLVM check, and register the plugins for it. Returns the active variant."""
    import mitsuba as mi
    if variant is None:
        variant = mi.variant() or DEFAULT_VARIANT
    if variant not in mi.variants():
        raise MirrorenvError(f"variant: unknown Mitsuba variant {variant!r}; "
                             f"available: {', '.join(mi.variants())}")
    if variant.startswith("llvm"):
        check_llvm()
    if variant.startswith("cuda"):
        import drjit as dr
        if not dr.has_backend(dr.JitBackend.CUDA):
            raise MirrorenvError(f"variant {variant!r}: no CUDA device or driver was found; "
                                 f"use an llvm_* variant (default {DEFAULT_VARIANT})")
    if mi.variant() != variant:
        mi.set_variant(variant)
    register()
    return variant


def register() -> list[str]:
    """Register every plugin for the active Mitsuba variant (idempotent).

    Call again after switching variants with ``mi.set_variant``. Raises if no variant
    is set: plugin files cannot be imported before one is.
    """
    import mitsuba as mi
    variant = mi.variant()
    if variant is None:
        raise RuntimeError("mirrorenv.register(): no Mitsuba variant is set; "
                           "call mirrorenv.set_variant() or mi.set_variant() first")
    add_search_paths()     # scene files find the bundled HDRIs (hdri/NAME.exr) from anywhere
    done = _registered.setdefault(variant, {})
    errors = failed.setdefault(variant, {})
    ad_base = _refresh_mitsuba_ad(variant)
    if ad_base is not None and _ad_base_of.get(variant, ad_base) is not ad_base:
        # Mitsuba rebuilt its AD integrators since this variant's integrator plugins were
        # imported (a variant switch in between): import them again, so that they derive
        # from the ADIntegrator that mi.ad.common (and stock prb) now hold.
        for key in [k for k in done if k.startswith("integrators/")]:
            del done[key]
    if ad_base is not None:
        _ad_base_of[variant] = ad_base
    for path in plugin_files():
        key = f"{path.parent.name}/{path.stem}"
        if key in done:
            continue
        reason = unserved_reason(path.parent.name, path.stem, variant)
        if reason is not None:
            # Not imported at all (its module-level classes would derive from another
            # variant's bases); the plugin's name answers with one clean line instead
            # of Mitsuba's "unknown plugin" or a traceback from deep inside a render.
            if key not in refused.setdefault(variant, {}):
                _register_unserved(path.parent.name, path.stem, reason)
                refused[variant][key] = reason
            continue
        name = f"mirrorenv.plugins._{variant}.{path.parent.name}.{path.stem}"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
            with _remembering_constructors(mi):
                module.register()
        except Exception as e:
            # One broken plugin must not take the others down: it is reported here,
            # by a warning and by `mirrorenv doctor` (which then fails).
            del sys.modules[name]
            errors[key] = f"{type(e).__name__}: {e}"
            warnings.warn(f"mirrorenv: plugin {key} failed to register: {errors[key]}",
                          RuntimeWarning, stacklevel=2)
            continue
        errors.pop(key, None)
        done[key] = module
    return sorted(done)


# ------------------------------------------------------------------ variant checks
#: Plugin files that also serve the scalar variants (Python called per ray: slow,
#: but correct). The integrators and emitters are Dr.Jit wavefront code (symbolic
#: loops, ``ADIntegrator``, ``mi.TensorXf`` texels) and need a JIT variant.
SCALAR_SERVED = frozenset({"bsdfs/glass", "bsdfs/blinnphong"})
#: Plugin files that also serve the polarized variants (their weights are Mueller
#: matrices there); the others compute unpolarized radiance.
POLARIZED_SERVED = frozenset({"bsdfs/glass", "bsdfs/blinnphong"})


def unserved_reason(kind: str, stem: str, variant: str) -> str | None:
    """Why plugin ``<kind>/<stem>`` cannot serve ``variant`` (``None`` when it can):
    the text after ``"<stem>: "`` in the error its name raises there.

    Served: every plugin on the unpolarized JIT AD variants (``{llvm,cuda}_ad_{rgb,
    mono,spectral}``); the BSDFs on every variant (scalar: Python called per ray;
    polarized: Mueller-matrix weights, as stock ``dielectric``/``diffuse``). Not
    served: the emitters and integrators on scalar variants (Dr.Jit wavefront code)
    and on polarized ones (their radiance is unpolarized: a polarized variant's
    ``mi.Spectrum`` is a Mueller matrix whose Stokes frames they do not track).
    """
    if variant.endswith("_polarized") and f"{kind}/{stem}" not in POLARIZED_SERVED:
        return (f"needs an unpolarized variant (llvm_ad_rgb, llvm_ad_mono, llvm_ad_spectral "
                f"or their cuda_ad_* twins), got {variant}")
    jit_ad = variant.startswith(("llvm_ad_", "cuda_ad_"))
    if not jit_ad and f"{kind}/{stem}" not in SCALAR_SERVED:
        return f"needs a JIT variant (llvm_ad_* or cuda_ad_*), got {variant}"
    return None


def _register_unserved(kind: str, stem: str, reason: str) -> None:
    """Register plugin name ``stem`` so that creating it raises ``MirrorenvError``
    (remembered like any constructor's error, :func:`_remembering`, and marked as a
    refusal of the variant: the API shows it without the XML position)."""
    import mitsuba as mi
    message = f"{stem}: {reason}"

    def refuse(props):
        err = MirrorenvError(message)
        err.refused_variant = True
        raise err

    {"emitters": mi.register_emitter, "bsdfs": mi.register_bsdf,
     "integrators": mi.register_integrator}[kind](stem, _remembering(refuse))


def take_plugin_error(exc: BaseException):
    """The :class:`MirrorenvError` behind Mitsuba exception ``exc`` if a plugin
    refused the variant (its message appears in ``exc``'s text), else ``None``."""
    text = one_line(exc)
    with _constructor_errors_lock:
        for err in reversed(constructor_errors):
            if getattr(err, "refused_variant", False) and one_line(err) in text:
                return err
    return None


def _refresh_mitsuba_ad(variant: str):
    """Make ``mi.ad.common`` the module of the *active* variant before plugins are
    imported.

    Why: plugin files write ``import mitsuba.ad`` and derive from
    ``mi.ad.common.ADIntegrator``. ``import mitsuba.ad`` executes Mitsuba's
    ``python/ad`` package a second time under the name ``mitsuba.ad`` (a copy of
    ``mitsuba.python.ad``), whose ``integrators`` submodules are built once, for the
    variant active at that moment. ``mi.set_variant`` reloads only the original
    ``mitsuba.python.ad.integrators``, so in a second variant ``mi.ad.common`` still
    held the first variant's ``ADIntegrator``: the plugin's integrator derived from
    ``llvm_ad_rgb``'s ``Integrator``, the spectral ``Scene`` dropped it ("scene has no
    integrator") and ``mi.render`` failed ``assert isinstance(integrator,
    mi.Integrator)``. Here the copy's submodule attributes are pointed at the reloaded
    originals.
    """
    if not variant.startswith(("llvm_ad_", "cuda_ad_")):
        return None
    current = importlib.import_module("mitsuba.python.ad.integrators")
    import mitsuba.ad   # noqa: F401  (the copy the plugins read as mi.ad)
    copies = [sys.modules.get("mitsuba.ad"), sys.modules.get("mitsuba.ad.integrators")]
    for name, value in list(vars(current).items()):
        if isinstance(value, type(sys)) and value.__name__.startswith(current.__name__ + "."):
            for copy in copies:
                if copy is not None and copy is not current:
                    setattr(copy, name, value)
    return current.common.ADIntegrator


#: The latest :class:`~mirrorenv.runtime.errors.MirrorenvError` raised by plugin constructors
#: (newest last, a few kept). Mitsuba's parser turns a plugin's exception into a
#: ``RuntimeError`` whose text embeds a traceback; :func:`mirrorenv.rendering.renderer.load_scene`
#: finds the original here (the parser may construct plugins on worker threads, so
#: this is process-wide, matched by message) and re-raises it.
constructor_errors: list = []
_constructor_errors_lock = threading.Lock()


def _remembering(factory):

    def construct(props):
        try:
            return factory(props)
        except MirrorenvError as e:
            # A copy without traceback: the original's frames hold the half-built
            # plugin object, and a Python wrapper kept alive past its C++ object is
            # handed out again for a new object at the same address (it then lacks
            # the attributes its __init__ never set).
            copy = MirrorenvError(*e.args)
            copy.refused_variant = getattr(e, "refused_variant", False)
            with _constructor_errors_lock:
                constructor_errors.append(copy)
                del constructor_errors[:-8]
            raise
    return construct


@contextmanager
def _remembering_constructors(mi):
    """While a plugin file's ``register()`` runs, ``mi.register_*`` wrap the plugin's
    constructor with :func:`_remembering`."""
    names = ("register_emitter", "register_bsdf", "register_integrator")
    saved = {n: mi.__dict__[n] for n in names if n in mi.__dict__}
    for n, fn in saved.items():
        setattr(mi, n, lambda name, factory, _fn=fn: _fn(name, _remembering(factory)))
    try:
        yield
    finally:
        for n, fn in saved.items():
            setattr(mi, n, fn)


def plugin_module(kind: str, stem: str):
    """The module of plugin ``plugins/<kind>/<stem>.py`` imported for the active variant."""
    import mitsuba as mi
    register()
    return _registered[mi.variant()][f"{kind}/{stem}"]


# ------------------------------------------------------------------ variant switches
def _on_variant_change(old, new) -> None:
    """Mitsuba's variant callback: after ``mi.set_variant(new)`` the plugins are
    registered for ``new`` too, so that a scene naming ``mirror`` loads without
    ``mirrorenv.register()`` (otherwise Mitsuba's ``Plugin "mirror" not found``, with
    no hint). Failures stay where :func:`register` reports them (warnings, ``failed``,
    ``mirrorenv doctor``); the switch itself never fails because of mirrorenv."""
    if new is None or new == old:
        return
    try:
        register()
    except Exception:        # noqa: BLE001  (a variant switch must not fail here)
        pass


def watch_variant_switches() -> None:
    """Register :func:`_on_variant_change` with Mitsuba (once per process)."""
    import mitsuba as mi
    global _watching
    if not _watching:
        mi.detail.add_variant_callback(_on_variant_change)
        _watching = True


_watching = False
