"""meshcat's web server, bound to one address (loopback by default), and its clean stop.

meshcat's own ``meshcat.servers.zmqserver`` (started by ``meshcat.Visualizer()``) puts its ZMQ
socket on ``tcp://127.0.0.1`` but its web server (tornado, ``app.listen(port)`` with no address)
on every interface, ``0.0.0.0:7000`` and ``[::]:7000``: anyone on the network could watch a run
log. This module runs the same bridge (:class:`meshcat.servers.zmqserver.ZMQWebSocketBridge`)
with the web server listening on ``host`` only (default ``127.0.0.1``) and the ZMQ socket on
loopback always, in a child process of its own process group (:func:`start`), and adds

- ``/static/replay.html``: a page the parent sends over ZMQ (``falcon_page``; the replay's page
  with its controls, :func:`set_page`);
- a watchdog: the server exits when its parent process is gone (killed without cleaning up).

:func:`stop` ends the whole process group (SIGTERM, then SIGKILL after ``timeout``).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

__all__ = ["DEFAULT_HOST", "start", "stop", "set_page", "PAGE_PATH", "main"]

DEFAULT_HOST = "127.0.0.1"
PAGE_PATH = "/static/replay.html"
_START_TIMEOUT = 30.0  # s for the child to print its URLs


def start(host: str = DEFAULT_HOST, port: int | None = None
          ) -> tuple[subprocess.Popen, str, str]:
    """Starts the server process; returns ``(process, zmq_url, web_url)``. ``port``: the web
    server's (default: the first free one from 7000, as meshcat)."""
    args = [sys.executable, "-u", "-m", "falcon_twin.replay.server", "--host", host,
            "--parent", str(os.getpid())]
    if port is not None:
        args += ["--port", str(int(port))]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    urls: dict[str, str] = {}
    deadline = time.monotonic() + _START_TIMEOUT
    try:
        while len(urls) < 2:
            line = proc.stdout.readline().decode("utf-8", "replace").strip()
            if "=" in line:
                key, value = line.split("=", 1)
                urls[key] = value
            if proc.poll() is not None or time.monotonic() > deadline:
                stop(proc, close=False)
                err = proc.stderr.read().decode("utf-8", "replace")[-2000:]
                raise RuntimeError(f"the meshcat server did not start on {host!r}: "
                                   f"{err.strip()}")
    except BaseException:  # also Ctrl-C or SIGTERM (as KeyboardInterrupt) while starting
        stop(proc)
        raise
    proc.stdout.close()
    return proc, urls["zmq_url"], urls["web_url"]


def stop(proc: subprocess.Popen, timeout: float = 5.0, close: bool = True) -> None:
    """Ends the server's process group: SIGTERM, SIGKILL if it is still there after
    ``timeout`` s; ``close``: also its pipes."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
    for f in (proc.stdout, proc.stderr) if close else ():
        if f is not None and not f.closed:
            f.close()


def set_page(vis, html: str) -> None:
    """Sends the page served at :data:`PAGE_PATH` to the server behind ``vis``."""
    sock = vis.window.zmq_socket
    sock.send_multipart([b"falcon_page", html.encode("utf-8")])
    reply = sock.recv()
    if reply != b"ok":
        raise RuntimeError(f"the replay server refused the page: {reply[:200]!r}")


def _bridge_class():
    # deferred: meshcat and tornado are heavy, only the viewer server needs them
    import tornado.web
    from meshcat.servers import zmqserver as zs

    class PageHandler(tornado.web.RequestHandler):
        def initialize(self, bridge):
            self.bridge = bridge

        def get(self):
            if self.bridge.page is None:
                raise tornado.web.HTTPError(404)
            self.set_header("Cache-Control", "no-store")
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.write(self.bridge.page)

    class Bridge(zs.ZMQWebSocketBridge):
        """meshcat's bridge with the web server on ``bind`` only and the page route."""

        def __init__(self, bind: str, port: int | None):
            self.bind = bind
            self.page: bytes | None = None
            super().__init__(host="127.0.0.1", port=port)  # the ZMQ socket: loopback
            shown = f"[{bind}]" if ":" in bind else bind
            self.web_url = f"http://{shown}:{self.fileserver_port}/static/"

        def make_app(self):
            app = tornado.web.Application([
                (PAGE_PATH, PageHandler, {"bridge": self}),
                (r"/static/(.*)", zs.StaticFileHandlerNoCache,
                 {"path": zs.VIEWER_ROOT, "default_filename": zs.VIEWER_HTML}),
                (r"/", zs.WebSocketHandler, {"bridge": self}),
            ])
            listen = app.listen

            def listen_on_bind(port, **kwargs):
                return listen(port, address=self.bind, **kwargs)

            app.listen = listen_on_bind
            return app

        def handle_zmq(self, frames):
            if frames[0] == b"falcon_page" and len(frames) == 2:
                self.page = bytes(frames[1])
                self.zmq_socket.send(b"ok")
            else:
                super().handle_zmq(frames)

    return Bridge


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="meshcat server bound to one address")
    parser.add_argument("--host", default=DEFAULT_HOST)
    parser.add_argument("--port", type=int, default=None)
    parser.add_argument("--parent", type=int, default=None,
                        help="exit when this process is gone")
    args = parser.parse_args(argv)
    import tornado.ioloop  # deferred: the viewer server only

    bridge = _bridge_class()(args.host, args.port)
    print(f"zmq_url={bridge.zmq_url}")
    print(f"web_url={bridge.web_url}")
    sys.stdout.flush()
    loop = tornado.ioloop.IOLoop.current()

    def quit_soon(*_):
        loop.add_callback_from_signal(loop.stop)

    signal.signal(signal.SIGTERM, quit_soon)
    signal.signal(signal.SIGINT, quit_soon)
    if args.parent is not None:
        def watch():
            try:
                os.kill(args.parent, 0)
            except ProcessLookupError:
                loop.stop()
                return
            if os.getppid() != args.parent:  # re-parented: the parent died
                loop.stop()

        tornado.ioloop.PeriodicCallback(watch, 500).start()
    loop.start()
    return 0


if __name__ == "__main__":
    sys.exit(main())
