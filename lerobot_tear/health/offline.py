"""The forecast replayed over a recorded or imported log: what it predicted at each moment, against what happened.

    result = forecast_log(checked, model, limit_c=65.0)
    for trace in result.traces:            # one per episode and joint that could be forecast
        trace.predicted_crossing_s          # [rows] when the limit was predicted to be reached (s on the log's clock)
        trace.actual_crossing_s             # when the reading first reached it (inf: never)
    result.unforecastable                   # joint -> why it cannot be forecast (from the data-quality report)

Rows are fed to one `ThermalForecaster` in order, as the live loop would; an episode whose clock starts
over is a separate run (an imported log's runs, hours apart) and gets a fresh forecaster, otherwise the
estimate carries on (a session's episodes follow each other on one clock).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from lerobot_tear.health.config import ForecastConfig
from lerobot_tear.health.estimator import NoiseModel
from lerobot_tear.health.forecaster import OK, HealthForecast, ThermalForecaster
from lerobot_tear.health.prior import ThermalPrior
from lerobot_tear.servo.model import ServoModel
from lerobot_tear.telemetry.external import CheckedLog
from lerobot_tear.telemetry.quality import FindingKind

NEEDED_CHANNELS = ("temperature", "current", "load")
"""What the forecast reads of each joint: the case temperature it predicts, and the motor current
(Present_Current over the duty) that heats it. Voltage only sets the small idle heat."""


class CannotForecast(ValueError):
    """No joint of a log can be forecast; the message says why for each."""


@dataclass(frozen=True)
class JointTrace:
    """The forecasts of one joint over one episode, row by row (`[rows]` arrays)."""

    episode: int
    label: str
    joint: str
    time_s: np.ndarray
    temperature_c: np.ndarray
    status: np.ndarray
    """Index into `FORECAST_STATES` per row (0: a forecast)."""
    predicted_crossing_s: np.ndarray
    """When the limit was predicted to be reached, on the log's clock: time + minutes to limit (inf: not reached)."""
    crossing_low_s: np.ndarray
    crossing_high_s: np.ndarray
    steady_c: np.ndarray
    steady_low_c: np.ndarray
    steady_high_c: np.ndarray
    limit_c: float
    actual_crossing_s: float
    """The first reading at or above the limit (inf: never in this episode)."""
    lead_s: tuple[float, ...] = ()
    lead_c: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    """[rows, len(lead_s)] where the forecast of each row put the case `lead_s` seconds on [°C]."""

    @property
    def start_s(self) -> float:
        return float(self.time_s[0])

    def at(self, seconds_in: float) -> int | None:
        """The row of the last forecast made from the first `seconds_in` seconds of the episode (None: none)."""
        rows = np.flatnonzero((self.time_s - self.start_s <= seconds_in + 1e-9) & (self.status == OK))
        return int(rows[-1]) if rows.size else None

    def error_minutes(self) -> np.ndarray:
        """Predicted minus actual crossing [min] per row: NaN without a forecast, 0 where both say "never"."""
        predicted, actual = self.predicted_crossing_s, self.actual_crossing_s
        with np.errstate(invalid="ignore"):
            error = np.where(np.isinf(predicted) & math.isinf(actual), 0.0, (predicted - actual) / 60.0)
        return np.where(self.status == OK, error, np.nan)


@dataclass(frozen=True)
class OfflineForecast:
    traces: tuple[JointTrace, ...]
    unforecastable: Mapping[str, tuple[str, ...]]
    """Joint → why it cannot be forecast in any episode (or in the episodes listed in the reason)."""
    notes: tuple[str, ...]
    """What the run assumed that the log does not say (e.g. a supply voltage the log does not measure)."""


