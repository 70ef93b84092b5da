"""The actuator-health forecast: per servo, where its temperature is heading at the present load and when it
reaches a limit, with an uncertainty band, from the telemetry as it arrives.

    forecaster = ThermalForecaster(model, JOINTS, limit_c=70.0)
    for record in telemetry:                       # every tick: cheap (the load is accumulated)
        result = forecaster.update(record)         # every `update_interval_s`: filter + forecast (~ms)
        result.minutes_to_limit                    # [n_joints]: inf "not reached", NaN "no forecast"

The heat input is estimated from two observations. The electrical one: the motor current the telemetry
gives, smoothed by the current filter (`lerobot_tear.health.sensitivity`: the present current and how it rises
with the winding temperature), and its Joule heat i²·R(T) by the servo model's relations. The thermal one:
the temperature response itself — the network filter (`lerobot_tear.health.estimator`) reads the case
temperature and corrects the electrical heat by its heat gain k and ambient offset b, so heat the electrical
model misses, or a current register that reads low, shows up in k.

Every `update_interval_s` the network filter is driven by the interval's heat — the measured current where
a fresh reading covers the interval, the current filter's estimate across a gap (a log that keeps a window of
readings a minute) — and corrected by the interval's mean reading. The forecast then asks the servo model's
own closed-form response (`servo.thermal.forecast`), for every member of the posterior and every sigma point
of its heat gain, ambient offset, the present current and its rise with temperature, where the case settles
and when it reaches the limit. The mixture's weighted median is the forecast, its 2.5–97.5 % quantiles the
band (the outer sigma points lie at ±√5σ ≈ ±2.2σ).

A joint gets no forecast (NaN, with the reason in `status`) while its telemetry is missing, stale or out of
range, and until it has `min_history_s` of usable telemetry: never a number that the data do not support.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Final

import numpy as np

from lerobot_tear.health.bank import copy_servos, member_bank
from lerobot_tear.health.config import ForecastConfig
from lerobot_tear.health.estimator import NoiseModel, ThermalEstimator
from lerobot_tear.health.prior import ThermalPrior, members
from lerobot_tear.health.sensitivity import CurrentSensitivity, SensitivityNoise
from lerobot_tear.servo.control_table import duty_from_load
from lerobot_tear.servo.model import ServoModel
from lerobot_tear.servo.replay import motor_current_a, predicted_sensed_current_a
from lerobot_tear.servo.thermal import forecast, held_torque_current_per_k
from lerobot_tear.telemetry.quality import PLAUSIBLE_RANGES
from lerobot_tear.telemetry.record import TelemetryRecord

FORECAST_STATES: Final = ("ok", "warming_up", "missing", "stale", "out_of_range")
"""Why a joint has (0) or has no forecast: not enough history yet, no reading, a reading too old, readings no
STS3215 produces. The log's `<joint>.forecast_status` holds the index."""
OK, WARMING_UP, MISSING, STALE, OUT_OF_RANGE = range(len(FORECAST_STATES))
QUANTILES: Final = (0.025, 0.5, 0.975)
SIGMA_DIMENSIONS: Final = 4
"""Heat gain, ambient offset, the present motor current, its rise per kelvin."""
SIGMA_SCALE: Final = math.sqrt(SIGMA_DIMENSIONS + 1.0)
"""Sigma points at ±√5σ ≈ ±2.2σ: n + κ = 5 for four dimensions (κ = 1), so the centre keeps weight κ/(n + κ)."""
SIGMA_WEIGHTS: Final = np.array([1.0 / SIGMA_SCALE**2] + [0.5 / SIGMA_SCALE**2] * (2 * SIGMA_DIMENSIONS))
PATH_LEADS_S: Final = (300.0, 900.0)
"""Leads [s] at which the forecast path is kept: where the case is predicted to be 5 and 15 minutes on."""
DEFAULT_AMBIENT_C: Final = 25.0


