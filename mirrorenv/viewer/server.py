"""The viewer's web server (aiohttp, with its WebSockets): the page, its assets, the
bundled data, the exported files and one WebSocket per page driving the shared
:class:`~mirrorenv.viewer.session.Session`.

Routes (nothing else is served):

- ``GET /``: the page (``static/index.html``); its query parameters (``?renderer=mirror
  &environment=courtyard ...``) are settings, sent by the page and validated by the core
  like every other setting (a bad one is an error line in the page);
- ``GET /static/NAME``: the viewer's own assets (the ``static`` folder of this package);
- ``GET /data/KIND/NAME``: a bundled file: ``hdri/NAME.exr`` or ``previews/NAME.png``;
- ``GET /export/NAME``: a file this server's "save this view" wrote;
- ``GET /ws``: the WebSocket (:mod:`mirrorenv.viewer.session`'s protocol; frames are
  binary messages: a 4-byte big-endian header length, the JSON header, the image).

Every name is matched against one folder's listing, never joined to a path, so no
request can reach a file elsewhere (``..``, encoded or absolute names are not in any
listing; ``tests/test_viewer.py`` tries them). On a loopback address only requests
naming a loopback ``Host`` are answered (DNS rebinding), and the WebSocket only from the
page's own origin (another site open in the same browser cannot drive the viewer).
"""

from __future__ import annotations

import asyncio
import errno
import ipaddress
import json
import re
import struct
from pathlib import Path

from ..data import HDRI_DIR, scenes_dir
from ..runtime.errors import MirrorenvError
from .session import Session


def _web():
    """``aiohttp.web``, imported on first use: an optional dependency (the ``viewer``
    extra), and ~0.3 s of start-up that every other command would pay."""
    try:
        from aiohttp import web
    except ImportError:
        raise MirrorenvError('the viewer needs its extra: pip install "mirrorenv[viewer]" '
                             '(aiohttp, anywidget)') from None
    return web


