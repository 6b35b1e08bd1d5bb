# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The model-inverse feedforward: static inverse, exact tracking of the model, limits."""

import math

import numpy as np
import pytest

from wrist_fes.control.feedforward import ModelFeedforward
from wrist_fes.errors import ConfigError
from wrist_fes.model.wiener import LinearBlock, Sigmoid, WienerModel


@pytest.fixture(scope='module')
def model():
    return WienerModel.paper('S1')


@pytest.mark.parametrize('angle', [5.0, 20.0, 35.0, 50.0])
def test_static_part_is_the_models_static_inverse(model, angle):
    ff = ModelFeedforward(model, 350.0)
    assert ff.static_us(angle) == pytest.approx(float(model.static_inverse(angle)), abs=1e-6)
    weak = ff.static_us(angle, capacity=0.9)
    assert 0.9 * float(model.static_curve(weak)) == pytest.approx(angle, abs=1e-3)
    assert weak > ff.static_us(angle)
    assert ff.static_us(0.0) == 0.0


def test_a_constant_preview_gives_the_static_inverse(model):
    ff = ModelFeedforward(model, 350.0, lead_s=0.1)
    assert ff.dynamic_us([30.0] * 3) == pytest.approx(ff.static_us(30.0), abs=1e-6)


def test_along_a_preview_the_model_follows_the_reference_delayed_by_the_horizon():
    model = WienerModel(LinearBlock((1.0,), (0.9,), delay_samples=2), Sigmoid(60.0, 40.0, 400.0))
    ff = ModelFeedforward(model, 350.0, lead_s=0.06, floor_deg=0.0)
    assert ff.horizon == 1 + 2 + 3
    t = np.arange(400) * 0.02
    ref = 30.0 + 10.0 * np.sin(2.0 * math.pi * 0.5 * t)
    state = model.initial_state()
    y = []
    for k in range(t.size - ff.horizon - 1):
        u = ff.dynamic_us(ref[k:k + ff.horizon + 1])
        state, angle = model.step(state, u)
        y.append(angle)  # y[k] is the angle at sample k + 1
    y = np.array(y)
    lead = ff.lead_samples
    # once the start-up transient (pole 0.9) has decayed, the model runs exactly ``lead``
    # samples ahead of the reference: the command at k reaches the angle at k + 1 + delay
    error = y[150:] - ref[150 + 1 + lead: y.size + 1 + lead]
    assert np.max(np.abs(error)) < 1e-3
    assert np.max(np.abs(y[150:] - ref[150 + ff.horizon: y.size + ff.horizon])) > 0.5


def test_the_floor_keeps_the_start_from_rest_free_of_a_kick(model):
    ramp = list(np.linspace(0.0, 2.0, 10))
    no_floor = ModelFeedforward(model, 350.0, floor_deg=0.0).dynamic_us(ramp)
    floored = ModelFeedforward(model, 350.0, floor_deg=3.0).dynamic_us(ramp)
    assert floored == pytest.approx(ModelFeedforward(model, 350.0).static_us(ramp[1]), abs=1.0)
    assert no_floor > floored + 20.0


def test_limits_and_rest(model):
    ff = ModelFeedforward(model, 200.0)
    assert ff.dynamic_us([]) == 0.0
    assert ff.dynamic_us([0.0, 0.0]) == 0.0
    assert ff.dynamic_us([60.0] * 5) == 200.0  # never beyond pw_max
    assert 0.0 <= ff.dynamic_us([40.0, 0.0]) <= 200.0
    with pytest.raises(ConfigError, match='non-finite'):
        ff.dynamic_us([30.0, math.nan])
    with pytest.raises(ConfigError, match='capacity'):
        ff.dynamic_us([30.0], capacity=0.0)


@pytest.mark.parametrize('kwargs, message', [
    ({'pw_max_us': 400.0}, 'pw_max_us'), ({'lead_s': 2.0}, 'ff_lead_s'),
    ({'floor_deg': -1.0}, 'floor_deg'),
])
def test_bad_settings_are_refused(model, kwargs, message):
    args = {'pw_max_us': 300.0, **kwargs}
    with pytest.raises(ConfigError, match=message):
        ModelFeedforward(model, **args)
