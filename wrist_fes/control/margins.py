# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Robustness margins of the discrete PID loop on a plant linearised at an operating point.

The loop the PID closes, in its own units (linear-block units for the
Wiener-inverse law, deg for the plain PID), is linearised numerically at the
steady state that holds the reference: from rest the plant is driven at the
constant command u* that holds the reference, then a small pulse +-delta in the
PID's output units gives the impulse response h[k] of command -> measurement
(through the controller's own input map and sigmoid inverse), so every plant
structure and the controller's maps are covered by one method. The plant's
frequency response is P(e^{jwT}) = sum_k h[k] e^{-jwkT} (an FFT, interpolated).

The PID as :class:`~wrist_fes.control.pid.Pid` computes it (backward Euler
integral, filtered derivative on the measurement; the loop transfer function is
the same as with the derivative on the error)::

    C(z) = kp + ki T / (1 - z^-1) + kd N (1 - z^-1) / (1 + N T - z^-1)

and L = C P. Margins (continuous-time meaning, on the discrete response up to
the Nyquist frequency pi / T):

* gain margin GM = 1 / |L| where the phase of L crosses -180 deg (the smallest
  over all crossings; inf if none): how much more loop gain destabilises;
* phase margin PM = 180 deg + arg L where |L| crosses 1 (the smallest over all
  crossings);
* delay margin DM = PM (rad) / w_c at that crossing (the smallest): how much
  more pure delay destabilises;
* sensitivity peak Ms = max |1 / (1 + L)|.
"""

import copy
from dataclasses import dataclass
import math

import numpy as np

from wrist_fes.control.pid import PidGains
from wrist_fes.control.plants import FastPlant, PlantVariant
from wrist_fes.control.wiener_pid import InputMap, scalar_inverse
from wrist_fes.errors import ConfigError
from wrist_fes.model.wiener import WienerModel

PULSE_V = 0.5  # linearisation pulse, PID output units (us-like)
SETTLE_SAMPLES = 1500  # samples at u* before the pulse (30 s at 0.02 s)
HORIZON_SAMPLES = 1024  # impulse-response length; doubled while the tail is not small
MAX_HORIZON_SAMPLES = 8192
TAIL = 1e-4  # the tail is small when |h| over the last 10 % is below this x max |h|
N_FREQUENCIES = 600
LOWEST_RAD_S = 0.01
FFT_MIN = 1 << 14


@dataclass(frozen=True)
class Margins:
    """
    The margins of one loop (module docstring): GM (ratio), PM (deg), DM (s), Ms.

    ``crossover_rad_s`` is the gain crossover with the smallest phase margin (NaN
    if |L| never crosses 1).
    """

    gain: float
    phase_deg: float
    delay_s: float
    sensitivity_peak: float
    crossover_rad_s: float

    @property
    def gain_db(self) -> float:
        """Return the gain margin in dB."""
        return 20.0 * math.log10(self.gain) if self.gain > 0.0 else -math.inf


def frequencies(sample_time_s: float) -> np.ndarray:
    """Return the frequency grid (rad/s): log-spaced from 0.01 rad/s to the Nyquist frequency."""
    return np.logspace(math.log10(LOWEST_RAD_S), math.log10(math.pi / sample_time_s),
                       N_FREQUENCIES)


def pid_response(gains: PidGains, sample_time_s: float, w: np.ndarray) -> np.ndarray:
    """Return C(e^{jwT}) of the discrete PID (module docstring) at ``w`` (rad/s)."""
    zi = np.exp(-1j * w * sample_time_s)
    t = sample_time_s
    return (gains.kp + gains.ki * t / (1.0 - zi)
            + gains.kd * gains.n * (1.0 - zi) / (1.0 + gains.n * t - zi))


@dataclass(frozen=True, eq=False)
class PlantResponse:
    """The linearised plant at one operating point: P(e^{jwT}) on a grid, and u*."""

    variant: PlantVariant
    reference_deg: float
    u_star_us: float
    w: np.ndarray
    response: np.ndarray

    def loop(self, gains: PidGains, sample_time_s: float) -> np.ndarray:
        """Return L = C P on the grid."""
        return pid_response(gains, sample_time_s, self.w) * self.response


def operating_point(model: WienerModel, variant: PlantVariant, reference_deg: float) -> float:
    """
    Return the constant pulse width u* (us) whose steady angle on the variant is the reference.

    Every structure's steady angle is gain_scale x the model's static curve at u + shift.

    :raises ConfigError: if the variant cannot reach the reference below 350 us.
    """
    target = reference_deg / variant.gain_scale
    ceiling = model.sigmoid.a_deg
    if not 0.0 < target < ceiling - 0.05:
        reach = variant.gain_scale * ceiling
        raise ConfigError(f'reference {reference_deg:g} deg is out of reach of plant '
                          f'"{variant.describe()}": allowed below {reach:.4g} deg')
    return max(0.0, float(model.static_inverse(target)) - variant.pw_shift_us)


def _run(plant: FastPlant, commands: list[float], measure) -> np.ndarray:
    return np.array([measure(plant.step(u)) for u in commands])


def linearise(model: WienerModel, variant: PlantVariant, reference_deg: float, mode: str,
              margin_deg: float = 0.05, w: np.ndarray | None = None) -> PlantResponse:
    """
    Return the plant's frequency response at the operating point of ``reference_deg``.

    :param model: the model the plant is built from.
    :param variant: which plant.
    :param reference_deg: the angle held (deg).
    :param mode: 'wiener' (through the model's input map and sigmoid inverse) or 'plain'.
    :param margin_deg: the controller's inverse clamp margin (deg).
    :param w: the frequency grid (rad/s); default :func:`frequencies`.
    :raises ConfigError: if the reference is out of the variant's reach.
    """
    dt = model.sample_time_s
    grid = frequencies(dt) if w is None else w
    u_star = operating_point(model, variant, reference_deg)
    wiener = mode == 'wiener'
    to_v = InputMap(model if wiener else None)
    measure = scalar_inverse(model.sigmoid, margin_deg) if wiener else float
    v_star = to_v.forward(u_star)
    plant = FastPlant(model, variant)
    for _ in range(SETTLE_SAMPLES):
        plant.step(u_star)
    horizon = HORIZON_SAMPLES
    while True:
        runs = []
        for sign in (1.0, -1.0):
            commands = [to_v.inverse(v_star + sign * PULSE_V)] + [u_star] * (horizon - 1)
            runs.append(_run(copy.deepcopy(plant), commands, measure))
        h = (runs[0] - runs[1]) / (2.0 * PULSE_V)
        peak = float(np.max(np.abs(h))) or 1.0
        if float(np.max(np.abs(h[-horizon // 10:]))) <= TAIL * peak \
                or horizon >= MAX_HORIZON_SAMPLES:
            break
        horizon *= 2
    return PlantResponse(variant, float(reference_deg), u_star, grid,
                         frequency_response(h, dt, grid))


def frequency_response(h: np.ndarray, sample_time_s: float, w: np.ndarray) -> np.ndarray:
    """
    Return sum_k h[k] e^{-jw(k+1)T} (h[0] is the response one sample after the pulse).

    An FFT of the zero-padded response on a grid at least 8x finer than the lowest
    frequency of ``w``, interpolated onto ``w`` (rad/s).
    """
    n = FFT_MIN
    while 2.0 * math.pi / (n * sample_time_s) > w[0] / 8.0:
        n *= 2
    spectrum = np.fft.rfft(np.concatenate([[0.0], h]), n)  # index 0 is the pulse sample
    grid = 2.0 * math.pi * np.arange(spectrum.size) / (n * sample_time_s)
    return np.interp(w, grid, spectrum.real) + 1j * np.interp(w, grid, spectrum.imag)


def _crossings(values: np.ndarray) -> np.ndarray:
    """Return the indices i where ``values`` changes sign between i and i + 1."""
    s = np.sign(values)
    return np.nonzero(s[:-1] * s[1:] < 0)[0]


def _interp(x: np.ndarray, y: np.ndarray, i: int) -> float:
    """Linear interpolation of y at the zero of x between i and i + 1."""
    t = x[i] / (x[i] - x[i + 1])
    return float(y[i] + t * (y[i + 1] - y[i]))


def loop_margins(loop: np.ndarray, w: np.ndarray) -> Margins:
    """Return the margins of the loop frequency response ``loop`` on grid ``w`` (rad/s)."""
    phase = np.unwrap(np.angle(loop))
    magnitude = np.abs(loop)
    log_mag = np.log(np.maximum(magnitude, 1e-300))
    gm = math.inf
    for odd in range(-15, 16, 2):  # crossings of -180, +-540, ... deg
        shifted = phase - odd * math.pi
        for i in _crossings(shifted):
            gm = min(gm, 1.0 / math.exp(_interp(shifted, log_mag, int(i))))
    pm, dm, wc = math.inf, math.inf, math.nan
    for i in _crossings(log_mag):
        i = int(i)
        ph = _interp(log_mag, phase, i)
        freq = _interp(log_mag, w, i)
        margin = (ph + math.pi) % (2.0 * math.pi)
        margin = margin - 2.0 * math.pi if margin > math.pi else margin
        if math.degrees(margin) < pm:
            pm, wc = math.degrees(margin), freq
        dm = min(dm, max(margin, 0.0) / freq)
    peak = float(np.max(1.0 / np.abs(1.0 + loop)))
    return Margins(gain=gm, phase_deg=pm, delay_s=dm, sensitivity_peak=peak,
                   crossover_rad_s=wc)