@dataclass(frozen=True)
class HealthForecast:
    """One forecast for every joint (arrays `[n_joints]` in `joints` order)."""

    timestamp: float
    joints: tuple[str, ...]
    status: np.ndarray
    """Index into `FORECAST_STATES` (0: a forecast)."""
    minutes_to_limit: np.ndarray
    """Median minutes until the case reaches `limit_c`: inf "not reached", 0 "already there", NaN no forecast."""
    minutes_low: np.ndarray
    """2.5 % quantile: the early (pessimistic) end of the band."""
    minutes_high: np.ndarray
    """97.5 % quantile: the late end (inf: possibly never)."""
    steady_c: np.ndarray
    """Median steady-state case temperature at the present load [°C]."""
    steady_low_c: np.ndarray
    steady_high_c: np.ndarray
    reach_probability: np.ndarray
    """Posterior probability that the limit is reached within the horizon."""
    limit_c: np.ndarray
    case_c: np.ndarray
    """The filtered case temperature now (posterior mean) [°C]."""
    heat_gain: np.ndarray
    """Posterior mean of the heat gain k."""
    time_constant_s: np.ndarray
    """Posterior mean of the case time constant R·C [s]."""
    current_per_k: np.ndarray
    """Posterior mean of the present load's current rise per kelvin of winding temperature [1/K]."""
    lead_s: tuple[float, ...] = PATH_LEADS_S
    lead_c: np.ndarray = field(default_factory=lambda: np.zeros((0, len(PATH_LEADS_S))))
    """[n_joints, len(lead_s)] median case temperature `lead_s` seconds on."""

    @classmethod
    def none(cls, timestamp: float, joints: tuple[str, ...], status: np.ndarray, limit_c: np.ndarray) -> HealthForecast:
        nan = np.full(len(joints), np.nan)
        return cls(timestamp, joints, np.asarray(status, dtype=np.int64), *(nan.copy() for _ in range(7)),
                   np.asarray(limit_c, dtype=float), nan.copy(), nan.copy(), nan.copy(), nan.copy(),
                   lead_c=np.full((len(joints), len(PATH_LEADS_S)), np.nan))  # fmt: skip

    def masked(self, status: np.ndarray) -> HealthForecast:
        """This forecast with the joints whose `status` is not OK emptied (NaN) and marked with it."""
        bad = np.asarray(status) != OK
        if not bad.any():
            return self
        values = {}
        for name in ("minutes_to_limit", "minutes_low", "minutes_high", "steady_c", "steady_low_c", "steady_high_c",
                     "reach_probability", "case_c", "heat_gain", "time_constant_s", "current_per_k"):  # fmt: skip
            values[name] = np.where(bad, np.nan, getattr(self, name))
        lead = np.where(bad[:, None], np.nan, self.lead_c)
        return HealthForecast(self.timestamp, self.joints, np.where(bad, status, self.status), lead_c=lead,
                              limit_c=self.limit_c, lead_s=self.lead_s, **values)  # fmt: skip

    def reached(self, joints: np.ndarray) -> HealthForecast:
        """This forecast with `joints` (a mask) already at the limit, as their reading says: 0 minutes left."""
        if not joints.any():
            return self
        zero = {name: np.where(joints, 0.0, getattr(self, name)) for name in ("minutes_to_limit", "minutes_low", "minutes_high")}
        return replace(self, reach_probability=np.where(joints, 1.0, self.reach_probability), **zero)

    def reasons(self) -> dict[str, str]:
        """Joint → why it has no forecast (only joints without one)."""
        return {joint: FORECAST_STATES[code] for joint, code in zip(self.joints, self.status) if code != OK}

    def within(self, minutes: float) -> np.ndarray:
        """Joints predicted (median) to reach the limit within `minutes`."""
        with np.errstate(invalid="ignore"):
            return (self.status == OK) & (self.minutes_to_limit <= minutes)


class _Interval:
    """Load and readings accumulated since the last update, per joint: `seconds` of telemetry, of which
    `fresh_s` are covered by a reading at most `max_age_s` old (its current is the interval's measured load)."""

    def __init__(self, n: int) -> None:
        self.current_sq_s = np.zeros(n)
        self.voltage_s = np.zeros(n)
        self.seconds = np.zeros(n)
        self.fresh_current_sq_s = np.zeros(n)
        self.fresh_s = np.zeros(n)
        self.reading_sum = np.zeros(n)
        self.readings = np.zeros(n, dtype=np.int64)

    def clear(self) -> None:
        for array in (self.current_sq_s, self.voltage_s, self.seconds, self.fresh_current_sq_s, self.fresh_s, self.reading_sum):
            array[:] = 0.0
        self.readings[:] = 0


