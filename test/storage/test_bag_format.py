# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Bag reading and the crash-safe session writer (wrist_fes.storage.bag_format)."""

import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer

from wrist_fes.errors import BagError, ConfigError
from wrist_fes.storage import bag_format, bag_messages, bag_reader, bag_writer, files

T0_NS = 1_700_000_000_000_000_000
TICK_NS = 20_000_000  # 50 Hz


def _write_trials(path: Path, trials: int, samples: int = 50) -> bag_writer.BagWriter:
    """Write ``trials`` closed parts of a ramp on wrist/angle and stim/pulse_width."""
    writer = bag_writer.BagWriter(path)
    writer.add_topic('wrist/angle', bag_format.FLOAT64)
    writer.add_topic('stim/pulse_width', bag_format.FLOAT64)
    writer.add_topic('imu/data_raw', bag_format.IMU, reliable=False)
    for k in range(trials):
        for i in range(samples):
            t_ns = T0_NS + k * 10**10 + i * TICK_NS
            writer.write('stim/pulse_width', t_ns, bag_messages.float64(i))
            writer.write('wrist/angle', t_ns + 1, bag_messages.float64(k * 100 + i * 0.5))
            writer.write('imu/data_raw', t_ns + 2,
                         bag_messages.imu(t_ns, (0.0, 0.1 * i, 9.81), (0.01 * k, 0.0, -0.5)))
        writer.close_part(label=f'trial {k + 1}')
    return writer


def test_float64_and_imu_round_trip_through_writer_and_reader(tmp_path):
    bag = tmp_path / 'session'
    _write_trials(bag, trials=2).close()
    series = bag_reader.read_series([bag], ['wrist/angle', 'stim/pulse_width'])
    angle, pw = series['wrist/angle'], series['stim/pulse_width']
    assert len(angle) == len(pw) == 100
    expected = np.concatenate([np.arange(50) * 0.5, 100 + np.arange(50) * 0.5])
    np.testing.assert_allclose(angle.values, expected)
    np.testing.assert_allclose(pw.values, np.tile(np.arange(50.0), 2))
    assert np.all(np.diff(angle.t_s) > 0)
    assert angle.t_s[0] == pytest.approx((T0_NS + 1) * 1e-9)
    imus = list(bag_reader.read_messages([bag], ['imu/data_raw']))
    assert len(imus) == 100
    topic, t_ns, msg = imus[51]
    assert topic == 'imu/data_raw'
    assert t_ns == T0_NS + 10**10 + TICK_NS + 2
    assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == t_ns - 2
    assert (msg.linear_acceleration.y, msg.angular_velocity.x) == pytest.approx((0.1, 0.01))
    assert msg.orientation_covariance[0] == -1.0


def test_bag_topics_lists_absolute_names_with_types(tmp_path):
    bag = tmp_path / 'session'
    _write_trials(bag, trials=1, samples=3).close()
    assert bag_reader.bag_topics([bag]) == {'/wrist/angle': bag_format.FLOAT64,
                                            '/stim/pulse_width': bag_format.FLOAT64,
                                            '/imu/data_raw': bag_format.IMU}


def test_relative_time_starts_at_the_earliest_returned_message(tmp_path):
    bag = tmp_path / 'session'
    _write_trials(bag, trials=1, samples=5).close()
    series = bag_reader.read_series([bag], ['stim/pulse_width', 'wrist/angle'], time='relative')
    assert series['stim/pulse_width'].t_s[0] == 0.0
    assert series['wrist/angle'].t_s[0] == pytest.approx(1e-9)
    np.testing.assert_allclose(np.diff(series['stim/pulse_width'].t_s), 0.02)


def test_unknown_time_base_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="'header'.*receive, relative"):
        bag_reader.read_series([tmp_path], ['wrist/angle'], time='header')


def _sqlite_bag(path: Path, topic: str, values, t0_ns: int) -> None:
    """Write a Float64 topic with rosbags' own writer, sqlite3 storage, version 9."""
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conn = writer.add_connection(topic, bag_format.FLOAT64, typestore=bag_format.TYPESTORE)
        for i, value in enumerate(values):
            writer.write(conn, t0_ns + i * TICK_NS,
                         bag_messages.serialize(bag_messages.float64(value)))