def forecast_log(
    checked: CheckedLog,
    model: ServoModel,
    *,
    limit_c: float | None = None,
    config: ForecastConfig | None = None,
    prior: ThermalPrior | None = None,
    noise: NoiseModel | None = None,
    ambient_c: float | None = None,
    joints: Sequence[str] | None = None,
    progress: bool = False,
) -> OfflineForecast:
    """Forecast every joint of `checked.log` that its data support; `limit_c` defaults to the log's
    Max_Temperature_Limit (the quality report's limits: the variant's or the mapping's register)."""
    config = config or ForecastConfig()
    log, quality = checked.log, checked.quality
    limit = float(limit_c if limit_c is not None else config.limit_c if config.limit_c is not None
                  else quality.limits.max_temperature_c)  # fmt: skip
    wanted = tuple(joints or log.joints)
    unknown = [joint for joint in wanted if joint not in log.joints]
    if unknown:
        raise CannotForecast(f"joints {unknown} are not in the log (its joints: {', '.join(log.joints)})")
    notes: list[str] = []
    supply_v = None
    if any(quality.unusable_reasons(joint, "voltage") for joint in wanted):
        supply_v = log.metadata.supply_voltage_v
        if supply_v is not None:
            notes.append(f"voltage is not measured: the log's stated supply of {supply_v:g} V sets the idle heat")
    needed = NEEDED_CHANNELS if supply_v is not None else (*NEEDED_CHANNELS, "voltage")
    unforecastable: dict[str, tuple[str, ...]] = {}
    for joint in wanted:
        reasons = [reason for channel in needed for reason in quality.unusable_reasons(joint, channel)]
        if reasons:
            unforecastable[joint] = tuple(dict.fromkeys(reasons))
    usable = tuple(joint for joint in wanted if joint not in unforecastable)
    if not usable:
        raise CannotForecast("cannot forecast any joint of the log:\n" + _reasons_text(unforecastable))
    if ambient_c is None:
        ambient_c = config.ambient_c if config.ambient_c is not None else log.metadata.ambient_temperature_c
        if ambient_c is None:
            notes.append("the log does not say the room temperature: 25 °C assumed (its spread is learnt)")
    traces: list[JointTrace] = []
    constant: dict[str, list[str]] = {}
    forecaster: ThermalForecaster | None = None
    last_time = -math.inf
    episodes = list(log.episodes())
    bar = _progress(len(log), progress)
    for episode_log in episodes:
        episode = int(episode_log.frame["episode_index"].iloc[0])
        label = checked.episode_labels.get(episode, f"episode {episode}")
        times = episode_log.frame["timestamp"].to_numpy(dtype=float)
        if forecaster is None or times[0] < last_time:
            forecaster = ThermalForecaster(model, log.joints, limit_c=limit, config=config, prior=prior, noise=noise,
                                           ambient_c=ambient_c, supply_v=supply_v)  # fmt: skip
        last_time = times[-1]
        rows = [forecaster.update(record) for record in episode_log.records()]
        bar.update(len(rows))
        flat = [joint for joint in usable if _constant(quality, joint, episode)]
        for joint in flat:
            constant.setdefault(joint, []).append(label)
        for joint in usable:
            if joint in flat:
                continue
            traces.append(_trace(episode, label, joint, log.joints.index(joint), times, episode_log, rows, limit))
    bar.close()
    for joint, labels in constant.items():
        reason = (f"its temperature reads the same in every row of {', '.join(labels)}: a constant temperature "
                  "says nothing about heating")  # fmt: skip
        if len(labels) == len(episodes):
            unforecastable[joint] = (reason,)
        else:
            notes.append(f"{joint}: no forecast in {', '.join(labels)}: {reason.split(': ', 1)[1]}")
    if not traces:
        raise CannotForecast("cannot forecast any joint of the log:\n" + _reasons_text(unforecastable))
    return OfflineForecast(tuple(traces), unforecastable, tuple(notes))


def _trace(episode: int, label: str, joint: str, j: int, times: np.ndarray, episode_log, rows: list[HealthForecast],
           limit: float) -> JointTrace:  # fmt: skip
    minutes = np.array([r.minutes_to_limit[j] for r in rows])
    low = np.array([r.minutes_low[j] for r in rows])
    high = np.array([r.minutes_high[j] for r in rows])
    temperature = episode_log.channel("temperature")[:, j]
    with np.errstate(invalid="ignore"):
        reached = np.flatnonzero(temperature >= limit)
    return JointTrace(
        episode=episode,
        label=label,
        joint=joint,
        time_s=times,
        temperature_c=temperature,
        status=np.array([r.status[j] for r in rows]),
        predicted_crossing_s=times + 60.0 * minutes,
        crossing_low_s=times + 60.0 * low,
        crossing_high_s=times + 60.0 * high,
        steady_c=np.array([r.steady_c[j] for r in rows]),
        steady_low_c=np.array([r.steady_low_c[j] for r in rows]),
        steady_high_c=np.array([r.steady_high_c[j] for r in rows]),
        limit_c=limit,
        actual_crossing_s=float(times[reached[0]]) if reached.size else math.inf,
        lead_s=rows[0].lead_s,
        lead_c=np.array([r.lead_c[j] for r in rows]),
    )


def _constant(quality, joint: str, episode: int) -> bool:
    return bool(quality.findings_about(joint, "temperature", episode=episode, kinds={FindingKind.CONSTANT}))


def _reasons_text(reasons: Mapping[str, Sequence[str]]) -> str:
    return "\n".join(
        f"  {joint}: cannot forecast because {'; '.join(reason.removeprefix(f'{joint}: ') for reason in why)}"
        for joint, why in reasons.items()
    )


def _progress(total: int, enabled: bool):
    from tqdm import tqdm

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return tqdm(total=total, desc="forecast", unit="row", disable=not enabled, mininterval=0.5)

