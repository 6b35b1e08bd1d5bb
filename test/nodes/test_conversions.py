# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Message <-> core conversions: the reference preview round trip and its refusals."""

import math

import pytest

from wrist_fes.control.profiles import check_profile, Repeat, Step
from wrist_fes.nodes import conversions


def test_preview_round_trip_keeps_values_task_and_repetition():
    checked = check_profile(Repeat(Step(20.0, 1.0), 3, 0.5), 60.0)
    ahead = checked.lookahead(1.6, 26)
    msg = conversions.preview_msg(ahead, 0.02)
    assert [d.label for d in msg.layout.dim] == ['task,repetition,index,samples,period_s',
                                                 'preview_deg']
    preview = conversions.preview_from_msg(msg, received_s=12.5)
    assert preview.values_deg == pytest.approx(ahead.values_deg)
    assert preview.task_key == ahead.task_key == Step(20.0, 1.0).key()
    assert (preview.repetition, preview.index, preview.samples) == (2, 5, 50)
    assert preview.received_s == 12.5 and preview.period_s == 0.02


def test_a_preview_outside_a_repetition_has_no_task():
    checked = check_profile(Step(10.0, 2.0), 60.0)
    preview = conversions.preview_from_msg(conversions.preview_msg(checked.lookahead(0.5, 3),
                                                                   0.02), 0.0)
    assert preview.task_key == '' and preview.repetition == 0
    assert preview.values_deg == (10.0, 10.0, 10.0)


def test_bad_preview_messages_are_refused():
    from std_msgs.msg import Float64MultiArray
    checked = check_profile(Step(10.0, 2.0), 60.0)
    good = conversions.preview_msg(checked.lookahead(0.5, 3), 0.02)
    assert conversions.preview_from_msg(Float64MultiArray(data=[1.0, 2.0]), 0.0) is None
    nan = conversions.preview_msg(checked.lookahead(0.5, 3), 0.02)
    nan.data[6] = math.nan
    assert conversions.preview_from_msg(nan, 0.0) is None
    short = conversions.preview_msg(checked.lookahead(0.5, 3), 0.02)
    short.data = list(short.data)[:-1]
    assert conversions.preview_from_msg(short, 0.0) is None
    zero_period = conversions.preview_msg(checked.lookahead(0.5, 3), 0.0)
    assert conversions.preview_from_msg(zero_period, 0.0) is None
    assert conversions.preview_from_msg(good, 0.0) is not None
