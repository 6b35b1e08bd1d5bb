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
averaged over the references and over optional robustness cases: extra samples
of pure delay on the command, a plant gain off by a factor (a weaker muscle:
fatigue, identification error), and measurement noise (a fixed seed, so the
cost is deterministic). It is minimised with Nelder-Mead from a few starting points
in a normalised, logarithmic gain space: kp = k / K (K the loop's DC gain in the
PID's domain), Ti = kp / ki, Td = kd / kp, N.

:func:`time_optimal_settling_s` gives the bound no controller can beat under a
pulse-width limit: full stimulation until the angle enters the 5 % band.
"""

from dataclasses import dataclass, field, replace
import math
import time
from typing import Optional, Sequence, Tuple

import numpy as np
from scipy.optimize import minimize

from wrist_fes.core.errors import ConfigError
from wrist_fes.core.pid import PidGains
from wrist_fes.core.subject import SCHEMA_BY_NAME
from wrist_fes.core.tracking import TrackingMetrics, trial_metrics
from wrist_fes.core.wiener import INPUT_SCALE_US, PW_HARD_MAX_US, WienerModel
from wrist_fes.core.wiener_pid import MODES, WienerPid, WienerPidConfig

TD_ZERO_S = 1e-4  # a derivative time below this is written as kd = 0


@dataclass(frozen=True)
class CostWeights:
    """
    Weights of the tuning cost, in deg of RMSE per unit of each term.

    ``steady_state_per_deg`` weighs the RMSE over the second half of each trial,
    so an offset that only the integral removes (model mismatch, fatigue) counts.
    """

    overshoot_per_pct: float = 1.0
    settling_per_s: float = 2.0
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


class FastPlant:
    """
    The model stepped with plain floats: the same equations as :meth:`WienerModel.step`.

    Tuning runs the closed loop hundreds of thousands of samples; numpy's scalar
    overhead would dominate. The test suite checks this agrees with
    :meth:`WienerModel.simulate`.

    :param model: the Wiener model.
    :param gain_scale: multiplies B(z) (a weaker or stronger muscle than identified).
    """

    def __init__(self, model: WienerModel, gain_scale: float = 1.0) -> None:
        """Start at rest (u = 0)."""
        lin = model.linear
        self._f = tuple(lin.f)
        self._b = tuple(gain_scale * b for b in lin.b)
        self._lag = 1 + lin.delay_samples
        self._identity = model.is_identity_input
        self._c = tuple(model.input_gain)
        sig = model.sigmoid
        self._a, self._sb, self._x0 = sig.a_deg, sig.b, sig.x0
        self._x = [0.0] * len(self._f)
        self._v = [0.0] * (self._lag + len(self._b) - 1)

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

    def angle(self) -> float:
        """Return the current angle y[k] (deg)."""
        return self._angle(self._x[0])

    def step(self, u_us: float) -> float:
        """Apply u[k] (us); return y[k + 1] (deg)."""
        v = self._v
        v.insert(0, self._input(u_us))
        v.pop()
        past = v[self._lag - 1:]
        x_next = sum(f * x for f, x in zip(self._f, self._x)) + \
            sum(b * w for b, w in zip(self._b, past))
        self._x.insert(0, x_next)
        self._x.pop()
        return self._angle(x_next)


def simulate_step(model: WienerModel, controller: WienerPid, reference_deg: float,
                  duration_s: float = 10.0, extra_delay_samples: int = 0,
                  noise_deg: Optional[np.ndarray] = None,
                  gain_scale: float = 1.0) -> ClosedLoopRun:
    """
    Run a closed-loop step from rest at the model's sample time.

    At sample k the controller sees y[k] (+ noise[k]) and chooses u[k]; the model
    applies u[k - extra_delay_samples] and gives y[k + 1].

    :param model: the plant.
    :param controller: a controller at rest (it is not reset here).
    :param reference_deg: the step's reference (deg).
    :param duration_s: trial length (s).
    :param extra_delay_samples: pure command delay added to the model's (samples).
    :param noise_deg: measurement noise per sample (deg), length >= the sample count.
    :param gain_scale: multiplies the plant's B(z) (model mismatch; the controller
        keeps the nominal model).
    """
    dt = model.sample_time_s
    n = int(round(duration_s / dt))
    if extra_delay_samples < 0:
        raise ConfigError(f'extra_delay_samples={extra_delay_samples!r} is out of range: '
                          'allowed >= 0 samples')
    if noise_deg is not None and len(noise_deg) < n:
        raise ConfigError(f'noise_deg holds {len(noise_deg)} samples: allowed >= {n}')
    plant = FastPlant(model, gain_scale)
    y = plant.angle()
    pending = [0.0] * extra_delay_samples
    angles = [y]
    pws = []
    for k in range(n):
        seen = y if noise_deg is None else y + float(noise_deg[k])
        u = controller.update(reference_deg, seen, dt).output_us
        pws.append(u)
        if extra_delay_samples:
            pending.append(u)
            u = pending.pop(0)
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


def loop_gain(model: WienerModel, references: Sequence[float], mode: str) -> float:
    """
    Return the DC gain K of the plant seen by the PID (linear-block units or deg per us).

    Wiener mode: dx/du in steady state (the linear block's DC gain, times the
    input polynomial's slope). Plain mode: d(static curve)/du at the references.
    """
    u_ops = np.asarray(model.static_inverse(np.asarray(references, dtype=float)))
    du = 1.0
    v_slope = (np.asarray(model.input_map(u_ops + du)) - np.asarray(model.input_map(u_ops))) / du
    gain = model.linear.dc_gain * v_slope
    if mode == 'plain':
        x_ops = model.linear.dc_gain * np.asarray(model.input_map(u_ops))
        gain = gain * np.asarray(model.sigmoid.derivative(x_ops))
    value = float(np.mean(gain))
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
    delay: int
    gain_scale: float
    noise: Optional[np.ndarray]


class _Problem:
    """The tuning objective over theta = (log10 k, log10 Ti, log10 Td, log10 N)."""

    def __init__(self, model: WienerModel, base: WienerPidConfig, references: Sequence[float],
                 robustness: dict, duration_s: float, weights: CostWeights) -> None:
        self.model, self.base, self.references = model, base, tuple(references)
        self.duration_s, self.weights = duration_s, weights
        self.gain = loop_gain(model, references, base.mode)
        self.tau_s = model.linear.time_constant_samples * model.sample_time_s
        n = int(round(duration_s / model.sample_time_s))
        rng = np.random.default_rng(robustness['seed'])
        sd = robustness['noise_deg']
        self.cases = [_Case(ref, int(delay), float(scale),
                            rng.normal(0.0, sd, n) if sd > 0.0 else None)
                      for ref in self.references for delay in robustness['extra_delays']
                      for scale in robustness['gain_scales']]
        self.evaluations = 0
        self.bounds = _bounds()

    def gains(self, theta: np.ndarray) -> PidGains:
        """Map theta to gains clipped to the subject schema's ranges."""
        k, ti, td, n = (10.0 ** float(v) for v in theta)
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

    def run(self, gains: PidGains, case: _Case,
            duration_s: Optional[float] = None) -> ClosedLoopRun:
        """Simulate one case with fresh controller state."""
        controller = WienerPid(replace(self.base, gains=gains), self.model)
        return simulate_step(self.model, controller, case.reference_deg,
                             duration_s or self.duration_s, case.delay, case.noise,
                             case.gain_scale)

    def __call__(self, theta: np.ndarray) -> float:
        self.evaluations += 1
        gains = self.gains(theta)
        return float(np.mean([self.case_cost(self.run(gains, case)) for case in self.cases]))

    def starts(self) -> list:
        ti = math.log10(max(self.tau_s, 0.05))
        return [np.array([math.log10(k), ti, -3.0, math.log10(20.0)]) for k in (2.0, 8.0, 30.0)]


def tune(model: WienerModel, pw_max_us: float, references: Sequence[float] = (30.0, 50.0),
         mode: str = 'wiener', feedforward: Optional[bool] = None,
         angle_max_deg: Optional[float] = None, extra_delays: Sequence[int] = (0,),
         gain_scales: Sequence[float] = (1.0,), noise_deg: float = 0.0, seed: int = 0,
         duration_s: float = 6.0, slew_us_per_s: float = 0.0, max_evaluations: int = 300,
         weights: CostWeights = CostWeights()) -> TuneResult:
    """
    Choose (Kp, Ki, Kd, N) on the model for steps to ``references`` (see module docstring).

    :param model: the identified model (the plant of the simulation).
    :param pw_max_us: the saturation of the controller output (us).
    :param references: step references (deg), each from rest.
    :param mode: 'wiener' (Fig. 3) or 'plain' (PID on degrees, the baseline).
    :param feedforward: add the static inverse; default True in wiener mode, False in plain.
    :param angle_max_deg: reference clamp (deg); default min(90, model ceiling).
    :param extra_delays: extra command delays (samples) the gains must also handle.
    :param gain_scales: plant gain factors (model mismatch, fatigue) the gains must handle.
    :param noise_deg: sd of Gaussian measurement noise in every case (deg; 0: none).
    :param seed: noise seed (the cost is deterministic for a given seed).
    :param duration_s: length of each simulated step in the cost (s); 6 s covers the
        settling with margin and keeps tuning fast. The predicted metrics use 10 s.
    :param slew_us_per_s: slew limit of the controller (us/s, 0: none).
    :param max_evaluations: cost evaluations in total, shared by the starting points.
    :param weights: the cost weights.
    :returns: the best gains, with metrics predicted on the nominal model (no extra
        delay, no mismatch, no noise) over 10 s steps.
    :raises ConfigError: for a bad mode, references outside the model's reach or budget.
    """
    if mode not in MODES:
        raise ConfigError(f'mode={mode!r} is unknown: allowed ' + ', '.join(MODES))
    if max_evaluations < 10:
        raise ConfigError(f'max_evaluations={max_evaluations!r} is out of range: allowed >= 10')
    if not references or any(not (0.0 < r < model.sigmoid.a_deg) for r in references):
        raise ConfigError(f'references={tuple(references)!r} are out of range: allowed '
                          f'0 < r < the model ceiling {model.sigmoid.a_deg:g} deg')
    if not extra_delays or not gain_scales or min(extra_delays) < 0 or min(gain_scales) <= 0:
        raise ConfigError(f'extra_delays={tuple(extra_delays)!r} and gain_scales='
                          f'{tuple(gain_scales)!r}: allowed non-empty, delays >= 0, scales > 0')
    started = time.perf_counter()
    ff = (mode == 'wiener') if feedforward is None else bool(feedforward)
    angle_max = min(90.0, model.sigmoid.a_deg) if angle_max_deg is None else angle_max_deg
    base = WienerPidConfig(gains=PidGains(1.0), pw_max_us=pw_max_us, angle_max_deg=angle_max,
                           feedforward=ff, slew_us_per_s=slew_us_per_s, mode=mode)
    robustness = {'extra_delays': extra_delays, 'gain_scales': gain_scales,
                  'noise_deg': noise_deg, 'seed': seed}
    problem = _Problem(model, base, references, robustness, duration_s, weights)
    starts = problem.starts()
    per_start = max(5, max_evaluations // len(starts))
    best_theta, best_cost = starts[0], math.inf
    for theta0 in starts:
        result = minimize(problem, theta0, method='Nelder-Mead',
                          options={'maxfev': per_start, 'xatol': 1e-3, 'fatol': 1e-4,
                                   'initial_simplex': _simplex(theta0)})
        if result.fun < best_cost:
            best_theta, best_cost = result.x, float(result.fun)
    gains = problem.gains(best_theta)
    nominal = [problem.run(gains, _Case(ref, 0, 1.0, None), 10.0) for ref in references]
    return TuneResult(gains=gains, mode=mode, feedforward=ff, cost=best_cost,
                      metrics=tuple(run.metrics() for run in nominal),
                      evaluations=problem.evaluations,
                      elapsed_s=time.perf_counter() - started)


def _simplex(theta0: np.ndarray) -> np.ndarray:
    """Return a starting simplex with steps of half a decade (k, Ti, N) and one (Td)."""
    steps = np.array([0.5, 0.5, 1.0, 0.5])
    return np.vstack([theta0] + [theta0 + np.eye(4)[i] * steps[i] for i in range(4)])
