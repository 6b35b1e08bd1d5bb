# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The console's HTTP/WebSocket server on a localhost socket, with a fake backend."""

import json
import os
import socket
import threading
import urllib.error
import urllib.request

import pytest

from wrist_fes.console import websocket as ws
from wrist_fes.console.app import ConsoleApp
from wrist_fes.console.server import asset_names, ConsoleServer

TOKEN = 'T' * 32


class SlowBackend:
    """arm() blocks until released; stop() answers at once."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.calls: list = []

    def stop(self):
        self.calls.append('stop')
        return True, 'stopped'

    def arm(self, on):
        self.calls.append(f'arm {on}')
        self.release.wait(10)
        return True, 'arm: ok'

    def reference(self, angle_deg):
        self.calls.append(f'reference {angle_deg:g}')

    def start_identification(self):
        return False, 'no identification node'

    def record(self, on):
        return False, 'not recording'


@pytest.fixture
def server():
    app = ConsoleApp(SlowBackend())
    app.set_subject({'subject.id': 'S1'}, 60.0)
    logs: list = []
    made = ConsoleServer(app, TOKEN, '127.0.0.1', 0, lambda level, text: logs.append(text))
    made.logs = logs
    made.start()
    try:
        yield made
    finally:
        made.app.backend.release.set()
        made.close()


class Client:
    """A minimal WebSocket client (masked frames), enough to talk to the console."""

    def __init__(self, port: int, session: str = 'tab1', origin: str | None = None) -> None:
        self.sock = socket.create_connection(('127.0.0.1', port), timeout=5)
        key = 'dGhlIHNhbXBsZSBub25jZQ=='
        origin = origin or f'http://127.0.0.1:{port}'
        self.sock.sendall((f'GET /ws?token={TOKEN}&session={session} HTTP/1.1\r\n'
                           f'Host: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n'
                           f'Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n'
                           f'Sec-WebSocket-Version: 13\r\nOrigin: {origin}\r\n\r\n').encode())
        head = b''
        while b'\r\n\r\n' not in head:
            head += self.sock.recv(1)
        self.status = int(head.split(b' ')[1])
        assert self.status != 101 or ws.accept_key(key).encode() in head
        self._buffer = b''

    def send(self, message: dict) -> None:
        payload = json.dumps(message).encode()
        mask = os.urandom(4)
        self.sock.sendall(bytes([0x81, 0x80 | len(payload)]) + mask + ws.unmask(payload, mask))

    def frame(self) -> tuple[int, bytes]:
        while True:
            if len(self._buffer) >= 2:
                size, offset = self._buffer[1] & 0x7F, 2
                if size == 126 and len(self._buffer) >= 4:
                    size, offset = int.from_bytes(self._buffer[2:4], 'big'), 4
                elif size == 127 and len(self._buffer) >= 10:
                    size, offset = int.from_bytes(self._buffer[2:10], 'big'), 10
                if size < 126 or offset > 2:
                    if len(self._buffer) >= offset + size:
                        opcode = self._buffer[0] & 0x0F
                        data = self._buffer[offset:offset + size]
                        self._buffer = self._buffer[offset + size:]
                        return opcode, data
            chunk = self.sock.recv(65536)
            assert chunk, 'the console closed the connection'
            self._buffer += chunk

    def message(self, kind: str) -> dict:
        while True:
            opcode, data = self.frame()
            if opcode == ws.OP_TEXT:
                message = json.loads(data)
                if message['type'] == kind:
                    return message

    def close(self) -> None:
        self.sock.close()


def _get(server, path: str, headers: dict | None = None) -> tuple[int, bytes, dict]:
    request = urllib.request.Request(f'http://127.0.0.1:{server.port}{path}',
                                     headers=headers or {})
    try:
        with urllib.request.urlopen(request, timeout=5) as response:
            return response.status, response.read(), dict(response.headers)
    except urllib.error.HTTPError as err:
        return err.code, err.read(), dict(err.headers)


def test_page_and_assets_need_the_token_and_carry_it(server):
    status, body, headers = _get(server, f'/?token={TOKEN}')
    assert status == 200 and TOKEN.encode() in body
    assert f'/static/console.js?token={TOKEN}'.encode() in body
    assert "frame-ancestors 'none'" in headers['Content-Security-Policy']
    assert headers['X-Frame-Options'] == 'DENY'
    for name in asset_names():
        if name != 'index.html':
            assert _get(server, f'/static/{name}?token={TOKEN}')[0] == 200
            assert _get(server, f'/static/{name}')[0] == 401
    assert _get(server, f'/static/../server.py?token={TOKEN}')[0] == 404
    assert _get(server, f'/figure/x.png?token={TOKEN}')[0] == 404
    assert _get(server, '/')[0] == 401
    assert 'refused GET /: 401' in server.logs[-1]


def test_websocket_hello_updates_and_pings(server):
    client = Client(server.port)
    assert client.status == 101
    hello = client.message('hello')
    assert hello['config']['angle_max_deg'] == 60.0
    server.app.add_sample('angle', 1.0, 12.5)
    seen_ping = False
    while not seen_ping:
        opcode, _ = client.frame()
        seen_ping = opcode == ws.OP_PING
    update = client.message('update')
    assert update['subject'] == {'subject.id': 'S1'}
    client.close()


def test_foreign_origin_websocket_is_refused(server):
    client = Client(server.port, origin='http://evil.example')
    assert client.status == 403
    assert 'foreign Origin' in server.logs[-1]


def test_stop_is_answered_while_an_arm_waits_for_its_service(server):
    client = Client(server.port)
    client.send({'type': 'arm_request', 'id': 1})
    code = client.message('reply')['code']
    client.send({'type': 'arm_confirm', 'id': 2, 'code': code})
    client.send({'type': 'stop', 'id': 3})
    reply = client.message('reply')
    assert reply['id'] == 3 and reply['message'] == 'stopped', 'STOP queued behind the arm'
    assert server.app.backend.calls[-1] == 'stop'
    server.app.backend.release.set()
    assert client.message('reply')['id'] == 2
    client.close()


def test_closing_the_page_reaches_the_policy(server):
    client = Client(server.port, session='tab9')
    client.message('hello')
    done = threading.Event()
    closed = server.app.closed

    def spy(session, now):
        closed(session, now)
        if session == 'tab9':
            done.set()
    server.app.closed = spy
    client.close()
    assert done.wait(5), 'the console never noticed the closed page'


def test_http_actions_and_their_limits(server):
    def post(path: str, body: bytes, headers: dict | None = None) -> tuple[int, dict]:
        request = urllib.request.Request(f'http://127.0.0.1:{server.port}{path}', data=body,
                                         headers=headers or {}, method='POST')
        try:
            with urllib.request.urlopen(request, timeout=5) as response:
                return response.status, json.loads(response.read())
        except urllib.error.HTTPError as err:
            text = err.read()
            return err.code, json.loads(text) if text.startswith(b'{') else {'text': text}
    assert post(f'/api/stop?token={TOKEN}', b'{}') == (200, {
        'type': 'reply', 'id': None, 'ok': True, 'message': 'stopped'})
    status, reply = post(f'/api/reference?token={TOKEN}', b'{"value": 61}')
    assert status == 409 and 'allowed 0 to 60 deg' in reply['message']
    status, reply = post(f'/api/arm_request?token={TOKEN}', b'{}')
    assert status == 409 and 'arming needs the page' in reply['message']
    assert post(f'/api/reference?token={TOKEN}', b'[1]')[0] == 400
    assert post(f'/api/reference?token={TOKEN}', b'{bad')[0] == 400
    assert post(f'/api/stop?token={TOKEN}', b'{}', {'Origin': 'http://evil.example'})[0] == 403
    assert 'reference 61' not in ' '.join(server.app.backend.calls)
