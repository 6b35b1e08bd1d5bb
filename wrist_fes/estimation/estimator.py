# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The wrist angle estimator: the filter with its calibration policy (pure, time injected).

:class:`AngleEstimator` is what the ``angle_filter`` node does between its topics. It
runs every IMU reading through the complementary filter (Eq. 4-6, :func:`update`) and
holds the policy around it:

* start-up calibration: with ``calibration_s`` > 0 no angle is given out until the
  first window at rest has given a gyro bias and a tare (phase ``calibrating`` ->
  ``done``; ``disabled`` with ``calibration_s`` = 0);
* the calibrate request (:meth:`AngleEstimator.calibrate`): refused while calibration
  is disabled, or if a pulse above 0 us was delivered within ``calibration_s`` +
  :data:`STIM_QUIET_S` seconds (a tare under stimulation would call a held flexion
  0 deg); else bias, tare and, with ``arc_on``, the accelerometer offsets fitted to
  the flexion arc (:func:`calibrate_at_rest`). A nonzero ``accel_offset_g`` (bench
  calibration) wins: the arc fit is then never applied;
* the IMU axis mapping (an IMU from any driver, :mod:`~wrist_fes.estimation.imu_mapping`):
  the start-up window at rest must fit gravity (:func:`rest_gravity_problem`) and the
  gyro must turn the way the accelerometer tilts over every movement
  (:class:`GyroSignCheck`). A mapping that fails either is refused for good (phase
  ``refused``, :attr:`AngleEstimator.mapping_error`): no angle is given out again;
  the fix is new parameters and a restart;
* the diagnostics: level, message and values, the arc refitted at most every
  :data:`ARC_FIT_PERIOD_S` seconds.

