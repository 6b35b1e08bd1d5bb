# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Angle accuracy, cost per sample and node delay of the complementary filter.

Samples and truth come from ``VirtualRig(subject='S1', seed=s)``. Two runs per seed,
each starting with ``CAL_S`` seconds at rest (the calibration window):

* ramp: the identification ramp (``ramp_profile()``, 0 -> 350 -> 0 us, one value per
  20 ms pulse), then 2 s of rest;
* tracking: a PI on the TRUE angle (the filter is not in the loop) through 10 s at
  30 deg, 3 s rest, 10 s at 50 deg, 3 s rest.

In-situ offsets: a third run per seed is a whole session on one rig: rest,
``n`` identification ramps with ``SESSION_REST_S`` rests, rest, then the tracking profile.
Right before tracking (at rest) the filter is recalibrated as the node's calibrate
service does (:func:`calibrate_at_rest`): bias + tare only, or also the accelerometer
offsets fitted to the ramps' arc (:class:`ArcAccumulator`), or with the bench offsets.

Every filter sees the same samples. Errors are taken over every sample after the
calibration window: against the true angle without tare, and against the true angle
minus its mean over the calibration window with tare (the tare makes rest read 0 deg).
Medians over the seeds are printed. Run: ``.venv/bin/python benchmarks/bench_angle_filter.py``
(``--quick``: one seed, shorter timing and delay runs; ``--no-node`` skips the node).
"""

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
import math
from pathlib import Path
import statistics
import sys
import tempfile
import time

import _harness_path  # noqa: F401 (test/ on sys.path: the shared harness)
from ahrs.common.orientation import q2R
from ahrs.filters import Complementary, Madgwick
from harness.processes import isolated_graph
import imufusion
import numpy as np

from wrist_fes.estimation.complementary import FilterConfig, FilterState, update
from wrist_fes.estimation.imu import ImuReading, STANDARD_GRAVITY
from wrist_fes.estimation.offsets import accel_offsets_from_flips, ArcAccumulator
from wrist_fes.estimation.rest import apply_calibration, BiasCalibrator, calibrate_at_rest
from wrist_fes.identification.ramp import ramp_profile
from wrist_fes.sim.mpu6050 import Mpu6050Model
from wrist_fes.sim.rig import VirtualRig

CAL_S = 2.0
DT = 0.01
ALPHAS = (0.90, 0.95, 0.98, 0.99)
PI_KP, PI_KI, PI_U0 = 3.0, 6.0, 150.0  # us/deg, us/(deg s), us: a plain PI, tuned by hand
TRACKING = ((30.0, 10.0), (None, 3.0), (50.0, 10.0), (None, 3.0))  # (reference deg, s)
SESSION_REST_S = 4.0  # rest between the session's ramps (the quick demo's), s


@dataclass(frozen=True)
class Recording:
    """One run of the rig: readings (SI), the true angle (deg) per reading, bench offsets."""

    readings: list[ImuReading]
    truth_deg: np.ndarray
    n_cal: int
    offsets_g: tuple[float, float, float]

    @property
    def rest_deg(self) -> float:
        """Return the mean true angle over the calibration window (deg)."""
        return float(self.truth_deg[:self.n_cal].mean())


def _period(rig: VirtualRig, pw_us: float, out: list[tuple[ImuReading, float]]) -> None:
    """Run one 20 ms pulse period (what VirtualRig.pulse does), keeping truth per sample."""
    for _ in range(2):
        rig.advance_us(10000, pw_us)
        out.append((rig.sample(), rig.true_angle_deg))


def bench_offsets(seed: int) -> tuple[float, float, float]:
    """
    Calibrate the accelerometer on the bench: four still poses, 2 s each, before mounting.

    ``Mpu6050Model(seed)`` is the same seeded sensor ``VirtualRig(seed=seed)`` carries
    (same offsets), read here in its own noise stream so the recordings are unchanged.
    """
    sensor = Mpu6050Model(seed)

    def pose(angle_deg: float) -> tuple[float, float, float]:
        reads = [sensor.scale.accel_to_si(sensor.read(angle_deg, 0.0, 0.0)[:3])
                 for _ in range(200)]
        return tuple(float(v) for v in np.mean(reads, axis=0))

    return accel_offsets_from_flips(z_up=pose(0.0), z_down=pose(180.0), x_up=pose(90.0),
                                    x_down=pose(-90.0))


def _finish(samples: list[tuple[ImuReading, float]], n_cal: int, seed: int) -> Recording:
    return Recording([s for s, _ in samples], np.array([t for _, t in samples]), n_cal,
                     bench_offsets(seed))


def record_ramp(seed: int) -> Recording:
    """Rest, the identification ramp, rest."""
    rig = VirtualRig(subject='S1', seed=seed)
    samples: list[tuple[ImuReading, float]] = []
    for _ in range(int(CAL_S * 50)):
        _period(rig, 0.0, samples)
    n_cal = len(samples)
    for pw in ramp_profile():
        _period(rig, float(pw), samples)
    for _ in range(100):
        _period(rig, 0.0, samples)
    return _finish(samples, n_cal, seed)


def record_tracking(seed: int) -> Recording:
    """Rest, then steps to 30 and 50 deg under a PI on the true angle."""
    rig = VirtualRig(subject='S1', seed=seed)
    samples: list[tuple[ImuReading, float]] = []
    for _ in range(int(CAL_S * 50)):
        _period(rig, 0.0, samples)
    n_cal = len(samples)
    _track(rig, samples)
    return _finish(samples, n_cal, seed)


def _track(rig: VirtualRig, samples: list[tuple[ImuReading, float]]) -> None:
    """Run the tracking profile under the PI on the true angle."""
    for reference, seconds in TRACKING:
        integral = 0.0
        for _ in range(int(seconds * 50)):
            if reference is None:
                _period(rig, 0.0, samples)
                continue
            error = reference - rig.true_angle_deg
            u = PI_U0 + PI_KP * error + PI_KI * integral
            if 0.0 < u < 350.0 or (u >= 350.0 and error < 0) or (u <= 0.0 and error > 0):
                integral += error * 0.02  # conditional integration (anti-windup)
            _period(rig, min(max(u, 0.0), 350.0), samples)


@dataclass(frozen=True)
class Session:
    """Rest, ramps, rest, tracking on one rig; ``track_start``: first tracking sample."""

    readings: list[ImuReading]
    truth_deg: np.ndarray
    n_cal: int
    track_start: int
    bench_offsets_g: tuple[float, float, float]
    true_offsets_g: tuple[float, float, float]


def record_session(seed: int, n_ramps: int) -> Session:
    """Rest (start-up calibration), ``n_ramps`` ramps, rest, then the tracking run."""
    rig = VirtualRig(subject='S1', seed=seed)
    samples: list[tuple[ImuReading, float]] = []
    for _ in range(int(CAL_S * 50)):
        _period(rig, 0.0, samples)
    n_cal = len(samples)
    for k in range(n_ramps):
        for pw in ramp_profile():
            _period(rig, float(pw), samples)
        for _ in range(int(SESSION_REST_S * 50)):
            _period(rig, 0.0, samples)
    for _ in range(int(CAL_S * 50)):  # the rest window of the calibrate call
        _period(rig, 0.0, samples)
    track_start = len(samples)
    _track(rig, samples)
    return Session([s for s, _ in samples], np.array([t for _, t in samples]), n_cal,
                   track_start, bench_offsets(seed), rig.imu.accel_offset_g)


def run_session(rec: Session, offsets: str):
    """
    Run the session as the node does; recalibrate at rest right before tracking.

    :param offsets: 'none' (bias + tare only), 'arc' (plus the arc offsets) or 'bench'.
    :returns: (angle per sample after track_start, NaN where not valid; the arc fit).
    """
    config = FilterConfig(accel_offset_g=rec.bench_offsets_g if offsets == 'bench'
                          else (0.0, 0.0, 0.0))
    calibrator = BiasCalibrator(config, CAL_S)
    arc = ArcAccumulator(config) if offsets == 'arc' else None
    state = FilterState()
    out = np.full(len(rec.readings) - rec.track_start, np.nan)
    fit = None
    for i, reading in enumerate(rec.readings):
        calibrator.add(reading)
        if arc is not None:
            arc.add(reading, state.bias_rad_s)
        state, result = update(config, state, reading)
        if i == rec.n_cal - 1 or i == rec.track_start - 1:
            done = calibrate_at_rest(config, calibrator, arc, offsets_fixed=offsets == 'bench')
            assert done.ok, done.calibration.reason
            config = done.config
            calibrator.config = config
            state = apply_calibration(state, done.calibration)
            fit = done.arc if done.arc is not None else fit
        elif i >= rec.track_start and result.valid:
            out[i - rec.track_start] = result.angle_deg
    return out, fit


def session_rows(seeds: Sequence[int], n_ramps: int) -> list[tuple[str, list[float]]]:
    """Return (workflow, [track rmse, track max, |dx| mg, |dz| mg, span, fits ok])."""
    sessions = [record_session(s, n_ramps) for s in seeds]
    rows = []
    for name, mode in (('default (alpha 0.95, bias + tare)', 'none'),
                       ('default + arc offsets from the ramps', 'arc'),
                       ('default + bench offsets (four poses)', 'bench')):
        per_seed = []
        for rec in sessions:
            est, fit = run_session(rec, mode)
            window = rec.truth_deg[rec.track_start - rec.n_cal:rec.track_start]
            truth = rec.truth_deg[rec.track_start:] - float(window.mean())
            ok = np.isfinite(est)
            err = est[ok] - truth[ok]
            used = (fit.offset_g if mode == 'arc' and fit is not None and fit.ok
                    else rec.bench_offsets_g if mode == 'bench' else (0.0, 0.0, 0.0))
            per_seed.append((float(np.sqrt(np.mean(err ** 2))), float(np.max(np.abs(err))),
                             1e3 * abs(used[0] - rec.true_offsets_g[0]),
                             1e3 * abs(used[2] - rec.true_offsets_g[2]),
                             fit.span_deg if fit is not None else math.nan,
                             1.0 if fit is not None and fit.ok else 0.0))
        medians = [statistics.median(c) for c in zip(*per_seed[:])]
        medians[5] = sum(p[5] for p in per_seed)  # fits ok: a count, not a median
        rows.append((name, medians))
    return rows


def run_ours(rec: Recording, alpha: float, calibrate: bool, offsets: bool = False,
             tolerance_g: float = 0.15) -> np.ndarray:
    """Run wrist_fes.estimation.complementary as the node does; NaN where not valid."""
    config = FilterConfig(alpha=alpha, accel_norm_tolerance_g=tolerance_g,
                          accel_offset_g=rec.offsets_g if offsets else (0.0, 0.0, 0.0))
    calibrator = BiasCalibrator(config, CAL_S)
    state = FilterState()
    out = np.full(len(rec.readings), np.nan)
    for i, reading in enumerate(rec.readings):
        state, result = update(config, state, reading)
        if i < rec.n_cal:
            calibrator.add(reading)
            if i == rec.n_cal - 1 and calibrate:
                cal = calibrator.evaluate()
                assert cal.ok, cal.reason
                state = apply_calibration(state, cal)
            continue
        if result.valid:
            out[i] = result.angle_deg
    return out


def _arrays(rec: Recording, debias: bool) -> tuple[np.ndarray, np.ndarray]:
    """
    Return (gyro rad/s, accel m/s^2) arrays for the libraries, in physical axes.

    The virtual sensor follows the paper's signs (ax = +g sin theta with gy = +theta'),
    which a right-handed sensor cannot have; x is flipped so that the libraries see a
    physically consistent right-handed IMU turning about +y. ``debias``: the gyro mean
    and the bench accelerometer offsets are removed (the calibrated case).
    """
    gyr = np.array([r.gyro for r in rec.readings])
    acc = np.array([r.accel for r in rec.readings])
    if debias:
        acc = acc - np.array(rec.offsets_g) * STANDARD_GRAVITY
    acc[:, 0] *= -1.0
    if debias:
        gyr = gyr - gyr[:rec.n_cal].mean(axis=0)
    return gyr, acc


def _tilt_deg(up: np.ndarray) -> np.ndarray:
    """Flexion (deg) from the up vector in (flipped-x) sensor axes."""
    return np.degrees(np.arctan2(-up[..., 0], np.hypot(up[..., 1], up[..., 2])))


def lib_ahrs_complementary(rec: Recording, debias: bool) -> np.ndarray:
    """ahrs.filters.Complementary (gain 0.95 = the paper's alpha), pitch = flexion."""
    gyr, acc = _arrays(rec, debias)
    return np.degrees(Complementary(gyr=gyr, acc=acc, frequency=100.0, gain=0.95).W[:, 1])


def lib_ahrs_madgwick(rec: Recording, debias: bool) -> np.ndarray:
    """ahrs.filters.Madgwick with its default IMU gain (0.033)."""
    gyr, acc = _arrays(rec, debias)
    q = Madgwick(gyr=gyr, acc=acc, frequency=100.0).Q
    return _tilt_deg(np.array([q2R(qi).T @ (0.0, 0.0, 1.0) for qi in q]))


def _fusion() -> imufusion.Ahrs:
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(imufusion.AhrsSettings(
        sample_rate=100.0, convention=imufusion.CONVENTION_NWU, gain=0.5,
        gyroscope_range=250.0, acceleration_rejection=10.0, magnetic_rejection=0.0,
        rejection_timeout=500))
    return ahrs


def lib_imufusion(rec: Recording, debias: bool) -> np.ndarray:
    """imufusion.Ahrs (x-io Fusion), gain 0.5, acceleration rejection 10 deg."""
    gyr, acc = _arrays(rec, debias)
    ahrs = _fusion()
    out = np.empty(len(gyr))
    gyr_dps, acc_g = np.degrees(gyr), acc / STANDARD_GRAVITY
    for i in range(len(gyr)):
        ahrs.update_no_magnetometer(gyr_dps[i], acc_g[i])
        out[i] = _tilt_deg(np.asarray(ahrs.get_gravity()))
    return out


LIBRARIES: dict[str, Callable[[Recording, bool], np.ndarray]] = {
    'ahrs Complementary (gain 0.95)': lib_ahrs_complementary,
    'ahrs Madgwick (gain 0.033)': lib_ahrs_madgwick,
    'imufusion Ahrs (gain 0.5)': lib_imufusion,
}


def errors(rec: Recording, estimate: np.ndarray, tare: bool) -> tuple[float, float, int]:
    """Return (RMSE deg, max |error| deg, invalid samples) after the calibration window."""
    est = np.asarray(estimate, dtype=float)[rec.n_cal:]
    truth = rec.truth_deg[rec.n_cal:] - (rec.rest_deg if tare else 0.0)
    ok = np.isfinite(est)
    err = est[ok] - truth[ok]
    return float(np.sqrt(np.mean(err ** 2))), float(np.max(np.abs(err))), int((~ok).sum())


def lib_tared(rec: Recording, raw: np.ndarray) -> np.ndarray:
    """Tare a library's output like ours: subtract its mean over the calibration window."""
    return raw - float(np.mean(raw[:rec.n_cal]))


def accuracy_rows(seeds: Sequence[int]) -> list[tuple[str, str, list[float]]]:
    """Return (filter, calibration, [ramp rmse, ramp max, track rmse, track max]) rows."""
    recs = [(record_ramp(s), record_tracking(s)) for s in seeds]
    cases = []
    modes = (('none', False, False), ('bias + tare', True, False),
             ('bias + tare + accel offsets', True, True))
    for alpha in ALPHAS:
        for mode, cal, off in modes:
            name = f'wrist_fes alpha {alpha:.2f}' + (' (default)' if alpha == 0.95 else '')
            cases.append((name, mode, lambda r, a=alpha, c=cal, o=off: run_ours(r, a, c, o),
                          cal))
    cases.append(('wrist_fes alpha 0.98, accel_norm_tolerance_g 0.05', modes[2][0],
                  lambda r: run_ours(r, 0.98, True, True, 0.05), True))
    for name, fn in LIBRARIES.items():
        cases.append((name, 'none', lambda r, f=fn: f(r, False), False))
        cases.append((name, modes[2][0], lambda r, f=fn: lib_tared(r, f(r, True)), True))
    rows = []
    for name, mode, fn, tare in cases:
        per_seed = []
        for ramp, track in recs:
            r_rmse, r_max, _ = errors(ramp, fn(ramp), tare)
            t_rmse, t_max, _ = errors(track, fn(track), tare)
            per_seed.append((r_rmse, r_max, t_rmse, t_max))
        rows.append((name, mode, [statistics.median(c) for c in zip(*per_seed)]))
    return rows


def cost_rows(n: int, repeats: int) -> list[tuple[str, float]]:
    """Return (filter, median us per sample) for single-sample updates."""
    rec = record_tracking(0)
    readings = (rec.readings * (n // len(rec.readings) + 1))[:n]
    readings = [ImuReading(i * DT, r.accel, r.gyro) for i, r in enumerate(readings)]
    gyr = np.array([r.gyro for r in readings])
    acc = np.array([r.accel for r in readings])
    config = FilterConfig()

    def ours() -> None:
        state = FilterState()
        for reading in readings:
            state, _ = update(config, state, reading)

    def madgwick() -> None:
        filt, q = Madgwick(frequency=100.0), np.array([1.0, 0.0, 0.0, 0.0])
        for i in range(n):
            q = filt.updateIMU(q, gyr[i], acc[i])

    def fusion() -> None:
        ahrs = _fusion()
        gd, ag = np.degrees(gyr), acc / STANDARD_GRAVITY
        for i in range(n):
            ahrs.update_no_magnetometer(gd[i], ag[i])

    def ahrs_complementary_batch() -> None:
        Complementary(gyr=gyr, acc=acc, frequency=100.0, gain=0.95)

    out = []
    for name, fn in (('wrist_fes update() (per sample, Python)', ours),
                     ('ahrs Madgwick.updateIMU (per sample)', madgwick),
                     ('imufusion Ahrs.update_no_magnetometer (per sample, C)', fusion),
                     ('ahrs Complementary (whole array at once)', ahrs_complementary_batch)):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append((time.perf_counter() - t0) / n * 1e6)
        out.append((name, statistics.median(times)))
    return out


def _imu_stream(n: int) -> list[ImuReading]:
    """Return 1 s at rest at 20 deg, then a 0.5 Hz, +-15 deg sway on a 0.1 deg/s drift."""
    out = []
    g = STANDARD_GRAVITY
    for k in range(n):
        moving = k >= 100
        th = math.radians(20.0 + (15.0 * math.sin(math.pi * k * DT) + 0.001 * (k - 100)
                                  if moving else 0.0))
        rate = math.radians(15.0 * math.pi * math.cos(math.pi * k * DT) + 0.1) if moving \
            else 0.0
        out.append(ImuReading(1000.0 + k * DT, (g * math.sin(th), 0.0, g * math.cos(th)),
                              (0.0, rate, 0.0)))
    return out


def node_delay(seconds: float) -> dict[str, object]:
    """
    Start angle_filter as a process; publish Imu at 100 Hz; time its two outputs.

    The delay is the monotonic time an output was received here minus the time the
    IMU message it came from was published here (both in this process; the receiving
    executor spins in its own thread). joint_states is matched by its stamp,
    wrist/angle by its value (equal to joint_states' position in deg).
    """
    import threading

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import Float64

    from wrist_fes.nodes.conversions import imu_msg_from_reading

    graph = isolated_graph(Path(tempfile.mkdtemp(prefix='bench_angle_filter_')))
    graph.start('angle_filter', ['angle_filter', '--ros-args', '-p', 'calibration_s:=0.5'])
    sent: dict[int, float] = {}
    joint_rx: list[tuple[int, float]] = []
    angle_rx: list[tuple[float, float]] = []
    rclpy.init()
    node = Node('bench_angle_filter')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    try:
        pub = node.create_publisher(Imu, 'imu/data_raw', 10)
        node.create_subscription(
            JointState, 'joint_states', lambda m: joint_rx.append(
                (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                 time.monotonic(), m.position[0])), 100)
        node.create_subscription(
            Float64, 'wrist/angle', lambda m: angle_rx.append((m.data, time.monotonic())), 100)
        spinner.start()
        deadline = time.monotonic() + 30.0
        while (pub.get_subscription_count() < 1 or node.count_publishers('wrist/angle') < 1) \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        next_t = time.monotonic()
        for reading in _imu_stream(int(seconds / DT)):
            msg = imu_msg_from_reading(reading, 'imu_link', 1e-4, 1e-6)
            ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            sent[ns] = time.monotonic()
            pub.publish(msg)
            next_t += DT
            time.sleep(max(0.0, next_t - time.monotonic()))
        time.sleep(1.0)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        graph.stop('angle_filter', timeout_s=5.0)
    joint_delay = [t - sent[ns] for ns, t, _ in joint_rx if ns in sent]
    by_value: dict[float, list[int]] = {}
    for ns, _, pos in joint_rx:
        by_value.setdefault(round(math.degrees(pos), 9), []).append(ns)
    angle_delay = []
    for value, t_rx in angle_rx:  # the latest sample with this value sent before receipt
        candidates = [sent[ns] for ns in by_value.get(round(value, 9), ())
                      if ns in sent and sent[ns] <= t_rx]
        if candidates:
            angle_delay.append(t_rx - max(candidates))
    return {'sent': len(sent), 'joint': joint_delay, 'angle': angle_delay}


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values) * 1e3, q)) if values else math.nan


