# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""fit_bags writes the current and rate the trials ran at into the subject file."""

import json

import numpy as np
import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.identification.pipeline import fit_bags, SESSION_KEY, session_stimulation
from wrist_fes.storage import bag_format, bag_messages, bag_writer
from wrist_fes.storage.subject import load_subject

T0_NS = 1_700_000_000_000_000_000


def _session(path, stimulation=None):
    """Write two ramp trials 0 -> 250 -> 0 us with a sigmoid answer, as a session bag."""
    t = np.arange(0.0, 2 * 14.0, 0.02)
    ramp = np.concatenate([np.zeros(100), np.linspace(0, 250, 250), np.linspace(250, 0, 250),
                           np.zeros(100)])
    pw = np.concatenate([ramp, ramp])[:t.size]
    angle = 5.0 + 40.0 / (1.0 + np.exp(-(pw - 150.0) / 20.0)) - 40.0 / (1 + np.exp(7.5))
    custom = None if stimulation is None else {
        SESSION_KEY: json.dumps({'subject_id': 'P1', 'stimulation': stimulation})}
    with bag_writer.BagWriter(path, custom_data=custom) as writer:
        writer.add_topic('stim/applied_pulse_width', bag_format.FLOAT64)
        writer.add_topic('wrist/angle', bag_format.FLOAT64)
        for ti, p, a in zip(t, pw, angle):
            t_ns = T0_NS + int(round(ti * 1e9))
            writer.write('stim/applied_pulse_width', t_ns, bag_messages.float64(float(p)))
            writer.write('wrist/angle', t_ns + 3_000_000, bag_messages.float64(float(a)))
    return path


SESSION = {'stimulation.amplitude_ma': 15.0, 'stimulation.frequency_hz': 30.0}


def test_the_sessions_current_and_rate_go_into_the_subject_file(tmp_path):
    bag = _session(tmp_path / 'bag', SESSION)
    assert session_stimulation([bag]) == SESSION
    out = fit_bags([bag], tmp_path / 'P1.yaml', subject_id='P1', structures=('wiener1',))
    subject = load_subject(out.subject_file)
    assert (subject['stimulation.amplitude_ma'], subject['stimulation.frequency_hz']) == \
        (15.0, 30.0)
    assert 'CHECK stimulation' not in out.subject_file.read_text()


def test_an_explicit_setting_wins_and_bags_without_one_get_a_caution(tmp_path):
    bag = _session(tmp_path / 'bag')
    assert session_stimulation([bag]) is None
    given = fit_bags([bag], tmp_path / 'G.yaml', subject_id='G', structures=('wiener1',),
                     stimulation={'stimulation.amplitude_ma': 20.0,
                                  'stimulation.frequency_hz': 40.0})
    assert load_subject(given.subject_file)['stimulation.amplitude_ma'] == 20.0
    unknown = fit_bags([bag], tmp_path / 'U.yaml', subject_id='U', structures=('wiener1',))
    text = unknown.subject_file.read_text()
    assert '# CHECK stimulation.amplitude_ma and frequency_hz: the bags do not record' in text


def test_bags_recorded_at_different_currents_are_refused(tmp_path):
    first = _session(tmp_path / 'a', SESSION)
    second = _session(tmp_path / 'b', {**SESSION, 'stimulation.amplitude_ma': 20.0})
    with pytest.raises(ConfigError, match='different stimulation settings'):
        fit_bags([first, second], tmp_path / 'X.yaml', structures=('wiener1',))
