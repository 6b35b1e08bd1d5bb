# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Gain tuning on an identified Wiener model, as the paper did in Simulink.

The paper tuned (Kp, Ki, Kd, N) on the identified model "to optimize for the
least root mean squared error between the desired and measured angles". Here the
closed loop runs step by step at the model's sample time (0.02 s) with the real
controller core (:class:`WienerPid`) and the model's equations (:class:`FastPlant`,
checked against :meth:`WienerModel.simulate`), far faster than real time, for
steps (6 s by default) to each reference (30 and 50 deg) from rest. The cost of
one step is::

    RMSE(r - y) over the trial (deg) + w_os * overshoot (%) + w_settle * settling (s)
        + w_ss * RMSE over the second half of the trial (deg)

(an unsettled trial counts as settling at the trial's end, plus a penalty),
averaged over the references and over the plants (:class:`PlantVariant`): the
model itself (:data:`NOMINAL`, as the paper), or muscle-like surrogates of it
with delay and gain errors (:func:`robust_variants`), optionally with
measurement noise (a fixed seed, so the cost is deterministic). It is
minimised with Nelder-Mead from three starting points in a normalised,
logarithmic gain space: kp = k / K (K the loop's DC gain in the PID's domain),
Ti = kp / ki, Td = kd / kp, N; the gains are clipped to the subject schema's ranges.
A law without feedforward may also tune its dead-zone offset (``offset=True``): a
fifth coordinate, the offset as a fraction in [0, 1] of the model's recruitment
threshold (:meth:`WienerModel.threshold_us`), searched with the gains.

:func:`time_optimal_settling_s` gives the bound no controller can beat under a
pulse-width limit: full stimulation until the angle enters the 5 % band.
"""

from dataclasses import dataclass, field, replace
import math
import time
from typing import Optional, Sequence, Tuple

import numpy as np
from scipy.optimize import minimize

from wrist_fes.control.pid import PidGains
from wrist_fes.control.tracking import TrackingMetrics, trial_metrics
from wrist_fes.control.wiener_pid import MODES, WienerPid, WienerPidConfig
from wrist_fes.errors import ConfigError
from wrist_fes.model.wiener import INPUT_SCALE_US, PW_HARD_MAX_US, WienerModel
from wrist_fes.storage.subject import SCHEMA_BY_NAME

TD_ZERO_S = 1e-4  # a derivative time below this is written as kd = 0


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


@dataclass(frozen=True, eq=False)
class ClosedLoopRun:
    """A simulated step: times (s), true angle (deg) and pulse width (us) per sample."""

    t_s: np.ndarray = field(repr=False)
    reference_deg: float
    angle_deg: np.ndarray = field(repr=False)
    pw_us: np.ndarray = field(repr=False)

    def metrics(self) -> TrackingMetrics:
        """Return the tracking metrics of this step (measured on the true angle)."""
        return trial_metrics(self.t_s, self.reference_deg, self.angle_deg, step_time_s=0.0,
                             start_deg=float(self.angle_deg[0]))


STRUCTURES = ('model', 'static_first')


@dataclass(frozen=True)
class PlantVariant:
    """
    One plant the gains must handle: the model, or a variant of it.

    ``structure='model'`` is the identified model as it is. ``'static_first'``
    keeps its static curve (the ramp data pin it down) but puts the whole
    nonlinearity before the linear dynamics (normalised to DC gain 1): a
    Hammerstein surrogate. Slow ramps cannot tell where the nonlinearity sits;
    a Wiener model with a steep sigmoid answers a step from rest only after the
    linear block has charged, while a muscle (recruitment, then activation and
    mechanics) answers at once. ``extra_delay_samples`` adds pure command delay
    (electromechanical delay, the filter, transport); ``gain_scale`` multiplies
    the angle the plant gives (a weaker muscle: fatigue, identification error);
    ``extra_lag_s`` adds a first-order lag on the angle (s), the second pole of
    activation plus limb mechanics that a first-order model lacks (the step
    response of a muscle is S-shaped); ``time_scale`` scales the time constants
    of the linear block (0.5: twice as fast), so that with ``extra_lag_s`` the
    same response time can be split into two lags.
    """

    structure: str = 'model'
    extra_delay_samples: int = 0
    gain_scale: float = 1.0
    extra_lag_s: float = 0.0
    time_scale: float = 1.0

    def __post_init__(self) -> None:
        """Check the structure name, delay >= 0 and gain > 0."""
        if self.structure not in STRUCTURES:
            raise ConfigError(f'structure={self.structure!r} is unknown: allowed '
                              + ', '.join(STRUCTURES))
        if isinstance(self.extra_delay_samples, bool) or not isinstance(
                self.extra_delay_samples, int) or self.extra_delay_samples < 0:
            raise ConfigError(f'extra_delay_samples={self.extra_delay_samples!r} is out of '
                              'range: allowed an integer >= 0 samples')
        if not (math.isfinite(self.gain_scale) and self.gain_scale > 0.0):
            raise ConfigError(f'gain_scale={self.gain_scale!r} is out of range: allowed > 0')
        if not (math.isfinite(self.time_scale) and self.time_scale > 0.0):
            raise ConfigError(f'time_scale={self.time_scale!r} is out of range: allowed > 0')
        if not (math.isfinite(self.extra_lag_s) and self.extra_lag_s >= 0.0):
            raise ConfigError(f'extra_lag_s={self.extra_lag_s!r} is out of range: allowed '
                              '>= 0 s')


NOMINAL = (PlantVariant(),)
EMD_SAMPLES = 3  # electromechanical delay of stimulated muscle, ~60 ms at 50 Hz


def robust_variants(model: WienerModel) -> Tuple[PlantVariant, ...]:
    """
    Return the plants the gains must handle on a person, built from ``model``.

    Ramp identification pins down the static curve (to within the ramps'
    hysteresis, fatigue and trial-to-trial variation) and the time scale, not the
    step dynamics (a steep identified sigmoid makes a step from rest wait for the
    linear block to charge; a muscle answers at once). So the robust set is
    muscle-like surrogates: the model's static curve first, then its time
    constant split into two equal lags (activation, then limb mechanics), after
    an electromechanical delay of 3 samples (60 ms); the same with twice the
    delay (fatigue lengthens it; a real-time graph adds transport) and 15 % less
    gain (fatigue), and with twice the delay and 15 % more gain (a static curve
    identified too low).
    """
    tau_s = model.linear.time_constant_samples * model.sample_time_s
    muscle = PlantVariant('static_first', EMD_SAMPLES, 1.0, 0.5 * tau_s, 0.5)
    slow = replace(muscle, extra_delay_samples=2 * EMD_SAMPLES)
    return (muscle, replace(slow, gain_scale=0.85), replace(slow, gain_scale=1.15))


def _scaled_poles(f: Sequence[float], time_scale: float) -> Tuple[float, ...]:
    """Return F(z) coefficients (f1, f2, ...) with every pole p moved to p^(1 / time_scale)."""
    if time_scale == 1.0:
        return tuple(float(v) for v in f)
    poles = np.roots(np.concatenate([[1.0], -np.asarray(f, dtype=float)]))
    moved = [p ** (1.0 / time_scale) if p.imag == 0.0 and p.real >= 0.0 else
             abs(p) ** (1.0 / time_scale) * np.exp(1j * np.angle(p) / time_scale)
             for p in poles.astype(complex)]
    return tuple(float(v) for v in -np.real(np.poly(moved))[1:])


class FastPlant:
    """
    A :class:`PlantVariant` of the model, stepped with plain floats.

    ``structure='model'`` runs the same equations as :meth:`WienerModel.step` (the
    test suite checks it against :meth:`WienerModel.simulate`). Tuning runs the
    closed loop hundreds of thousands of samples; numpy's scalar overhead would
    dominate.

    :param model: the Wiener model.
    :param variant: which plant (see :class:`PlantVariant`).
    """

    def __init__(self, model: WienerModel, variant: PlantVariant = PlantVariant()) -> None:
        """Start at rest (u = 0)."""
        lin = model.linear
        self._static_first = variant.structure == 'static_first'
        self._f = _scaled_poles(lin.f, variant.time_scale)
        scale = variant.gain_scale
        # static_first: y_lin = B/F (S(u)) / dc, S the (gain-scaled) static curve
        # keep the DC gain of B/F when the poles move (time_scale)
        dc_ratio = (1.0 - sum(self._f)) / (1.0 - sum(lin.f))
        self._b = tuple(b * dc_ratio / (lin.dc_gain if self._static_first else 1.0)
                        for b in lin.b)
        self._scale = scale
        self._dc = lin.dc_gain
        self._lag = 1 + lin.delay_samples
        self._identity = model.is_identity_input
        self._c = tuple(model.input_gain)
        sig = model.sigmoid
        self._a, self._sb, self._x0 = sig.a_deg, sig.b, sig.x0
        rest = self._angle(0.0) if self._static_first else 0.0  # x and input at u = 0
        self._x = [rest] * len(self._f)
        self._v = [rest] * (self._lag + len(self._b) - 1)
        self._pending = [0.0] * variant.extra_delay_samples
        self._lag_pole = (math.exp(-model.sample_time_s / variant.extra_lag_s)
                          if variant.extra_lag_s > 0.0 else 0.0)
        self._y = self._raw_angle()

    def _input(self, u: float) -> float:
        if self._identity:
            return u
        s = u / INPUT_SCALE_US
        acc = 0.0
        for c in reversed(self._c):
            acc = acc * s + c
        return INPUT_SCALE_US * s * acc

    def _angle(self, x: float) -> float:
        z = (x - self._x0) / self._sb
        if z >= 0.0:
            return self._a / (1.0 + math.exp(-z))
        e = math.exp(z)
        return self._a * e / (1.0 + e)

    def _raw_angle(self) -> float:
        return self._scale * (self._x[0] if self._static_first else self._angle(self._x[0]))

    def angle(self) -> float:
        """Return the current angle y[k] (deg)."""
        return self._y

    def step(self, u_us: float) -> float:
        """Apply u[k] (us, after any extra delay); return y[k + 1] (deg)."""
        if self._pending:
            self._pending.append(u_us)
            u_us = self._pending.pop(0)
        v = self._input(u_us)
        if self._static_first:
            v = self._angle(self._dc * v)
        hist = self._v
        hist.insert(0, v)
        hist.pop()
        past = hist[self._lag - 1:]
        x_next = sum(f * x for f, x in zip(self._f, self._x)) + \
            sum(b * w for b, w in zip(self._b, past))
        self._x.insert(0, x_next)
        self._x.pop()
        pole = self._lag_pole
        self._y = pole * self._y + (1.0 - pole) * self._raw_angle()
        return self._y


def simulate_step(model: WienerModel, controller: WienerPid, reference_deg: float,
                  duration_s: float = 10.0, variant: PlantVariant = PlantVariant(),
                  noise_deg: Optional[np.ndarray] = None) -> ClosedLoopRun:
    """
    Run a closed-loop step from rest at the model's sample time.

    At sample k the controller sees y[k] (+ noise[k]) and chooses u[k]; the plant
    (a :class:`PlantVariant` of the model) gives y[k + 1].

    :param model: the model the plant is built from.
    :param controller: a controller at rest (it is not reset here).
    :param reference_deg: the step's reference (deg).
    :param duration_s: trial length (s).
    :param variant: the plant variant (default: the model itself).
    :param noise_deg: measurement noise per sample (deg), length >= the sample count.
    """
    dt = model.sample_time_s
    n = int(round(duration_s / dt))
    if noise_deg is not None and len(noise_deg) < n:
        raise ConfigError(f'noise_deg holds {len(noise_deg)} samples: allowed >= {n}')
    plant = FastPlant(model, variant)
    y = plant.angle()
    angles = [y]
    pws = []
    for k in range(n):
        seen = y if noise_deg is None else y + float(noise_deg[k])
        u = controller.update(reference_deg, seen, dt).output_us
        pws.append(u)
        y = plant.step(u)
        angles.append(y)
    pws.append(pws[-1] if pws else 0.0)
    t = np.arange(n + 1) * dt
    return ClosedLoopRun(t, float(reference_deg), np.asarray(angles), np.asarray(pws))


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


@dataclass(frozen=True)
class TuneResult:
    """The tuned gains, the cost, and the predicted metrics on the nominal model."""

    gains: PidGains
    mode: str
    feedforward: bool
    cost: float
    metrics: Tuple[TrackingMetrics, ...]
    evaluations: int
    elapsed_s: float
    offset_us: float = 0.0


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


@dataclass(frozen=True, eq=False)
class _Case:
    reference_deg: float
    variant: PlantVariant
    noise: Optional[np.ndarray]


class _Problem:
    """
    The tuning objective over theta = (log10 k, log10 Ti, log10 Td, log10 N[, f]).

    ``f``, present when the offset is tuned, is the dead-zone offset as a fraction
    of ``threshold_us`` (clipped to [0, 1]; the offset stays below pw_max).
    """

    def __init__(self, model: WienerModel, base: WienerPidConfig, references: Sequence[float],
                 variants: Sequence[PlantVariant], noise_deg: float, seed: int,
                 duration_s: float, weights: CostWeights, threshold_us: float = 0.0) -> None:
        self.model, self.base, self.references = model, base, tuple(references)
        self.threshold_us = min(threshold_us, 0.95 * base.pw_max_us)
        self.duration_s, self.weights = duration_s, weights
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
            duration_s: Optional[float] = None) -> ClosedLoopRun:
        """Simulate one case with fresh controller state."""
        controller = WienerPid(config, self.model)
        return simulate_step(self.model, controller, case.reference_deg,
                             duration_s or self.duration_s, case.variant, case.noise)

    def __call__(self, theta: np.ndarray) -> float:
        self.evaluations += 1
        config = self.config(theta)
        return float(np.mean([self.case_cost(self.run(config, case)) for case in self.cases]))

    def starts(self) -> list:
        ti = math.log10(max(self.tau_s, 0.05))
        tail = [0.5] if self.threshold_us > 0.0 else []
        return [np.array([math.log10(k), ti, -3.0, math.log10(20.0)] + tail)
                for k in (2.0, 8.0, 30.0)]


def tune(model: WienerModel, pw_max_us: float, references: Sequence[float] = (30.0, 50.0),
         mode: str = 'wiener', feedforward: Optional[bool] = None,
         angle_max_deg: Optional[float] = None, variants: Sequence[PlantVariant] = NOMINAL,
         noise_deg: float = 0.0, seed: int = 0, duration_s: float = 6.0,
         slew_us_per_s: float = 0.0, max_evaluations: int = 300,
         weights: CostWeights = CostWeights(), offset: bool = False) -> TuneResult:
    """
    Choose (Kp, Ki, Kd, N) on the model for steps to ``references`` (see module docstring).

    :param model: the identified model (the plants of the simulation are built from it).
    :param pw_max_us: the saturation of the controller output (us).
    :param references: step references (deg), each from rest.
    :param mode: 'wiener' (Fig. 3) or 'plain' (PID on degrees, the baseline).
    :param feedforward: add the static inverse; default True in wiener mode, False in plain.
    :param angle_max_deg: reference clamp (deg); default min(90, model ceiling).
    :param variants: the plants the gains must handle (:data:`NOMINAL`: the model alone,
        as the paper; :func:`robust_variants`: muscle-like surrogates of it).
    :param noise_deg: sd of Gaussian measurement noise in every case (deg; 0: none).
    :param seed: noise seed (the cost is deterministic for a given seed).
    :param duration_s: length of each simulated step in the cost (s); 6 s covers the
        settling with margin and keeps tuning fast. The predicted metrics use 10 s.
    :param slew_us_per_s: slew limit of the controller (us/s, 0: none).
    :param max_evaluations: cost evaluations in total, shared by the starting points.
    :param weights: the cost weights.
    :param offset: also tune the dead-zone offset (0 to the model's recruitment
        threshold, :meth:`WienerModel.threshold_us`); only without feedforward.
    :returns: the best gains (and offset), with metrics predicted on the nominal model
        (no variant, no noise) over 10 s steps.
    :raises ConfigError: for a bad mode, references outside the model's reach or budget,
        or an offset asked for with feedforward.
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
                           feedforward=ff, slew_us_per_s=slew_us_per_s, mode=mode)
    problem = _Problem(model, base, references, variants, noise_deg, seed, duration_s,
                       weights, model.threshold_us() if offset else 0.0)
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
    nominal = [problem.run(config, _Case(ref, PlantVariant(), None), 10.0)
               for ref in references]
    return TuneResult(gains=config.gains, mode=mode, feedforward=ff, cost=best_cost,
                      metrics=tuple(run.metrics() for run in nominal),
                      evaluations=problem.evaluations,
                      elapsed_s=time.perf_counter() - started, offset_us=config.offset_us)


def _simplex(theta0: np.ndarray) -> np.ndarray:
    """
    Return a starting simplex.

    Steps of half a decade (k, Ti, N), one decade (Td) and, when the offset is tuned,
    0.3 of the threshold (f).
    """
    steps = np.array([0.5, 0.5, 1.0, 0.5, 0.3])[:len(theta0)]
    eye = np.eye(len(theta0))
    return np.vstack([theta0] + [theta0 + eye[i] * steps[i] for i in range(len(theta0))])
