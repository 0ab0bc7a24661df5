"""The explorer's server: :func:`make_server` serves an :class:`~gridnav.explore.model.Explorer` and the page's
static files (``gridnav/explore/static/``) with the standard library's :mod:`http.server` (an
:class:`~http.server.HTTPServer` with a bounded set of threads, :class:`ExploreServer`).

The page keeps the map and its edits and sends the whole map each time, one request at a time;
``POST /api/cancel {"job": ID}`` stops a running oracle or attack. The server writes no file; it answers only
requests whose ``Host`` (and ``Origin``, when sent) is the address it serves (others get 403), and serves only the
files of its static folder. No client can hold it: one thread that never blocks reads each request whole
(:data:`TIMEOUT` seconds for all of it, a body of at most :data:`MAX_BODY` bytes, JSON at most
:data:`~gridnav_env.storage.MAX_JSON_DEPTH` deep) and sends each answer; one of a bounded set of threads computes the
answer in between (:data:`WORKERS`, with :data:`QUEUED` requests more waiting; beyond that, 503 at once). A client
that hangs up is let go quietly; nothing a client sends puts a traceback on the terminal.
"""

from __future__ import annotations

import io
import json
import queue
import re
import selectors
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, HTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from gridnav_env.storage import loads_json

from .model import (
    Explorer,
    RequestError,
    map_npz,
)

#: Where the page's files lie in the installed package.
STATIC_PACKAGE = "gridnav.explore"
STATIC_DIR = "static"

#: Content types of the static files the server may serve, by suffix.
CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                 ".css": "text/css; charset=utf-8", ".svg": "image/svg+xml"}

#: The most bytes a request body may have (a 28x28 map as JSON is about 3 KB); a larger one is answered 413.
MAX_BODY = 1 << 20

#: The most bytes of a request's line and headers; more is answered 431.
MAX_HEADERS = 64 * 1024

#: Seconds a client has to send its whole request (and each write of the answer may wait); more is answered 408.
TIMEOUT = 10.0

#: Threads that answer requests, and requests that may wait for one; a request beyond both is answered 503.
WORKERS = 4
QUEUED = 16

#: Connections whose request is still arriving or whose answer is still leaving (each holds a socket and its bytes,
#: no thread); more are answered 503.
MAX_CONNECTIONS = 128

#: Seconds a client answered 503 is asked to wait (``Retry-After``).
RETRY_AFTER = 1

#: The names of files the server may serve from its static folder.
_NAME = re.compile(r"^[A-Za-z0-9_-]+\.[a-z]+$")

# -- the server ------------------------------------------------------------------------------------
def static_files() -> dict[str, Path]:
    """The page's files by name (the only files the server serves)."""
    root = resources.files(STATIC_PACKAGE) / STATIC_DIR
    return {p.name: Path(str(p)) for p in root.iterdir()
            if p.is_file() and _NAME.match(p.name) and Path(p.name).suffix in CONTENT_TYPES}


def _content_length(text: str | None) -> int | None:
    """The byte count a ``Content-Length`` value announces; None if it is missing or not a plain decimal number."""
    if text is None or not re.fullmatch(r"[0-9]+", text.strip()):
        return None
    digits = text.strip().lstrip("0") or "0"
    return int(digits) if len(digits) <= 18 else 10**18  # a number that long is too large all the same


def _one_line(exc: BaseException) -> str:
    """``Type: message`` of an exception, in one line of at most 300 characters."""
    text = " ".join(str(exc).split())
    line = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return line if len(line) <= 300 else line[:297] + "..."


def _hung_up(exc: BaseException | None) -> bool:
    """Whether ``exc`` says the client went away or stopped reading (nobody left to answer)."""
    return isinstance(exc, (ConnectionError, TimeoutError))


def _answer_bytes(status: HTTPStatus, message: str, extra: dict[str, str] | None = None) -> bytes:
    """A whole HTTP/1.0 answer ``{"error": message}``, for the I/O thread, which has no handler to write it."""
    body = json.dumps({"error": message}).encode()
    head = [f"HTTP/1.0 {status.value} {status.phrase}", "Server: gridnav-explore", "Content-Type: application/json",
            f"Content-Length: {len(body)}", "Cache-Control: no-store", "X-Content-Type-Options: nosniff",
            "Connection: close", *(f"{k}: {v}" for k, v in (extra or {}).items())]
    return ("\r\n".join(head) + "\r\n\r\n").encode("latin-1") + body


