# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Token, Origin and Host checks of the console (pure)."""

import pytest

from wrist_fes.console.access import AccessPolicy, new_token, token_of

TOKEN = 'a' * 32
HOST = {'host': '127.0.0.1:8765'}


@pytest.fixture
def policy():
    return AccessPolicy(TOKEN, '127.0.0.1', 8765)


def test_tokens_are_new_and_long():
    tokens = {new_token() for _ in range(100)}
    assert len(tokens) == 100 and all(len(t) >= 32 for t in tokens)
    with pytest.raises(ValueError, match='at least 16'):
        AccessPolicy('short', '127.0.0.1', 1)


def test_token_from_the_query_or_the_header():
    assert token_of('/?token=abc', {}) == 'abc'
    assert token_of('/api/state', {'x-console-token': 'def'}) == 'def'
    assert token_of('/', {}) is None


def test_right_token_from_the_console_itself_is_allowed(policy):
    for host in ('127.0.0.1:8765', 'localhost:8765', 'LOCALHOST:8765'):
        assert policy.check(f'/?token={TOKEN}', {'host': host}).allowed
    assert policy.check(f'/ws?token={TOKEN}', {**HOST, 'origin': 'http://127.0.0.1:8765'},
                        websocket=True).allowed
    assert policy.check(f'/?token={TOKEN}', {**HOST, 'origin': 'http://localhost:8765'}).allowed


@pytest.mark.parametrize('target,headers,websocket,status,words', [
    ('/', HOST, False, 401, 'no token'),
    ('/?token=', HOST, False, 401, 'no token'),
    ('/?token=' + 'b' * 32, HOST, False, 403, 'wrong token'),
    (f'/?token={TOKEN}', {**HOST, 'origin': 'http://evil.example'}, False, 403, 'foreign Origin'),
    (f'/?token={TOKEN}', {**HOST, 'origin': 'http://127.0.0.1:9999'}, False, 403, 'foreign'),
    (f'/?token={TOKEN}', {**HOST, 'origin': 'https://127.0.0.1:8765'}, False, 403, 'foreign'),
    (f'/?token={TOKEN}', {**HOST, 'origin': 'null'}, False, 403, 'foreign Origin'),
    (f'/ws?token={TOKEN}', HOST, True, 403, 'without an Origin'),
    (f'/?token={TOKEN}', {'host': 'attacker.example:8765'}, False, 403, 'Host'),
    (f'/?token={TOKEN}', {}, False, 403, 'Host'),
])
def test_refusals_name_the_cause(policy, target, headers, websocket, status, words):
    verdict = policy.check(target, headers, websocket)
    assert not verdict.allowed
    assert verdict.status == status and words in verdict.reason


def test_origin_is_checked_before_the_token(policy):
    # A foreign page never learns whether its token guess was right.
    verdict = policy.check(f'/?token={TOKEN}', {**HOST, 'origin': 'http://evil.example'})
    assert verdict.status == 403 and 'Origin' in verdict.reason
