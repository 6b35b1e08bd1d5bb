# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The documented ``ros2 topic pub`` commands for a reference cannot lose it."""

from pathlib import Path
import re

REPO = Path(__file__).resolve().parents[1]


def _reference_pubs():
    for path in [REPO / 'README.md', *sorted((REPO / 'docs').glob('*.md'))]:
        for n, line in enumerate(path.read_text(encoding='utf-8').splitlines(), 1):
            if re.search(r'ros2 topic pub\b.*wrist/reference', line):
                yield f'{path.name}:{n}', line


def test_every_documented_reference_pub_waits_for_the_controller_and_stays_up():
    found = list(_reference_pubs())
    assert found, 'the README shows how to send a reference'
    for where, line in found:
        assert re.search(r'(--once|-1)\b', line), f'{where}: send it once: {line}'
        assert re.search(r'(-w|--wait-matching-subscriptions) 1\b', line), \
            f'{where}: wait for the controller to match first: {line}'
        assert re.search(r'--keep-alive [1-9]', line), \
            f'{where}: keep the publisher up while the reliable delivery completes: {line}'
