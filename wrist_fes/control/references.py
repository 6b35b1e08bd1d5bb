# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Which step references (deg) to tune for and track: the paper's, or fractions of the range.

The paper tracked 30 and 50 deg. A person whose identified range (the steady-state
flexion the model reaches at ``stimulation.pw_max_us``) is smaller cannot be held at
50 deg; the tuner refuses references at or above the model's ceiling and the main job
would fail. :func:`choose_references` keeps the paper's references where the person
reaches the higher one with a margin (10 % of the reach, at least 5 deg), and otherwise
takes fixed fractions (40 % and 60 %) of the range from the rest angle. The choice says
which rule applied, for the report.
"""

from collections.abc import Sequence
from dataclasses import dataclass
import math

from wrist_fes.errors import ConfigError
from wrist_fes.model.wiener import WienerModel

PAPER_REFERENCES_DEG = (30.0, 50.0)
RANGE_FRACTIONS = (0.4, 0.6)
MARGIN_FRACTION = 0.10  # of the reach
MARGIN_MIN_DEG = 5.0
PAPER = 'paper'
RANGE = 'range'


@dataclass(frozen=True)
class ReferenceChoice:
    """
    The references and why: ``source`` 'paper' or 'range'.

    ``reach_deg``: the model's steady-state angle at the pulse-width ceiling (deg);
    ``rest_deg``: its angle at rest (deg); ``margin_deg``: the margin the paper's
    references needed below the reach.
    """

    references_deg: tuple[float, ...]
    source: str
    reach_deg: float
    rest_deg: float
    margin_deg: float

    @property
    def text(self) -> str:
        """Return one line for logs and reports."""
        refs = ' and '.join(f'{r:.1f}' for r in self.references_deg)
        if self.source == PAPER:
            return (f"the paper's {refs} deg (the model reaches {self.reach_deg:.1f} deg, "
                    f'at least {self.margin_deg:.1f} deg above them)')
        fractions = ' and '.join(f'{100 * f:g} %' for f in RANGE_FRACTIONS)
        return (f'{refs} deg: {fractions} of the identified range {self.rest_deg:.1f} to '
                f"{self.reach_deg:.1f} deg (the paper's "
                + '/'.join(f'{r:g}' for r in PAPER_REFERENCES_DEG)
                + f' deg need a reach of at least {self._paper_reach_deg:.1f} deg)')

    @property
    def _paper_reach_deg(self) -> float:
        high = max(PAPER_REFERENCES_DEG)
        return max(high + MARGIN_MIN_DEG, high / (1.0 - MARGIN_FRACTION))


def margin_deg(reach_deg: float) -> float:
    """Return the margin (deg) a reference needs below the reach: 10 %, at least 5 deg."""
    return max(MARGIN_MIN_DEG, MARGIN_FRACTION * reach_deg)


def choose_references(reach_deg: float, rest_deg: float = 0.0,
                      paper: Sequence[float] = PAPER_REFERENCES_DEG,
                      fractions: Sequence[float] = RANGE_FRACTIONS) -> ReferenceChoice:
    """
    Return the paper's references if the reach covers them with margin, else fractions.

    :param reach_deg: the steady-state angle at the pulse-width ceiling (deg).
    :param rest_deg: the angle at rest (deg); fractions are of reach - rest.
    :raises ConfigError: if the range is not positive (no response to fit a step to).
    """
    for name, value in (('reach_deg', reach_deg), ('rest_deg', rest_deg)):
        if not (isinstance(value, (int, float)) and math.isfinite(value)):
            raise ConfigError(f'{name}={value!r} must be a finite angle in deg')
    span = reach_deg - rest_deg
    if not span > 0.0:
        raise ConfigError(f'identified range {rest_deg:g} to {reach_deg:g} deg is empty: the '
                          'model reaches nothing above rest at the pulse-width ceiling')
    margin = margin_deg(reach_deg)
    if max(paper) <= reach_deg - margin:
        return ReferenceChoice(tuple(float(r) for r in paper), PAPER, float(reach_deg),
                               float(rest_deg), margin)
    refs = tuple(round(rest_deg + f * span, 1) for f in fractions)
    return ReferenceChoice(refs, RANGE, float(reach_deg), float(rest_deg), margin)


def references_for(model: WienerModel, pw_max_us: float) -> ReferenceChoice:
    """Return the references for a subject's model and its pulse-width ceiling (us)."""
    reach = float(model.static_curve(float(pw_max_us)))
    return choose_references(reach, float(model.rest_angle_deg))
