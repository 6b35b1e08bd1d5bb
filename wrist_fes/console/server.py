# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The console's HTTP and WebSocket server, on the standard library only.

One thread per connection (``socketserver.ThreadingTCPServer``), a broadcaster
thread that sends every open page an update at ``rate_hz`` and a WebSocket ping
every ``PING_PERIOD_S``, and a watch thread that applies the lost-page policy
every ``WATCH_PERIOD_S``.
Routes (every one needs the token, see :mod:`wrist_fes.console.access`):

========================  ====================================================
``GET /``                 the page (assets referenced with the token)
``GET /static/<file>``    the page's JavaScript and CSS, shipped in the package
``GET /api/state``        one update as JSON (for scripts and tests)
``POST /api/<type>``      one page message as JSON (stop, reference, record, ...)
``GET /ws``               the page's WebSocket (JSON messages both ways)
========================  ====================================================
"""

from collections.abc import Callable
from dataclasses import dataclass, field
import http.server
import importlib.resources
import json
import socket
import socketserver
import sys
import threading
import time
from urllib.parse import parse_qs, unquote, urlsplit

from wrist_fes.console import websocket as ws
from wrist_fes.console.access import AccessPolicy, Verdict
from wrist_fes.console.app import ConsoleApp

PING_PERIOD_S = 0.2
WATCH_PERIOD_S = 0.02  # the lost-page policy is checked this often, s
SEND_TIMEOUT_S = 1.0  # a page that does not read for this long is dropped, s
ASSET_TYPES = {'.html': 'text/html; charset=utf-8', '.js': 'text/javascript; charset=utf-8',
               '.css': 'text/css; charset=utf-8'}
MAX_BODY_BYTES = 16 * 1024
HTTP_REFUSED = ('arm_request', 'arm_confirm')  # only a watched page may arm


def asset_names() -> list[str]:
    """Return the names of the page's assets shipped in the package (static/)."""
    folder = importlib.resources.files('wrist_fes.console') / 'static'
    return sorted(p.name for p in folder.iterdir() if p.is_file())


def read_asset(name: str) -> bytes:
    """Return one shipped asset's bytes."""
    return (importlib.resources.files('wrist_fes.console') / 'static' / name).read_bytes()


@dataclass
class PageConnection:
    """One open WebSocket: its page session, update cursor and a send lock."""

    sock: socket.socket
    session: str
    cursor: dict = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)
    alive: bool = True

    def send(self, data: bytes) -> bool:
        """Send bytes; return False (and mark the page dead) if that fails."""
        with self.lock:
            if not self.alive:
                return False
            try:
                self.sock.sendall(data)
                return True
            except OSError:
                self.alive = False
                return False


class ConsoleServer:
    """
    Serve the console on ``host:port`` (port 0: any free port).

    :param app: the console's logic.
    :param token: this start's token.
    :param log: called with (level 'INFO'|'WARN', text) for refused requests and events.
    :param rate_hz: page updates per second.
    """

    def __init__(self, app: ConsoleApp, token: str, host: str = '127.0.0.1', port: int = 0,
                 log: Callable[[str, str], None] = lambda level, text: None,
                 rate_hz: float = 25.0, clock: Callable[[], float] = time.monotonic,
                 wall: Callable[[], float] = time.time) -> None:
        if not 1.0 <= rate_hz <= 100.0:
            raise ValueError(f'rate_hz={rate_hz!r}: allowed 1 to 100 Hz')
        self.app = app
        self.log = log
        self.rate_hz = rate_hz
        self.clock = clock
        self.wall = wall
        self.pages: list[PageConnection] = []
        self._pages_lock = threading.Lock()
        self._stop = threading.Event()
        handler = type('Handler', (_Handler,), {'console': self})
        self.httpd = _Server((host, port), handler)
        self.host = host
        self.port = self.httpd.server_address[1]
        self.access = AccessPolicy(token, host, self.port)
        self.token = token
        self._threads = [threading.Thread(target=self.httpd.serve_forever,
                                          kwargs={'poll_interval': 0.1}, daemon=True,
                                          name='console-http'),
                         threading.Thread(target=self._broadcast, daemon=True,
                                          name='console-broadcast'),
                         threading.Thread(target=self._watch, daemon=True,
                                          name='console-watch')]

    @property
    def url(self) -> str:
        """Return the URL to open (with the token)."""
        return f'http://{self.host}:{self.port}/?token={self.token}'

    def start(self) -> None:
        """Start serving in background threads."""
        for thread in self._threads:
            thread.start()

    def close(self) -> None:
        """Close every page and stop serving."""
        self._stop.set()
        with self._pages_lock:
            pages = list(self.pages)
        for page in pages:
            page.send(ws.encode_close(ws.CLOSE_NORMAL, 'console stopped'))
            page.alive = False
            try:
                page.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self.httpd.shutdown()
        self.httpd.server_close()
        for thread in self._threads:
            thread.join(timeout=2.0)

    # ------------------------------------------------------------------ pages

    def add_page(self, page: PageConnection) -> None:
        """Register an open WebSocket."""
        with self._pages_lock:
            self.pages.append(page)
        self.app.opened(page.session, self.clock())

    def remove_page(self, page: PageConnection) -> None:
        """Forget a closed WebSocket."""
        page.alive = False
        with self._pages_lock:
            if page in self.pages:
                self.pages.remove(page)
        self.app.closed(page.session, self.clock())

    def _broadcast(self) -> None:
        period = 1.0 / self.rate_hz
        next_ping = 0.0
        next_t = self.clock()
        while not self._stop.is_set():
            now = self.clock()
            with self._pages_lock:
                pages = list(self.pages)
            ping = now >= next_ping
            if ping:
                next_ping = now + PING_PERIOD_S
            for page in pages:
                frame = ws.encode_text(json.dumps(self.app.update(page.cursor, now,
                                                                  self.wall())))
                if not page.send(frame) or (ping and not page.send(
                        ws.encode_frame(ws.OP_PING, b'console'))):
                    self._drop(page)
            next_t += period
            self._stop.wait(max(0.0, next_t - self.clock()))
            if self.clock() - next_t > 1.0:
                next_t = self.clock()

    def _watch(self) -> None:
        while not self._stop.wait(WATCH_PERIOD_S):
            reason = self.app.tick(self.clock())
            if reason is not None:
                self.log('WARN', f'stimulation stopped: {reason}')

    def _drop(self, page: PageConnection) -> None:
        try:
            page.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass

    def refused(self, verdict: Verdict, what: str) -> None:
        """Log a refused request."""
        self.log('WARN', f'refused {what}: {verdict.status} {verdict.reason}')


