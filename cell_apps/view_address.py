"""The view's address: the plain ``http://127.0.0.1:<web port>`` that the README prints, which sends the browser
on to rerun's web viewer with its data source (no rclpy).

rerun's web viewer opened without ``?url=...`` shows its welcome page, not the recording. So the view serves
rerun's viewer on a port of its own and answers every request on the web port with a redirect to that viewer
reading the view's data server: the address a person types shows the live recording.
"""
from __future__ import annotations

import socket
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


def free_port() -> int:
    """A TCP port of this machine that is free now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def plain_address(port: int) -> str:
    return f"http://127.0.0.1:{port}/"


def serve_redirect(port: int, target: str) -> ThreadingHTTPServer:
    """Answer every GET and HEAD on 127.0.0.1:``port`` with a redirect to ``target`` (in a daemon thread)."""

    class Redirect(BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 (http.server's names)
            self.send_response(302)
            self.send_header("Location", target)
            self.send_header("Content-Length", "0")
            self.end_headers()

        do_HEAD = do_GET

        def log_message(self, *args):  # the view's output is for people: no request log
            pass

    server = ThreadingHTTPServer(("127.0.0.1", port), Redirect)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, name="view-address", daemon=True).start()
    return server
