# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The virtual person: a stimulated wrist that is deliberately NOT a Wiener model.

Signal chain, per integration sub-step h <= 5 ms (docs/virtual_device.md):

1. Charge and rate: ``pw_eff = pw * amplitude / 25 mA``; force-frequency factor
   ``q(f) = s(f) / s(50 Hz)``, ``s(f) = f^n / (f^n + f_half^n)``.
2. Electromechanical delay: the muscle sees ``pw_eff(t - EMD)``, EMD = 40-100 ms
   growing with fatigue (research/fes_anchors.md 3.1).
3. Recruitment with a dead zone and saturation (Ding et al. 2007's saturating
   exponential with a dead zone, capped at full recruitment)::

       x = softclip((pw - pw_th) / (pw_sat - pw_th)),  r = (1 - exp(-c x)) / (1 - exp(-c))

   with knees smoothed over ``knee_us``; pw_th and pw_sat are perturbed per burst.
4. Activation, slow rise and faster fall (Bobet-Stein-like direction-dependent
   rate): ``da/dt = (q r - a) / tau``, tau = tau_rise if q r > a else tau_fall.
5. Fatigue, Riener-type fitness mu: ``dmu/dt = (mu_min - mu) a / T_fat
   + (1 - mu)(1 - a) / T_rec``.
6. Limb, second order, angle theta (rad, + = flexion, 0 = hand horizontal)::

       I theta'' = mu g T_max a - k (theta - theta_n) - T_end(theta)
                   - (b + b_a a) theta' + m g l cos(theta) + d(t)

   with one-sided exponential end-of-range torques and an Ornstein-Uhlenbeck
   drift torque d(t) (slow involuntary movement).
7. Physiological tremor (8-12 Hz, a few hundredths of a degree) is added to the
   kinematics: angle, velocity and acceleration stay mutually consistent.

