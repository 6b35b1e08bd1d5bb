# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
A seeded family of virtual subjects that spans how people differ.

Besides the calibrated S1 and S2 (:data:`wrist_fes.sim.physiology.SUBJECTS`, which
reproduce the paper's Table 1), :func:`family` builds members F01, F02, ... from a
Latin hypercube over the ranges of :data:`RANGES` (docs/virtual_device.md, "The
family"): every range is cut into as many strata as there are members, and each
member gets one stratum of each range, in a seeded order, so 20 members cover every
range from end to end. A member is given by its *design* values (:class:`Design`:
delay, limb natural frequency and damping, recruitment threshold and spread, maximum
flexion, ...); :func:`profile_for` turns them into the physical parameters of
:class:`~wrist_fes.sim.physiology.SubjectProfile`:

* the saturation pulse width is ``threshold + 6 spread`` (a sigmoid of width
  ``spread`` covers about six widths between 5 % and 95 %); it may lie above 350 us,
  a person who never reaches full recruitment;
* the flexor torque is set so that 350 us (or saturation, if lower) holds the wrist
  at ``max_flexion_deg`` above its rest angle, fresh;
* the limb is linearised at half the maximum flexion (passive stiffness, end-of-range
  stiffness, gravity, the activation that holds it there): the inertia gives the
  natural frequency and the damping, 30 % of it activation-dependent, the damping
  ratio (:func:`limb_linearisation` computes both back from a profile).

:func:`virtual_subject` finds any member by name; :data:`NAMES` lists them.
"""

from dataclasses import dataclass, fields, replace
import math

import numpy as np

from wrist_fes.errors import ConfigError
from wrist_fes.sim.physiology import SubjectProfile, SUBJECTS, VirtualWrist

FAMILY_SEED = 16
FAMILY_SIZE = 20
PW_MAX_US = 350.0
ACTIVE_DAMPING_SHARE = 0.3  # part of the limb's damping that comes with activation
OPERATING_FRACTION = 0.5  # the limb is linearised at this fraction of max flexion


@dataclass(frozen=True)
class SensorMount:
    """
    How the IMU sits on one person's hand.

    ``tilt_deg``: fixed tilt about the flexion axis (deg); ``gyro_bias_dps``: fixed
    bias of the flexion-axis gyro (deg/s, None: drawn by the sensor model);
    ``roll_deg``: half-width of the random mounting roll (deg).
    """

    tilt_deg: float = 0.0
    gyro_bias_dps: float | None = None
    roll_deg: float = 2.0


@dataclass(frozen=True)
class Design:
    """The design values of one family member (units in the names)."""

    emd_s: float
    natural_frequency_rad_s: float
    damping_ratio: float
    pw_threshold_us: float
    spread_us: float
    max_flexion_deg: float
    tau_rise_s: float
    fall_ratio: float  # tau_fall / tau_rise (< 1: activation falls faster than it rises)
    fatigue_time_s: float
    fitness_min: float
    tremor_deg: float
    tremor_hz: float
    stiffness_nm_per_rad: float
    neutral_deg: float
    tilt_deg: float
    gyro_bias_dps: float


RANGES: dict[str, tuple[float, float]] = {
    'emd_s': (0.040, 0.100),
    'natural_frequency_rad_s': (5.0, 10.0),
    'damping_ratio': (0.5, 1.0),
    'pw_threshold_us': (130.0, 250.0),
    'spread_us': (10.0, 40.0),
    'max_flexion_deg': (35.0, 70.0),
    'tau_rise_s': (0.10, 0.30),
    'fall_ratio': (0.4, 0.9),
    'fatigue_time_s': (100.0, 300.0),
    'fitness_min': (0.2, 0.5),
    'tremor_deg': (0.02, 0.10),  # at 12 Hz, 0.1 deg is 0.07 g at the sensor
    'tremor_hz': (8.0, 12.0),
    'stiffness_nm_per_rad': (0.8, 1.6),
    'neutral_deg': (-15.0, -5.0),
    'tilt_deg': (-10.0, 10.0),
    'gyro_bias_dps': (-3.0, 3.0),
}


@dataclass(frozen=True)
class VirtualSubject:
    """One virtual person: physiology, sensor mount, and the design it came from (if any)."""

    name: str
    profile: SubjectProfile
    mount: SensorMount = SensorMount()
    design: Design | None = None


def _base(code: str) -> SubjectProfile:
    return replace(SUBJECTS['S1'], code=code)


def _rest_and_equilibrium(profile: SubjectProfile, theta_deg: float) -> tuple[float, float]:
    """Return (rest angle deg, active torque N m that holds ``theta_deg``) of ``profile``."""
    wrist = VirtualWrist(profile, 0)
    return wrist.rest_angle_deg, wrist.holding_torque_nm(theta_deg)


def _stiffness_at(profile: SubjectProfile, theta_deg: float) -> float:
    """Return d(holding torque)/d theta at ``theta_deg`` (N m/rad): passive + end + gravity."""
    wrist = VirtualWrist(profile, 0)
    h_deg = 0.01
    slope = wrist.holding_torque_nm(theta_deg + h_deg) - wrist.holding_torque_nm(theta_deg - h_deg)
    return slope / math.radians(2.0 * h_deg)


def _full_activation(profile: SubjectProfile) -> float:
    """Return the recruited fraction at the highest usable pulse width (350 us or saturation)."""
    wrist = VirtualWrist(profile, 0)
    return wrist.recruitment(min(PW_MAX_US, profile.pw_saturation_us))


def profile_for(name: str, design: Design) -> SubjectProfile:
    """Return the physical profile of a family member from its design values."""
    base = _base(name)
    shaped = replace(
        base, pw_threshold_us=design.pw_threshold_us,
        pw_saturation_us=design.pw_threshold_us + 6.0 * design.spread_us,
        emd_s=design.emd_s, tau_rise_s=design.tau_rise_s,
        tau_fall_s=design.tau_rise_s * design.fall_ratio,
        stiffness_nm_per_rad=design.stiffness_nm_per_rad, neutral_deg=design.neutral_deg,
        fatigue_time_s=design.fatigue_time_s, fitness_min=design.fitness_min,
        tremor_deg=design.tremor_deg, tremor_hz=design.tremor_hz)
    rest, _ = _rest_and_equilibrium(shaped, 0.0)
    _, torque = _rest_and_equilibrium(shaped, rest + design.max_flexion_deg)
    torque_max = torque / _full_activation(shaped)
    theta_op = rest + OPERATING_FRACTION * design.max_flexion_deg
    _, torque_op = _rest_and_equilibrium(shaped, theta_op)
    a_op = torque_op / torque_max
    k_eff = _stiffness_at(shaped, theta_op)
    inertia = k_eff / design.natural_frequency_rad_s ** 2
    damping = 2.0 * design.damping_ratio * math.sqrt(k_eff * inertia)
    active = ACTIVE_DAMPING_SHARE * damping / max(a_op, 1e-3)
    return replace(shaped, torque_max_nm=torque_max, inertia_kgm2=inertia,
                   damping_nms_per_rad=(1.0 - ACTIVE_DAMPING_SHARE) * damping,
                   active_damping_nms_per_rad=active)


def limb_linearisation(profile: SubjectProfile, flexion_deg: float) -> tuple[float, float]:
    """
    Return the limb's (natural frequency rad/s, damping ratio) at ``flexion_deg`` above rest.

    Linearised about the static equilibrium there, fresh muscle: stiffness = passive +
    end-of-range + gravity slope; damping = passive + active at the activation that
    holds the angle.
    """
    rest, torque = _rest_and_equilibrium(profile, 0.0)
    theta = rest + flexion_deg
    _, torque = _rest_and_equilibrium(profile, theta)
    activation = max(0.0, torque / profile.torque_max_nm)
    k_eff = _stiffness_at(profile, theta)
    b = profile.damping_nms_per_rad + profile.active_damping_nms_per_rad * activation
    wn = math.sqrt(max(k_eff, 1e-9) / profile.inertia_kgm2)
    return wn, b / (2.0 * math.sqrt(max(k_eff, 1e-9) * profile.inertia_kgm2))


def designs(size: int = FAMILY_SIZE, seed: int = FAMILY_SEED) -> tuple[Design, ...]:
    """Return ``size`` designs from a seeded Latin hypercube over :data:`RANGES`."""
    if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= 200:
        raise ConfigError(f'size={size!r} is out of range: allowed an integer 1 to 200')
    rng = np.random.default_rng([int(seed), 0xFA])
    columns = {}
    for name, (low, high) in RANGES.items():
        strata = (rng.permutation(size) + rng.uniform(0.0, 1.0, size)) / size
        columns[name] = low + strata * (high - low)
    return tuple(Design(**{f.name: float(columns[f.name][i]) for f in fields(Design)})
                 for i in range(size))


def family(size: int = FAMILY_SIZE, seed: int = FAMILY_SEED) -> tuple[VirtualSubject, ...]:
    """Return S1, S2 and the members F01 .. F<size> of the seeded family."""
    members = [VirtualSubject(code, profile) for code, profile in SUBJECTS.items()]
    for i, design in enumerate(designs(size, seed)):
        name = f'F{i + 1:02d}'
        members.append(VirtualSubject(name, profile_for(name, design),
                                      SensorMount(tilt_deg=design.tilt_deg,
                                                  gyro_bias_dps=design.gyro_bias_dps),
                                      design))
    return tuple(members)


_MEMBERS: dict[str, VirtualSubject] = {}


def _members() -> dict[str, VirtualSubject]:
    if not _MEMBERS:
        _MEMBERS.update({m.name: m for m in family()})
    return _MEMBERS


NAMES: tuple[str, ...] = tuple(SUBJECTS) + tuple(f'F{i + 1:02d}' for i in range(FAMILY_SIZE))


def virtual_subject(name: str) -> VirtualSubject:
    """
    Return the virtual subject ``name`` (S1, S2, F01 .. F20).

    :raises ConfigError: for an unknown name, listing the known ones.
    """
    try:
        return _members()[name]
    except (KeyError, TypeError):
        raise ConfigError(f'virtual subject {name!r} unknown: allowed '
                          + ', '.join(NAMES)) from None