class _Server(socketserver.ThreadingMixIn, http.server.HTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def handle_error(self, request, client_address) -> None:
        """Ignore a client that went away (reset, broken pipe, timeout); print others."""
        if isinstance(sys.exc_info()[1], (ConnectionError, TimeoutError)):
            return
        super().handle_error(request, client_address)


class _Handler(http.server.BaseHTTPRequestHandler):
    """One HTTP connection (and, after an upgrade, one WebSocket)."""

    console: ConsoleServer
    protocol_version = 'HTTP/1.1'
    server_version = 'wrist_fes-console'

    def log_message(self, format: str, *args) -> None:  # noqa: A002 - the base's name
        """Silence the per-request log (refusals are logged by the console)."""

    def _headers(self) -> dict[str, str]:
        return {k.lower(): v for k, v in self.headers.items()}

    def _security_headers(self) -> None:
        port = self.console.port
        self.send_header('Cache-Control', 'no-store')
        self.send_header('X-Content-Type-Options', 'nosniff')
        self.send_header('X-Frame-Options', 'DENY')
        self.send_header('Referrer-Policy', 'no-referrer')
        self.send_header('Content-Security-Policy',
                         "default-src 'self'; img-src 'self' data:; "
                         f"connect-src 'self' ws://127.0.0.1:{port} ws://localhost:{port}; "
                         "frame-ancestors 'none'")

    def _send(self, status: int, body: bytes, content_type: str = 'text/plain; charset=utf-8'
              ) -> None:
        self.send_response(status)
        self.send_header('Content-Type', content_type)
        self.send_header('Content-Length', str(len(body)))
        self._security_headers()
        self.end_headers()
        if self.command != 'HEAD':
            self.wfile.write(body)

    def _json(self, status: int, data: dict) -> None:
        self._send(status, json.dumps(data).encode('utf-8'), 'application/json')

    def _allowed(self, websocket: bool = False) -> bool:
        verdict = self.console.access.check(self.path, self._headers(), websocket)
        if verdict.allowed:
            return True
        self.console.refused(verdict, f'{self.command} {urlsplit(self.path).path}')
        self._send(verdict.status, (verdict.reason + '\n').encode('utf-8'))
        return False

    def do_GET(self) -> None:  # noqa: N802 - the base class's name
        """Serve the page, an asset, the state or the WebSocket."""
        path = urlsplit(self.path).path
        if not self._allowed(websocket=path == '/ws'):
            return
        if path in ('/', '/index.html'):
            self._page()
        elif path.startswith('/static/'):
            self._asset(unquote(path[len('/static/'):]))
        elif path == '/api/state':
            console = self.console
            self._json(200, console.app.update({}, console.clock(), console.wall()))
        elif path == '/ws':
            self._websocket()
        else:
            self._send(404, b'not found\n')

    def do_POST(self) -> None:  # noqa: N802 - the base class's name
        """Act on one message: POST /api/<type> with a JSON object body."""
        path = urlsplit(self.path).path
        if not self._allowed():
            return
        if not path.startswith('/api/'):
            self._send(404, b'not found\n')
            return
        length = int(self.headers.get('Content-Length') or 0)
        if length > MAX_BODY_BYTES:
            self._send(413, f'body of {length} bytes: allowed {MAX_BODY_BYTES}\n'.encode())
            return
        try:
            message = json.loads(self.rfile.read(length) or b'{}')
        except json.JSONDecodeError as err:
            self._send(400, f'body is not JSON: {err}\n'.encode())
            return
        if not isinstance(message, dict):
            self._send(400, b'body must be a JSON object\n')
            return
        message['type'] = path[len('/api/'):]
        if message['type'] in HTTP_REFUSED:
            self._json(409, {'type': 'reply', 'id': None, 'ok': False, 'message': (
                "arming needs the page: the console watches the arming page's WebSocket "
                'and stops stimulation when it is gone')})
            return
        session = self.headers.get('X-Console-Session', 'http')
        reply = self.console.app.handle(session, message, self.console.clock())
        self._json(200 if reply.ok else 409, reply.to_json(None))

    def _page(self) -> None:
        html = read_asset('index.html').decode('utf-8')
        html = html.replace('{{TOKEN}}', self.console.token)
        self._send(200, html.encode('utf-8'), ASSET_TYPES['.html'])

    def _asset(self, name: str) -> None:
        if name not in asset_names() or name == 'index.html':
            self._send(404, b'no such asset\n')
            return
        suffix = name[name.rfind('.'):]
        self._send(200, read_asset(name), ASSET_TYPES.get(suffix, 'application/octet-stream'))

    # ------------------------------------------------------------------ WebSocket

    def _websocket(self) -> None:
        headers = self._headers()
        key = headers.get('sec-websocket-key', '')
        if 'websocket' not in headers.get('upgrade', '').lower() \
                or headers.get('sec-websocket-version') != '13' or not ws.valid_client_key(key):
            self._send(400, b'expected a WebSocket upgrade (version 13, a valid key)\n')
            return
        session = _session_of(self.path)
        self.send_response(101, 'Switching Protocols')
        self.send_header('Upgrade', 'websocket')
        self.send_header('Connection', 'Upgrade')
        self.send_header('Sec-WebSocket-Accept', ws.accept_key(key))
        self.end_headers()
        self.wfile.flush()
        sock = self.connection
        sock.settimeout(SEND_TIMEOUT_S)
        page = PageConnection(sock, session)
        console = self.console
        page.send(ws.encode_text(json.dumps({'type': 'hello', 'session': session,
                                             'config': console.app.config()})))
        console.add_page(page)
        try:
            self._read_frames(page)
        finally:
            console.remove_page(page)
            self.close_connection = True

    def _read_frames(self, page: PageConnection) -> None:
        decoder = ws.FrameDecoder()
        console = self.console
        while page.alive:
            try:
                data = page.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            if not data:
                return
            try:
                messages = decoder.feed(data)
            except ws.WebSocketError as err:
                page.send(ws.encode_close(err.code, str(err)[:100]))
                console.log('WARN', f'WebSocket closed: {err}')
                return
            console.app.contact(page.session, console.clock())
            for message in messages:
                if not self._on_message(page, message):
                    return

    def _on_message(self, page: PageConnection, message: ws.Message) -> bool:
        if message.opcode == ws.OP_CLOSE:
            page.send(ws.encode_close(ws.close_code(message) or ws.CLOSE_NORMAL))
            return False
        if message.opcode == ws.OP_PING:
            page.send(ws.encode_frame(ws.OP_PONG, message.data))
            return True
        if message.opcode != ws.OP_TEXT:
            return True
        try:
            request = json.loads(message.text)
        except json.JSONDecodeError:
            request = None
        if not isinstance(request, dict):
            page.send(ws.encode_text(json.dumps({'type': 'reply', 'id': None, 'ok': False,
                                                 'message': 'not a JSON object'})))
            return True
        if request.get('type') == 'alive':
            return True
        if request.get('type') == 'stop':
            self._answer(page, request)  # at once, on this thread: nothing queues before it
        else:  # arm and identification wait for a service: never block a STOP behind them
            threading.Thread(target=self._answer, args=(page, request), daemon=True).start()
        return True

    def _answer(self, page: PageConnection, request: dict) -> None:
        reply = self.console.app.handle(page.session, request, self.console.clock())
        page.send(ws.encode_text(json.dumps(reply.to_json(request.get('id')))))


def _session_of(target: str) -> str:
    """Return the page session id of a WebSocket URL (``session=``; 'anonymous' if none)."""
    values = parse_qs(urlsplit(target).query).get('session')
    session = values[0] if values else 'anonymous'
    return session[:64] if session.isascii() and session.isprintable() else 'anonymous'