def test_sqlite3_bags_from_rosbags_writer_are_read_and_merged_in_time_order(tmp_path):
    later, earlier = tmp_path / 'later', tmp_path / 'earlier'
    _sqlite_bag(later, '/wrist/angle', [10.0, 11.0], T0_NS + 10**9)
    _sqlite_bag(earlier, '/wrist/angle', [1.0, 2.0, 3.0], T0_NS)
    series = bag_reader.read_series([later, earlier], ['wrist/angle'])['wrist/angle']
    np.testing.assert_allclose(series.values, [1.0, 2.0, 3.0, 10.0, 11.0])
    assert np.all(np.diff(series.t_s) > 0)
    parts = bag_reader.bag_parts([later, earlier])
    assert [p.bag for p in parts] == [earlier, later]
    assert parts[0].message_count == 3


def test_a_single_mcap_file_of_a_session_is_a_bag_too(tmp_path):
    bag = tmp_path / 'session'
    _write_trials(bag, trials=2, samples=4).close()
    second = bag / 'session_1.mcap'
    values = bag_reader.read_series([second], ['wrist/angle'])['wrist/angle'].values
    np.testing.assert_allclose(values, 100 + np.arange(4) * 0.5)
    (part,) = bag_reader.bag_parts([second])
    assert (part.file, part.message_count) == ('session_1.mcap', 12)
    assert part.end_ns - part.start_ns == 3 * TICK_NS + 2  # last: the imu at t + 2 ns


def test_missing_topics_error_names_the_bag_and_every_missing_topic(tmp_path):
    bag = tmp_path / 'session'
    _write_trials(bag, trials=1, samples=2).close()
    with pytest.raises(BagError) as info:
        bag_reader.read_series([bag], ['wrist/angle', 'stim/applied_pulse_width', 'joint_states'])
    text = str(info.value)
    assert str(bag) in text
    assert 'stim/applied_pulse_width' in text and 'joint_states' in text
    assert 'lack topic(s) stim/applied_pulse_width, joint_states' in text
    with pytest.raises(BagError, match='joint_states'):
        bag_reader.read_messages([bag], ['joint_states'])


def test_unreadable_bags_are_named(tmp_path):
    good = tmp_path / 'good'
    _write_trials(good, trials=1, samples=2).close()
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information: [not, a, map]\n')
    missing = tmp_path / 'missing'
    with pytest.raises(BagError) as info:
        bag_reader.read_series([good, broken, missing], ['wrist/angle'])
    text = str(info.value)
    assert str(broken) in text and str(missing) in text
    assert f'{good}:' not in text


def test_read_series_refuses_a_topic_that_is_not_float64(tmp_path):
    bag = tmp_path / 'session'
    _write_trials(bag, trials=1, samples=2).close()
    with pytest.raises(BagError, match=r'/imu/data_raw \(sensor_msgs/msg/Imu\)'):
        bag_reader.read_series([bag], ['imu/data_raw'])


def test_float64_cdr_fast_path_matches_the_typestore(tmp_path):
    for value in (0.0, -1.25, 350.0, 1e-300):
        raw = bag_messages.serialize(bag_messages.float64(value))
        assert bag_reader.float64_from_cdr(raw) == value
    assert bag_reader.float64_from_cdr(b'\x00\x01\x00\x00') is None


def test_writer_records_raw_cdr_bytes_verbatim(tmp_path):
    bag = tmp_path / 'raw'
    raw = bag_messages.serialize(bag_messages.bool_msg(True))
    with bag_writer.BagWriter(bag) as writer:
        writer.add_topic('/stim/armed', bag_format.BOOL)
        writer.write('stim/armed', T0_NS, raw)
    with AnyReader([bag]) as reader:
        stored = [data for _, _, data in reader.messages()]
    assert stored == [raw]
    assert [m.data for _, _, m in bag_reader.read_messages([bag], ['/stim/armed'])] == [True]


