# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Gain tuning on an identified model, with an overshoot limit and robustness margins.

The paper tuned (Kp, Ki, Kd, N) on the identified model "to optimize for the
least root mean squared error between the desired and measured angles". Here the
closed loop runs step by step at the model's sample time (0.02 s) with the real
controller core (:class:`WienerPid`) and the plants of
:mod:`wrist_fes.control.plants`, far faster than real time, for steps (6 s by
default) to each reference (30 and 50 deg) from rest. The cost of one step is::

    RMSE(r - y) over the trial (deg) + w_os * overshoot (%) + w_settle * settling (s)
        + w_ss * RMSE over the second half of the trial (deg)

(an unsettled trial counts as settling at the trial's end, plus a penalty),
averaged over the references and over the cost plants (``variants``).

**Constraints** (:class:`Constraints`; a design that violates one is rejected):

* overshoot of the 10 s steps on the nominal plant (the identified model, or the
  identified step dynamics when the subject file has them) <= 2 %;
* over every plant of the uncertainty set (the nominal plant and every variant:
  :func:`~wrist_fes.control.plants.robust_variants`, the prior corners of
  :func:`~wrist_fes.control.plants.prior_variants` or, with identified dynamics,
  :func:`~wrist_fes.control.plants.dynamics_variants`), linearised at each
  reference's operating point (:mod:`wrist_fes.control.margins`): gain margin
  >= 2 (6 dB), phase margin >= 45 deg, delay margin >= 40 ms (the real-time
  graph's transport and jitter, on top of the delays the set already holds).

The search minimises cost + 50 x the sum of the relative violations with
Nelder-Mead from four starting points in a normalised, logarithmic gain space:
kp = k / K (K the loop's DC gain in the PID's domain), Ti = kp / ki,
Td = kd / kp, N; the gains are clipped to the subject schema's ranges. A law
without feedforward may also tune its dead-zone offset (``offset=True``): a
fifth coordinate, the offset as a fraction in [0, 1] of the model's recruitment
threshold (:meth:`WienerModel.threshold_us`). If the best design still violates
a constraint, its gains are scaled down (x0.8 per try, at most 7 tries: x0.21); a
design found that way is ``status='detuned'``. If none meets the constraints,
:func:`tune` raises :class:`~wrist_fes.errors.TuningError` naming the violated
constraints, with a conservative fallback attached: integral action only (no
P, no D, no offset, no feedforward), its gain the largest that meets stricter
margins (gain margin 3, phase margin 60 deg, delay margin 100 ms, or the caller's
if stricter). Every result
says which constraint bound (:attr:`DesignCheck.binding`: the smallest relative
slack).

:func:`time_optimal_settling_s` gives the bound no controller can beat under a
pulse-width limit: full stimulation until the angle enters the 5 % band.
"""

from collections.abc import Sequence
from dataclasses import dataclass, replace
import math
import time

import numpy as np
from scipy.optimize import minimize

from wrist_fes.control.margins import linearise, loop_margins, Margins, PlantResponse
from wrist_fes.control.pid import PidGains
from wrist_fes.control.plants import ClosedLoopRun, NOMINAL, PlantVariant, simulate_step
from wrist_fes.control.tracking import TrackingMetrics
from wrist_fes.control.wiener_pid import MODES, WienerPid, WienerPidConfig
from wrist_fes.errors import ConfigError, TuningError
from wrist_fes.hardware import PW_HARD_MAX_US
from wrist_fes.model.wiener import WienerModel
from wrist_fes.storage.subject import SCHEMA_BY_NAME

TD_ZERO_S = 1e-4  # a derivative time below this is written as kd = 0
PENALTY = 50.0  # cost per unit of relative constraint violation
DETUNE_FACTOR = 0.8
DETUNE_TRIES = 7  # down to x0.21: a slower design is no longer the tuned one
OPERATING_FRACTIONS = (1.0 / 3.0, 2.0 / 3.0, 1.0)


@dataclass(frozen=True)
class CostWeights:
    """
    Weights of the tuning cost, in deg of RMSE per unit of each term.

    ``steady_state_per_deg`` weighs the RMSE over the second half of each trial,
    so an offset that only the integral removes (model mismatch, fatigue) counts.
    """

    overshoot_per_pct: float = 1.0
    settling_per_s: float = 4.0
    steady_state_per_deg: float = 4.0
    unsettled_penalty: float = 20.0


@dataclass(frozen=True)
class Constraints:
    """
    What a design must meet (module docstring); the stated values of the tuner.

    :param overshoot_pct: largest predicted overshoot on the nominal plant (%).
    :param gain_margin: smallest gain margin over the uncertainty set (ratio; 2 = 6 dB).
    :param phase_margin_deg: smallest phase margin over the set (deg).
    :param delay_margin_s: smallest delay margin over the set (s).
    """

    overshoot_pct: float = 2.0
    gain_margin: float = 2.0
    phase_margin_deg: float = 45.0
    delay_margin_s: float = 0.04

    def __post_init__(self) -> None:
        """Check every limit is finite and positive (gain margin > 1)."""
        for name in ('overshoot_pct', 'phase_margin_deg', 'delay_margin_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f'{name}={value!r} is out of range: allowed a finite '
                                  'number > 0')
        if not (math.isfinite(self.gain_margin) and self.gain_margin > 1.0):
            raise ConfigError(f'gain_margin={self.gain_margin!r} is out of range: allowed > 1')


DEFAULT_CONSTRAINTS = Constraints()
FALLBACK_CONSTRAINTS = Constraints(overshoot_pct=2.0, gain_margin=3.0, phase_margin_deg=60.0,
                                   delay_margin_s=0.1)


@dataclass(frozen=True)
class ConstraintValue:
    """
    One constraint of a design: its worst value, the limit, where, and the slack.

    ``slack`` is relative (>= 0: met): (value - limit) / limit for the margins
    (in dB for the gain margin), (limit - value) / limit for the overshoot.
    """

    name: str
    value: float
    limit: float
    unit: str
    where: str
    slack: float

    @property
    def ok(self) -> bool:
        """Return True if the constraint is met."""
        return self.slack >= 0.0

    def text(self) -> str:
        """Return e.g. 'phase margin 38.2 deg < 45 deg (late, weak at 50 deg)'."""
        relation = ('<=' if self.name == 'overshoot' else '>=') if self.ok else (
            '>' if self.name == 'overshoot' else '<')
        return (f'{self.name} {self.value:.3g} {self.unit} {relation} {self.limit:g} '
                f'{self.unit} ({self.where})')


@dataclass(frozen=True)
class MarginRow:
    """The margins of one plant at one reference's operating point."""

    plant: str
    reference_deg: float
    margins: Margins


@dataclass(frozen=True)
class DesignCheck:
    """Every constraint of one design, worst case first found, and the margins table."""

    constraints: tuple[ConstraintValue, ...]
    margins: tuple[MarginRow, ...]

    @property
    def ok(self) -> bool:
        """Return True if every constraint is met."""
        return all(c.ok for c in self.constraints)

    @property
    def binding(self) -> ConstraintValue:
        """Return the constraint with the smallest relative slack (the one that bound)."""
        return min(self.constraints, key=lambda c: c.slack)

    def violated(self) -> tuple[ConstraintValue, ...]:
        """Return the constraints not met."""
        return tuple(c for c in self.constraints if not c.ok)

    def penalty(self) -> float:
        """Return the sum of the relative violations (0 when every constraint is met)."""
        return sum(-c.slack for c in self.constraints if not c.ok)


@dataclass(frozen=True)
class TuneResult:
    """
    The tuned gains, the cost, the predicted metrics on the nominal plant and the check.

    ``status``: 'met' (the search's best design meets every constraint), 'detuned'
    (its gains were scaled down to meet them) or 'fallback' (the conservative
    integral-only design of a :class:`~wrist_fes.errors.TuningError`).
    """

    gains: PidGains
    mode: str
    feedforward: bool
    cost: float
    metrics: tuple[TrackingMetrics, ...]
    evaluations: int
    elapsed_s: float
    offset_us: float = 0.0
    check: DesignCheck | None = None
    status: str = 'met'
    detune: float = 1.0
    setpoint_weight: float = 1.0


def time_optimal_settling_s(model: WienerModel, reference_deg: float,
                            u_max_us: float = PW_HARD_MAX_US, band: float = 0.05,
                            duration_s: float = 10.0) -> float:
    """
    Return the shortest possible 5 % settling time (s) of a step from rest under u <= u_max.

    Full stimulation u_max until the angle first enters the band is the fastest
    entry for a plant whose impulse response is non-negative (the paper's first
    order Wiener models); holding the static inverse then keeps it there. The
    crossing is interpolated between samples as :func:`trial_metrics` does.
    NaN if u_max cannot reach the band.
    """
    dt = model.sample_time_s
    n = int(round(duration_s / dt)) + 1
    y = model.simulate(np.full(n, float(u_max_us)))
    y0 = model.rest_angle_deg
    edge = reference_deg - band * abs(reference_deg - y0)
    inside = np.nonzero(y >= edge)[0]
    if inside.size == 0:
        return math.nan
    k = int(inside[0])
    if k == 0:
        return 0.0
    return float((k - 1 + (edge - y[k - 1]) / (y[k] - y[k - 1])) * dt)


def loop_gain(model: WienerModel, references: Sequence[float], mode: str) -> float:
    """
    Return the DC gain K of the plant seen by the PID (linear-block units or deg per us).

    Wiener mode: the linear block's DC gain (x per input unit; the controller
    inverts the sigmoid and any input polynomial, :class:`InputMap`). Plain mode:
    d(static curve)/du at the references (deg per us).
    """
    if mode != 'plain':
        return float(model.linear.dc_gain)
    u_ops = np.asarray(model.static_inverse(np.asarray(references, dtype=float)))
    du = 1.0
    slope = (np.asarray(model.static_curve(u_ops + du)) -
             np.asarray(model.static_curve(u_ops - du))) / (2.0 * du)
    value = float(np.mean(slope))
    if not (math.isfinite(value) and value > 0.0):
        raise ConfigError(f'the model has no positive loop gain at the references '
                          f'{tuple(references)!r} (got {value!r})')
    return value


def _bounds() -> dict:
    return {name.split('.')[1]: (SCHEMA_BY_NAME[name].low, SCHEMA_BY_NAME[name].high)
            for name in ('control.kp', 'control.ki', 'control.kd', 'control.n')}


def _name(variant: PlantVariant) -> str:
    return variant.label or variant.describe()


class Checker:
    """
    Checks designs against :class:`Constraints` on one model, law and uncertainty set.

    The plants' frequency responses are computed once (:func:`linearise`); each
    design then costs one loop evaluation per plant and reference, and one
    simulated step per reference on the nominal plant.

    :param model: the identified model.
    :param base: the law (mode, feedforward, limits); its gains are replaced.
    :param references: the operating points and step references (deg).
    :param nominal: the nominal plant (overshoot).
    :param uncertainty: the plants the margins must hold on (the nominal is added).
    :param constraints: the limits.
    """

    def __init__(self, model: WienerModel, base: WienerPidConfig, references: Sequence[float],
                 nominal: PlantVariant, uncertainty: Sequence[PlantVariant],
                 constraints: Constraints = DEFAULT_CONSTRAINTS) -> None:
        """Linearise every plant of the set at every reference."""
        self.model, self.base, self.references = model, base, tuple(references)
        self.nominal, self.constraints = nominal, constraints
        plants = [nominal] + [v for v in uncertainty if v != nominal]
        self.responses: list[PlantResponse] = []
        self.unreachable: list[str] = []
        self.operating_points = operating_angles(self.references)
        for variant in plants:
            for ref in self.operating_points:
                try:
                    self.responses.append(linearise(model, variant, ref, base.mode,
                                                    base.margin_deg))
                except ConfigError:
                    self.unreachable.append(f'{_name(variant)} at {ref:g} deg')
        if not self.responses:
            raise ConfigError('no plant of the uncertainty set reaches the references '
                              f'{self.references!r} deg')

    def run(self, config: WienerPidConfig, reference_deg: float, duration_s: float = 10.0,
            variant: PlantVariant | None = None) -> ClosedLoopRun:
        """Simulate one step from rest on ``variant`` (default the nominal plant)."""
        return simulate_step(self.model, WienerPid(config, self.model), reference_deg,
                             duration_s, self.nominal if variant is None else variant)

    def margin_rows(self, gains: PidGains) -> tuple[MarginRow, ...]:
        """Return the margins of ``gains`` on every plant and reference."""
        dt = self.model.sample_time_s
        return tuple(MarginRow(_name(r.variant), r.reference_deg,
                               loop_margins(r.loop(gains, dt), r.w)) for r in self.responses)

    def check(self, config: WienerPidConfig, duration_s: float = 10.0,
              constraints: Constraints | None = None,
              overshoots: dict[float, float] | None = None) -> DesignCheck:
        """
        Return every constraint's worst value for ``config``.

        :param overshoots: the nominal steps' overshoot (%) by reference, when the
            caller simulated them already (the tuning cost does).
        """
        c = self.constraints if constraints is None else constraints
        rows = self.margin_rows(config.gains)
        out = []
        for name, unit, limit, value_of, slack_of in (
                ('gain margin', '', c.gain_margin, lambda m: m.gain,
                 lambda v: (_db(v) - _db(c.gain_margin)) / _db(c.gain_margin)),
                ('phase margin', 'deg', c.phase_margin_deg, lambda m: m.phase_deg,
                 lambda v: (v - c.phase_margin_deg) / c.phase_margin_deg),
                ('delay margin', 's', c.delay_margin_s, lambda m: m.delay_s,
                 lambda v: (v - c.delay_margin_s) / c.delay_margin_s)):
            worst = min(rows, key=lambda row: value_of(row.margins))
            value = value_of(worst.margins)
            out.append(ConstraintValue(name, value, limit, unit,
                                       f'{worst.plant} at {worst.reference_deg:g} deg',
                                       slack_of(value) if math.isfinite(value) else math.inf))
        if overshoots is None:
            overshoots = {ref: self.run(config, ref, duration_s).metrics().overshoot_pct
                          for ref in self.references}
        worst_os, ref = max((overshoots[r], r) for r in self.references)
        out.insert(0, ConstraintValue('overshoot', worst_os, c.overshoot_pct, '%',
                                      f'{_name(self.nominal)} at {ref:g} deg',
                                      (c.overshoot_pct - worst_os) / c.overshoot_pct))
        return DesignCheck(tuple(out), rows)


def operating_angles(references: Sequence[float]) -> tuple[float, ...]:
    """
    Return the angles (deg) the margins are checked at: 1/3, 2/3 and all of each reference.

    A step passes through the lower angles, where the local loop gain of a
    mismatched plant differs most (the sigmoid inverse is steepest near rest).
    """
    return tuple(sorted({round(f * r, 6) for r in references for f in OPERATING_FRACTIONS}))


def _db(gain: float) -> float:
    return 20.0 * math.log10(max(gain, 1e-12))


@dataclass(frozen=True, eq=False)
class _Case:
    reference_deg: float
    variant: PlantVariant
    noise: np.ndarray | None


class _Problem:
    """
    The tuning objective over theta = (log10 k, log10 Ti, log10 Td, log10 N[, f]).

    ``f``, present when the offset is tuned, is the dead-zone offset as a fraction
    of ``threshold_us`` (clipped to [0, 1]; the offset stays below pw_max).
    """

    def __init__(self, model: WienerModel, base: WienerPidConfig, references: Sequence[float],
                 variants: Sequence[PlantVariant], noise_deg: float, seed: int,
                 duration_s: float, weights: CostWeights, threshold_us: float,
                 checker: Checker | None) -> None:
        self.model, self.base, self.references = model, base, tuple(references)
        self.threshold_us = min(threshold_us, 0.95 * base.pw_max_us)
        self.duration_s, self.weights, self.checker = duration_s, weights, checker
        self.gain = loop_gain(model, references, base.mode)
        self.tau_s = model.linear.time_constant_samples * model.sample_time_s
        n = int(round(duration_s / model.sample_time_s))
        rng = np.random.default_rng(seed)
        self.cases = [_Case(ref, variant, rng.normal(0.0, noise_deg, n) if noise_deg > 0.0
                            else None)
                      for ref in self.references for variant in variants]
        self.evaluations = 0
        self.bounds = _bounds()

    def gains(self, theta: np.ndarray) -> PidGains:
        """Map theta to gains clipped to the subject schema's ranges."""
        k, ti, td, n = (10.0 ** float(v) for v in theta[:4])
        kp = k / self.gain
        ki = kp / ti
        kd = 0.0 if td < TD_ZERO_S else kp * td

        def clip(name: str, value: float) -> float:
            low, high = self.bounds[name]
            return min(max(value, low), high)
        return PidGains(kp=clip('kp', kp), ki=clip('ki', ki), kd=clip('kd', kd),
                        n=clip('n', n))

    def case_cost(self, run: ClosedLoopRun) -> float:
        """Return RMSE + weighted overshoot and settling of one simulated step."""
        m = run.metrics()
        w = self.weights
        err = run.reference_deg - run.angle_deg
        rmse = float(np.sqrt(np.mean(err ** 2)))
        late = float(np.sqrt(np.mean(err[err.size // 2:] ** 2)))
        settling = m.settling_time_s
        unsettled = not math.isfinite(settling)
        if unsettled:
            settling = self.duration_s
        return (rmse + w.overshoot_per_pct * m.overshoot_pct + w.settling_per_s * settling
                + w.steady_state_per_deg * late + (w.unsettled_penalty if unsettled else 0.0))

    def offset_us(self, theta: np.ndarray) -> float:
        """Map theta to the dead-zone offset (us); 0 when the offset is not tuned."""
        if len(theta) < 5:
            return 0.0
        return round(min(max(float(theta[4]), 0.0), 1.0) * self.threshold_us, 1)

    def config(self, theta: np.ndarray) -> WienerPidConfig:
        """Return the controller configuration that ``theta`` stands for."""
        return replace(self.base, gains=self.gains(theta), offset_us=self.offset_us(theta))

    def run(self, config: WienerPidConfig, case: _Case,
            duration_s: float | None = None) -> ClosedLoopRun:
        """Simulate one case with fresh controller state."""
        controller = WienerPid(config, self.model)
        return simulate_step(self.model, controller, case.reference_deg,
                             duration_s or self.duration_s, case.variant, case.noise)

    def cost(self, config: WienerPidConfig) -> float:
        """Return the mean step cost over the cases (no constraints)."""
        return self._cost_and_nominal(config)[0]

    def _cost_and_nominal(self, config: WienerPidConfig) -> tuple[float, dict[float, float]]:
        """Return the mean step cost and the nominal plant's overshoot by reference."""
        costs, nominal = [], {}
        wanted = self.checker.nominal if self.checker is not None else None
        for case in self.cases:
            run = self.run(config, case)
            costs.append(self.case_cost(run))
            if case.variant == wanted and case.noise is None:
                nominal[case.reference_deg] = run.metrics().overshoot_pct
        return float(np.mean(costs)), nominal

    def __call__(self, theta: np.ndarray) -> float:
        self.evaluations += 1
        config = self.config(theta)
        cost, nominal = self._cost_and_nominal(config)
        if self.checker is not None:
            complete = set(nominal) >= set(self.references)
            cost += PENALTY * self.checker.check(config, self.duration_s,
                                                 overshoots=nominal if complete else None
                                                 ).penalty()
        return cost

    def starts(self) -> list:
        ti = math.log10(max(self.tau_s, 0.05))
        tail = [0.5] if self.threshold_us > 0.0 else []
        ks = (2.0, 8.0, 30.0) if self.checker is None else (0.5, 2.0, 8.0, 30.0)
        return [np.array([math.log10(k), ti, -3.0, math.log10(20.0)] + tail) for k in ks]


def stricter(a: Constraints, b: Constraints) -> Constraints:
    """Return the constraints that meet both ``a`` and ``b``."""
    return Constraints(overshoot_pct=min(a.overshoot_pct, b.overshoot_pct),
                       gain_margin=max(a.gain_margin, b.gain_margin),
                       phase_margin_deg=max(a.phase_margin_deg, b.phase_margin_deg),
                       delay_margin_s=max(a.delay_margin_s, b.delay_margin_s))


def _scaled(config: WienerPidConfig, factor: float) -> WienerPidConfig:
    g = config.gains
    return replace(config, gains=PidGains(g.kp * factor, g.ki * factor, g.kd * factor, g.n))


def conservative_design(checker: Checker, constraints: Constraints = FALLBACK_CONSTRAINTS
                        ) -> tuple[WienerPidConfig, DesignCheck]:
    """
    Return the integral-only design with the largest gain that meets ``constraints``.

    No P, no D, no offset, no feedforward: ki found by bisection on a log scale
    (ki -> 0 meets every margin on a stable plant with a positive gain).

    :raises TuningError: if even the smallest integral gain misses the constraints.
    """
    base = replace(checker.base, feedforward=False, offset_us=0.0)
    low, high = -6.0, 4.0  # log10 ki

    def config(log_ki: float) -> WienerPidConfig:
        return replace(base, gains=PidGains(kp=0.0, ki=10.0 ** log_ki, kd=0.0,
                                            n=base.gains.n))
    smallest = checker.check(config(low), constraints=constraints)
    if not smallest.ok:
        raise TuningError('no conservative design either: integral gain 1e-06 misses '
                          + '; '.join(c.text() for c in smallest.violated()))
    best = (config(low), smallest)
    for _ in range(30):
        mid = 0.5 * (low + high)
        result = checker.check(config(mid), constraints=constraints)
        if result.ok:
            low, best = mid, (config(mid), result)
        else:
            high = mid
    return best


def tune(model: WienerModel, pw_max_us: float, references: Sequence[float] = (30.0, 50.0),
         mode: str = 'wiener', feedforward: bool | None = None,
         angle_max_deg: float | None = None, variants: Sequence[PlantVariant] = NOMINAL,
         noise_deg: float = 0.0, seed: int = 0, duration_s: float = 6.0,
         slew_us_per_s: float = 0.0, max_evaluations: int = 300,
         weights: CostWeights = CostWeights(), offset: bool = False,
         constraints: Constraints | None = DEFAULT_CONSTRAINTS,
         nominal: PlantVariant = PlantVariant(label='model'),
         uncertainty: Sequence[PlantVariant] | None = None,
         setpoint_weight: float = 1.0) -> TuneResult:
    """
    Choose (Kp, Ki, Kd, N) for steps to ``references`` under the constraints (module docstring).

    :param model: the identified model (the plants of the simulation are built from it).
    :param pw_max_us: the saturation of the controller output (us).
    :param references: step references (deg), each from rest.
    :param mode: 'wiener' (Fig. 3) or 'plain' (PID on degrees, the baseline).
    :param feedforward: add the static inverse; default True in wiener mode, False in plain.
    :param angle_max_deg: reference clamp (deg); default min(90, model ceiling).
    :param variants: the plants of the cost (:data:`NOMINAL`: the model alone, as the
        paper; :func:`~wrist_fes.control.plants.robust_variants`: muscle-like surrogates).
    :param noise_deg: sd of Gaussian measurement noise in every case (deg; 0: none).
    :param seed: noise seed (the cost is deterministic for a given seed).
    :param duration_s: length of each simulated step in the cost (s); 6 s covers the
        settling with margin and keeps tuning fast. The predicted metrics use 10 s.
    :param slew_us_per_s: slew limit of the controller (us/s, 0: none).
    :param max_evaluations: cost evaluations in total, shared by the starting points.
    :param weights: the cost weights.
    :param offset: also tune the dead-zone offset (0 to the model's recruitment
        threshold, :meth:`WienerModel.threshold_us`); only without feedforward.
    :param constraints: the limits a design must meet; None: unconstrained (the
        paper's tuning, as before the margins existed).
    :param nominal: the nominal plant (overshoot, predicted metrics).
    :param uncertainty: the plants the margins must hold on; default ``variants``.
    :param setpoint_weight: beta of the law (P = kp (beta r - m)); the margins do not
        depend on it, the step response does.
    :returns: the design (status 'met' or 'detuned') with its metrics predicted on
        the nominal plant over 10 s steps and its :class:`DesignCheck`.
    :raises ConfigError: for a bad mode, references outside the model's reach or budget,
        or an offset asked for with feedforward.
    :raises TuningError: when no design meets the constraints (``fallback`` attached).
    """
    if mode not in MODES:
        raise ConfigError(f'mode={mode!r} is unknown: allowed ' + ', '.join(MODES))
    if max_evaluations < 10:
        raise ConfigError(f'max_evaluations={max_evaluations!r} is out of range: allowed >= 10')
    if not references or any(not (0.0 < r < model.sigmoid.a_deg) for r in references):
        raise ConfigError(f'references={tuple(references)!r} are out of range: allowed '
                          f'0 < r < the model ceiling {model.sigmoid.a_deg:g} deg')
    if not variants or not all(isinstance(v, PlantVariant) for v in variants):
        raise ConfigError(f'variants={tuple(variants)!r}: allowed a non-empty sequence of '
                          'PlantVariant')
    started = time.perf_counter()
    ff = (mode == 'wiener') if feedforward is None else bool(feedforward)
    if offset and ff:
        raise ConfigError('offset=True needs feedforward=False: the static inverse already '
                          'covers the dead zone')
    angle_max = min(90.0, model.sigmoid.a_deg) if angle_max_deg is None else angle_max_deg
    base = WienerPidConfig(gains=PidGains(1.0), pw_max_us=pw_max_us, angle_max_deg=angle_max,
                           feedforward=ff, slew_us_per_s=slew_us_per_s, mode=mode,
                           setpoint_weight=setpoint_weight)
    checker = None if constraints is None else Checker(
        model, base, references, nominal, variants if uncertainty is None else uncertainty,
        constraints)
    problem = _Problem(model, base, references, variants, noise_deg, seed, duration_s,
                       weights, model.threshold_us() if offset else 0.0, checker)
    starts = problem.starts()
    per_start = max(5, max_evaluations // len(starts))
    best_theta, best_cost = starts[0], math.inf
    for theta0 in starts:
        result = minimize(problem, theta0, method='Nelder-Mead',
                          options={'maxfev': per_start, 'xatol': 1e-3, 'fatol': 1e-4,
                                   'initial_simplex': _simplex(theta0)})
        if result.fun < best_cost:
            best_theta, best_cost = result.x, float(result.fun)
    config = problem.config(best_theta)

    def result_of(config: WienerPidConfig, status: str, check: DesignCheck | None,
                  factor: float = 1.0) -> TuneResult:
        nominal_runs = [simulate_step(model, WienerPid(config, model), ref, 10.0, nominal)
                        for ref in references]
        return TuneResult(gains=config.gains, mode=mode, feedforward=config.feedforward,
                          cost=problem.cost(config),
                          metrics=tuple(run.metrics() for run in nominal_runs),
                          evaluations=problem.evaluations,
                          elapsed_s=time.perf_counter() - started, offset_us=config.offset_us,
                          check=check, status=status, detune=factor,
                          setpoint_weight=config.setpoint_weight)
    if checker is None:
        return result_of(config, 'met', None)
    check = checker.check(config)
    if check.ok:
        return result_of(config, 'met', check)
    first = check
    for k in range(1, DETUNE_TRIES + 1):
        factor = DETUNE_FACTOR ** k
        check = checker.check(_scaled(config, factor))
        if check.ok:
            return result_of(_scaled(config, factor), 'detuned', check, factor)
    fallback_config, fallback_check = conservative_design(
        checker, FALLBACK_CONSTRAINTS if constraints is None
        else stricter(constraints, FALLBACK_CONSTRAINTS))
    fallback = result_of(fallback_config, 'fallback', fallback_check)
    raise TuningError(
        f'no {mode} design met the constraints: the best one ({_gains_text(config)}) '
        f'misses ' + '; '.join(c.text() for c in first.violated())
        + f', and scaling its gains down to x{DETUNE_FACTOR ** DETUNE_TRIES:.3g} did not help; '
        f'conservative fallback: integral only, ki {fallback.gains.ki:.4g} '
        f'(binding: {fallback_check.binding.text()})', fallback)


def _gains_text(config: WienerPidConfig) -> str:
    g = config.gains
    return (f'kp {g.kp:.4g}, ki {g.ki:.4g}, kd {g.kd:.4g}, n {g.n:.4g}, offset '
            f'{config.offset_us:g} us')


def _simplex(theta0: np.ndarray) -> np.ndarray:
    """
    Return a starting simplex.

    Steps of half a decade (k, Ti, N), one decade (Td) and, when the offset is tuned,
    0.3 of the threshold (f).
    """
    steps = np.array([0.5, 0.5, 1.0, 0.5, 0.3])[:len(theta0)]
    eye = np.eye(len(theta0))
    return np.vstack([theta0] + [theta0 + eye[i] * steps[i] for i in range(len(theta0))])
