"""One viewer session: a :class:`~mirrorenv.viewer.core.ViewerCore` on its own render
thread, fed by messages and answering with frames, for both the web page and the
Jupyter widget (the same protocol, the same JavaScript).

Messages in (dicts, from JSON), each with an optional ``seq`` (the client's input
counter, echoed in the frames that show it):

- ``{"type": "orbit", "dx": deg, "dy": deg}``, ``{"type": "pan", "dx": w, "dy": w}``
  (image widths), ``{"type": "zoom", "factor": f}``, ``{"type": "camera", "yaw": ...}``,
  ``{"type": "reset"}``;
- ``{"type": "set", "settings": {...}}`` (:meth:`ViewerCore.update`);
- ``{"type": "export"}`` ("save this view"); ``{"type": "status"}``.

Out, through ``publish(header, data)`` (called on the render thread): ``{"type":
"frame", "mime", "spp", "final", "kind", "render_ms", "input", "version"}`` with the
encoded image as ``data``; ``{"type": "status", ...}`` (:meth:`ViewerCore.status`);
``{"type": "error", "message"}`` (a bad value: one line naming it; the session goes on);
``{"type": "exported", "files": {...}}``.

Input never waits on a frame: messages are queued, and before each frame the render
thread applies *all* queued messages, so camera moves that arrive while a frame renders
merge into the next one (the latest camera state wins; stale states are never rendered).

Frames are encoded and published on a second thread while the render thread renders
the next one (JPEG encoding and the kernels both run without the GIL, so the two
overlap). Its mailbox holds one frame: a frame not yet encoded when a newer one is
ready is replaced by it (dropped, never queued).
"""

from __future__ import annotations

import io
import threading
from pathlib import Path

from ..rendering.renderer import input_error
from ..runtime.errors import MirrorenvError

#: JPEG quality of the frames sent while the view changes or refines (final frames are PNG).
JPEG_QUALITY = 85
#: Largest number of messages a client may queue before a frame (a flood is cut).
MAX_QUEUE = 1000


def encode(pixels, mime: str) -> bytes:
    """``(H, W, 3)`` uint8 as JPEG or PNG bytes (Pillow)."""
    from PIL import Image    # optional: Pillow
    buf = io.BytesIO()
    im = Image.fromarray(pixels)
    if mime == "image/jpeg":
        im.save(buf, format="JPEG", quality=JPEG_QUALITY)
    else:
        im.save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


