# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The paper's scoring protocol: % best fit (Eq. 7) over random 8/2 trial splits."""

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike

from wrist_fes.errors import IdentificationError


def best_fit_percent(y: ArrayLike, y_hat: ArrayLike) -> float:
    """
    Return the % best fit of Eq. 3: 100 (1 - ||y - y_hat|| / ||y - mean(y)||).

    100 is a perfect fit; 0 is no better than the mean; it can be negative.

    :raises IdentificationError: if the shapes differ or y is constant.
    """
    y_arr = np.asarray(y, dtype=float)
    yh_arr = np.asarray(y_hat, dtype=float)
    if y_arr.shape != yh_arr.shape or y_arr.size == 0:
        raise IdentificationError(f'best fit needs y and y_hat of one non-empty shape, got '
                                  f'{y_arr.shape} and {yh_arr.shape}')
    spread = float(np.linalg.norm(y_arr - np.mean(y_arr)))
    if spread == 0.0:
        raise IdentificationError('best fit is undefined for a constant measured angle')
    return 100.0 * (1.0 - float(np.linalg.norm(y_arr - yh_arr)) / spread)


@dataclass(frozen=True)
class Split:
    """One iteration's trial indices: identification and validation (disjoint)."""

    identification: tuple[int, ...]
    validation: tuple[int, ...]


def splits(n_trials: int, seed: int, iterations: int = 3, n_validation: int = 2) -> list[Split]:
    """
    Return random identification/validation splits, seeded, one per iteration.

    Each split holds ``n_validation`` validation trials and the rest for
    identification; validation sets differ between iterations while enough
    combinations exist.

    :raises IdentificationError: if ``n_validation`` is not in 1 .. n_trials - 1.
    """
    if not 1 <= n_validation < n_trials:
        raise IdentificationError(f'n_validation={n_validation} is out of range for '
                                  f'{n_trials} trials: allowed 1 to {n_trials - 1}')
    if iterations < 1:
        raise IdentificationError(f'iterations={iterations} is out of range: allowed >= 1')
    rng = np.random.default_rng(seed)
    n_sets = math.comb(n_trials, n_validation)
    seen: set = set()
    out: list[Split] = []
    while len(out) < iterations:
        validation = tuple(sorted(int(i) for i in rng.choice(n_trials, n_validation,
                                                             replace=False)))
        if validation in seen and len(seen) < n_sets:
            continue
        seen.add(validation)
        identification = tuple(i for i in range(n_trials) if i not in validation)
        out.append(Split(identification, validation))
    return out


def _validation_count(n_trials: int) -> int:
    """Return the paper's 2 of 10 share of validation trials (at least 1)."""
    return max(1, int(round(0.2 * n_trials)))
