# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Margins: the linearisation, the discrete PID's response and the margin definitions."""

import math

import numpy as np
import pytest

from wrist_fes.control.margins import frequencies, linearise, loop_margins, pid_response
from wrist_fes.control.pid import Pid, PidGains
from wrist_fes.control.plants import PlantVariant
from wrist_fes.errors import ConfigError
from wrist_fes.model.wiener import WienerModel

S1 = WienerModel.paper('S1')
DT = 0.02


def test_linearised_wiener_loop_is_the_linear_block():
    response = linearise(S1, PlantVariant(), 30.0, 'wiener')
    zi = np.exp(-1j * response.w * DT)
    exact = S1.linear.b[0] * zi / (1.0 - S1.linear.f[0] * zi)
    assert np.max(np.abs(response.response - exact) / np.abs(exact)) < 1e-5
    assert response.u_star_us == pytest.approx(float(S1.static_inverse(30.0)))


def test_plain_linearisation_is_the_static_slope_at_low_frequency():
    response = linearise(S1, PlantVariant(), 30.0, 'plain')
    u = float(S1.static_inverse(30.0))
    slope = (float(S1.static_curve(u + 0.5)) - float(S1.static_curve(u - 0.5))) / 1.0
    assert abs(response.response[0]) == pytest.approx(slope, rel=1e-3)


def test_an_unreachable_operating_point_is_refused():
    with pytest.raises(ConfigError, match='out of reach'):
        linearise(S1, PlantVariant(gain_scale=0.5), 50.0, 'wiener')


def _impulse_response(gains: PidGains, n: int) -> np.ndarray:
    """Return u[k] of the Pid class for a unit impulse on the measurement (setpoint 0)."""
    pid = Pid(gains, (-1e9, 1e9))
    pid.update(0.0, 0.0, DT)  # a first sample, so the derivative has a past
    m = np.zeros(n)
    m[0] = 1.0
    return -np.array([pid.update(0.0, float(v), DT).output for v in m])


def test_pid_response_is_the_transfer_function_of_the_pid_class():
    w = np.array([0.5, 3.0, 20.0, 100.0])
    pd = PidGains(kp=0.7, ki=0.0, kd=0.05, n=25.0)
    direct = np.exp(-1j * np.outer(w * DT, np.arange(400))) @ _impulse_response(pd, 400)
    assert np.allclose(direct, pid_response(pd, DT, w), rtol=1e-9, atol=1e-9)
    integral = PidGains(kp=0.0, ki=3.0)  # ki T / (1 - z^-1): ki T at every sample
    assert _impulse_response(integral, 50) == pytest.approx([3.0 * DT] * 50)
    both = PidGains(kp=0.7, ki=3.0, kd=0.05, n=25.0)
    assert np.allclose(pid_response(both, DT, w),
                       pid_response(pd, DT, w) + pid_response(integral, DT, w))


def test_margins_of_an_integrator_with_delay():
    # L = K / (j w) e^{-j w L}: crossover at K, PM = 90 deg - K L, GM = pi / (2 K L)
    w = np.logspace(-2, 3, 20000)
    k, delay = 2.0, 0.1
    loop = k / (1j * w) * np.exp(-1j * w * delay)
    margins = loop_margins(loop, w)
    assert margins.crossover_rad_s == pytest.approx(k, rel=1e-3)
    assert margins.phase_deg == pytest.approx(90.0 - math.degrees(k * delay), abs=0.05)
    assert margins.delay_s == pytest.approx(math.pi / 2 / k - delay, rel=1e-3)
    assert margins.gain == pytest.approx(math.pi / (2.0 * k * delay), rel=1e-3)
    assert margins.gain_db == pytest.approx(20.0 * math.log10(margins.gain))


def test_an_unstable_loop_has_a_gain_margin_below_one_and_a_negative_phase_margin():
    w = np.logspace(-2, 3, 20000)
    loop = 20.0 / (1j * w) * np.exp(-1j * w * 0.1)
    margins = loop_margins(loop, w)
    assert margins.gain < 1.0 and margins.phase_deg < 0.0 and margins.delay_s == 0.0


def test_frequency_grid_ends_at_nyquist():
    w = frequencies(DT)
    assert w[-1] == pytest.approx(math.pi / DT) and w[0] == pytest.approx(0.01)