@dataclass
class _Departure:
    """An answer still leaving: its bytes, how many the socket took so far, and until when the client may take the
    rest."""

    data: memoryview
    deadline: float
    sent: int = 0


@dataclass
class _Arrival:
    """A request still arriving: who sends it, until when it may, and its bytes so far."""

    address: tuple
    deadline: float
    data: bytearray = field(default_factory=bytearray)
    body_start: int = -1  # where the body starts, once the headers are in
    body_length: int = 0  # the bytes of body to wait for

    def feed(self, data: bytes) -> bool:
        """Add ``data``; whether the request is now whole: its headers, and the body they announce. A missing, bad
        or too large ``Content-Length`` waits for no body: the handler refuses it without reading one."""
        searched = max(0, len(self.data) - 2)
        self.data += data
        if self.body_start < 0:
            ends = [i for i in (self.data.find(b"\n\r\n", searched), self.data.find(b"\n\n", searched)) if i >= 0]
            if not ends:
                return False
            end = min(ends)
            self.body_start = end + (3 if self.data[end + 1] == 13 else 2)  # after the empty line (13: "\r")
            length = None
            for line in bytes(self.data[:end]).split(b"\n")[1:]:
                name, colon, value = line.partition(b":")
                if colon and name.lower() == b"content-length":
                    length = _content_length(value.decode("latin-1"))
                    break  # the first one, as the handler's headers.get reads it
            self.body_length = length if length is not None and length <= MAX_BODY else 0
        return len(self.data) - self.body_start >= self.body_length


