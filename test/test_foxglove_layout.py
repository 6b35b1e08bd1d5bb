# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The Foxglove layout in docs/foxglove/ names only topics the recorder writes."""

import json
from pathlib import Path
import re

from wrist_fes.nodes.recorder import KNOWN_TOPICS

LAYOUT = Path(__file__).resolve().parents[1] / 'docs' / 'foxglove' / 'wrist_fes.json'


def _leaves(tree):
    if isinstance(tree, str):
        return [tree]
    return _leaves(tree['first']) + _leaves(tree['second'])


def test_layout_panels_exist_and_plot_recorded_topics():
    layout = json.loads(LAYOUT.read_text())
    panels = _leaves(layout['layout'])
    assert sorted(panels) == sorted(layout['configById'])
    paths = [p['value'] for c in layout['configById'].values() for p in c.get('paths', [])]
    paths += [c['topicToRender'] for c in layout['configById'].values() if 'topicToRender' in c]
    topics = {re.match(r'/([\w/]+?)(\.|$)', p).group(1) for p in paths}
    assert topics == {'wrist/angle', 'wrist/reference', 'stim/applied_pulse_width',
                      'stim/pulse_width', 'stim/armed', 'diagnostics'}
    assert topics <= set(KNOWN_TOPICS), topics - set(KNOWN_TOPICS)
    for config in layout['configById'].values():
        for path in config.get('paths', []):
            assert path['timestampMethod'] == 'receiveTime'  # the recorder's log time
