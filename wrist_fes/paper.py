# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The paper's published numbers, the reference every report compares with.

Closed-loop FES for wrist flexion, Int. J. of Circuits, Systems and Signal
Processing 15 (2021). Table 2's sigmoid numbers are read as a (deg), b, x0
(the reading whose ramp responses match Table 1); Table 5's garbled header is
read in Table 4's column order.
"""

# Table 1: response to the ramp, mean of ten trials.
TABLE1 = {
    'S1': {'max_flexion_deg': 64.5, 'rise_time_s': 2.48, 'pw_thresh_us': 153.0,
           'pw_sat_us': 277.0},
    'S2': {'max_flexion_deg': 60.91, 'rise_time_s': 2.14, 'pw_thresh_us': 164.0,
           'pw_sat_us': 271.0},
}

# Table 2: identified Wiener models (F = 1 - f1 z^-1, B = 1, 50 Hz).
TABLE2 = {
    'S1': {'f1': 0.9837, 'a_deg': 67.32, 'b': 1618.0, 'x0': 9090.0},
    'S2': {'f1': 0.9821, 'a_deg': 62.3, 'b': 1327.0, 'x0': 7870.0},
}

# Table 3: % best fit on validation trials, (mean, sd) per iteration.
TABLE3 = {
    'S1': ((79.06, 1.30), (71.26, 1.00), (57.94, 9.20)),
    'S2': ((65.88, 25.90), (74.34, 9.60), (78.50, 10.60)),
}
KEPT_FIT = {'S1': 79.06, 'S2': 78.50}

_T45_KEYS = ('rise_s', 'settle_s', 'rmse_deg', 'overshoot_pct')


def _by_reference(row):
    return {30.0: dict(zip(_T45_KEYS, row[0::2])), 50.0: dict(zip(_T45_KEYS, row[1::2]))}


# Table 4: nonlinear PID on the volunteers (5 x 10 s per reference).
TABLE4 = {
    'S1': _by_reference((0.82, 1.43, 2.38, 2.32, 0.63, 1.08, 5.94, 7.30)),
    'S2': _by_reference((1.64, 0.97, 1.98, 3.02, 2.72, 1.82, 3.48, 10.20)),
}

# Table 5: the same controller in simulation on the identified models.
TABLE5 = {
    'S1': _by_reference((1.75, 1.50, 1.32, 1.29, 0.02, 0.14, 1.53, 0.50)),
    'S2': _by_reference((1.78, 1.51, 1.36, 1.30, 0.11, 0.18, 1.53, 0.50)),
}
