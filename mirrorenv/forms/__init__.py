"""Environment-map forms as types: :class:`LatLong`, :class:`Cube`, :class:`Sphere`.

A *form* is one way of storing an environment as texels (the word is used for nothing
else; *layout* means only how a cube's faces are arranged on disk, see
:mod:`mirrorenv.io.cubelayouts`). :func:`get` is the only place where a form's name string
maps to code:

>>> from mirrorenv import forms
>>> cube = forms.get("cube", 64)             # six 64 x 64 faces
>>> cube.grid, cube.plugin                    # ((6, 64, 64), 'cubemap')
>>> omega = cube.solid_angles()               # (6, 64, 64) sr, sums to 4 pi
>>> taps = cube.lookup_taps(d_local)          # the cubemap emitter's bilinear lookup
>>> texels = forms.validate("cube", a)        # shape + the one negative-texel policy

=========  ============  =================  ===========================================
name       class         emitter plugin     grid (resolution r)
=========  ============  =================  ===========================================
latlong    LatLong       envmap (stock)     (r, 2r), Mitsuba's equirectangular map
cube       Cube          cubemap            (6, r, r), OpenGL faces +x -x +y -y +z -z
sphere     Sphere        spheremap          (r, r), OpenGL GL_SPHERE_MAP mirror ball
angular    Angular       angularmap         (r, r), Debevec's angular map (light probe)
cylinder   Cylinder      cylindermap        (r, 3r), Blinn's cylindrical panorama
=========  ============  =================  ===========================================

Every form also has a mip pyramid and footprint-filtered lookups
(:mod:`mirrorenv.forms.pyramid`; the emitters' ``eval_footprint``); the lat-long form's
emitter with them is ``latlongmap`` (``envmap``'s lookup).

What each offers (:class:`~mirrorenv.forms.base.Form`): ``grid``, ``validate`` (one
negative-texel policy, :data:`~mirrorenv.io.texels.NEGATIVE_TOLERANCE`),
``directions``/``solid_angles``/``valid``/``neighbours`` (NumPy), the Dr.Jit hooks
``lookup_taps``, ``subtexel_directions`` and the emitter's sampling distribution
(``sampling_pmf``, ``sample``, ``pdf``), ``read``/``write``, ``emitter_dict``/``to_data``.

Adding a form (the extension point). Write ``mirrorenv/forms/NAME.py`` with a
:class:`~mirrorenv.forms.base.Form` subclass (its mapping and Jacobian go into
:mod:`mirrorenv.forms.mapping`), decorate it with :func:`register` and import it below
(:mod:`mirrorenv.forms.angular`, Debevec's angular map, is such a form: a
:class:`Sphere` subclass with its own radial law, Jacobian and sampling). :mod:`mirrorenv.tools.convert` and the emitter base
(:mod:`mirrorenv.rendering.envemitter`) then serve it; its emitter plugin is a file in
``plugins/emitters/`` that subclasses ``envemitter.environment_emitter()`` with
``FORM = "NAME"``.
"""

from __future__ import annotations

import numpy as np

from ..io.texels import NEGATIVE_TOLERANCE
from ..runtime.errors import MirrorenvError
from .base import Form

_REGISTRY: dict[str, type] = {}


def register(cls: type) -> type:
    """Class decorator: make ``cls`` (a :class:`Form` subclass) available by
    ``cls.name`` to :func:`get`."""
    _REGISTRY[cls.name] = cls
    return cls


def names() -> tuple[str, ...]:
    """The registered form names, in registration order."""
    return tuple(_REGISTRY)


def filtered_emitter(name: str) -> str:
    """The emitter plugin type that draws form ``name`` with footprint-filtered lookups
    (``eval_footprint``): the form's own emitter, except for the lat-long form, whose
    stock ``envmap`` has none: ``latlongmap`` (``envmap``'s lookup with a pyramid)."""
    return "latlongmap" if name == "latlong" else form_class(name).plugin


def emitter_types() -> tuple[str, ...]:
    """The emitter plugin types that draw an environment (what replacing a scene's
    environment must remove): every form's emitter (``envmap``, ``cubemap``,
    ``spheremap``, ``angularmap``, ``cylindermap``, ...), the filtered ones
    (:func:`filtered_emitter`: ``latlongmap``) and Mitsuba's other infinite emitters
    (``constant``, ``sunsky``)."""
    plugins = [form_class(name).plugin for name in names()]
    plugins += [p for p in map(filtered_emitter, names()) if p not in plugins]
    return tuple(plugins) + ("constant", "sunsky")


def form_class(name: str, param: str = "form") -> type:
    """The :class:`Form` subclass registered as ``name``."""
    cls = _REGISTRY.get(name) if isinstance(name, str) else None
    if cls is None:
        raise MirrorenvError(f"{param}: unknown form {name!r}; "
                             f"use one of {', '.join(_REGISTRY)}")
    return cls


def get(name: str, resolution: int, **options) -> Form:
    """The form ``name`` (``"latlong"``, ``"cube"``, ``"sphere"``, ...) at
    ``resolution`` (lat-long: H; cube, sphere: N). ``options``: form-specific
    (``orientation`` for ``sphere``); an option of another form is ignored, so that
    generic code can pass them to any form, an option no form has is an error."""
    cls = form_class(name)
    known = {o for c in _REGISTRY.values() for o in c.option_names}
    for key in options:
        if key not in known:
            raise MirrorenvError(f"{key}: not an option of any environment-map form "
                                 f"(options: {', '.join(sorted(known)) or 'none'})")
    return cls(resolution, **{k: v for k, v in options.items() if k in cls.option_names})


def validate(name: str, a, param: str = "data", path=None, channels=(1, 3, 4),
             negative_tolerance: float = NEGATIVE_TOLERANCE) -> np.ndarray:
    """``a`` checked as texels of form ``name`` (:meth:`Form.validate`)."""
    return form_class(name).validate(a, param, path, channels, negative_tolerance)


def of_array(name: str, a, **options) -> Form:
    """The form ``name`` at the resolution of array ``a`` (shape checked)."""
    return form_class(name).of_array(a, **options)


from .latlong import LatLong  # noqa: E402
from .cube import Cube  # noqa: E402
from .sphere import Sphere  # noqa: E402
from .angular import Angular  # noqa: E402
from .cylinder import Cylinder  # noqa: E402

for _cls in (LatLong, Cube, Sphere, Angular, Cylinder):
    register(_cls)

__all__ = ["Form", "LatLong", "Cube", "Sphere", "Angular", "Cylinder",
           "register", "names", "form_class", "get", "validate", "of_array"]
