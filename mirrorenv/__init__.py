"""mirrorenv: mirrors, refraction and environment maps as differentiable Mitsuba 3 plugins.

Importing the package registers every plugin under ``plugins/`` for the active Mitsuba
variant; when no variant is set yet it selects ``llvm_ad_rgb`` (after checking that
Dr.Jit's LLVM is usable). After ``mi.set_variant(...)`` to another variant, call
:func:`mirrorenv.register` (or use :func:`mirrorenv.set_variant`, which does both).

Layers, one folder each (a module imports only from its own layer or below;
``tests/test_layers.py`` checks it):

0. ``runtime/`` (``llvm``: the LLVM guard, ``startup``: Ctrl-C during imports,
   ``resources``: refusals before work, ``errors``) and ``data/`` (bundled HDRIs and
   scenes by name);
1. ``io/`` (``images``: image formats and atomic output, ``cubelayouts``: cube maps on
   disk), ``forms/`` (``mapping``: each direction <-> image mapping with its Jacobian;
   ``LatLong``, ``Cube``, ``Sphere``, ``Angular``; ``forms.get(name, resolution)``) and
   ``geometry/`` (``shapes``, ``teapot``);
2. ``rendering/`` (``registry``: plugin loading, ``props``, ``envemitter``: the
   environment-emitter base and scene bounds, ``lighting``, ``renderer``: scene loading
   and rendering, ``determinism``, ``tracing``, ``views``) and the plugins themselves;
3. ``tools/`` (``convert``, ``capture``, ``compare``, ``lecture``), ``fitting/``,
   ``raster/`` (OpenGL), ``batch/`` (Dask), ``viewer/`` (the interactive viewer);
4. ``commands/`` (one module per command), ``cli``, this package's top level.

Plugins. The top-level ``plugins/`` folder (``emitters/``, ``bsdfs/``,
``integrators/``, one plugin per file) is installed as the subpackage
``mirrorenv.plugins`` (``pyproject.toml``: ``package-dir``), so an installed mirrorenv
and a checkout find it the same way. Plugin classes derive from variant-specific
Mitsuba classes, so :mod:`mirrorenv.rendering.registry` imports each file once per variant,
after that variant is set, under ``mirrorenv.plugins._<variant>.<kind>.<name>``, and
calls its ``register()`` (``mi.register_emitter`` / ``register_bsdf`` /
``register_integrator``). Plugin files never import each other; what they share lives
in the library (layer 2 and below).
"""

from __future__ import annotations

__version__ = "0.1.0"

from .runtime import startup  # noqa: F401  (first: Ctrl-C while the command line starts)
from .runtime.llvm import LLVMError, check_llvm, select_llvm

select_llvm()  # before anything imports drjit
from .rendering.registry import DEFAULT_VARIANT, register, set_variant, watch_variant_switches
from .runtime.errors import MirrorenvError
from .rendering.renderer import load_scene, render, write_image, read_image
from . import data  # noqa: F401  (bundled HDRIs and scenes by name: mirrorenv.data.hdri("courtyard"))
from .viewer import view as _view


def view(scene, **kwargs):
    """An interactive view of ``scene`` in Jupyter (an ``anywidget`` widget driving the
    viewer's renderer core; ``mirrorenv view SCENE`` is the same in the browser).
    Keywords as :class:`mirrorenv.viewer.core.ViewerCore` (``width``, ``height``,
    ``renderer``, ``environment``, ``form``, ``rotation``, ``exposure``, ...)."""
    return _view(scene, **kwargs)

__all__ = ["__version__", "LLVMError", "MirrorenvError", "DEFAULT_VARIANT", "check_llvm",
           "register", "set_variant", "load_scene", "render", "write_image", "read_image", "view"]

#: Why the import-time registration did not happen (``None`` when it did). Importing
#: never raises for a bad LLVM, so that ``mirrorenv doctor`` can still report it;
#: :func:`set_variant` and :func:`render` raise the error instead.
import_error: Exception | None = None
try:
    set_variant()
    watch_variant_switches()     # mi.set_variant(...) later registers the plugins too
except LLVMError as e:
    import_error = e
