# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Gain tuning on an identified Wiener model, as the paper did in Simulink.

The paper tuned (Kp, Ki, Kd, N) on the identified model "to optimize for the
least root mean squared error between the desired and measured angles". Here the
closed loop runs step by step at the model's sample time (0.02 s) with the real
controller core (:class:`WienerPid`) and the model's own :meth:`WienerModel.step`,
far faster than real time, for 10 s steps to each reference (30 and 50 deg)
from rest. The cost of one step is::

    RMSE(r - y) over the trial (deg) + w_os * overshoot (%) + w_settle * settling (s)

(an unsettled trial counts as settling at the trial's end, plus a penalty),
averaged over the references and over optional robustness cases: extra samples
of pure delay on the command, and measurement noise (a fixed seed, so the cost
is deterministic). It is minimised with Nelder-Mead from a few starting points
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
from wrist_fes.core.wiener import PW_HARD_MAX_US, WienerModel
from wrist_fes.core.wiener_pid import MODES, WienerPid, WienerPidConfig

TD_ZERO_S = 1e-4  # a derivative time below this is written as kd = 0


@dataclass(frozen=True)
class CostWeights:
    """Weights of the tuning cost: deg of RMSE per % overshoot and per s of settling."""

    overshoot_per_pct: float = 1.0
    settling_per_s: float = 2.0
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


def simulate_step(model: WienerModel, controller: WienerPid, reference_deg: float,
                  duration_s: float = 10.0, extra_delay_samples: int = 0,
                  noise_deg: Optional[np.ndarray] = None) -> ClosedLoopRun:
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
    """
    dt = model.sample_time_s
    n = int(round(duration_s / dt))
    if extra_delay_samples < 0:
        raise ConfigError(f'extra_delay_samples={extra_delay_samples!r} is out of range: '
                          'allowed >= 0 samples')
    if noise_deg is not None and len(noise_deg) < n:
        raise ConfigError(f'noise_deg holds {len(noise_deg)} samples: allowed >= {n}')
    state = model.initial_state()
    y = model.rest_angle_deg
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
        state, y = model.step(state, u)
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


class _Problem:
    """The tuning objective over theta = (log10 k, log10 Ti, log10 Td, log10 N)."""

    def __init__(self, model: WienerModel, base: WienerPidConfig, references: Sequence[float],
                 delays: Sequence[int], noise_deg: float, seed: int, duration_s: float,
                 weights: CostWeights) -> None:
        self.model, self.base, self.references = model, base, tuple(references)
        self.delays, self.duration_s, self.weights = tuple(delays), duration_s, weights
        self.gain = loop_gain(model, references, base.mode)
        self.tau_s = model.linear.time_constant_samples * model.sample_time_s
        n = int(round(duration_s / model.sample_time_s))
        rng = np.random.default_rng(seed)
        self.noise = None if noise_deg <= 0.0 else [
            rng.normal(0.0, noise_deg, n) for _ in self.references for _ in self.delays]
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
        m = run.metrics()
        w = self.weights
        err = run.reference_deg - run.angle_deg
        rmse = float(np.sqrt(np.mean(err ** 2)))
        settling = m.settling_time_s
        unsettled = not math.isfinite(settling)
        if unsettled:
            settling = self.duration_s
        return (rmse + w.overshoot_per_pct * m.overshoot_pct + w.settling_per_s * settling
                + (w.unsettled_penalty if unsettled else 0.0))

    def runs(self, gains: PidGains, delays: Sequence[int]) -> list:
        config = replace(self.base, gains=gains)
        out = []
        for r_index, ref in enumerate(self.references):
            for d_index, delay in enumerate(delays):
                noise = None if self.noise is None else \
                    self.noise[r_index * len(self.delays) + d_index]
                controller = WienerPid(config, self.model)
                out.append(simulate_step(self.model, controller, ref, self.duration_s,
                                         delay, noise))
        return out

    def __call__(self, theta: np.ndarray) -> float:
        self.evaluations += 1
        gains = self.gains(theta)
        return float(np.mean([self.case_cost(run) for run in self.runs(gains, self.delays)]))

    def starts(self) -> list:
        ti = math.log10(max(self.tau_s, 0.05))
        return [np.array([math.log10(k), ti, -3.0, math.log10(20.0)]) for k in (2.0, 8.0, 30.0)]


def tune(model: WienerModel, pw_max_us: float, references: Sequence[float] = (30.0, 50.0),
         mode: str = 'wiener', feedforward: Optional[bool] = None,
         angle_max_deg: Optional[float] = None, extra_delays: Sequence[int] = (0,),
         noise_deg: float = 0.0, seed: int = 0, duration_s: float = 10.0,
         slew_us_per_s: float = 0.0, max_evaluations: int = 360,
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
    :param noise_deg: sd of Gaussian measurement noise in the robustness cases (deg).
    :param seed: noise seed (the cost is deterministic for a given seed).
    :param duration_s: length of each simulated step (s).
    :param slew_us_per_s: slew limit of the controller (us/s, 0: none).
    :param max_evaluations: cost evaluations in total, shared by the starting points.
    :param weights: the cost weights.
    :returns: the best gains, with metrics predicted on the nominal model (no extra
        delay, no noise).
    :raises ConfigError: for a bad mode, references outside the model's reach or budget.
    """
    if mode not in MODES:
        raise ConfigError(f'mode={mode!r} is unknown: allowed ' + ', '.join(MODES))
    if max_evaluations < 10:
        raise ConfigError(f'max_evaluations={max_evaluations!r} is out of range: allowed >= 10')
    if not references or any(not (0.0 < r < model.sigmoid.a_deg) for r in references):
        raise ConfigError(f'references={tuple(references)!r} are out of range: allowed '
                          f'0 < r < the model ceiling {model.sigmoid.a_deg:g} deg')
    started = time.perf_counter()
    ff = (mode == 'wiener') if feedforward is None else bool(feedforward)
    angle_max = min(90.0, model.sigmoid.a_deg) if angle_max_deg is None else angle_max_deg
    base = WienerPidConfig(gains=PidGains(1.0), pw_max_us=pw_max_us, angle_max_deg=angle_max,
                           feedforward=ff, slew_us_per_s=slew_us_per_s, mode=mode)
    problem = _Problem(model, base, references, extra_delays, noise_deg, seed, duration_s,
                       weights)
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
    problem.noise = None
    nominal = problem.runs(gains, (0,))
    return TuneResult(gains=gains, mode=mode, feedforward=ff, cost=best_cost,
                      metrics=tuple(run.metrics() for run in nominal),
                      evaluations=problem.evaluations,
                      elapsed_s=time.perf_counter() - started)


def _simplex(theta0: np.ndarray) -> np.ndarray:
    """Return a starting simplex with steps of half a decade (k, Ti, N) and one (Td)."""
    steps = np.array([0.5, 0.5, 1.0, 0.5])
    return np.vstack([theta0] + [theta0 + np.eye(4)[i] * steps[i] for i in range(4)])