def test_writer_refuses_an_existing_path_and_unknown_topics(tmp_path):
    with pytest.raises(BagError, match='exists already'):
        bag_writer.BagWriter(tmp_path)
    writer = bag_writer.BagWriter(tmp_path / 'bag')
    writer.add_topic('wrist/angle', bag_format.FLOAT64)
    with pytest.raises(BagError, match='wrist/reference was not added'):
        writer.write('wrist/reference', T0_NS, bag_messages.float64(1.0))
    with pytest.raises(BagError, match='registered as std_msgs/msg/Float64'):
        writer.add_topic('wrist/angle', bag_format.BOOL)
    with pytest.raises(BagError, match='not in the ROS 2 Humble typestore'):
        writer.add_topic('x', 'no_pkg/msg/Nothing')
    writer.close()


def test_a_new_bag_is_readable_and_empty_before_any_part_closes(tmp_path):
    bag = tmp_path / 'session'
    writer = bag_writer.BagWriter(bag)
    writer.add_topic('wrist/angle', bag_format.FLOAT64)
    writer.write('wrist/angle', T0_NS, bag_messages.float64(3.0))
    with AnyReader([bag]) as reader:
        assert reader.message_count == 0
    assert bag_reader.bag_parts([bag]) == ()
    writer.close()
    assert bag_reader.read_series([bag], ['wrist/angle'])['wrist/angle'].values.tolist() == [3.0]


def test_part_labels_and_exclusion_flags_are_read_back(tmp_path):
    bag = tmp_path / 'session'
    writer = bag_writer.BagWriter(bag, custom_data={'wrist_fes.subject_id': 'S1'})
    writer.add_topic('wrist/angle', bag_format.FLOAT64)
    for k, excluded in enumerate((False, True, False)):
        writer.write('wrist/angle', T0_NS + k * 10**9, bag_messages.float64(k))
        writer.write('wrist/angle', T0_NS + k * 10**9 + 5, bag_messages.float64(k))
        info = writer.close_part(f'trial {k + 1}', excluded=excluded,
                                 reason='electrode off' if excluded else '')
        assert info.file == f'session_{k}.mcap'
    writer.close()
    parts = bag_reader.bag_parts([bag])
    assert [p.label for p in parts] == ['trial 1', 'trial 2', 'trial 3']
    assert [p.excluded for p in parts] == [False, True, False]
    assert parts[1].reason == 'electrode off'
    assert (parts[2].start_ns, parts[2].end_ns) == (T0_NS + 2 * 10**9, T0_NS + 2 * 10**9 + 5)
    with AnyReader([bag]) as reader:
        assert reader.message_count == 6


def test_an_unclosed_part_is_not_listed_and_closed_parts_stay_readable(tmp_path):
    bag = tmp_path / 'session'
    writer = _write_trials(bag, trials=2, samples=10)
    # trial 3, never closed
    writer.write('wrist/angle', T0_NS + 9 * 10**10, bag_messages.float64(-1.0))
    assert writer.part_open
    del writer  # a crash: no close, no finaliser that writes metadata
    with AnyReader([bag]) as reader:
        assert reader.message_count == 2 * 3 * 10
    values = bag_reader.read_series([bag], ['wrist/angle'])['wrist/angle'].values
    assert -1.0 not in values
    assert len(values) == 20


def _synthetic_trial(writer: bag_writer.BagWriter, t0_ns: int, pulses: np.ndarray) -> None:
    """Write 1 s of rest and a ramp (50 Hz) with a lagged sigmoid wrist angle (100 Hz)."""
    commands = np.concatenate([np.zeros(50), pulses, np.zeros(25)])
    angle = 0.0
    for i, pw in enumerate(commands):
        t_ns = t0_ns + i * TICK_NS
        writer.write('stim/pulse_width', t_ns, bag_messages.float64(pw))
        target = 60.0 / (1.0 + np.exp(-(pw - 200.0) / 20.0))
        for half in (0, 1):
            angle += 0.1 * (target - angle)
            writer.write('wrist/angle', t_ns + half * TICK_NS // 2 + 1,
                         bag_messages.float64(angle))


