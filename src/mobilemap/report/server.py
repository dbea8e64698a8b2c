"""The viewer's HTTP server: loopback only, a fixed set of routes, nothing outside them.

Routes (the same relative layout as :func:`mobilemap.report.viewer_data.write_static`):

- ``/`` and ``/index.html``: the viewer page;
- ``/static/<name>``: the viewer's assets shipped in the package (a fixed list of names);
- ``/data/<path>``: the viewer's data export (``products/viewer/data``);
- ``/products/<path>``: the project's products (the cloud, the report, the CSV files).

A path is percent-decoded once, split on ``/``; an empty, ``.`` or ``..`` segment, a backslash
or a NUL is refused (400). The file is resolved with every symbolic link followed and must lie
inside its route's folder, itself resolved (403 otherwise: a link in ``products/`` that leads
out of it is refused); anything else that is not a regular file is 404. A request whose
``Host`` is not this server's loopback name and port is refused (403: DNS rebinding, a page of
another site reaching the server through a name that resolves to 127.0.0.1). The server binds
to 127.0.0.1 only and stops on Ctrl-C.
"""

from __future__ import annotations

import http.server
import mimetypes
import os
import signal
import socketserver
import threading
import urllib.parse
from collections.abc import Callable, Mapping
from pathlib import Path

__all__ = ["LOOPBACK", "ViewerServer", "resolve_request", "serve"]

LOOPBACK = "127.0.0.1"
_TYPES = {
    ".js": "text/javascript; charset=utf-8",
    ".mjs": "text/javascript; charset=utf-8",
    ".json": "application/json",
    ".bin": "application/octet-stream",
    ".html": "text/html; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".txt": "text/plain; charset=utf-8",
    ".md": "text/plain; charset=utf-8",
    ".csv": "text/csv; charset=utf-8",
    ".toml": "text/plain; charset=utf-8",
    ".laz": "application/octet-stream",
}


class Refused(Exception):
    """A request path that is not served: ``status`` is 400, 403 or 404."""

    def __init__(self, status: int, why: str) -> None:
        super().__init__(why)
        self.status = status


def resolve_request(raw_path: str, routes: Mapping[str, Path], index: Path) -> Path:
    """The file a request path names, or :class:`Refused`.

    Parameters
    ----------
    raw_path : str
        The path of the request line (query and fragment are dropped).
    routes : mapping of str to Path
        First path segment -> folder served under it.
    index : Path
        The page answered for ``/`` and ``/index.html``.
    """
    # not urlsplit: it reads "//host/x" as a network location
    path = raw_path.split("?", 1)[0].split("#", 1)[0]
    if not path.startswith("/"):
        raise Refused(400, "the path does not start with /")
    path = urllib.parse.unquote(path, errors="strict")
    if path in ("/", "/index.html"):
        return index
    parts = path[1:].split("/")
    for seg in parts:
        if seg in ("", ".", "..") or "\\" in seg or "\x00" in seg:
            raise Refused(400, f"segment {seg!r} refused")
    base = routes.get(parts[0])
    if base is None or len(parts) < 2:
        raise Refused(404, "no such route")
    root = base.resolve()
    target = root.joinpath(*parts[1:])
    real = Path(os.path.realpath(target))
    if os.path.commonpath([str(real), str(root)]) != str(root):
        raise Refused(403, "resolves outside the served folder")
    if not real.is_file():
        raise Refused(404, "no such file")
    return real


class _Handler(http.server.BaseHTTPRequestHandler):
    server_version = "mobilemap-view"
    routes: Mapping[str, Path] = {}
    index: Path = Path()
    log: Callable[[str], None] | None = None

    def _answer(self, head_only: bool) -> None:
        # DNS rebinding: a page of another site whose name resolves to 127.0.0.1 sends its own
        # host name; only the loopback names of this server are answered
        host = (self.headers.get("Host") or "").strip().lower()
        port = self.server.server_address[1]  # type: ignore[index]
        if host not in {f"{LOOPBACK}:{port}", f"localhost:{port}", LOOPBACK, "localhost"}:
            self.send_error(403, "unexpected Host header")
            return
        try:
            path = resolve_request(self.path, self.routes, self.index)
        except (Refused, UnicodeDecodeError) as exc:
            status = exc.status if isinstance(exc, Refused) else 400
            self.send_error(status)
            return
        try:
            size = path.stat().st_size
            self.send_response(200)
            ctype = _TYPES.get(path.suffix.lower()) or (
                mimetypes.guess_type(path.name)[0] or "application/octet-stream"
            )
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(size))
            self.send_header("Cache-Control", "no-cache")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.end_headers()
            if not head_only:
                with path.open("rb") as fh:
                    while chunk := fh.read(1 << 20):
                        self.wfile.write(chunk)
        except (BrokenPipeError, ConnectionResetError):
            pass

    def do_GET(self) -> None:  # noqa: N802 - the http.server protocol
        self._answer(head_only=False)

    def do_HEAD(self) -> None:  # noqa: N802
        self._answer(head_only=True)

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002
        if self.log is not None:
            self.log(f"{self.address_string()} {format % args}")


class ViewerServer(socketserver.ThreadingMixIn, http.server.HTTPServer):
    """A threading HTTP server on the loopback address; threads die with the process."""

    daemon_threads = True
    allow_reuse_address = True


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _stop_on_signals() -> None:
    """Ctrl-C (SIGINT) and SIGTERM stop the server, even where SIGINT was ignored at start-up
    (a child of a process that ignores it, such as a background job of a script: Python then
    leaves SIGINT ignored)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, _raise_interrupt)


def serve(
    site: Path,
    products: Path,
    *,
    port: int,
    ready: Callable[[str], None] | None = None,
    log: Callable[[str], None] | None = None,
) -> None:
    """Serve the viewer written in ``site`` and the ``products`` folder until Ctrl-C.

    Parameters
    ----------
    site : Path
        Folder with ``index.html``, ``static/`` and ``data/`` (:func:`write_static`).
    products : Path
        The project's products folder, served under ``/products/``.
    port : int
        TCP port on 127.0.0.1 (0: any free port).
    ready : callable(url), optional
        Called with the page's URL once the socket listens.
    log : callable(line), optional
        Receives one line per request.
    """
    handler = type(
        "Handler",
        (_Handler,),
        {
            "routes": {"static": site / "static", "data": site / "data", "products": products},
            "index": (site / "index.html").resolve(),
            "log": staticmethod(log) if log is not None else None,
        },
    )
    _stop_on_signals()
    with ViewerServer((LOOPBACK, port), handler) as httpd:
        if ready is not None:
            ready(f"http://{LOOPBACK}:{httpd.server_address[1]}/")
        try:
            httpd.serve_forever(poll_interval=0.2)
        except KeyboardInterrupt:
            pass