def main(argv=None) -> int:
    """Run the benchmark and print Markdown tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true', help='one seed, short runs')
    parser.add_argument('--no-node', action='store_true', help='skip the node delay run')
    args = parser.parse_args(argv)
    seeds = [0] if args.quick else [0, 1, 2, 3, 4]
    print(f'## Angle error against the virtual rig (S1, seeds {seeds}, median over seeds)\n')
    print('Errors in deg over every sample after the 2 s calibration window; "bias + tare": '
          'gyro bias and resting angle from that window, truth minus its resting mean.\n')
    print('| filter | calibration | ramp RMSE | ramp max | tracking RMSE | tracking max |')
    print('|---|---|---|---|---|---|')
    for name, mode, (rr, rm, tr, tm) in accuracy_rows(seeds):
        print(f'| {name} | {mode} | {rr:.3f} | {rm:.2f} | {tr:.3f} | {tm:.2f} |')
    n_ramps = 3 if args.quick else 5
    print(f'\n## In-situ accelerometer offsets: session of {n_ramps} identification ramps, then '
          f'tracking (S1, seeds {seeds}, median over seeds)\n')
    print('One rig per seed: 2 s rest (start-up calibration), the ramps with '
          f'{SESSION_REST_S:g} s rests, 2 s rest, calibrate at rest (as angle_filter/calibrate),'
          ' then the tracking run. Errors in deg over the tracking run, against the truth '
          'minus its mean over the calibrate window; offset errors |fitted - true| in mg.\n')
    print('| workflow | tracking RMSE | tracking max | offset error x (mg) | '
          'offset error z (mg) | arc span (deg) | arc fits ok |')
    print('|---|---|---|---|---|---|---|')
    for name, (tr, tm, ex, ez, span, n_ok) in session_rows(seeds, n_ramps):
        span_text = '-' if math.isnan(span) else f'{span:.1f}'
        fits = f'{int(n_ok)} / {len(seeds)}' if 'arc' in name else '-'
        print(f'| {name} | {tr:.3f} | {tm:.2f} | {ex:.1f} | {ez:.1f} | {span_text} | {fits} |')
    n, repeats = (5000, 3) if args.quick else (20000, 7)
    print(f'\n## Cost per sample ({n} samples, median of {repeats} runs)\n')
    print('| filter | us per sample |')
    print('|---|---|')
    for name, us in cost_rows(n, repeats):
        print(f'| {name} | {us:.2f} |')
    if not args.no_node:
        seconds = 5.0 if args.quick else 20.0
        result = node_delay(seconds)
        print(f'\n## Node end-to-end delay (Imu published -> received here, 100 Hz, '
              f'{seconds:g} s, localhost)\n')
        print('The first 0.5 s (calibration_s) give no output by design.\n')
        print('| topic | received / sent | p50 (ms) | p99 (ms) | max (ms) |')
        print('|---|---|---|---|---|')
        for topic, key in (('wrist/angle', 'angle'), ('joint_states', 'joint')):
            values = result[key]
            print(f"| {topic} | {len(values)} / {result['sent']} | {_pct(values, 50):.2f} | "
                  f'{_pct(values, 99):.2f} | {_pct(values, 100):.2f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
