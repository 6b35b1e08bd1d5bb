# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The one topics table: docs/architecture.md shows it, and the converted nodes use it."""

import ast
from pathlib import Path
import re

from rclpy.qos import ReliabilityPolicy

from wrist_fes.nodes import recorder, topics

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / 'docs' / 'architecture.md'
CONVERTED = ('stim_bridge', 'angle_filter', 'recorder', 'reference_profile')


def _doc_rows():
    text = DOC.read_text(encoding='utf-8')
    section = text.split('## Topics, services and QoS', 1)[1].split('\n## ', 1)[0]
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if line.startswith('| `') and len(cells) == 5:
            yield cells[0].strip('`'), cells[1], cells[2], cells[3]


def _short(type_name: str) -> str:
    return re.sub(r'/(msg|srv)/', '/', type_name)


def test_the_architecture_doc_lists_exactly_the_table():
    documented = sorted(_doc_rows())
    table = sorted([(t.name, _short(t.type_name), t.qos, t.unit) for t in topics.TOPICS]
                   + [(s.name, _short(s.type_name), 'service', '-') for s in topics.SERVICES])
    assert documented == table


def test_qos_follows_the_kind():
    for topic in topics.TOPICS:
        reliability = topic.subscriber_qos().reliability
        expected = (ReliabilityPolicy.BEST_EFFORT if topic.qos == topics.SENSOR
                    else ReliabilityPolicy.RELIABLE)
        assert reliability == expected, topic.name
        assert topic.publisher_qos().reliability == ReliabilityPolicy.RELIABLE
        assert topic.publisher_qos().depth == 10


def test_the_recorder_knows_every_topic_of_the_table():
    assert recorder.KNOWN_TOPICS == {t.name: (t.msg_type, t.sensor) for t in topics.TOPICS}
    assert set(recorder.COMMAND_TOPICS) == {'stim/pulse_width', 'wrist/reference'}


def _string_literals(path: Path):
    tree = ast.parse(path.read_text(encoding='utf-8'))
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef))
                  and n.body and isinstance(n.body[0], ast.Expr)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and id(node) not in docstrings:
            yield node.value


def test_converted_nodes_name_no_topic_or_service_in_a_string():
    names = {t.name for t in topics.TOPICS} | {s.name for s in topics.SERVICES}
    for node in CONVERTED:
        path = REPO / 'wrist_fes' / 'nodes' / f'{node}.py'
        found = sorted(names & set(_string_literals(path)))
        assert not found, f'{path.name} spells {found}: use wrist_fes.nodes.topics'
