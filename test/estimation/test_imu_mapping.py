# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""IMUs with another axis convention: the same angle, and a wrong mapping is an error."""

import math

import pytest
from wrist_fes.estimation.complementary import FilterConfig, run
from wrist_fes.estimation.imu import ImuReading, STANDARD_GRAVITY
from wrist_fes.estimation.imu_mapping import GyroSignCheck, rest_gravity_problem

G = STANDARD_GRAVITY
DT = 0.01


def movement():
    """Rest 1 s, flex to 40 deg and back (2 s each way), rest: readings in our frame."""
    out = []
    for k in range(600):
        t = k * DT
        phase = min(max(t - 1.0, 0.0), 4.0)
        th = math.radians(20.0 * (1.0 - math.cos(math.pi * phase / 2.0)))
        rate = (math.radians(20.0) * math.pi / 2.0 * math.sin(math.pi * phase / 2.0)
                if 1.0 < t < 5.0 else 0.0)
        # wrist_fes's convention: flexion tilts gravity onto +x, turns about +y
        out.append(ImuReading(t, (G * math.sin(th), 0.0, G * math.cos(th)), (0.0, rate, 0.0)))
    return out


def foreign(r: ImuReading) -> ImuReading:
    """Return ``r`` as a driver sees it whose x is our z, y our -x and z our -y."""
    (ax, ay, az), (gx, gy, gz) = r.accel, r.gyro
    return ImuReading(r.t_s, (az, -ax, -ay), (gz, -gx, -gy))


OURS = FilterConfig()
FOREIGN = FilterConfig(accel_axis='y', gyro_axis='z', sign=-1, gyro_sign=1)


def angles(config, readings):
    return [o.angle_deg for o in run(config, readings)[1]]


def test_foreign_convention_gives_the_same_angle():
    ours = movement()
    theirs = [foreign(r) for r in ours]
    a, b = angles(OURS, ours), angles(FOREIGN, theirs)
    assert max(a) > 35.0
    assert max(abs(x - y) for x, y in zip(a, b)) < 1e-9


def test_the_default_mapping_on_the_foreign_driver_is_refused_at_rest():
    rest = foreign(movement()[0]).accel
    assert rest_gravity_problem(FOREIGN, rest) is None
    assert rest_gravity_problem(OURS, movement()[0].accel) is None
    problem = rest_gravity_problem(OURS, rest)  # the foreign x carries gravity
    assert problem is not None and 'accel_axis=x' in problem and 'mostly on x' in problem


def test_a_rotation_axis_along_gravity_is_refused():
    config = FilterConfig(accel_axis='y', gyro_axis='z')
    problem = rest_gravity_problem(config, (0.0, 0.0, G))
    assert problem is not None and 'gyro_axis=z carries 1.00 of gravity' in problem


def test_units_that_are_not_m_s2_are_refused():
    problem = rest_gravity_problem(OURS, (0.0, 0.0, 1.0))  # a driver publishing g
    assert problem is not None and '0.10 g' in problem


@pytest.mark.parametrize('gyro_sign,contradicts', [(1, False), (-1, True)])
def test_gyro_sign_check_over_a_movement(gyro_sign, contradicts):
    config = FilterConfig(accel_axis='y', gyro_axis='z', sign=-1, gyro_sign=gyro_sign)
    check = GyroSignCheck()
    verdicts = []
    for r in (foreign(x) for x in movement()):
        tilt = math.degrees(config.sign * math.atan2(r.accel[1], math.hypot(r.accel[0],
                                                                            r.accel[2])))
        rate = math.degrees(config.sign * config.gyro_sign * r.gyro[2])
        verdict = check.add(tilt, rate, DT)
        if verdict is not None:
            verdicts.append(verdict)
    assert verdicts
    assert all(v.contradicts == contradicts for v in verdicts)


def test_a_gap_in_the_samples_starts_a_new_movement_and_gives_no_false_refusal():
    check = GyroSignCheck()
    assert check.add(0.0, 0.0, 0.01) is None  # the movement starts at 0 deg
    # 2 s without samples (a bridge restart) while the wrist fell 40 deg: the gyro saw
    # none of it; integrated as one movement the check refused a correct mapping
    assert check.add(-40.0, 0.0, 2.0) is None
    verdict = None
    for _ in range(100):  # then a real 20 deg flexion in 1 s, gyro and tilt agreeing
        verdict = check.add(-40.0 + 0.2 * (_ + 1), 20.0, 0.01) or verdict
    assert verdict is not None and not verdict.contradicts