class ThermalForecaster:
    """The forecast of `joints` (servos of `model`), fed one `TelemetryRecord` at a time.

    Args:
        model: the servo model (nominal or from a calibrated-model file) whose network is forecast.
        joints: the telemetry's joints, in order; each must be a servo of `model`.
        limit_c: the limit per joint (or one for all) [°C].
        config: timing and windows (`ForecastConfig`; `limit_c` and `model` there are resolved by the caller).
        prior, noise: the estimator's prior and noise model.
        sensitivity_noise: what the current-rise filter assumes (`lerobot_tear.health.sensitivity`).
        ambient_c: room temperature; None: `config.ambient_c`, else 25 °C.
        supply_v: voltage to assume for joints whose voltage is not measured (an imported log's stated
            supply); None: such joints have no forecast.
    """

    def __init__(
        self,
        model: ServoModel,
        joints: Sequence[str],
        *,
        limit_c: float | Sequence[float] | np.ndarray,
        config: ForecastConfig | None = None,
        prior: ThermalPrior | None = None,
        noise: NoiseModel | None = None,
        sensitivity_noise: SensitivityNoise | None = None,
        ambient_c: float | None = None,
        supply_v: float | None = None,
    ) -> None:
        self.joints = tuple(joints)
        unknown = [joint for joint in self.joints if joint not in model.servo_names]
        if unknown:
            raise ValueError(f"joints {unknown} are not servos of the model ({', '.join(model.servo_names)})")
        if not model.thermal_network().cooled:
            raise ValueError("the servo model's case does not exchange heat with the room (thermal_rc is off): "
                             "there is no heating to forecast; switch thermal_rc on")  # fmt: skip
        self.config = config or ForecastConfig()
        self.prior = prior or ThermalPrior()
        self.model = model
        self.limit_c = np.broadcast_to(np.asarray(limit_c, dtype=float), (len(self.joints),)).copy()
        self.ambient_c = float(ambient_c if ambient_c is not None else self.config.ambient_c or DEFAULT_AMBIENT_C)
        self.supply_v = supply_v
        self.members = members(model, self.joints, self.prior)
        self.estimator = ThermalEstimator(model, self.joints, self.members, self.prior, noise or NoiseModel())
        self.sensitivity = CurrentSensitivity(len(self.joints), sensitivity_noise or SensitivityNoise())
        self._forecast_model = member_bank(model, self.joints, self.members, repeats=len(SIGMA_WEIGHTS))
        self._joint_model = copy_servos(model, self.joints, self.joints)  # the electrical fallback, per joint
        n = len(self.joints)
        self._interval = _Interval(n)
        self._last_time: float | None = None
        self._interval_start: float | None = None
        self._held_current_sq = np.full(n, np.nan)
        self._held_voltage = np.full(n, np.nan)
        self._last_valid = np.full(n, -np.inf)
        self._history_s = np.zeros(n)
        self._latest = HealthForecast.none(math.nan, self.joints, np.full(n, WARMING_UP), self.limit_c)

    @property
    def latest(self) -> HealthForecast:
        return self._latest

    # --- per tick --------------------------------------------------------------------------------------------
    def update(self, record: TelemetryRecord, *, stale: np.ndarray | None = None) -> HealthForecast:
        """Take one tick's telemetry; returns the latest forecast, masked where this tick's telemetry is not
        usable. `stale` [n_joints] marks joints the caller knows to be old (e.g. the rectifier's fault)."""
        if record.joints != self.joints:
            raise ValueError(f"record is for joints {record.joints}, the forecast for {self.joints}")
        t = float(record.timestamp)
        n = len(self.joints)
        status = self._tick_status(record, stale)
        usable = status == OK
        if not math.isfinite(t):
            return self._latest.masked(np.full(n, STALE))
        if self._last_time is not None and t < self._last_time:
            self._restart_clock()
        if self._last_time is not None:
            dt = t - self._last_time
            held = np.isfinite(self._held_current_sq) & (t - self._last_valid <= self.config.max_gap_s)
            fresh = np.where(held, np.clip(self.config.max_age_s - (self._last_time - self._last_valid), 0.0, dt), 0.0)
            self._interval.current_sq_s += np.where(held, self._held_current_sq * dt, 0.0)
            self._interval.fresh_current_sq_s += np.where(held, self._held_current_sq * fresh, 0.0)
            self._interval.fresh_s += fresh
            self._interval.voltage_s += np.where(held, self._held_voltage * dt, 0.0)
            self._interval.seconds += np.where(held, dt, 0.0)
            self._history_s += np.where(held & self.estimator.started, dt, 0.0)
        current_sq, voltage = self._load(record)
        self._held_current_sq = np.where(usable, current_sq, self._held_current_sq)
        self._held_voltage = np.where(usable, voltage, self._held_voltage)
        gap = usable & (t - self._last_valid > self.config.max_gap_s)
        if gap.any():  # first reading, or back after a long gap: the temperature estimate starts over
            self.estimator.start(gap, np.asarray(record.temperature, dtype=float))
            self.sensitivity.new_level(gap)
            self._history_s[gap] = 0.0
        self._interval.reading_sum += np.where(usable, record.temperature, 0.0)
        self._interval.readings += usable
        self._last_valid = np.where(usable, t, self._last_valid)
        self._last_time = t
        if self._interval_start is None:
            self._interval_start = t
        if t - self._interval_start >= self.config.update_interval_s:
            self._step(t - self._interval_start, t)
            self._interval_start = t
        age = t - self._last_valid
        status = np.where(~usable & (status == OK), STALE, status)
        status = np.where(usable & (age > self.config.max_age_s), STALE, status)
        with np.errstate(invalid="ignore"):
            there = usable & (self._latest.status == OK) & (np.asarray(record.temperature, dtype=float) >= self.limit_c)
        return self._latest.reached(there).masked(status)

    def _tick_status(self, record: TelemetryRecord, stale: np.ndarray | None) -> np.ndarray:
        """OK, or why this tick's reading of each joint cannot be used."""
        channels = {"temperature": record.temperature, "current": record.current, "load": record.load}
        if self.supply_v is None:
            channels["voltage"] = record.voltage
        status = np.full(len(self.joints), OK)
        for name, values in channels.items():
            values = np.asarray(values, dtype=float)
            low, high, _ = PLAUSIBLE_RANGES[name]
            with np.errstate(invalid="ignore"):
                status = np.where((status == OK) & ~np.isfinite(values), MISSING, status)
                status = np.where((status == OK) & ((values < low) | (values > high)), OUT_OF_RANGE, status)
        if stale is not None:
            status = np.where((status == OK) & np.asarray(stale, dtype=bool), STALE, status)
        return status

    def _load(self, record: TelemetryRecord) -> tuple[np.ndarray, np.ndarray]:
        """Motor current squared [A²] and supply voltage [V] of this tick, per joint."""
        voltage = np.asarray(record.voltage, dtype=float)
        if self.supply_v is not None:
            voltage = np.where(np.isfinite(voltage), voltage, self.supply_v)
        case = np.asarray(record.temperature, dtype=float)
        estimate = self._winding_estimate()
        winding = np.where(self.estimator.started & np.isfinite(estimate), estimate, case)
        velocity = np.nan_to_num(np.radians(np.asarray(record.velocity, dtype=float)))
        duty = duty_from_load(np.asarray(record.load, dtype=float))
        predicted = predicted_sensed_current_a(self._joint_model, duty, voltage, velocity, winding, case)
        current = motor_current_a(duty, np.asarray(record.current, dtype=float), np.nan_to_num(predicted))
        return current**2, voltage

    def _restart_clock(self) -> None:
        """Time went backwards (a new episode on its own clock): the gap is unknown, so estimates restart."""
        self._last_time = None
        self._interval_start = None
        self._interval.clear()
        self._last_valid[:] = -np.inf
        self._held_current_sq[:] = np.nan

    # --- every update_interval_s -----------------------------------------------------------------------------
    def _step(self, dt: float, t: float) -> None:
        interval = self._interval
        covered = interval.seconds > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            voltage = np.where(covered, interval.voltage_s / interval.seconds, np.nan)
            reading = interval.reading_sum / interval.readings
            measured_sq = np.where(interval.fresh_s > 0, interval.fresh_current_sq_s / interval.fresh_s, 0.0)
        running = self.estimator.started & covered
        read = running & (interval.readings > 0)
        self._learn_sensitivity(dt, read & (interval.fresh_s > 0), measured_sq)
        self.estimator.predict(dt, running, self._interval_heat_current_sq(), np.nan_to_num(voltage), self.ambient_c)
        self.estimator.observe(read, np.nan_to_num(reading))
        interval.clear()
        ready = running & (self._history_s >= self.config.min_history_s)
        status = np.where(ready, OK, WARMING_UP)
        self._latest = self._forecast(t, ready, voltage).masked(status)

    def _interval_heat_current_sq(self) -> np.ndarray:
        """[n_joints] the mean i² [A²] that heated each joint over the interval: measured while a fresh reading
        covers it, the current filter's present current across the rest (one held reading would carry its
        ~23 % scatter over the whole gap); the held reading where the filter does not track the joint."""
        interval = self._interval
        present, _ = self.sensitivity.present(self._winding_estimate())
        gap_sq = np.where(np.isfinite(present), present**2, np.nan)
        with np.errstate(invalid="ignore", divide="ignore"):
            held_sq = interval.current_sq_s - interval.fresh_current_sq_s
            gap = np.where(np.isfinite(gap_sq), gap_sq * (interval.seconds - interval.fresh_s), held_sq)
            return np.where(interval.seconds > 0, (interval.fresh_current_sq_s + gap) / interval.seconds, 0.0)

    def _winding_estimate(self) -> np.ndarray:
        """[n_joints] posterior mean of the winding temperature (NaN before a joint starts)."""
        with np.errstate(invalid="ignore"):
            return (self.estimator.weights() * self.estimator.mean[..., 0]).sum(axis=1)

    def _learn_sensitivity(self, dt: float, joints: np.ndarray, current_sq: np.ndarray) -> None:
        """Fold the interval's rms current against the winding temperature into the current-rise filter; a
        joint starts at the servo model's held-torque rise (kt_derating) at its present temperature."""
        winding = self._winding_estimate()
        known = joints & np.isfinite(winding)
        fresh = known & ~self.sensitivity.started
        if fresh.any():
            prior = held_torque_current_per_k(self._joint_model, np.where(known, winding, 25.0))
            self.sensitivity.start(fresh, winding, prior, self.prior.current_per_k_sd)
        self.sensitivity.update(dt, known, winding, np.sqrt(current_sq))

    def _forecast(self, t: float, ready: np.ndarray, voltage_v: np.ndarray) -> HealthForecast:
        if not ready.any():
            return HealthForecast.none(t, self.joints, np.full(len(self.joints), WARMING_UP), self.limit_c)
        est = self.estimator
        n, m = est.shape
        load, load_sd = self._present_load()
        mean, cov = est.mean, est.cov
        per_k = np.nan_to_num(self.sensitivity.per_k)
        load_cov = np.zeros((n, 2, 2))
        load_cov[:, 0, 0], load_cov[:, 1, 1] = load_sd**2, np.nan_to_num(self.sensitivity.per_k_sd) ** 2
        # sigma points of (k, b, load, current rise) per member: centre, then ± SIGMA_SCALE along each
        # Cholesky column
        d = SIGMA_DIMENSIONS
        spread = np.zeros((n, m, d, d))
        spread[..., :2, :2] = cov[..., 2:, 2:]
        spread[..., 2:, 2:] = load_cov[:, None]
        factor = np.linalg.cholesky(spread + 1e-12 * np.eye(d))
        external = np.broadcast_to(np.stack([load, per_k], axis=-1)[:, None, :], (n, m, 2))
        centre = np.concatenate([mean[..., 2:], external], axis=-1)
        offsets = SIGMA_SCALE * np.swapaxes(factor, -1, -2)  # rows: the columns of the factor
        points = np.concatenate([centre[..., None, :], centre[..., None, :] + offsets, centre[..., None, :] - offsets], axis=-2)
        gain, offset, level, rise = (np.nan_to_num(points[..., i]) for i in range(d))  # [n, m, 2d + 1]
        repeat = (slice(None), slice(None), None)
        result = forecast(
            self._forecast_model,
            motor_current_a=np.sqrt(np.maximum(gain, 0.0) * np.maximum(level, 0.0)).ravel(),
            voltage_v=np.broadcast_to(np.nan_to_num(voltage_v)[:, None, None], gain.shape).ravel(),
            case_c=np.broadcast_to(np.nan_to_num(mean[..., 1])[repeat], gain.shape).ravel(),
            winding_c=np.broadcast_to(np.nan_to_num(mean[..., 0])[repeat], gain.shape).ravel(),
            ambient_c=(self.ambient_c + offset).ravel(),
            current_per_k=rise.ravel(),
            limit_c=np.broadcast_to(self.limit_c[:, None, None], gain.shape).ravel(),
            horizon_s=self.config.horizon_min * 60.0,
            path_s=np.array(PATH_LEADS_S),
        )
        weights = (est.weights()[..., None] * SIGMA_WEIGHTS).reshape(n, -1)
        seconds = result.seconds_to_limit.reshape(n, -1)
        steady = result.steady_case_c.reshape(n, -1)
        minutes = weighted_quantiles(seconds / 60.0, weights, QUANTILES)
        steady_q = weighted_quantiles(steady, weights, QUANTILES)
        paths = result.case_path_c.reshape(n, -1, len(PATH_LEADS_S))
        lead = np.stack([weighted_quantiles(paths[..., i], weights, (0.5,))[:, 0] for i in range(len(PATH_LEADS_S))], axis=-1)
        member_w = est.weights()
        tau = self.members.values["thermal_rc.c_case_j_per_k"] * self.members.values["thermal_rc.r_case_ambient_k_per_w"]
        return HealthForecast(
            timestamp=t,
            joints=self.joints,
            status=np.where(ready, OK, WARMING_UP),
            minutes_to_limit=minutes[:, 1],
            minutes_low=minutes[:, 0],
            minutes_high=minutes[:, 2],
            steady_c=steady_q[:, 1],
            steady_low_c=steady_q[:, 0],
            steady_high_c=steady_q[:, 2],
            reach_probability=(weights * np.isfinite(seconds)).sum(axis=1),
            limit_c=self.limit_c,
            case_c=(member_w * mean[..., 1]).sum(axis=1),
            heat_gain=(member_w * mean[..., 2]).sum(axis=1),
            time_constant_s=(member_w * tau).sum(axis=1),
            current_per_k=per_k,
            lead_c=lead,
        )

    def _present_load(self) -> tuple[np.ndarray, np.ndarray]:
        """The present motor current squared [A²] per joint and its standard deviation: the current filter's
        estimate at the filtered winding temperature (the last reading's where the filter does not track the
        joint: an idle servo, or one not read since a gap)."""
        present, log_sd = self.sensitivity.present(self._winding_estimate())
        tracked = np.isfinite(present)
        fallback = np.where(self._held_current_sq >= 0, self._held_current_sq, 0.0)
        load = np.where(tracked, present**2, fallback)
        return load, np.where(tracked, 2.0 * log_sd * load, 0.0)


def weighted_quantiles(values: np.ndarray, weights: np.ndarray, quantiles: Sequence[float]) -> np.ndarray:
    """Per row of `values` [n, s] (NaN ignored, ±inf allowed), the `quantiles` of the discrete distribution
    with `weights` [n, s]: the smallest value whose cumulative weight reaches q. Returns [n, len(quantiles)]."""
    weights = np.where(np.isnan(values), 0.0, weights)
    order = np.argsort(np.where(np.isnan(values), np.inf, values), axis=1, kind="stable")
    sorted_values = np.take_along_axis(values, order, axis=1)
    cumulative = np.cumsum(np.take_along_axis(weights, order, axis=1), axis=1)
    total = cumulative[:, -1:]
    out = np.full((values.shape[0], len(quantiles)), np.nan)
    for k, q in enumerate(quantiles):
        index = np.argmax(cumulative >= q * total - 1e-12, axis=1)
        out[:, k] = np.where(total[:, 0] > 0, sorted_values[np.arange(values.shape[0]), index], np.nan)
    return out
