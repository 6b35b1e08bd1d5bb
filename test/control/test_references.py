# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Which step references to tune for and track (control/references.py)."""

import pytest

from wrist_fes.control.references import choose_references, PAPER, RANGE, references_for
from wrist_fes.errors import ConfigError
from wrist_fes.model.wiener import WienerModel
from wrist_fes.storage.subject import paper_subject


@pytest.mark.parametrize('code', ['S1', 'S2'])
def test_the_paper_subjects_keep_the_paper_references(code):
    values = paper_subject(code)
    choice = references_for(WienerModel.from_subject(values), values['stimulation.pw_max_us'])
    assert choice.references_deg == (30.0, 50.0) and choice.source == PAPER
    assert "the paper's 30.0 and 50.0 deg" in choice.text


def test_a_smaller_range_takes_forty_and_sixty_percent_of_it():
    choice = choose_references(43.5642, rest_deg=1.0)  # the ceiling in the refusal
    assert choice.source == RANGE
    assert choice.references_deg == (round(1.0 + 0.4 * 42.5642, 1), round(1.0 + 0.6 * 42.5642, 1))
    assert '40 % and 60 % of the identified range 1.0 to 43.6 deg' in choice.text
    assert 'need a reach of at least 55.6 deg' in choice.text


def test_the_margin_is_ten_percent_of_the_reach_and_at_least_five_degrees():
    assert choose_references(55.6).source == PAPER  # 50 <= 55.6 - 5.56
    assert choose_references(55.4).source == RANGE
    assert choose_references(54.9).margin_deg == 5.49
    assert choose_references(40.0).margin_deg == 5.0


def test_an_empty_range_is_an_error():
    with pytest.raises(ConfigError, match='identified range 5 to 4 deg is empty'):
        choose_references(4.0, rest_deg=5.0)
    with pytest.raises(ConfigError, match='reach_deg=nan'):
        choose_references(float('nan'))
