# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
An IMU-only device: the virtual MPU6050 streaming protocol v1 SAMPLE frames.

This is what a lab builds when the stimulator carries no IMU: an MPU6050 on a
microcontroller that sends one SAMPLE frame (docs/protocol.md) every 10 ms and
never stimulates, so ``pw_us`` and ``state`` are always 0 and it sends no
STATUS (the host then uses the MPU6050 defaults, +-2 g and +-250 deg/s). The
same link code that reads the stimulator's SAMPLEs reads these.
"""

from wrist_fes.protocol.v1 import encode_frame, Sample, State
from wrist_fes.sim.rig import VirtualRig

SAMPLE_PERIOD_US = 10000
U32 = 1 << 32


class ImuOnlySource:
    """Encode the rig's latest raw reading as a SAMPLE frame, with its own sequence."""

    def __init__(self, rig: VirtualRig) -> None:
        self.rig = rig
        self.seq = 0
        self.frames = 0

    def sample(self, t_us: int) -> bytes:
        """Read the IMU at device time ``t_us`` (us); return the SAMPLE frame's bytes."""
        self.rig.sample()
        raw = self.rig.raw_last
        assert raw is not None  # set by sample()
        ax, ay, az, gx, gy, gz = raw
        frame = encode_frame(Sample(t_us=t_us % U32, ax=ax, ay=ay, az=az, gx=gx, gy=gy, gz=gz,
                                    pw_us=0, state=int(State.DISARMED)), self.seq)
        self.seq = (self.seq + 1) % 256
        self.frames += 1
        return frame