def test_wrist_fes_fit_reads_a_session_bag_after_a_crash_mid_trial(tmp_path):
    from wrist_fes.identification.pipeline import fit_bags
    bag = tmp_path / 'session'
    writer = bag_writer.BagWriter(bag)
    writer.add_topic('stim/pulse_width', bag_format.FLOAT64)
    writer.add_topic('wrist/angle', bag_format.FLOAT64)
    profile = np.concatenate([np.arange(0, 351, 5.0), np.arange(345, -1, -5.0)])
    for k in range(3):
        _synthetic_trial(writer, T0_NS + k * 20 * 10**9, profile)
        writer.close_part(f'trial {k + 1}')
    _synthetic_trial(writer, T0_NS + 3 * 20 * 10**9, profile[:60])  # trial 4: never closed
    del writer
    report = fit_bags([bag], seed=0, subject_id='T1', structures=('wiener1',)).report
    assert len(report.trials) == 3 and not report.excluded


WRITER_SCRIPT = r"""
import sys
from pathlib import Path
from wrist_fes.storage import bag_format, bag_messages, bag_writer
writer = bag_writer.BagWriter(Path(sys.argv[1]))
writer.add_topic('wrist/angle', bag_format.FLOAT64)
t = 1_700_000_000_000_000_000
for k in range(2):
    for i in range(20):
        t += 20_000_000
        writer.write('wrist/angle', t, bag_messages.float64(100 * k + i))
    writer.close_part('trial %d' % (k + 1))
i = 0
while True:
    t += 20_000_000
    writer.write('wrist/angle', t, bag_messages.float64(-1.0))
    i += 1
    if i == 5000:
        print('trial 3 writing', flush=True)
"""


def test_sigkill_while_writing_keeps_every_completed_trial_readable(tmp_path):
    bag = tmp_path / 'session'
    proc = subprocess.Popen([sys.executable, '-c', WRITER_SCRIPT, str(bag)],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == 'trial 3 writing'
    finally:
        proc.kill()
        proc.wait(timeout=10)
    assert proc.returncode == -9
    assert any((bag / bag_format.PARTIAL_DIR).iterdir()), 'trial 3 should be in progress'
    with AnyReader([bag]) as reader:
        assert reader.message_count == 40
    series = bag_reader.read_series([bag], ['wrist/angle'])['wrist/angle']
    np.testing.assert_allclose(series.values, [*range(20), *range(100, 120)])
    assert [p.label for p in bag_reader.bag_parts([bag])] == ['trial 1', 'trial 2']


def test_check_writable_accepts_a_new_folder_and_leaves_it_clean(tmp_path):
    target = tmp_path / 'runs' / 'identification'
    files.check_writable(target, 1)
    assert target.is_dir()
    assert list(target.iterdir()) == []


def test_check_writable_names_a_folder_that_cannot_be_written(tmp_path):
    blocker = tmp_path / 'a_file'
    blocker.write_text('x')
    with pytest.raises(BagError, match=f'{blocker}/out is not writable'):
        files.check_writable(blocker / 'out', 1)
    if os.geteuid() == 0:
        return  # root ignores permission bits; the regular-file case above covers it
    locked = tmp_path / 'locked'
    locked.mkdir(mode=0o500)
    try:
        with pytest.raises(BagError, match=f'{locked} is not writable'):
            files.check_writable(locked, 1)
    finally:
        locked.chmod(0o700)


def test_check_writable_reports_too_little_free_space(tmp_path):
    stat = os.statvfs(tmp_path)
    free = stat.f_bavail * stat.f_frsize
    with pytest.raises(BagError, match=r'MB free, less than the .* MB required'):
        files.check_writable(tmp_path, free * 2 + 10**9)


def test_wrist_fes_fit_skips_a_trial_the_session_flagged(tmp_path):
    from wrist_fes.identification.pipeline import fit_bags
    bag = tmp_path / 'session'
    writer = bag_writer.BagWriter(bag)
    writer.add_topic('stim/pulse_width', bag_format.FLOAT64)
    writer.add_topic('wrist/angle', bag_format.FLOAT64)
    profile = np.concatenate([np.arange(0, 351, 5.0), np.arange(345, -1, -5.0)])
    for k in range(4):
        _synthetic_trial(writer, T0_NS + k * 20 * 10**9, profile)
        writer.close_part(f'trial {k + 1}', excluded=(k == 1), reason='aborted' if k == 1 else '')
    writer.close()
    report = fit_bags([bag], seed=0, subject_id='T1', structures=('wiener1',)).report
    assert len(report.trials) == 3
    assert [reason for _, reason in report.excluded] == ['excluded_by_session']