Times (``now_s``, s) are the caller's clock; the readings carry their own stamps.
Nothing here logs: results carry the texts the caller is to log.
"""

from collections.abc import Mapping
from dataclasses import dataclass, replace
import enum
import math
from typing import Any

from wrist_fes.errors import ConfigError
from wrist_fes.estimation.complementary import accel_angle_rad, FilterConfig, FilterCounters
from wrist_fes.estimation.complementary import FilterOutput, FilterState, SETTINGS, Status
from wrist_fes.estimation.complementary import update, VALID_STATUSES
from wrist_fes.estimation.imu import ImuReading
from wrist_fes.estimation.imu_mapping import GyroSignCheck, rest_gravity_problem
from wrist_fes.estimation.offsets import arc_plane_axes, ArcAccumulator, ArcFit
from wrist_fes.estimation.rest import apply_calibration, BiasCalibrator, calibrate_at_rest
from wrist_fes.estimation.rest import CalibrationResult
from wrist_fes.validate import in_range

STIM_QUIET_S = 0.5  # calibrate refuses if a pulse > 0 us came within window + this, s
ARC_FIT_PERIOD_S = 5.0  # diagnostics refit the arc at most this often, s
TROUBLES = ('reinitialised', 'dropped_dt', 'rejected_nonfinite', 'rejected_range',
            'rejected_accel_norm')
LIVE_SETTINGS = frozenset(spec.name for spec in SETTINGS if spec.live)


class Phase(str, enum.Enum):
    """Where the start-up calibration is."""

    CALIBRATING = 'calibrating'
    DONE = 'done'
    DISABLED = 'disabled'
    REFUSED = 'refused'  # the IMU axis mapping did not fit gravity at rest


@dataclass(frozen=True)
class SampleStep:
    """
    What one IMU reading gave.

    ``output`` is the angle to publish (deg, deg/s), None while calibrating or when the
    sample gave no valid angle. ``calibrated`` is an info line when this sample
    completed the start-up calibration; ``waiting`` a warning that repeats with every
    sample while the start-up window is full but not at rest (throttle it);
    ``mapping_error`` an error line, given once, when this sample showed the IMU axis
    mapping wrong (no angle is given out from then on).
    """

    output: FilterOutput | None
    calibrated: str = ''
    waiting: str = ''
    mapping_error: str = ''


@dataclass(frozen=True)
class CalibrateAnswer:
    """The answer to a calibrate request: ``ok``, the ``message``, an info line if applied."""

    ok: bool
    message: str
    calibrated: str = ''


@dataclass(frozen=True)
class Diagnostics:
    """One diagnostic status: level ('OK', 'WARN', 'ERROR', 'STALE'), message, values."""

    level: str
    message: str
    values: dict[str, Any]


def troubles(counters: FilterCounters) -> int:
    """Return the number of samples dropped, rejected or re-initialised so far."""
    return sum(getattr(counters, k) for k in TROUBLES)


def _mg(offset_g: tuple[float, float, float]) -> str:
    """Return offsets (g) as 'x, y, z' in mg with one decimal."""
    return ', '.join(f'{1e3 * v:+.1f}' for v in offset_g)


class AngleEstimator:
    """The complementary filter with its start-up calibration and calibrate policy."""

    def __init__(self, config: FilterConfig, calibration_s: float, arc_on: bool,
                 now_s: float) -> None:
        """
        Create the estimator at time ``now_s`` (s, the caller's clock).

        :param config: the filter's settings.
        :param calibration_s: rest window (s) at start and for :meth:`calibrate`, in
            [0, 60]; 0 disables both.
        :param arc_on: fit the accelerometer offsets to the flexion arc (needs
            ``calibration_s`` > 0).
        :raises ConfigError: if ``calibration_s`` is out of range.
        """
        in_range('calibration_s', calibration_s, 0.0, 60.0, unit='s')
        self._config = config
        self._calibrator = (BiasCalibrator(config, calibration_s)
                            if calibration_s > 0.0 else None)
        self._offsets_fixed = config.accel_offset_g != (0.0, 0.0, 0.0)
        self._offsets_source = 'parameter' if self._offsets_fixed else 'none'
        self._arc = (ArcAccumulator(config)
                     if arc_on and self._calibrator is not None else None)
        self._arc_fit: ArcFit | None = None
        self._arc_fit_t: float | None = None
        self._arc_note = 'no calibrate call yet'
        self._phase = Phase.CALIBRATING if self._calibrator else Phase.DISABLED
        self._state = FilterState()
        self._last_status: Status | None = None
        self._last_stim_s: float | None = None
        self._mapping_error: str | None = None
        self._sign_check = GyroSignCheck()
        self._last_t_s: float | None = None
        self._n_samples = 0
        self._n_published = 0
        self._diag_t = now_s
        self._diag_samples = 0
        self._diag_counters = self._state.counters

    @property
    def config(self) -> FilterConfig:
        """Return the filter settings in use (new offsets after an arc calibrate)."""
        return self._config

    @property
    def state(self) -> FilterState:
        """Return the filter state: bias, tare, theta, counters."""
        return self._state

    @property
    def phase(self) -> Phase:
        """Return the start-up calibration's phase."""
        return self._phase

    @property
    def mapping_error(self) -> str | None:
        """Return why the IMU axis mapping was refused, or None while it stands."""
        return self._mapping_error

    @property
    def offsets_source(self) -> str:
        """Return where the offsets in use came from: 'none', 'parameter' or 'arc'."""
        return self._offsets_source

    def describe(self) -> str:
        """Return the settings and the start-up state in words (for the ready line)."""
        c = self._config
        what = (f'calibrating: keep the wrist still for {self._calibrator.duration_s:g} s'
                if self._calibrator else 'calibration disabled')
        return (f'alpha {c.alpha:g}, accel axis {c.accel_axis}, gyro axis {c.gyro_axis}, '
                f'sign {c.sign:+d}, accel offsets {c.accel_offset_g} g ({self._arc_mode()}); '
                f'{what}')

    def on_imu(self, reading: ImuReading) -> SampleStep:
        """Take one IMU reading (s, m/s^2, rad/s); return the angle to publish, if any."""
        self._n_samples += 1
        if self._calibrator is not None:
            self._calibrator.add(reading)
        if self._arc is not None:
            self._arc.add(reading, self._state.bias_rad_s)
        self._state, out = update(self._config, self._state, reading)
        self._last_status = out.status
        if self._phase is Phase.CALIBRATING:
            return self._try_startup_calibration()
        if not out.valid or self._mapping_error is not None:
            return SampleStep(None)
        wrong = self._check_gyro_sign(reading, out.rate_dps)
        if wrong:
            return SampleStep(None, mapping_error=wrong)
        self._n_published += 1
        return SampleStep(out)

    def _check_gyro_sign(self, reading: ImuReading, rate_dps: float) -> str:
        """Compare the gyro with the accelerometer tilt; return the error line if wrong."""
        dt = reading.t_s - self._last_t_s if self._last_t_s is not None else 0.0
        self._last_t_s = reading.t_s
        tilt = math.degrees(accel_angle_rad(self._config, reading.accel))
        verdict = self._sign_check.add(tilt, rate_dps, dt)
        if verdict is None or not verdict.contradicts:
            return ''
        gyro_sign = self._config.gyro_sign
        return self._refuse_mapping(
            f'gyro_sign={gyro_sign:+d} looks wrong: over one movement the accelerometer '
            f'turned {verdict.accel_change_deg:+.1f} deg and the gyro '
            f'{verdict.gyro_change_deg:+.1f} deg; set gyro_sign to {-gyro_sign:+d}')

    def _refuse_mapping(self, text: str) -> str:
        """Refuse the IMU axis mapping for good; return the error line to log."""
        self._mapping_error = text
        return (f'IMU axis mapping: {text}; not publishing wrist/angle, exiting (fix the '
                'parameters and restart)')

    def _try_startup_calibration(self) -> SampleStep:
        """Apply the start-up calibration once its window is full and at rest."""
        if self._calibrator is None or not self._calibrator.full:
            return SampleStep(None)
        result = self._calibrator.evaluate()
        if not result.ok:
            return SampleStep(None, waiting=f'start-up calibration waiting: {result.reason}')
        problem = rest_gravity_problem(self._config, self._calibrator.mean_accel())
        if problem is not None:
            self._phase = Phase.REFUSED
            return SampleStep(None, mapping_error=self._refuse_mapping(
                f'does not fit gravity at rest: {problem}'))
        return SampleStep(None, calibrated=self._apply(result))

    def _apply(self, result: CalibrationResult) -> str:
        """Put bias and tare into the filter; return the line that says so."""
        self._state = apply_calibration(self._state, result)
        self._phase = Phase.DONE
        return (f'calibrated over {result.duration_s:.2f} s: gyro bias {result.bias_dps:+.3f} '
                f'deg/s, tare {result.tare_deg:+.2f} deg (now 0 deg); publishing wrist/angle')

    def on_applied_pulse_width(self, now_s: float, pulse_width_us: float) -> None:
        """
        Note the pulse width the stimulator delivered (us) at ``now_s`` (s).

        A value that is not a finite number counts as stimulation: in doubt, no tare.
        """
        if not math.isfinite(pulse_width_us) or pulse_width_us > 0.0:
            self._last_stim_s = now_s

    def stimulated_recently(self, now_s: float) -> float | None:
        """Return how long ago (s) a pulse above 0 us was delivered, if within the window."""
        if self._last_stim_s is None or self._calibrator is None:
            return None
        age = now_s - self._last_stim_s
        return age if age <= self._calibrator.duration_s + STIM_QUIET_S else None

    def calibrate(self, now_s: float) -> CalibrateAnswer:
        """
        Recompute bias and tare from the last window at rest (and the arc offsets).

        Refused (nothing changes) while calibration is disabled, once the IMU axis
        mapping was refused, after stimulation within the window plus
        :data:`STIM_QUIET_S`, or if the wrist moved.
        """
        stim_age = self.stimulated_recently(now_s)
        if self._calibrator is None:
            return CalibrateAnswer(False, 'refused: calibration is disabled (calibration_s = 0)')
        if self._mapping_error is not None:
            return CalibrateAnswer(False, f'refused: the IMU axis mapping was refused '
                                   f'({self._mapping_error}); fix the parameters and restart')
        if stim_age is not None:
            return CalibrateAnswer(False, f'refused: stimulation was delivered {stim_age:.2f} s '
                                   'ago (stim/applied_pulse_width > 0 us); calibrate only with '
                                   'the stimulator at 0 us for the whole window (offsets, bias '
                                   'and tare unchanged)')
        done = calibrate_at_rest(self._config, self._calibrator, self._arc,
                                 self._offsets_fixed)
        result = done.calibration
        if not result.ok:
            return CalibrateAnswer(False, f'refused: {result.reason} (offsets unchanged)')
        if done.arc_applied:  # the only place the offsets ever change
            self._config = done.config
            self._calibrator.config = done.config
            self._offsets_source = 'arc'
        if done.arc is not None:
            self._arc_fit, self._arc_fit_t = done.arc, now_s
        self._arc_note = done.arc_note
        calibrated = self._apply(result)
        return CalibrateAnswer(True, f'calibrated: gyro bias {result.bias_dps:+.3f} deg/s, '
                               f'tare {result.tare_deg:+.2f} deg; {done.arc_note}', calibrated)

    def apply_changes(self, changes: Mapping[str, Any]) -> None:
        """
        Apply live changes of filter settings (:data:`LIVE_SETTINGS`), all or none.

        :raises ConfigError: naming a setting that is not live or a value out of range.
        """
        frozen = sorted(set(changes) - LIVE_SETTINGS)
        if frozen:
            raise ConfigError(f'{", ".join(frozen)}: not a live filter setting; allowed: '
                              f'{", ".join(sorted(LIVE_SETTINGS))}')
        config = replace(self._config, **changes)
        self._config = config
        if self._calibrator is not None:
            self._calibrator.config = config

    def _arc_mode(self) -> str:
        """Return whether the arc offsets are on, off, or overruled by accel_offset_g."""
        if self._arc is None:
            return 'arc offsets off'
        if self._offsets_fixed:
            return 'arc offsets not applied: accel_offset_g is set'
        return 'arc offsets on'

    def _arc_values(self, now_s: float) -> dict[str, Any]:
        """Return the offsets' diagnostic values (the arc refit at most every ARC_FIT_PERIOD_S)."""
        values: dict[str, Any] = {
            'arc_offsets': self._arc_mode(), 'accel_offsets_source': self._offsets_source,
            'accel_offset_mg': _mg(self._config.accel_offset_g),
            'arc_last_calibrate': self._arc_note}
        if self._arc is None:
            return values
        if self._arc_fit_t is None or now_s - self._arc_fit_t >= ARC_FIT_PERIOD_S:
            j = arc_plane_axes(self._config)[2]
            self._arc_fit = self._arc.fit(out_of_plane_offset_g=self._config.accel_offset_g[j])
            self._arc_fit_t = now_s
        fit = self._arc_fit
        if fit is None:
            return values
        values.update({
            'arc_fit': fit.reason, 'arc_span_deg': f'{fit.span_deg:.1f}',
            'arc_points': fit.n_samples, 'arc_radius_g': f'{fit.radius_g:.4f}',
            'arc_residual_mg': f'{1e3 * fit.residual_g:.2f}',
            'arc_fit_offset_mg': ', '.join(f'{v:+.1f}' for v in fit.offset_mg)})
        return values

    def diagnostics(self, now_s: float) -> Diagnostics:
        """
        Return the status since the previous call (or the start) at ``now_s`` (s).

        The rate (Hz) and the new troubles are counted over that interval.
        """
        rate = (self._n_samples - self._diag_samples) / max(now_s - self._diag_t, 1e-9)
        counters = self._state.counters
        rejected = troubles(counters) > troubles(self._diag_counters)
        self._diag_t, self._diag_samples, self._diag_counters = now_s, self._n_samples, counters
        level, message = self._level(rate, rejected)
        state = self._state
        values = {
            'imu_rate_hz': f'{rate:.1f}', 'samples': self._n_samples,
            'published': self._n_published, 'calibration': self._phase.value,
            'bias_dps': f'{math.degrees(state.bias_rad_s):.4f}',
            'tare_deg': f'{math.degrees(state.tare_rad):.3f}',
            'angle_deg': f'{state.angle_deg:.3f}',
            'last_status': self._last_status.value if self._last_status else 'none',
            'alpha': self._config.alpha,
            'count_gyro_only': counters.gyro_only,
            **{f'count_{k}': getattr(counters, k) for k in TROUBLES},
            **self._arc_values(now_s),
        }
        return Diagnostics(level, message, values)

    def _level(self, rate: float, rejected: bool) -> tuple[str, str]:
        """Return the diagnostic level and message for the rate (Hz) and new troubles."""
        if self._mapping_error is not None:
            return 'ERROR', f'IMU axis mapping: {self._mapping_error}'
        if rate <= 0.0:
            return 'STALE', 'no samples on imu/data_raw in the last second'
        if self._phase is Phase.CALIBRATING and self._calibrator is not None:
            why = self._calibrator.evaluate().reason
            return 'WARN', f'calibrating, not publishing: {why}'
        if self._last_status is None or self._last_status not in VALID_STATUSES:
            last = 'none' if self._last_status is None else self._last_status.value
            return 'ERROR', f'not publishing: last sample {last}'
        if rejected:
            return 'WARN', 'samples dropped, rejected or re-initialised in the last second'
        return 'OK', 'publishing wrist/angle'
