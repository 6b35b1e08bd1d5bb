# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The stimulator's and the sensor's fixed figures: the single home of each.

From the paper's device (STM32 stimulator with an MPU6050, ``docs/paper.md``):
biphasic pulses at a constant current, 50 Hz, whose pulse width (0-350 us) is the
one regulated quantity; the IMU sampled at 100 Hz. Change a figure here and every
module that depends on it follows.
"""

PW_HARD_MAX_US = 350.0  # us; the stimulator's hard pulse-width ceiling (protocol v1)
STIM_RATE_HZ = 50.0  # Hz; the paper's pulse rate, also the control rate
CONTROL_PERIOD_S = 1.0 / STIM_RATE_HZ  # s; one stimulation pulse: the model's sample time
IMU_RATE_HZ = 100.0  # Hz; MPU6050 sample rate of the paper's device
IMU_PERIOD_S = 1.0 / IMU_RATE_HZ  # s
AMPLITUDE_RANGE_MA = (1.0, 65.0)  # mA; constant-current amplitudes protocol v1 accepts
FREQUENCY_RANGE_HZ = (1.0, 100.0)  # Hz; pulse rates protocol v1 accepts
STANDARD_GRAVITY = 9.80665  # m/s^2
ELECTRODE_OFF_DEG = 2.0  # deg; a ramp that raises the wrist less than this: electrode off