class ExploreServer(HTTPServer):
    """An :class:`~http.server.HTTPServer` that serves one :class:`Explorer` to the address it is bound to, and that
    no client can hold.

    ``serve_forever``'s thread only accepts connections. One I/O thread, which never blocks, does all the reading and
    writing: it reads each request until it is whole (a client has ``request_timeout`` seconds for all of it, else it
    is answered 408) and sends each answer (with as long for the client to take it, else it is closed). In between,
    one of ``workers`` threads computes the answer from the request in memory, never touching the client's socket;
    at most ``queued`` more requests wait for one. Beyond that, or beyond ``max_connections`` connections being read
    or written at once, a connection is answered ``503 Service Unavailable`` with ``Retry-After`` at once, without a
    thread. So a client that stalls, whether it never sends its body or never reads its answer, costs a socket for
    ``request_timeout`` seconds, not a thread, and the server's threads are ``workers`` + 1 however many clients
    connect. They start with the first connection and are daemons (as :class:`~http.server.ThreadingHTTPServer`'s
    ``daemon_threads``): stopping the server does not wait for an answer being computed.
    """

    request_queue_size = 64  # connections the kernel holds before they are accepted (socketserver's 5 drops bursts)

    def __init__(self, address: tuple[str, int], explorer: Explorer, *, request_timeout: float | None = None,
                 workers: int | None = None, queued: int | None = None, max_connections: int | None = None) -> None:
        self.request_timeout = TIMEOUT if request_timeout is None else float(request_timeout)
        self.workers = WORKERS if workers is None else int(workers)
        self.queued = QUEUED if queued is None else int(queued)
        self.max_connections = MAX_CONNECTIONS if max_connections is None else int(max_connections)
        self._threads: list[threading.Thread] = []
        self._closed = False
        self._arrivals: queue.SimpleQueue = queue.SimpleQueue()  # accepted connections, for the I/O thread
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()  # whole requests, for the workers (None stops one)
        self._answers: queue.SimpleQueue = queue.SimpleQueue()  # the workers' answers, for the I/O thread
        self._receiving: dict[socket.socket, _Arrival] = {}  # these two are the I/O thread's own
        self._sending: dict[socket.socket, _Departure] = {}
        self._selector = selectors.DefaultSelector()
        self._wakeup, self._waker = socket.socketpair()  # a byte on _waker wakes the I/O thread
        for sock in (self._wakeup, self._waker):
            sock.setblocking(False)
        self._selector.register(self._wakeup, selectors.EVENT_READ)
        self._count_lock = threading.Lock()
        self._in_flight = 0  # requests handed to the workers and not yet answered
        super().__init__(address, ExploreHandler)  # binds (a failure calls server_close, so the above comes first)
        self.explorer = explorer
        self.files = static_files()
        host, port = self.server_address[:2]
        self.url = f"http://{host}:{port}/"
        hosts = {f"{host}:{port}"}
        if host in ("127.0.0.1", "localhost", "::1"):
            hosts |= {f"127.0.0.1:{port}", f"localhost:{port}"}
        self.allowed_hosts = frozenset(hosts)

    @property
    def receiving(self) -> int:
        """Connections whose request is still arriving."""
        return len(self._receiving)

    @property
    def sending(self) -> int:
        """Connections whose answer is still leaving (more than the socket took at once)."""
        return len(self._sending)

    @property
    def in_flight(self) -> int:
        """Requests being answered or waiting for a worker."""
        return self._in_flight

    @property
    def threads(self) -> tuple[threading.Thread, ...]:
        """The server's own threads (the I/O one, then the workers; none before the first connection)."""
        return tuple(self._threads)

    # -- socketserver's hooks ------------------------------------------------------------------------
    def process_request(self, request: socket.socket, client_address: tuple) -> None:  # type: ignore[override]
        """Hand the accepted connection to the I/O thread (the threads start with the first one)."""
        if not self._threads:
            self._threads = [threading.Thread(target=self._serve_io, name="gridnav-explore-io", daemon=True)]
            self._threads += [threading.Thread(target=self._work, name=f"gridnav-explore-{i}", daemon=True)
                              for i in range(self.workers)]
            for thread in self._threads:
                thread.start()
        self._arrivals.put((request, client_address))
        self._wake()

    def handle_error(self, request: Any, client_address: tuple) -> None:
        """One line on the terminal for a fault of the server's own, never a traceback; nothing for a client that
        hung up."""
        exc = sys.exc_info()[1]
        if exc is not None and not _hung_up(exc):
            sys.stderr.write(f"gridnav explore: a request from {client_address[0]} failed: {_one_line(exc)}\n")

    def server_close(self) -> None:
        """Close the listening socket and every connection being read or written; stop the threads (an answer being
        computed is not waited for)."""
        super().server_close()
        self._closed = True
        self._wake()
        if self._threads:
            self._threads[0].join()
            for _ in self._threads[1:]:
                self._jobs.put(None)
        for sock in [*self._receiving, *self._sending]:
            self._drop(sock)
        for waiting in (self._arrivals, self._answers):
            while not waiting.empty():
                self._close(waiting.get()[0])
        self._selector.close()
        self._wakeup.close()
        self._waker.close()

    # -- the I/O thread ---------------------------------------------------------------------------------
    def _wake(self) -> None:
        try:
            self._waker.send(b"\0")
        except OSError:  # the buffer is full (a wake-up is pending anyway) or the server is closed
            pass

    def _serve_io(self) -> None:
        """Read the requests and write the answers as the sockets allow, until the server is closed."""
        while not self._closed:
            deadlines = [c.deadline for c in (*self._receiving.values(), *self._sending.values())]
            timeout = max(0.0, min(deadlines) - time.monotonic()) if deadlines else None
            for key, _ in self._selector.select(timeout):
                sock = key.fileobj
                try:
                    if sock is self._wakeup:
                        self._take_arrivals()
                        self._take_answers()
                    elif sock in self._receiving:
                        self._read(sock)  # type: ignore[arg-type]
                    elif sock in self._sending:
                        self._write(sock)  # type: ignore[arg-type]
                except Exception as exc:  # noqa: BLE001 - one connection's fault must not stop the thread
                    sys.stderr.write(f"gridnav explore: a connection failed: {_one_line(exc)}\n")
                    if sock is not self._wakeup:
                        self._drop(sock)  # type: ignore[arg-type]
            now = time.monotonic()
            for sock, arrival in list(self._receiving.items()):
                if arrival.deadline <= now:
                    self._refuse(sock, HTTPStatus.REQUEST_TIMEOUT,
                                 f"the request did not arrive whole within {self.request_timeout:g} s")
            for sock, departure in list(self._sending.items()):
                if departure.deadline <= now:  # the client does not read its answer: nobody to tell
                    self._drop(sock)

    def _take_arrivals(self) -> None:
        try:
            while self._wakeup.recv(4096):
                pass
        except OSError:  # nothing more to read
            pass
        while not self._arrivals.empty():
            sock, address = self._arrivals.get()
            held = len(self._receiving) + len(self._sending)
            if held >= self.max_connections:
                self._refuse(sock, HTTPStatus.SERVICE_UNAVAILABLE,
                             f"the server holds {held} connections already; try again in a moment", retry=True)
                continue
            sock.setblocking(False)
            self._receiving[sock] = _Arrival(address, time.monotonic() + self.request_timeout)
            self._selector.register(sock, selectors.EVENT_READ)

    def _read(self, sock: socket.socket) -> None:
        arrival = self._receiving[sock]
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return
        except OSError:  # reset by the client
            data = b""
        if not data:  # the client hung up before its request was whole: nobody to answer
            return self._drop(sock)
        if not arrival.feed(data):
            if arrival.body_start < 0 and len(arrival.data) > MAX_HEADERS:
                self._refuse(sock, HTTPStatus.REQUEST_HEADER_FIELDS_TOO_LARGE,
                             f"the request line and headers must be at most {MAX_HEADERS:,} bytes")
            return
        self._selector.unregister(sock)
        del self._receiving[sock]
        with self._count_lock:
            admitted = self._in_flight < self.workers + self.queued
            if admitted:
                self._in_flight += 1
        if not admitted:
            return self._refuse(sock, HTTPStatus.SERVICE_UNAVAILABLE,
                                f"the server is answering {self.workers + self.queued} requests already; "
                                "try again in a moment", retry=True, received=True)
        self._jobs.put((sock, arrival.address, bytes(arrival.data)))

    def _take_answers(self) -> None:
        while not self._answers.empty():
            sock, answer = self._answers.get()
            if not answer:  # nothing to send (a fault that could not be answered)
                self._close(sock)
                continue
            self._sending[sock] = _Departure(memoryview(answer), time.monotonic() + self.request_timeout)
            self._selector.register(sock, selectors.EVENT_WRITE)
            self._write(sock)

    def _write(self, sock: socket.socket) -> None:
        departure = self._sending[sock]
        try:
            departure.sent += sock.send(departure.data[departure.sent:])
        except BlockingIOError:
            return
        except OSError:  # the client hung up: nobody to answer
            return self._drop(sock)
        if departure.sent == len(departure.data):
            self._drop(sock)

    def _refuse(self, sock: socket.socket, status: HTTPStatus, message: str, retry: bool = False,
                received: bool = False) -> None:
        """Answer ``status`` with ``{"error": message}`` (as far as the socket takes it without waiting: a few hundred
        bytes into an empty buffer) and close."""
        try:
            sock.setblocking(False)
            sock.send(_answer_bytes(status, message, {"Retry-After": str(RETRY_AFTER)} if retry else None))
            if not received:  # read what the client sent, so that closing does not reset the connection
                sock.recv(65536)
        except OSError:
            pass
        self._drop(sock)

    def _drop(self, sock: socket.socket) -> None:
        """Forget the connection and close it."""
        self._receiving.pop(sock, None)
        self._sending.pop(sock, None)
        try:
            self._selector.unregister(sock)
        except (KeyError, ValueError):  # not registered, or closed already
            pass
        self._close(sock)

    @staticmethod
    def _close(sock: socket.socket) -> None:
        try:
            sock.shutdown(socket.SHUT_WR)
        except OSError:
            pass
        sock.close()

    # -- the workers ------------------------------------------------------------------------------------
    def _work(self) -> None:
        """Answer whole requests in memory, one at a time, and hand the answers to the I/O thread, until told to
        stop."""
        while (job := self._jobs.get()) is not None:
            sock, address, received = job
            answer = b""
            try:
                handler = self.RequestHandlerClass(sock, address, self, received=received)  # type: ignore[call-arg]
                answer = handler.answer  # type: ignore[attr-defined]
            except Exception:  # noqa: BLE001 - one line on the terminal, the thread goes on
                self.handle_error(sock, address)
            finally:
                with self._count_lock:
                    self._in_flight -= 1
                self._answers.put((sock, answer))
                self._wake()


