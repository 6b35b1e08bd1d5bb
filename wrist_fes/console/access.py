# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Who may use the console: a random token per start, same-origin requests only.

Every request (page, assets, WebSocket, actions) must carry the token of this
start (``?token=`` or the ``X-Console-Token`` header); without it the answer is
401, with a wrong one 403. A request whose ``Origin`` is not the console's own
(``http://127.0.0.1:PORT`` or ``http://localhost:PORT``) gets 403, so another
page open in the same browser cannot arm the stimulator; a WebSocket upgrade
without an ``Origin`` is refused too (browsers always send one). The ``Host``
header must name the console itself (a DNS-rebinding page gets 403).
"""

from dataclasses import dataclass
import hmac
import secrets
from urllib.parse import parse_qs, urlsplit

TOKEN_BYTES = 24
TOKEN_HEADER = 'x-console-token'
LOCAL_NAMES = ('127.0.0.1', 'localhost', '[::1]')


def new_token() -> str:
    """Return a fresh URL-safe random token (24 bytes of entropy)."""
    return secrets.token_urlsafe(TOKEN_BYTES)


@dataclass(frozen=True)
class Verdict:
    """The answer to one request: HTTP status (200 allowed) and the reason if refused."""

    status: int
    reason: str = ''

    @property
    def allowed(self) -> bool:
        """Return True if the request may proceed."""
        return self.status == 200


ALLOWED = Verdict(200)


def token_of(target: str, headers: dict[str, str]) -> str | None:
    """Return the token a request carries (query ``token`` first, then the header)."""
    values = parse_qs(urlsplit(target).query).get('token')
    if values:
        return values[0]
    return headers.get(TOKEN_HEADER)


def allowed_hosts(bind_host: str, port: int) -> frozenset[str]:
    """Return the host[:port] values the console answers to."""
    names = set(LOCAL_NAMES) | {bind_host}
    return frozenset(f'{name}:{port}' for name in names)


def allowed_origins(bind_host: str, port: int) -> frozenset[str]:
    """Return the Origin values of the console's own page."""
    return frozenset(f'http://{host}' for host in allowed_hosts(bind_host, port))


class AccessPolicy:
    """
    The checks of one console start.

    :param token: the token of this start.
    :param bind_host: the address the server listens on (127.0.0.1 by default).
    :param port: its TCP port.
    """

    def __init__(self, token: str, bind_host: str, port: int) -> None:
        if len(token) < 16:
            raise ValueError(f'token of {len(token)} characters: allowed at least 16')
        self.token = token
        self.hosts = allowed_hosts(bind_host, port)
        self.origins = allowed_origins(bind_host, port)

    def check(self, target: str, headers: dict[str, str], websocket: bool = False) -> Verdict:
        """
        Judge one request.

        :param target: the request target (path and query).
        :param headers: request headers with lower-case names.
        :param websocket: True for a WebSocket upgrade (an Origin is then required).
        """
        host = headers.get('host', '')
        if host.lower() not in self.hosts:
            return Verdict(403, f'Host {host!r} is not this console (allowed: '
                                f'{", ".join(sorted(self.hosts))})')
        origin = headers.get('origin')
        if origin is None and websocket:
            return Verdict(403, 'WebSocket without an Origin header')
        if origin is not None and origin.lower() not in self.origins:
            return Verdict(403, f'foreign Origin {origin!r} (allowed: '
                                f'{", ".join(sorted(self.origins))})')
        given = token_of(target, headers)
        if not given:
            return Verdict(401, 'no token: open the URL printed in the console log '
                                '(http://127.0.0.1:PORT/?token=...)')
        if not hmac.compare_digest(given.encode('utf-8'), self.token.encode('utf-8')):
            return Verdict(403, 'wrong token (a new one is made at every start)')
        return ALLOWED
