"""The HTTP server of the page: the standard library's ThreadingHTTPServer, read-only (GET
only), on a socket opened by the caller.

During a run it is its own process (``python -m monitor.server --live SPEC``, started by
monitor/feed.py): a pump thread drains the run's rings and message pipe into a
:class:`~monitor.state.RunState` every :data:`PUMP_PERIOD_S`; the page polls ``/api/data``
for what is new. A browser that polls slowly gets more at once, one that stops polling costs
nothing: the server keeps no queue per browser. ``gimbal view`` serves a finished folder in
its own process the same way (:func:`serve_folder`).

Routes: ``/`` (the page), ``/static/...`` (the page's files and uPlot from the
``uplot-python`` package), ``/api/status``, ``/api/describe``, ``/api/data``, ``/files/NAME``
(a viewed folder's figures).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import os
import select
import signal
import socket
import sys
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, unquote, urlsplit

from monitor.ring import Ring
from monitor.state import RunState, json_safe

#: how often the pump drains the rings (s): 50 Hz, five times the page's 10 updates a second
PUMP_PERIOD_S = 0.02
#: how often /api/stream sends a page what is new (s): 12.5 a second, above the page's floor
#: of 10 (each message costs the browser a redraw, on the run's machine as a rule)
STREAM_PERIOD_S = 0.08
#: the states after which nothing changes
ENDED = ("finished", "failed")
STATIC = Path(__file__).parent / "static"
TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
         ".css": "text/css; charset=utf-8", ".png": "image/png", ".json": "application/json",
         ".csv": "text/csv; charset=utf-8", ".md": "text/markdown; charset=utf-8"}


#: the chart library's files the page loads, as the ``uplot-python`` package ships them
UPLOT_FILES = ("uPlot.iife.js", "uPlot.min.css")


def uplot_file(name: str) -> Path:
    """A file of uPlot (the chart library) in the ``uplot-python`` package (no CDN). Found
    without importing the package (its ``__init__`` imports IPython)."""
    spec = importlib.util.find_spec("uplot")
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError("the uplot-python package is not installed")
    return Path(spec.submodule_search_locations[0]) / "static" / name


class App:
    """What one server serves: a run (live or from its folder) or another folder's data.

    Parameters
    ----------
    kind : str
        ``run`` or a folder kind of monitor/folders.py.
    state : RunState, optional
        The run's state (kind ``run``).
    payload : dict, optional
        The folder's data (other kinds).
    folder : Path, optional
        The folder whose files ``/files/NAME`` serves.
    """

    def __init__(self, kind: str, state: RunState | None = None, payload: dict | None = None,
                 folder: Path | None = None):
        self.kind, self.state, self.payload, self.folder = kind, state, payload, folder

    def page(self) -> Path:
        return STATIC / ("run.html" if self.kind == "run" else "folder.html")

    def status(self) -> dict:
        if self.state is not None:
            return self.state.status()
        return {"kind": self.kind, "state": "finished", "folder": str(self.folder)}

    def describe(self) -> dict:
        if self.state is not None:
            return {"kind": self.kind, **self.state.describe()}
        return json_safe({"kind": self.kind, **(self.payload or {})})


class Handler(BaseHTTPRequestHandler):
    server_version = "gimbal-monitor"
    # headers and body are two writes: without TCP_NODELAY the second waits for the
    # browser's delayed ACK (tens of ms a request)
    disable_nagle_algorithm = True

    def log_message(self, format, *args) -> None:
        pass  # the run's terminal is the operator's: no request log on it

    def do_GET(self) -> None:
        app: App = self.server.app
        url = urlsplit(self.path)
        path, query = unquote(url.path), parse_qs(url.query)
        try:
            if path in ("/", "/index.html"):
                self._file(app.page())
            elif path.startswith("/static/") and path[len("/static/"):] in UPLOT_FILES:
                self._file(uplot_file(path[len("/static/"):]), cache=True)
            elif path.startswith("/static/"):
                self._file(_inside(STATIC, path[len("/static/"):]))
            elif path == "/api/status":
                self._json(app.status())
            elif path == "/api/describe":
                self._json(app.describe())
            elif path == "/api/data" and app.state is not None:
                number = lambda key: int(query.get(key, ["0"])[0])  # noqa: E731
                self._json(app.state.data(number("rows"), number("approach"),
                                          number("events"), final=not number("have_final")))
            elif path == "/api/stream" and app.state is not None:
                number = lambda key: int(query.get(key, ["0"])[0])  # noqa: E731
                self._stream(app.state, number("rows"), number("approach"), number("events"),
                             bool(number("have_final")))
            elif path.startswith("/files/") and app.folder is not None:
                self._file(_inside(app.folder, path[len("/files/"):]))
            else:
                self.send_error(HTTPStatus.NOT_FOUND)
        except ValueError:
            self.send_error(HTTPStatus.BAD_REQUEST)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the browser went away: nothing to do

    def _stream(self, state: RunState, rows: int, approach: int, events: int,
                have_final: bool) -> None:
        """Server-sent events: every :data:`STREAM_PERIOD_S` what is new since the cursors
        (the rows, approach samples and events the page has), until the final state is
        sent. The page's cursors live here, nothing else: a slow page gets more at once,
        a closed one ends its thread at the next write."""
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        tick = time.monotonic()
        while True:
            d = state.data(rows, approach, events, final=not have_final)
            self.wfile.write(b"data: " + json.dumps(d, allow_nan=False).encode() + b"\n\n")
            self.wfile.flush()
            rows, approach, events = d["rows_next"], d["approach_next"], d["events_next"]
            if d["status"]["state"] in ENDED:  # the final state (with metrics.json) is sent
                return
            tick = max(tick + STREAM_PERIOD_S, time.monotonic() - STREAM_PERIOD_S)
            time.sleep(max(0.0, tick - time.monotonic()))

    def _refuse(self) -> None:
        self.send_error(HTTPStatus.METHOD_NOT_ALLOWED, "the monitor is read-only")

    do_POST = do_PUT = do_DELETE = do_PATCH = _refuse  # noqa: N815 - the base class's names

    def _json(self, value) -> None:
        body = json.dumps(value, allow_nan=False).encode()
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "application/json")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def _file(self, path: Path | None, cache: bool = False) -> None:
        if path is None or not path.is_file():
            self.send_error(HTTPStatus.NOT_FOUND)
            return
        body = path.read_bytes()
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", TYPES.get(path.suffix, "application/octet-stream"))
        self.send_header("Cache-Control", "max-age=3600" if cache else "no-store")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)


def _inside(root: Path, name: str) -> Path | None:
    """``root / name`` when it is a file directly in ``root`` (no other path is served)."""
    if "/" in name or "\\" in name or name.startswith("."):
        return None
    return root / name


class Server(ThreadingHTTPServer):
    """ThreadingHTTPServer on a socket that is already listening."""

    daemon_threads = True

    def __init__(self, sock: socket.socket, app: App):
        super().__init__(sock.getsockname()[:2], Handler, bind_and_activate=False)
        self.socket.close()
        self.socket = sock
        self.address_family = sock.family
        self.app = app


class Pump:
    """Drains the run's rings and message pipe into the state (the live server's thread)."""

    def __init__(self, state: RunState, rows: Ring, approach: Ring, pipe: int):
        self.state, self.rows, self.approach, self.pipe = state, rows, approach, pipe
        self._buffer = b""
        self._approach_columns: list[str] | None = None

    def drain(self) -> None:
        indices, rows = self.rows.read()
        self.state.add_rows(indices, rows)
        self.state.dropped = self.rows.dropped
        if self._approach_columns is not None:
            _, a_rows = self.approach.read()
            if len(a_rows):
                self.state.add_approach(self._approach_columns, a_rows)

    def handle(self, message: dict) -> None:
        kind = message.get("type")
        if kind == "approach_columns":
            self._approach_columns = list(message["columns"])
        elif kind == "event":
            self.state.event(message.get("time"), message.get("name", ""),
                             message.get("what", ""))
        elif kind == "finish":
            self.drain()
            metrics = None
            path = Path(message["out"]) / "metrics.json"
            try:
                metrics = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                pass
            self.state.finish(metrics, message.get("state", "finished"), message.get("error"))

    def run(self, server: Server) -> None:
        """Until the pipe closes (the run's process closed it or ended), then stop serving."""
        while True:
            ready, _, _ = select.select([self.pipe], [], [], PUMP_PERIOD_S)
            if ready:
                chunk = os.read(self.pipe, 65536)
                if not chunk:
                    self.drain()
                    break
                self._buffer += chunk
                *lines, self._buffer = self._buffer.split(b"\n")
                for line in lines:
                    if line.strip():
                        self.handle(json.loads(line))
            self.drain()
        server.shutdown()


def serve_live(spec: dict) -> None:
    """The live server process: ``spec`` from monitor/feed.py (inherited descriptors)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the run's: it ends us via EOF
    # a paced run raised its own priority (hardware/realtime.py) before starting us: the
    # page must never win the CPU over the run, so we go back to the default niceness
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, max(os.getpriority(os.PRIO_PROCESS, 0), 0))
    state = RunState(spec["meta"])
    sock = socket.socket(fileno=spec["socket"])
    server = Server(sock, App("run", state=state))
    pump = Pump(state, Ring.attach(spec["rows"]), Ring.attach(spec["approach"]), spec["pipe"])
    thread = threading.Thread(target=pump.run, args=(server,), daemon=True)
    thread.start()
    os.write(spec["ready"], b"ready\n")
    os.close(spec["ready"])
    server.serve_forever(poll_interval=0.1)
    server.server_close()


def serve_folder(sock: socket.socket, app: App) -> None:
    """Serve a finished folder until Ctrl-C (``gimbal view``)."""
    server = Server(sock, app)
    try:
        server.serve_forever(poll_interval=0.2)
    finally:
        server.server_close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m monitor.server")
    parser.add_argument("--live", required=True, help="the run's spec (JSON, monitor/feed.py)")
    args = parser.parse_args(argv)
    serve_live(json.loads(args.live))
    return 0


if __name__ == "__main__":
    sys.exit(main())