class Session:
    """``make_core()`` builds the :class:`ViewerCore` (on the render thread, which owns
    it and its OpenGL context); ``publish(header, data)`` delivers what it sends.
    ``export_dir``: where "save this view" writes."""

    def __init__(self, make_core, publish, export_dir=None):
        self._make_core = make_core
        self._publish = publish
        self.export_dir = Path(export_dir) if export_dir is not None else Path.cwd() / "mirrorenv-view"
        self._queue: list = []
        self._lock = threading.Condition()
        self._stop = False
        self._thread = None
        self.ready = threading.Event()
        self.error: BaseException | None = None
        self.last_frame = None
        self.last_sent = None       # (header, data) of the last frame published
        self.exported: set[str] = set()
        self.frames = 0             # frames published
        self._watched = True        # a page or widget shows the frames (refine only then)
        self._mailbox = None        # (header, frame) rendered, waiting for the encoder
        self._mail = threading.Condition()
        self._closing = False
        self._encoder = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="mirrorenv-viewer", daemon=True)
        self._encoder = threading.Thread(target=self._encode_loop, name="mirrorenv-viewer-encoder",
                                         daemon=True)
        self._encoder.start()
        self._thread.start()

    def submit(self, message) -> None:
        """Queue one client message (any thread)."""
        with self._lock:
            if len(self._queue) >= MAX_QUEUE:
                self._queue.pop(0)
            self._queue.append(message)
            self._lock.notify()

    def watch(self, watched: bool) -> None:
        """Whether anyone shows the frames: unwatched, the session applies messages but
        renders nothing (a closed page must not keep the cores busy refining)."""
        with self._lock:
            self._watched = bool(watched)
            self._lock.notify()

    def stop(self, timeout: float = 10.0) -> None:
        with self._lock:
            self._stop = True
            self._lock.notify()
        if self._thread is not None:
            self._thread.join(timeout)
        self._close_mailbox()
        if self._encoder is not None:
            self._encoder.join(timeout)

    # ------------------------------------------------------------------ the thread

    def _run(self):
        try:
            self.core = self._make_core()
        except BaseException as e:          # reported by whoever waits on ready
            self.error = e
            self.ready.set()
            return
        self.ready.set()
        core = self.core
        self._publish(self._status(), None)
        seq = 0
        try:
            while True:
                with self._lock:
                    while not self._stop and not self._queue and not (self._watched and core.needs_work()):
                        self._lock.wait(0.25)
                    if self._stop:
                        return
                    batch, self._queue = self._queue, []
                    watched = self._watched
                for msg in batch:
                    seq = max(seq, self._apply(msg))
                if not (watched and core.needs_work()):
                    continue
                try:
                    frame = core.step()
                except MirrorenvError as e:
                    self._error(str(e))
                    core.reset_after_error()
                    continue
                except Exception as e:          # a bug: reported, and the session goes on
                    self._error(f"internal error: {input_error(e, 'render')}")
                    core.reset_after_error()
                    continue
                if frame is None:
                    continue
                self.last_frame = frame
                # Lossless once final (the still view, exact); JPEG while it changes or
                # refines (a third of PNG's encoding time at 320 x 240).
                mime = "image/png" if frame.final else "image/jpeg"
                header = {"type": "frame", "mime": mime, "spp": frame.spp,
                          "final": frame.final, "kind": frame.kind,
                          "render_ms": round(frame.seconds * 1e3, 2), "input": seq,
                          "version": frame.version, "width": core.width,
                          "height": core.height, "exposure": core.settings["exposure"],
                          "tonemap": core.settings["tonemap"]}
                with self._mail:
                    self._mailbox = (header, frame)     # replaces one not yet encoded
                    self._mail.notify()
        finally:
            self._close_mailbox()
            core.close()

    def _close_mailbox(self):
        """No more frames: the encoder publishes the one waiting, if any, and ends."""
        with self._mail:
            self._closing = True
            self._mail.notify()

    def _encode_loop(self):
        """The encoder thread: encode and publish the newest rendered frame."""
        while True:
            with self._mail:
                while self._mailbox is None and not self._closing:
                    self._mail.wait()
                if self._mailbox is None:
                    return
                (header, frame), self._mailbox = self._mailbox, None
            try:
                data = encode(frame.pixels, header["mime"])
            except Exception as e:                # a bug: reported, and the session goes on
                self._error(f"internal error: {input_error(e, 'encode')}")
                continue
            self.frames += 1
            self.last_sent = (header, data)
            self._publish(header, data)

    def _status(self) -> dict:
        return {"type": "status", **self.core.status(), "export_dir": str(self.export_dir)}

    def _error(self, message: str) -> None:
        self._publish({"type": "error", "message": " ".join(str(message).split())}, None)

    def _apply(self, msg) -> int:
        """Apply one message; returns its ``seq`` (0 without one)."""
        core = self.core
        if not isinstance(msg, dict):
            self._error(f"message: must be a JSON object, got {type(msg).__name__}")
            return 0
        seq = msg.get("seq", 0)
        if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq < 2 ** 53:
            self._error(f"seq: must be a non-negative integer, got {seq!r}")
            seq = 0
        kind = msg.get("type")
        try:
            if kind == "orbit":
                core.orbit(msg.get("dx", 0), msg.get("dy", 0))
            elif kind == "pan":
                core.pan(msg.get("dx", 0), msg.get("dy", 0))
            elif kind == "zoom":
                core.zoom(msg.get("factor", 1))
            elif kind == "camera":
                unknown = sorted(set(msg) - {"type", "seq", "yaw", "pitch", "distance", "target"})
                if unknown:
                    raise MirrorenvError(f"camera: unknown field(s) {', '.join(map(str, unknown))} "
                                         f"(expected yaw, pitch, distance, target)")
                core.set_camera(**{k: msg[k] for k in ("yaw", "pitch", "distance", "target") if k in msg})
            elif kind == "reset":
                core.reset_camera()
            elif kind == "set":
                settings = msg.get("settings")
                if not isinstance(settings, dict):
                    raise MirrorenvError(f"settings: must be a JSON object, got {settings!r}")
                core.update(**settings)
                self._publish(self._status(), None)
            elif kind == "status":
                self._publish(self._status(), None)
            elif kind == "refresh":                  # a view that attached late
                if self.last_sent is not None:
                    self._publish(*self.last_sent)
            elif kind == "export":
                files = core.export(self.export_dir, frame=self.last_frame)
                self.exported |= {Path(p).name for p in files.values()}
                self._publish({"type": "exported", "files": files}, None)
            else:
                raise MirrorenvError(f"type: unknown message type {kind!r} (expected orbit, "
                                     f"pan, zoom, camera, reset, set, status, refresh or export)")
        except MirrorenvError as e:
            self._error(str(e))
        except TypeError as e:               # camera fields that are not keywords
            self._error(f"{kind}: {e}")
        return seq

    def wait_ready(self, timeout: float = 120.0):
        """Wait until the core is built; re-raise what building it raised."""
        if not self.ready.wait(timeout):
            raise MirrorenvError("viewer: the renderer did not start in time")
        if self.error is not None:
            raise self.error
        return self.core