class ExploreHandler(BaseHTTPRequestHandler):
    """The page's files at ``/`` and ``/static/NAME``, and the JSON API under ``/api/``.

    ``received`` is the whole request, as :class:`ExploreServer` read it: the handler reads it from memory and writes
    its answer to memory (``answer``, for the server to send), never touching the client's socket. None reads and
    writes the socket, as a stdlib handler does.
    """

    server: ExploreServer
    server_version = "gridnav-explore"
    _answered = False  # whether the answer's headers went out (a fault after that cannot be answered 500)

    def __init__(self, request: Any, client_address: tuple, server: Any, *, received: bytes | None = None) -> None:
        self.received = received
        self.answer = b""
        super().__init__(request, client_address, server)

    def setup(self) -> None:
        if self.received is None:
            self.timeout = getattr(self.server, "request_timeout", TIMEOUT)  # each read and write of the socket
            return super().setup()
        self.connection = self.request
        self.rfile = io.BytesIO(self.received)
        self.wfile = io.BytesIO()

    def finish(self) -> None:
        if self.received is not None:
            self.answer = self.wfile.getvalue()
        super().finish()

    def handle(self) -> None:
        """Answer the request. A fault of the server's own is answered 500 (when the client still listens) and shown
        on the terminal in one line; a client that hangs up or stops reading (on a socket the handler reads and
        writes itself) is let go quietly."""
        try:
            super().handle()
        except Exception as exc:  # noqa: BLE001 - whatever a client sends, no traceback on the terminal
            self.close_connection = True
            if not _hung_up(exc):
                self._fail(exc)

    def _fail(self, exc: Exception) -> None:
        line = _one_line(exc)
        request = " ".join(getattr(self, "requestline", "").split()[:2])[:200] or "a request"
        sys.stderr.write(f"gridnav explore: {request} failed: {line}\n")
        if self.received is not None:  # nothing has left yet: the 500 replaces what was written
            self.wfile = io.BytesIO()
        elif self._answered:
            return
        self._headers_buffer = []
        try:
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"the server failed on this request ({line})")
        except OSError:
            pass

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base class's name
        """Quiet: the terminal shows the URL, not every click."""

    # -- answers -------------------------------------------------------------------------------
    def _send(self, status: int, body: bytes, content_type: str, extra: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Content-Security-Policy", "default-src 'self'; img-src 'self' blob: data:")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self._answered = True
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, obj: Any) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json")

    def _error(self, status: int, message: str) -> None:
        self._json(status, {"error": message})

    def _same_origin(self) -> bool:
        """Whether the request comes from the page this server serves (Host, and Origin when sent)."""
        if self.headers.get("Host", "") not in self.server.allowed_hosts:
            return False
        origin = self.headers.get("Origin")
        if origin is not None and origin not in {f"http://{h}" for h in self.server.allowed_hosts}:
            return False
        return self.headers.get("Sec-Fetch-Site", "same-origin") in ("same-origin", "none")

    # -- methods ---------------------------------------------------------------------------------
    def do_GET(self) -> None:  # noqa: N802 - BaseHTTPRequestHandler's name
        if not self._same_origin():
            return self._error(HTTPStatus.FORBIDDEN, "requests from other origins are refused")
        url = urlsplit(self.path)
        try:
            if url.path in ("/", "/index.html"):
                return self._file("index.html")
            if url.path.startswith("/static/"):
                return self._file(url.path[len("/static/"):])
            if url.path == "/api/info":
                return self._json(HTTPStatus.OK, self.server.explorer.info())
            if url.path == "/api/map":
                query = parse_qs(url.query)
                source = query.get("source", ["authors"])[0]
                key = "seed" if source == "generated" else "index"
                text = query.get(key, ["0"])[0]
                if not re.fullmatch(r"\d{1,10}", text):
                    raise RequestError(f"{key} must be a non-negative integer, got {text!r}")
                return self._json(HTTPStatus.OK, self.server.explorer.map(source, int(text)))
        except RequestError as exc:
            return self._error(HTTPStatus.BAD_REQUEST, str(exc))
        return self._error(HTTPStatus.NOT_FOUND, f"no such page: {url.path}")

    do_HEAD = do_GET

    def do_POST(self) -> None:  # noqa: N802 - BaseHTTPRequestHandler's name
        if not self._same_origin():
            return self._error(HTTPStatus.FORBIDDEN, "requests from other origins are refused")
        routes = {"/api/plan": self.server.explorer.plan, "/api/overlay": self.server.explorer.overlay,
                  "/api/attack": self.server.explorer.attack, "/api/cancel": self.server.explorer.cancel}
        path = urlsplit(self.path).path
        if path not in routes and path != "/api/npz":
            return self._error(HTTPStatus.NOT_FOUND, f"no such endpoint: POST {path}")
        try:
            payload = self._body()
            if path == "/api/npz":
                body = map_npz(payload, self.server.explorer.size)
                return self._send(HTTPStatus.OK, body, "application/octet-stream",
                                  {"Content-Disposition": 'attachment; filename="gridnav_map.npz"'})
            return self._json(HTTPStatus.OK, routes[path](payload))
        except RequestError as exc:
            return self._error(exc.status, str(exc))
        except ValueError as exc:  # a map the package's own checks refuse
            return self._error(HTTPStatus.BAD_REQUEST, str(exc))

    def _body(self) -> Any:
        """The request's JSON, its length checked before a byte of it is read; :class:`RequestError` (400, 411 or
        413) with what is wrong: no or a bad ``Content-Length``, too large, not JSON, not UTF-8, nested too deep."""
        text = self.headers.get("Content-Length")
        if text is None:
            raise RequestError("send the request body with a Content-Length header", HTTPStatus.LENGTH_REQUIRED)
        length = _content_length(text)
        if length is None:
            raise RequestError(f"Content-Length must be a number of bytes, got {text[:40]!r}")
        if length > MAX_BODY:
            raise RequestError(f"the request body must be at most {MAX_BODY:,} bytes, its Content-Length is "
                               f"{text.strip()[:40]}", HTTPStatus.REQUEST_ENTITY_TOO_LARGE)
        if "json" not in self.headers.get("Content-Type", ""):
            raise RequestError("send the request body as JSON (Content-Type: application/json)")
        data = self.rfile.read(length)
        if len(data) < length:
            raise RequestError(f"the request body ended after {len(data):,} of the {length:,} bytes its "
                               "Content-Length announced")
        try:
            return loads_json(data or b"null", "the request body", max_bytes=MAX_BODY)
        except ValueError as exc:  # too large, too deep, not UTF-8, not JSON: one line saying which
            raise RequestError(str(exc)) from None

    def _file(self, name: str) -> None:
        path = self.server.files.get(name)  # a name of the static folder, never a path built from the request
        if path is None:
            return self._error(HTTPStatus.NOT_FOUND, f"no such file: {name}")
        self._send(HTTPStatus.OK, path.read_bytes(), CONTENT_TYPES[path.suffix])


def make_server(explorer: Explorer, host: str = "127.0.0.1", port: int = 0, **limits: Any) -> ExploreServer:
    """An :class:`ExploreServer` bound to ``host:port`` (0: any free port; its URL is ``server.url``); ``limits``
    are its keywords ``request_timeout``, ``workers``, ``queued`` and ``max_connections`` (default: the module's
    :data:`TIMEOUT`, :data:`WORKERS`, :data:`QUEUED`, :data:`MAX_CONNECTIONS`).

    Raises:
        OSError: the port is in use, or the address cannot be bound; the message says which.
    """
    try:
        return ExploreServer((host, port), explorer, **limits)
    except OSError as exc:
        reason = "is in use" if getattr(exc, "errno", None) in (98, 48, 10048) else f"cannot be bound: {exc.strerror}"
        raise OSError(f"port {port} on {host} {reason}; pick another with --port") from None


__all__ = ["ExploreHandler", "ExploreServer", "make_server", "static_files"]