Everything is deterministic under the seed.
"""

from collections import deque
from dataclasses import dataclass, fields, replace
import math

import numpy as np

from wrist_fes.errors import ConfigError
from wrist_fes.hardware import STANDARD_GRAVITY, STIM_RATE_HZ

GRAVITY = STANDARD_GRAVITY  # m/s^2
AMPLITUDE_REF_UA = 25000.0  # the paper's constant current (uA)
FREQUENCY_REF_HZ = STIM_RATE_HZ  # the paper's pulse rate (Hz)
MAX_SUBSTEP_S = 0.005  # integration sub-step (s)
_NOISE_BLOCK = 4096


@dataclass(frozen=True)
class SubjectProfile:
    """
    Every physiological parameter of one virtual subject (units in the names).

    Recruitment and torque values are calibrated so that the paper's ramp
    reproduces Table 1 (docs/virtual_device.md); the others are plausible
    values with sources given there.
    """

    code: str
    pw_threshold_us: float  # end of the recruitment dead zone (us, at 25 mA)
    pw_saturation_us: float  # full recruitment (us, at 25 mA)
    recruitment_curvature: float  # c of the saturating exponential (-, 0 = linear)
    knee_us: float  # smoothing width of the two knees (us)
    emd_s: float  # electromechanical delay, fresh muscle (s)
    emd_fatigue_s: float  # extra EMD at mu = mu_min (s)
    tau_rise_s: float  # activation time constant while rising (s)
    tau_fall_s: float  # activation time constant while falling (s)
    frequency_half_hz: float  # force-frequency half point (Hz)
    frequency_exponent: float  # force-frequency steepness n (-)
    torque_max_nm: float  # stimulated flexor torque at full recruitment, fresh (N m)
    inertia_kgm2: float  # hand inertia about the wrist axis (kg m^2)
    hand_mass_kg: float  # hand mass (kg)
    com_m: float  # wrist axis to hand centre of mass (m)
    stiffness_nm_per_rad: float  # passive stiffness k (N m/rad)
    neutral_deg: float  # passive neutral angle theta_n without gravity (deg)
    damping_nms_per_rad: float  # passive damping b (N m s/rad)
    active_damping_nms_per_rad: float  # extra damping at a = 1, b_a (N m s/rad)
    end_flexion_deg: float  # flexion where end-of-range stiffening starts (deg)
    end_extension_deg: float  # extension where it starts (deg, negative)
    end_stiffness_nm_per_rad: float  # end-of-range stiffness scale (N m/rad)
    end_width_deg: float  # e-folding width of the end-of-range torque (deg)
    fitness_min: float  # Riener mu_min (-)
    fatigue_time_s: float  # Riener T_fat (s)
    recovery_time_s: float  # Riener T_rec (s)
    gain_sd: float  # per-burst torque gain variation, relative sd (-)
    threshold_sd_us: float  # per-burst threshold shift sd (us)
    saturation_sd_us: float  # per-burst saturation shift sd (us), independent of the threshold
    new_burst_rest_s: float  # rest after which stimulation starts a new burst (s)
    tremor_deg: float  # tremor amplitude (deg, peak)
    tremor_hz: float  # tremor centre frequency (Hz)
    drift_nm: float  # drift torque sd (N m)
    drift_tau_s: float  # drift torque correlation time (s)

    def __post_init__(self) -> None:
        """Check signs and orderings; ConfigError names the bad field."""
        for item in fields(self):
            value = getattr(self, item.name)
            if item.name == 'code':
                continue
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f'{item.name}={value!r} must be a finite number')
            if item.name not in ('neutral_deg', 'end_extension_deg',
                                 'recruitment_curvature') and value < 0.0:
                raise ConfigError(f'{item.name}={value!r} is out of range: allowed >= 0')
        if not 0.0 < self.pw_threshold_us < self.pw_saturation_us:
            raise ConfigError(f'pw_saturation_us={self.pw_saturation_us!r} must exceed '
                              f'pw_threshold_us={self.pw_threshold_us!r} > 0')
        if not 0.0 <= self.fitness_min < 1.0:
            raise ConfigError(f'fitness_min={self.fitness_min!r} is out of range: 0 to <1')
        for name in ('tau_rise_s', 'tau_fall_s', 'inertia_kgm2', 'fatigue_time_s',
                     'recovery_time_s', 'drift_tau_s', 'end_width_deg', 'knee_us'):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f'{name}={getattr(self, name)!r} is out of range: '
                                  'allowed > 0')


_COMMON = {
    'recruitment_curvature': 0.3, 'knee_us': 6.0, 'emd_fatigue_s': 0.02,
    'frequency_half_hz': 16.0, 'frequency_exponent': 2.5, 'inertia_kgm2': 0.0035,
    'hand_mass_kg': 0.45, 'com_m': 0.075, 'end_flexion_deg': 72.0, 'end_extension_deg': -60.0,
    'end_stiffness_nm_per_rad': 4.0, 'end_width_deg': 6.0, 'fitness_min': 0.2, 'gain_sd': 0.04,
    'threshold_sd_us': 4.0, 'saturation_sd_us': 5.0, 'new_burst_rest_s': 1.0,
    'drift_tau_s': 3.0,
}

SUBJECTS: dict[str, SubjectProfile] = {
    'S1': SubjectProfile(
        code='S1', pw_threshold_us=132.9, pw_saturation_us=277.8, emd_s=0.06,
        tau_rise_s=0.22, tau_fall_s=0.12, torque_max_nm=1.653, stiffness_nm_per_rad=1.2,
        neutral_deg=-12.0, damping_nms_per_rad=0.03, active_damping_nms_per_rad=0.10,
        fatigue_time_s=150.0, recovery_time_s=120.0, tremor_deg=0.06, tremor_hz=9.5,
        drift_nm=0.003, **_COMMON),
    'S2': SubjectProfile(
        code='S2', pw_threshold_us=146.5, pw_saturation_us=270.9, emd_s=0.05,
        tau_rise_s=0.18, tau_fall_s=0.10, torque_max_nm=1.668, stiffness_nm_per_rad=1.3,
        neutral_deg=-10.0, damping_nms_per_rad=0.03, active_damping_nms_per_rad=0.10,
        fatigue_time_s=140.0, recovery_time_s=120.0, tremor_deg=0.07, tremor_hz=10.5,
        drift_nm=0.003, **_COMMON),
}

# Fatigue presets (Riener fitness: fitness_min, fatigue_time_s, recovery_time_s). 'mild'
# keeps each subject's own values (ten ramps lose a few degrees). 'session' makes a
# 10-minute session honest: a 35 deg hold loses ~40 % of capacity in 120 s and
# becomes unreachable near 180 s, and a session of identification plus 20 tasks ends
# 30-40 % down, recovering at rest with T_rec = 150 s (docs/virtual_device.md).
FATIGUE: dict[str, dict[str, float]] = {
    'mild': {},
    'session': {'fitness_min': 0.3, 'fatigue_time_s': 70.0, 'recovery_time_s': 150.0},
}


def with_fatigue(profile: SubjectProfile, preset: str) -> SubjectProfile:
    """
    Return ``profile`` with the fatigue parameters of ``preset`` (see :data:`FATIGUE`).

    :raises ConfigError: for an unknown preset.
    """
    if preset not in FATIGUE:
        raise ConfigError(f'fatigue preset {preset!r} is unknown: allowed '
                          + ', '.join(FATIGUE))
    values = FATIGUE[preset]
    if not values:
        return profile
    return replace(profile, fitness_min=values['fitness_min'],
                   fatigue_time_s=values['fatigue_time_s'],
                   recovery_time_s=values['recovery_time_s'])


def _softplus(x: float) -> float:
    return x + math.log1p(math.exp(-x)) if x > 0.0 else math.log1p(math.exp(x))


def _end_torque(excess: float, stiffness: float, width: float) -> float:
    """One-sided exponential stiffening, C1 at the start: k w (e^(x/w) - 1 - x/w)."""
    if excess <= 0.0:
        return 0.0
    z = min(excess / width, 30.0)
    return stiffness * width * (math.exp(z) - 1.0 - z)


class VirtualWrist:
    """
    The simulated wrist of one subject under pulse-width stimulation.

    :param profile: the subject's parameters.
    :param seed: seed of every random draw (tremor, drift, per-burst variation).
    """

    def __init__(self, profile: SubjectProfile, seed: int = 0) -> None:
        self.profile = profile
        self._rng = np.random.default_rng([int(seed), 0x5EED])
        self._noise = self._rng.standard_normal(_NOISE_BLOCK)
        self._noise_i = 0
        p = profile
        self._rad = math.radians
        self._neutral = math.radians(p.neutral_deg)
        self._end_flex = math.radians(p.end_flexion_deg)
        self._end_ext = math.radians(p.end_extension_deg)
        self._end_w = math.radians(p.end_width_deg)
        self._mgl = p.hand_mass_kg * GRAVITY * p.com_m
        self._sat_norm = 1.0 - math.exp(-p.recruitment_curvature) \
            if abs(p.recruitment_curvature) > 1e-9 else 0.0
        self._q_ref = self._rate_shape(FREQUENCY_REF_HZ)
        self._t = 0.0
        self._theta = self._rest_theta()
        self._omega = 0.0
        self._alpha = 0.0
        self._activation = 0.0
        self._fitness = 1.0
        self._gain = 1.0
        self._thr_shift = 0.0
        self._sat_shift = 0.0
        self._quiet_s = math.inf
        self._history: deque = deque([(-math.inf, 0.0, 1.0)])
        self._drift = p.drift_nm * self._normal()
        self._tremor_phase = float(self._rng.uniform(0.0, 2.0 * math.pi))
        self._tremor_mod = 0.0
        self._tremor = (0.0, 0.0, 0.0)
        self._update_tremor(0.0)

    # --- public state -------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Return the simulated time since construction (s)."""
        return self._t

    @property
    def angle_deg(self) -> float:
        """Return the true flexion angle (deg, + = flexion, 0 = hand in line with the forearm)."""
        return math.degrees(self._theta) + self._tremor[0]

    @property
    def velocity_dps(self) -> float:
        """Return the true angular velocity (deg/s)."""
        return math.degrees(self._omega) + self._tremor[1]

    @property
    def acceleration_dps2(self) -> float:
        """Return the true angular acceleration (deg/s^2)."""
        return math.degrees(self._alpha) + self._tremor[2]

    @property
    def activation(self) -> float:
        """Return the muscle activation a (0..~1)."""
        return self._activation

    @property
    def fitness(self) -> float:
        """Return the Riener fitness mu (1 = fresh, fitness_min = exhausted)."""
        return self._fitness

    @property
    def emd_s(self) -> float:
        """Return the current electromechanical delay (s), longer when fatigued."""
        p = self.profile
        tired = (1.0 - self._fitness) / (1.0 - p.fitness_min)
        return p.emd_s + p.emd_fatigue_s * tired

    @property
    def burst_gain(self) -> float:
        """Return the torque gain drawn at the start of the current burst (-)."""
        return self._gain

    @property
    def burst_threshold_shift_us(self) -> float:
        """Return the threshold shift drawn at the start of the current burst (us)."""
        return self._thr_shift

    @property
    def burst_saturation_shift_us(self) -> float:
        """Return the saturation shift drawn at the start of the current burst (us)."""
        return self._sat_shift

    @property
    def rest_angle_deg(self) -> float:
        """Return the static resting angle without stimulation (deg)."""
        return math.degrees(self._rest_theta())

    def holding_torque_nm(self, angle_deg: float) -> float:
        """Return the active torque that holds the wrist still at ``angle_deg`` (N m, step 6)."""
        theta = math.radians(angle_deg)
        return self._torque_passive(theta) - self._mgl * math.cos(theta)

    def static_angle_deg(self, pw_us: float) -> float:
        """
        Return the angle (deg) the muscle as it is now would hold at a constant ``pw_us``.

        The torque balance of step 6 at rest velocity with the current fitness and
        burst gain (no drift, no tremor): the truth a benchmark compares with ("is
        this target still reachable at pw_max?").
        """
        p = self.profile
        active = self._fitness * self._gain * p.torque_max_nm * self.recruitment(pw_us)
        low, high = math.radians(p.end_extension_deg - 30.0), math.radians(
            p.end_flexion_deg + 30.0)
        for _ in range(60):  # the net torque falls monotonically with the angle
            mid = 0.5 * (low + high)
            if active - self._torque_passive(mid) + self._mgl * math.cos(mid) > 0.0:
                low = mid
            else:
                high = mid
        return math.degrees(0.5 * (low + high))

    def recruitment(self, pw_us: float) -> float:
        """Return the recruited fraction r (0..1) for ``pw_us`` at 25 mA (step 3)."""
        p = self.profile
        lo = p.pw_threshold_us + self._thr_shift
        span = max(p.knee_us, p.pw_saturation_us + self._sat_shift - lo)
        w = p.knee_us / span
        x = (pw_us - lo) / span
        x = w * (_softplus(x / w) - _softplus((x - 1.0) / w))
        if self._sat_norm == 0.0:
            return x
        return (1.0 - math.exp(-p.recruitment_curvature * x)) / self._sat_norm

    def step(self, pw_us: float, dt_s: float, *, frequency_hz: float = FREQUENCY_REF_HZ,
             amplitude_ua: float = AMPLITUDE_REF_UA) -> None:
        """
        Advance by ``dt_s`` while pulses of ``pw_us`` are delivered (0 = none).

        :param pw_us: pulse width being delivered (us, >= 0).
        :param dt_s: time step (s, > 0); split into sub-steps of at most 5 ms.
        :param frequency_hz: pulse rate (Hz), 50 in the paper.
        :param amplitude_ua: current amplitude (uA), 25000 in the paper.
        :raises ConfigError: for a negative or non-finite input.
        """
        if not (math.isfinite(pw_us) and pw_us >= 0.0):
            raise ConfigError(f'pw_us={pw_us!r} is out of range: allowed >= 0 us')
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ConfigError(f'dt_s={dt_s!r} is out of range: allowed > 0 s')
        if pw_us > 0.0:
            if self._quiet_s >= self.profile.new_burst_rest_s:
                self._new_burst()
            self._quiet_s = 0.0
        else:
            self._quiet_s += dt_s
        drive = pw_us * amplitude_ua / AMPLITUDE_REF_UA
        rate = self._rate_shape(frequency_hz) / self._q_ref if pw_us > 0.0 else 1.0
        n = max(1, math.ceil(dt_s / MAX_SUBSTEP_S - 1e-9))
        h = dt_s / n
        for _ in range(n):
            self._history.append((self._t, drive, rate))
            self._substep(h)
        self._update_tremor(dt_s)

    # --- internals ------------------------------------------------------------------
    def _normal(self) -> float:
        if self._noise_i >= _NOISE_BLOCK:
            self._noise = self._rng.standard_normal(_NOISE_BLOCK)
            self._noise_i = 0
        value = self._noise[self._noise_i]
        self._noise_i += 1
        return float(value)

    def _rate_shape(self, frequency_hz: float) -> float:
        p = self.profile
        f = max(frequency_hz, 1e-3) ** p.frequency_exponent
        return f / (f + p.frequency_half_hz ** p.frequency_exponent)

    def _new_burst(self) -> None:
        p = self.profile
        self._gain = max(0.5, 1.0 + p.gain_sd * self._normal())
        self._thr_shift = p.threshold_sd_us * self._normal()
        self._sat_shift = p.saturation_sd_us * self._normal()

    def _delayed(self) -> tuple:
        cutoff = self._t - self.emd_s
        history = self._history
        while len(history) > 1 and history[1][0] <= cutoff:
            history.popleft()
        return history[0]

    def _torque_passive(self, theta: float) -> float:
        p = self.profile
        return (p.stiffness_nm_per_rad * (theta - self._neutral)
                + _end_torque(theta - self._end_flex, p.end_stiffness_nm_per_rad, self._end_w)
                - _end_torque(self._end_ext - theta, p.end_stiffness_nm_per_rad, self._end_w))

    def _rest_theta(self) -> float:
        theta = 0.0
        k = self.profile.stiffness_nm_per_rad
        for _ in range(50):  # Newton on k(theta - theta_n) + T_end - m g l cos(theta) = 0
            f = self._torque_passive(theta) - self._mgl * math.cos(theta)
            slope = k + self._mgl * math.sin(theta) + 1e-9
            theta -= f / max(slope, 0.1 * k)
        return theta

    def _substep(self, h: float) -> None:
        p = self.profile
        self._t += h
        _, drive, rate = self._delayed()
        target = self.recruitment(drive) * rate if drive > 0.0 else 0.0
        tau = p.tau_rise_s if target > self._activation else p.tau_fall_s
        a = self._activation + (target - self._activation) * (1.0 - math.exp(-h / tau))
        self._activation = a
        mu = self._fitness
        mu += h * ((p.fitness_min - mu) * a / p.fatigue_time_s
                   + (1.0 - mu) * max(0.0, 1.0 - a) / p.recovery_time_s)
        self._fitness = min(1.0, max(p.fitness_min, mu))
        decay = math.exp(-h / p.drift_tau_s)
        self._drift = self._drift * decay \
            + p.drift_nm * math.sqrt(1.0 - decay * decay) * self._normal()
        torque = (self._fitness * self._gain * p.torque_max_nm * a
                  - self._torque_passive(self._theta)
                  - (p.damping_nms_per_rad + p.active_damping_nms_per_rad * a) * self._omega
                  + self._mgl * math.cos(self._theta) + self._drift)
        self._alpha = torque / p.inertia_kgm2
        self._omega += h * self._alpha
        self._theta += h * self._omega

    def _update_tremor(self, dt_s: float) -> None:
        p = self.profile
        decay = math.exp(-dt_s / 2.0)
        self._tremor_mod = self._tremor_mod * decay \
            + math.sqrt(1.0 - decay * decay) * self._normal()
        omega = 2.0 * math.pi * p.tremor_hz * (1.0 + 0.04 * self._tremor_mod)
        self._tremor_phase = (self._tremor_phase + omega * dt_s) % (2.0 * math.pi)
        amp = p.tremor_deg * max(0.2, 1.0 + 0.3 * self._tremor_mod)
        s, c = math.sin(self._tremor_phase), math.cos(self._tremor_phase)
        self._tremor = (amp * s, amp * omega * c, -amp * omega * omega * s)
