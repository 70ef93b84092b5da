"""The forecast inside the control loop: a `TickHook` that adds each joint's forecast to every tick.

    hook = ForecastHook.for_arm(ForecastConfig(enabled=True), servo_variant="sts3215_c018")
    step = ControlStep(driver, hooks=[hook], sinks=[TelemetryLogSink(path, meta, extra_channels=LOGGED)])

Every tick the hook feeds the tick's telemetry to a `ThermalForecaster` (cheap: the load is accumulated; the
filter and the closed-form forecast run once per `update_interval_s`) and returns the per-joint channels

    minutes_to_limit   median minutes until the case reaches the limit (inf: not reached; NaN: no forecast)
    t_steady           median steady-state case temperature at the present load [°C] (NaN: no forecast)
    forecast_status    index into `FORECAST_STATES` (0: a forecast; else why not: warming_up, missing, ...)
    forecast_c         the case temperature forecast `PATH_LEADS_S[0]` (5 min) on [°C], for Rerun
    limit_c            the limit forecast against [°C], for Rerun

The telemetry log keeps `LOGGED_CHANNELS` (a replay of it draws what the live view drew); Rerun draws `forecast_c` and `limit_c` in the per-joint
actuator-health views (`lerobot_tear.viz.entities.HEALTH_EXTRAS`). When a joint is predicted to reach the
limit within `warn_minutes`, one console line says so, at most once per `warn_interval_s` (on the
telemetry's clock). A forecast that raises is reported once and switched off: the hook never stops the loop.

Never slowing the loop: with `background=True` (what the TeAR robots use) the control thread only queues
the tick's telemetry (a deque append); one worker thread feeds the forecaster in order and publishes each
result, and a tick's channels are the latest published forecast (of that tick's telemetry or one a few
ticks older). The filter update every `update_interval_s` (tens of ms on a loaded machine) then never lands
inside a tick. If the worker falls `QUEUE_S` behind, the oldest readings are dropped (the forecaster treats
that as a gap) and the joints show "stale" rather than an old forecast. `close()` stops the worker. With
`background=False` every tick is forecast in the caller's thread (tests, offline runs: deterministic).
Costs: benchmarks/bench_forecast.py.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Final

import numpy as np

from lerobot_tear.control.tick import ControlTick
from lerobot_tear.drivers.base import ArmDriver
from lerobot_tear.health.config import ForecastConfig
from lerobot_tear.health.forecaster import FORECAST_STATES, STALE, HealthForecast, ThermalForecaster
from lerobot_tear.servo.model import ServoModel

logger = logging.getLogger(__name__)
MAX_TEMPERATURE_LIMIT_RANGE_C: Final = 100.0
"""The highest Max_Temperature_Limit the STS3215 accepts (memory table: 0–100 °C)."""

LOGGED_CHANNELS: Final = ("minutes_to_limit", "t_steady", "forecast_status", "forecast_c", "limit_c")
"""The forecast's column groups in the telemetry log: `<joint>.minutes_to_limit`, `<joint>.t_steady`,
`<joint>.forecast_status`, and what Rerun draws (`forecast_c`, `limit_c`), so that `lerobot-tear replay`
draws the forecast path and the limit line as the live view did."""
OBSERVED_CHANNELS: Final = ("minutes_to_limit", "t_steady")
"""What `--robot.forecast.observe=true` adds to the observation, as `<joint>.<channel>`."""
RERUN_CHANNELS: Final = ("forecast_c", "limit_c")
QUEUE_S: Final = 10.0
"""Seconds of telemetry the background worker may fall behind before the oldest readings are dropped."""


class ForecastHook:
    """Adds the forecast of every joint to each control tick and warns before a joint reaches its limit.

    Args:
        model: the servo model whose thermal network is forecast (nominal or calibrated).
        joints: the arm's joints, in the telemetry's order.
        config: the robot's `--robot.forecast.*`.
        limit_c: the limit [°C] (per joint or one for all): `config.limit_c`, else the servos'
            Max_Temperature_Limit.
        ambient_c: room temperature when known (the twin's); else `config.ambient_c`, else 25 °C.
        background: forecast in a worker thread (see the module docstring); call `close()` when done.
    """

    def __init__(
        self,
        model: ServoModel,
        joints: Sequence[str],
        config: ForecastConfig,
        *,
        limit_c: float | Sequence[float],
        ambient_c: float | None = None,
        background: bool = False,
    ) -> None:
        self.config = config
        self.joints = tuple(joints)
        ambient = config.ambient_c if config.ambient_c is not None else ambient_c
        self.forecaster = ThermalForecaster(model, self.joints, limit_c=limit_c, config=config, ambient_c=ambient)
        self.latest: HealthForecast = self.forecaster.latest
        self.failed: Exception | None = None
        self._last_warning_s = -math.inf
        nan = np.full(len(self.joints), np.nan)
        self._blank = {"minutes_to_limit": nan, "t_steady": nan, "forecast_c": nan,
                       "limit_c": self.forecaster.limit_c.copy(),
                       "forecast_status": np.full(len(self.joints), float(FORECAST_STATES.index("missing")))}  # fmt: skip
        self._processed_s = -math.inf
        """Timestamp of the latest telemetry the forecaster has taken."""
        self._queue: deque = deque()
        self._wake = threading.Condition()
        self._closed = False
        self._worker: threading.Thread | None = None
        if background:
            self._worker = threading.Thread(target=self._work, name="thermal-forecast", daemon=True)
            self._worker.start()

    @classmethod
    def for_arm(
        cls,
        config: ForecastConfig,
        servo_variant: str,
        joints: Sequence[str] | None = None,
        *,
        ambient_c: float | None = None,
        background: bool = False,
        driver: ArmDriver | None = None,
    ) -> ForecastHook:
        """The hook a TeAR robot builds: the model from `config.model` (or the nominal `servo_variant`), the
        limit from `config.limit_c`, else each servo's Max_Temperature_Limit read over `driver`
        (`control_table_limits_c`), else the variant's register default."""
        from lerobot_tear.servo.calibrated import build_servo_model
        from lerobot_tear.so101 import JOINTS
        from lerobot_tear.telemetry.quality import ServoLimits

        joints = tuple(joints or JOINTS)
        model = build_servo_model(servo_variant, model_file=config.model)
        default = ServoLimits.for_arm(servo_variant).max_temperature_c
        if config.limit_c is not None:
            limit: float | np.ndarray = config.limit_c
        elif driver is not None:
            limit = control_table_limits_c(driver, joints, default)
        else:
            limit = default
        return cls(model, joints, config, limit_c=limit, ambient_c=ambient_c, background=background)

    def __call__(self, tick: ControlTick) -> Mapping[str, np.ndarray]:
        if self.failed is not None:
            return self._blank
        stale = np.asarray(tick.fault) != 0
        if self._worker is None:
            self._forecast(tick.record, stale)
        else:
            with self._wake:
                self._queue.append((tick.record, stale))
                self._wake.notify()
        latest = self.latest
        if self.failed is not None:
            return self._blank
        if math.isfinite(self._processed_s) and tick.timestamp - self._processed_s > QUEUE_S:
            latest = latest.masked(np.full(len(self.joints), STALE))  # the worker is that far behind
        self._warn(latest, float(tick.timestamp))
        return self.channels(latest)

    def close(self) -> None:
        """Stop the worker thread (after the readings it has queued); idempotent."""
        with self._wake:
            self._closed = True
            self._wake.notify()
        if self._worker is not None:
            self._worker.join(timeout=5.0)
            self._worker = None

    def _forecast(self, record, stale: np.ndarray) -> None:
        try:
            self.latest = self.forecaster.update(record, stale=stale)
            self._processed_s = float(record.timestamp)
        except Exception as error:  # a forecast must never stop the arm: report it once and go on without it
            self.failed = error
            logger.error("The actuator-health forecast failed and is switched off for this session: %s", error,
                         exc_info=error)  # fmt: skip

    def _work(self) -> None:
        while True:
            with self._wake:
                while not self._queue and not self._closed:
                    self._wake.wait()
                if not self._queue:
                    return
                record, stale = self._queue.popleft()
                behind = self._queue[-1][0].timestamp - record.timestamp if self._queue else 0.0
                while self._queue and behind > QUEUE_S:  # too far behind: drop the oldest (a gap)
                    record, stale = self._queue.popleft()
                    behind = self._queue[-1][0].timestamp - record.timestamp if self._queue else 0.0
            if self.failed is None:
                self._forecast(record, stale)

    @staticmethod
    def channels(forecast: HealthForecast) -> dict[str, np.ndarray]:
        """The per-joint channels of one forecast (see the module docstring)."""
        return {
            "minutes_to_limit": forecast.minutes_to_limit,
            "t_steady": forecast.steady_c,
            "forecast_status": forecast.status.astype(float),
            "forecast_c": forecast.lead_c[:, 0],
            "limit_c": forecast.limit_c,
        }

    def observation(self) -> dict[str, float]:
        """`<joint>.minutes_to_limit` and `<joint>.t_steady` of the latest forecast (NaN: no forecast; inf:
        not reached)."""
        values = self.channels(self.latest)
        return {f"{joint}.{name}": float(values[name][j]) for name in OBSERVED_CHANNELS for j, joint in enumerate(self.joints)}

    def _warn(self, forecast: HealthForecast, now_s: float) -> None:
        soon = forecast.within(self.config.warn_minutes)
        if not soon.any() or now_s - self._last_warning_s < self.config.warn_interval_s:
            return
        self._last_warning_s = now_s
        logger.warning(warning_line(forecast, soon))


def control_table_limits_c(driver: ArmDriver, joints: Sequence[str], default_c: float) -> np.ndarray:
    """Each joint's Max_Temperature_Limit [°C] as its servo's control table holds it (read over `driver`),
    where the firmware cuts torque; `default_c` (logged as a notice) for a servo that does not answer or
    holds a value outside the register's 0–100 °C range (STS3215 memory table)."""
    try:
        values = driver.read_register("Max_Temperature_Limit")
    except (ConnectionError, NotImplementedError) as error:
        logger.warning("Thermal forecast: could not read Max_Temperature_Limit over the bus (%s); forecasting "
                       "against the variant's default %g °C. Give --robot.forecast.limit_c to be sure.", error, default_c)  # fmt: skip
        return np.full(len(joints), float(default_c))
    limits = np.array([float(values.get(joint, math.nan)) for joint in joints])
    bad = ~((limits > 0.0) & (limits <= MAX_TEMPERATURE_LIMIT_RANGE_C))
    if bad.any():
        named = ", ".join(f"{joint} ({values.get(joint, 'no answer')})" for joint, b in zip(joints, bad) if b)
        logger.warning("Thermal forecast: Max_Temperature_Limit of %s is not a limit (0-100 °C); forecasting them "
                       "against the variant's default %g °C.", named, default_c)  # fmt: skip
    return np.where(bad, float(default_c), limits)


def warning_line(forecast: HealthForecast, joints: np.ndarray) -> str:
    """One console line naming every joint of the mask `joints` and when it is predicted to reach its limit."""
    parts = []
    for j in np.flatnonzero(joints):
        minutes, low, high = forecast.minutes_to_limit[j], forecast.minutes_low[j], forecast.minutes_high[j]
        late = f"{high:.1f}" if math.isfinite(high) else "never"
        when = "is at" if minutes <= 0 else f"is predicted to reach in {minutes:.1f} min ({low:.1f}-{late})"
        parts.append(f"{forecast.joints[j]} {when} its {forecast.limit_c[j]:g} °C limit "
                     f"(now {forecast.case_c[j]:.1f} °C, settling at {forecast.steady_c[j]:.1f} °C)")  # fmt: skip
    return "Thermal forecast: " + "; ".join(parts) + ": lighten its load or let it cool"
