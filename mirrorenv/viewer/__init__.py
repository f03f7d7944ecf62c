"""The interactive viewer: ``mirrorenv view SCENE`` (a page in the browser) and
:func:`view` (a Jupyter widget), both driving one renderer core
(:class:`mirrorenv.viewer.core.ViewerCore`) through :class:`mirrorenv.viewer.session.Session`.
"""

from __future__ import annotations

from .core import FORMS, RENDERERS, ViewerCore  # noqa: F401  (re-exported)
from .widget import widget_class

__all__ = ["FORMS", "RENDERERS", "ViewerCore", "view"]


def view(scene, **kwargs):
    """An interactive view of ``scene`` in Jupyter: returns an ``anywidget`` widget
    (:class:`mirrorenv.viewer.widget.ViewerWidget`; keywords as
    :class:`~mirrorenv.viewer.core.ViewerCore`). Needs ``pip install "mirrorenv[viewer]"``."""
    return widget_class()(scene, **kwargs)
