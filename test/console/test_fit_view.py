# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The page's fit figure data: the kept model's static curve and the structures' scores."""

import json

import numpy as np
import pytest

from wrist_fes.console.fit_view import fit_view
from wrist_fes.model.wiener import WienerModel
from wrist_fes.storage.subject import load_subject, paper_subject, write_subject


def test_static_curve_of_the_subject_file_and_the_report_rows(tmp_path):
    yaml = write_subject(tmp_path / 'S1.yaml', paper_subject('S1'))
    report = tmp_path / 'S1.fit.json'
    report.write_text(json.dumps({
        'structures': {'wiener1': {'held_out_mean_percent': 91.5, 'controller_usable': True},
                       'narx': {'held_out_mean_percent': 93.0, 'controller_usable': False}},
        'kept': {'structure': 'wiener1', 'mean_percent': 92.0, 'held_out_mean_percent': 91.5}}))
    view = fit_view(str(yaml), str(report))
    curve = np.asarray(view['curve'])
    assert curve[0, 0] == 0.0 and curve[-1, 0] == 350.0 and len(curve) == 71
    model = WienerModel.from_subject(load_subject(yaml))
    assert curve[:, 1] == pytest.approx(model.static_curve(curve[:, 0]), abs=1e-3)
    assert np.all(np.diff(curve[:, 1]) >= -1e-9), 'the static curve rises with the width'
    assert view['kept']['structure'] == 'wiener1'
    assert {r['name']: r['usable'] for r in view['structures']} == {'wiener1': True,
                                                                    'narx': False}


def test_unreadable_files_give_the_reason(tmp_path):
    assert 'cannot draw the fit' in fit_view(str(tmp_path / 'missing.yaml'))['error']
    yaml = write_subject(tmp_path / 'S1.yaml', paper_subject('S1'))
    (tmp_path / 'bad.json').write_text('{not json')
    view = fit_view(str(yaml), str(tmp_path / 'bad.json'))
    assert view['curve'] and 'unreadable' in view['report_error']
