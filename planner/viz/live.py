"""Live meshcat viewer bound to 127.0.0.1 only.

meshcat's stock server (``python -m meshcat.servers.zmqserver``) binds its
ZeroMQ socket to 127.0.0.1 but its tornado HTTP/websocket server to every
interface (``Application.listen(port)`` without an address). This module
starts the same ``ZMQWebSocketBridge`` in a subprocess whose HTTP server
listens on 127.0.0.1 only, then connects a ``meshcat.Visualizer`` to it over
ZeroMQ and sends the scene's recorded commands (the very list the static HTML
page replays).

The server serves meshcat's viewer files unchanged, except the page at
``/static/`` which is :func:`planner.viz.static_html.live_page_html` (the stock
page plus the camera-target hook). The subprocess runs this file as a script
(``python -P -u live.py``) and reads that page from its stdin, so it does not
import the ``planner`` package.
"""

from __future__ import annotations

import atexit
import queue
import subprocess
import sys
import threading
import time
import webbrowser
from typing import IO, Any

HOST = "127.0.0.1"


def _drain(stream: IO[bytes], out: "queue.Queue[str | None]") -> None:
    """Forward the server's stdout lines to ``out`` (keeps the pipe from filling up)."""
    for raw in iter(stream.readline, b""):
        out.put(raw.decode("utf-8", "replace").strip())
    out.put(None)



class RawCommand:
    """An already-lowered meshcat command, sendable by ``ViewerWindow.send``."""

    __slots__ = ("data",)

    def __init__(self, data: dict[str, Any]) -> None:
        self.data = data

    def lower(self) -> dict[str, Any]:
        """Return the command as the dict meshcat msgpack-packs on the wire."""
        return self.data

class LiveViewer:
    """A running meshcat server (our own subprocess) and a client connected to it.

    Attributes:
        url: Web address of the viewer page (http://127.0.0.1:PORT/static/).
        zmq_url: ZeroMQ address the server listens on (tcp://127.0.0.1:PORT).
        visualizer: The connected ``meshcat.Visualizer``.
        process: The server subprocess.
    """

    def __init__(self, title: str = "planner", startup_timeout: float = 20.0) -> None:
        """Start the server subprocess and connect to it.

        Args:
            title: Title of the viewer page.
            startup_timeout: Seconds to wait for the server to report its URLs.
        """
        from planner.viz.static_html import live_page_html

        self.process = subprocess.Popen(
            [sys.executable, "-P", "-u", __file__], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL, start_new_session=True)
        atexit.register(self.close)
        self.process.stdin.write(live_page_html(title).encode("utf-8"))
        self.process.stdin.close()
        out: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=_drain, args=(self.process.stdout, out), daemon=True).start()
        lines: dict[str, str] = {}
        deadline = time.monotonic() + startup_timeout
        while "web_url" not in lines:
            try:
                line = out.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                self.close()
                raise RuntimeError("meshcat server did not start in time") from None
            if line is None:
                raise RuntimeError(f"meshcat server exited with code {self.process.wait()}")
            if "=" in line:
                key, value = line.split("=", 1)
                lines[key] = value
        self.zmq_url, self.url = lines["zmq_url"], lines["web_url"]
        import meshcat

        self.visualizer = meshcat.Visualizer(zmq_url=self.zmq_url)

    def send(self, commands: list[dict[str, Any]]) -> None:
        """Send lowered meshcat commands (see ``Scene.commands``) in order."""
        for command in commands:
            self.visualizer.window.send(RawCommand(command))

    def open(self) -> None:
        """Open :attr:`url` in the default web browser."""
        webbrowser.open(self.url, new=2)

    def wait(self) -> None:
        """Block until a browser is connected to the server."""
        self.visualizer.wait()

    def close(self) -> None:
        """Stop the server subprocess (``Visualizer.close`` is broken in meshcat 0.3.2)."""
        proc = getattr(self, "process", None)
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)

    def __enter__(self) -> "LiveViewer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def show_live(scene: Any, open_browser: bool = False) -> LiveViewer:
    """Start a local meshcat server, send ``scene`` to it and print its URL.

    Args:
        scene: A :class:`planner.viz.Scene` (anything with ``commands()``).
        open_browser: Also open the page in the default browser.

    Returns:
        The :class:`LiveViewer`; call ``close()`` to stop the server (it is
        stopped at interpreter exit anyway).
    """
    viewer = LiveViewer(title=getattr(scene, "title", "planner"))
    viewer.send(scene.commands())
    print(f"planner.viz live viewer: {viewer.url}", flush=True)
    if open_browser:
        viewer.open()
    return viewer


def _serve() -> None:
    """Run meshcat's ZMQ/websocket bridge with its HTTP server on 127.0.0.1 only."""
    import tornado.web
    from meshcat.servers import zmqserver

    page = sys.stdin.buffer.read()

    class PageHandler(tornado.web.RequestHandler):
        def get(self) -> None:
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.set_header("Cache-Control", "no-store")
            self.write(page)

    class LocalApplication(tornado.web.Application):
        def listen(self, port: int, address: str | None = None, **kwargs: Any) -> Any:
            return super().listen(port, address=HOST, **kwargs)

    class LocalBridge(zmqserver.ZMQWebSocketBridge):
        def make_app(self) -> tornado.web.Application:
            return LocalApplication([
                (r"/static/(?:index\.html)?", PageHandler),
                (r"/static/(.*)", zmqserver.StaticFileHandlerNoCache,
                 {"path": zmqserver.VIEWER_ROOT, "default_filename": zmqserver.VIEWER_HTML}),
                (r"/", zmqserver.WebSocketHandler, {"bridge": self}),
            ])

    bridge = LocalBridge(host=HOST)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    _serve()