STATIC_DIR = Path(__file__).resolve().parent / "static"
#: Largest WebSocket message accepted from a page (settings and camera moves are small).
MAX_MESSAGE_BYTES = 64 * 1024
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")
_CONTENT_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css",
                  ".png": "image/png", ".exr": "image/x-exr", ".xml": "application/xml",
                  ".svg": "image/svg+xml"}


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine only (``localhost``, 127.0.0.0/8, ``::1``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _listed(folder: Path, name: str, suffixes) -> Path | None:
    """``folder/name`` when ``name`` is a plain file name (no separators, no leading
    dot) of a regular file directly in ``folder`` with one of ``suffixes``."""
    if not _NAME.fullmatch(name) or Path(name).suffix.lower() not in suffixes:
        return None
    try:
        entries = {p.name: p for p in folder.iterdir() if p.is_file()}
    except OSError:
        return None
    return entries.get(name)


def bundled_folders() -> dict:
    """The bundled folders ``/data/KIND/`` serves, with the suffixes allowed."""
    return {"hdri": (HDRI_DIR, (".exr",)), "previews": (scenes_dir() / "previews", (".png",))}


class Server:
    """The aiohttp application around one :class:`Session` (built from ``make_core``)."""

    def __init__(self, make_core, export_dir=None):
        self.clients: dict = {}           # WebSocketResponse -> _Client
        self.loop = None
        self.loopback = True              # set by _serve from the address it binds
        self.session = Session(make_core, self._publish, export_dir)

    # ------------------------------------------------------------------ publishing

    def _publish(self, header: dict, data: bytes | None) -> None:
        """Called on the render thread: hand the message to the event loop."""
        if self.loop is not None and not self.loop.is_closed():
            try:
                self.loop.call_soon_threadsafe(self._deliver, header, data)
            except RuntimeError:          # the loop closed meanwhile (shutting down)
                pass
        if header.get("type") == "status":
            self._last_status = header

    def _deliver(self, header: dict, data: bytes | None) -> None:
        for client in list(self.clients.values()):
            client.put(header, data)

    # ------------------------------------------------------------------ routes

    def app(self):
        web = _web()

        @web.middleware
        async def same_origin(request, handler):
            # DNS rebinding and cross-site WebSockets: a page from elsewhere, open in the
            # same browser, must not drive the viewer. On a loopback address only a
            # loopback Host is answered, and a WebSocket only from the page's own origin.
            host = request.headers.get("Host", "")
            if self.loopback and host.rsplit(":", 1)[0] not in ("127.0.0.1", "localhost", "[::1]"):
                raise web.HTTPForbidden(text="forbidden host")
            origin = request.headers.get("Origin")
            if request.path == "/ws" and origin is not None and origin != f"http://{host}":
                raise web.HTTPForbidden(text="forbidden origin")
            return await handler(request)

        app = web.Application(client_max_size=MAX_MESSAGE_BYTES, middlewares=[same_origin])
        app.router.add_get("/", self.index)
        app.router.add_get("/static/{name}", self.static)
        app.router.add_get("/data/{kind}/{name}", self.data)
        app.router.add_get("/export/{name}", self.exported)
        app.router.add_get("/ws", self.websocket)
        return app

    def _file(self, path: Path | None):
        web = _web()
        if path is None:
            raise web.HTTPNotFound(text="not found")
        return web.Response(body=path.read_bytes(),
                            content_type=_CONTENT_TYPES.get(path.suffix.lower(), "application/octet-stream"),
                            headers={"Cache-Control": "no-store", "X-Content-Type-Options": "nosniff"})

    async def index(self, request):
        return self._file(STATIC_DIR / "index.html")

    async def static(self, request):
        return self._file(_listed(STATIC_DIR, request.match_info["name"], (".html", ".js", ".css", ".svg")))

    async def data(self, request):
        kind = request.match_info["kind"]
        folders = bundled_folders()
        if kind not in folders:
            return self._file(None)
        folder, suffixes = folders[kind]
        return self._file(_listed(folder, request.match_info["name"], suffixes))

    async def exported(self, request):
        name = request.match_info["name"]
        if name not in self.session.exported:
            return self._file(None)
        return self._file(_listed(self.session.export_dir, name, (".xml", ".exr", ".png")))

    async def websocket(self, request):
        web = _web()
        ws = web.WebSocketResponse(max_msg_size=MAX_MESSAGE_BYTES, heartbeat=30)
        await ws.prepare(request)
        client = _Client(ws)
        self.clients[ws] = client
        self.session.watch(True)
        sender = asyncio.ensure_future(client.run())
        self.session.submit({"type": "status"})
        if self.session.last_sent is not None:
            client.put(*self.session.last_sent)     # the view as it is, at once
        try:
            async for msg in ws:
                if msg.type == web.WSMsgType.TEXT:
                    try:
                        message = json.loads(msg.data)
                    except ValueError as e:
                        client.put({"type": "error", "message": f"message: not JSON ({e})"}, None)
                        continue
                    self.session.submit(message)
                elif msg.type == web.WSMsgType.BINARY:
                    client.put({"type": "error", "message": "message: binary messages are not accepted"}, None)
        finally:
            self.clients.pop(ws, None)
            sender.cancel()
            if not self.clients:                  # the last page closed: stop refining
                self.session.watch(False)
        return ws


class _Client:
    """One page: control messages in order, frames latest-only (a frame that arrives
    while the previous one is still being sent replaces the waiting one)."""

    def __init__(self, ws):
        self.ws = ws
        self.control: list = []
        self.frame = None
        self.event = asyncio.Event()

    def put(self, header: dict, data: bytes | None) -> None:
        if header.get("type") == "frame":
            self.frame = (header, data)
        else:
            self.control.append(header)
        self.event.set()

    async def run(self):
        try:
            while not self.ws.closed:
                await self.event.wait()
                self.event.clear()
                while self.control:
                    await self.ws.send_str(json.dumps(self.control.pop(0)))
                if self.frame is not None:
                    (header, data), self.frame = self.frame, None
                    head = json.dumps(header).encode()
                    await self.ws.send_bytes(struct.pack(">I", len(head)) + head + data)
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            pass


async def _serve(server: Server, host: str, port: int, ready=None, stop=None):
    server.loop = asyncio.get_running_loop()
    server.loopback = is_loopback(host)
    web = _web()
    runner = web.AppRunner(server.app(), access_log=None, handle_signals=False)
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    try:
        await site.start()
    except OSError as e:
        await runner.cleanup()
        if e.errno == errno.EADDRINUSE:
            raise MirrorenvError(f"--port {port}: already in use on {host} (choose another "
                                 f"port, or --port 0 for any free one)") from None
        raise MirrorenvError(f"--host {host} --port {port}: cannot listen ({e.strerror or e})") from None
    sockets = site._server.sockets if site._server is not None else []
    bound = sockets[0].getsockname()[1] if sockets else port
    url = f"http://{'[' + host + ']' if ':' in host else host}:{bound}/"
    server.url = url
    if ready is not None:
        ready(url)
    try:
        if stop is None:
            while True:
                await asyncio.sleep(3600)
        else:
            while not stop.is_set():
                await asyncio.sleep(0.05)
    finally:
        for ws in list(server.clients):
            await ws.close()
        await runner.cleanup()


def serve(make_core, host: str = "127.0.0.1", port: int = 8765, ready=None, stop=None,
          export_dir=None) -> None:
    """Run the viewer's server until Ctrl-C (``KeyboardInterrupt`` propagates) or until
    ``stop`` (a ``threading.Event``) is set. The core is built first (errors in the scene
    are raised before anything listens); ``ready(url)`` is called once it listens."""
    _web()                              # the extra is there, before the core is built
    server = Server(make_core, export_dir)
    server.session.start()
    try:
        server.session.wait_ready()
        asyncio.run(_serve(server, host, port, ready, stop))
    finally:
        server.session.stop()
