"""``mirrorenv.view(scene)``: the viewer as a Jupyter widget (``anywidget``), driving the
same renderer core and the same JavaScript as the web page (the transport is the
widget's comm instead of a WebSocket).

In a notebook whose widget state is not available (an executed notebook opened
elsewhere, ``nbconvert`` to HTML), the widget's representation carries a PNG of the
view as it is when displayed: the static fallback.
"""

from __future__ import annotations

import base64
import functools
import time

from ..runtime.errors import MirrorenvError
from .core import ViewerCore
from .server import STATIC_DIR
from .session import Session, encode

_ADAPTER = """
export default {
  render({ model, el }) {
    const listeners = [];
    model.on("msg:custom", (msg, buffers) => {
      const bytes = buffers && buffers.length ? new Uint8Array(buffers[0].buffer || buffers[0]) : null;
      for (const f of listeners) f(msg, bytes);
    });
    mount(el, { send(m) { model.send(m); }, listen(f) { listeners.push(f); } });
    model.send({ type: "status" });
    model.send({ type: "refresh" });
  },
};
"""


def _esm() -> str:
    return (STATIC_DIR / "viewer.js").read_text() + _ADAPTER


@functools.cache
def widget_class():
    """The :class:`ViewerWidget` class (an ``anywidget.AnyWidget``), made on first use:
    anywidget is an optional dependency (the ``viewer`` extra) and, with IPython and
    ipywidgets, ~0.5 s of start-up that no command but a notebook's needs."""
    try:
        import anywidget
    except ImportError:
        raise MirrorenvError('mirrorenv.view: needs anywidget (pip install "mirrorenv[viewer]")') from None

    class ViewerWidget(anywidget.AnyWidget):
        """The viewer in a notebook cell. ``scene`` and keywords as
        :class:`~mirrorenv.viewer.core.ViewerCore`; ``export_dir``: where "save this
        view" writes (default ``./mirrorenv-view``). Methods: :meth:`update`,
        :meth:`orbit` (the same as dragging), :meth:`snapshot` (the current view as an
        ``IPython.display.Image``), :meth:`close`."""

        _esm = _esm()

        def __init__(self, scene, *, export_dir=None, **kwargs):
            super().__init__()
            self._session = Session(lambda: ViewerCore(scene, **kwargs), self._publish, export_dir)
            self._session.start()
            self._session.wait_ready()            # a bad scene raises here, at once
            self.on_msg(self._on_msg)

        def _publish(self, header, data):
            try:
                self.send(header, [data] if data is not None else None)
            except Exception:                     # the comm is closed: nothing to show
                pass

        def _on_msg(self, _widget, content, _buffers):
            self._session.submit(content)

        def update(self, **settings) -> None:
            """Change settings (:meth:`ViewerCore.update`), as the controls do."""
            self._session.submit({"type": "set", "settings": settings})

        def orbit(self, d_yaw: float, d_pitch: float = 0.0) -> None:
            self._session.submit({"type": "orbit", "dx": d_yaw, "dy": d_pitch})

        def frame(self, timeout: float = 120.0):
            """Wait until the view is final (or ``timeout`` s) and return its
            :class:`~mirrorenv.viewer.core.Frame`."""
            t_end = time.monotonic() + timeout
            time.sleep(0.05)                       # let queued messages reach the core
            while time.monotonic() < t_end:
                f = self._session.last_frame
                core = getattr(self._session, "core", None)
                if f is not None and core is not None and f.final and f.version == core.version \
                        and not self._session._queue:
                    return f
                time.sleep(0.05)
            if self._session.last_frame is None:
                raise MirrorenvError("viewer: no frame rendered in time")
            return self._session.last_frame

        def snapshot(self, timeout: float = 120.0):
            """The current view (once final) as an ``IPython.display.Image`` (PNG)."""
            from IPython.display import Image    # optional: notebooks
            return Image(data=encode(self.frame(timeout).pixels, "image/png"), format="png")

        def _repr_mimebundle_(self, **kwargs):
            bundle = super()._repr_mimebundle_(**kwargs)
            try:
                png = encode(self.frame(60.0).pixels, "image/png")
                data = bundle[0] if isinstance(bundle, tuple) else bundle
                data["image/png"] = base64.b64encode(png).decode()
            except MirrorenvError:
                pass
            return bundle

        def close(self):
            self._session.stop()
            super().close()

    return ViewerWidget
