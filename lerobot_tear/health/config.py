"""The forecast's settings: one dataclass for the TeAR robots (`--robot.forecast.*`) and `lerobot-tear forecast`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

MIN_UPDATE_INTERVAL_S = 0.5


@dataclass
class ForecastConfig:
    """When and how the actuator-health forecast runs (docs/health.md)."""

    enabled: bool = False
    """Run the forecast (the TeAR robots' opt-in; `lerobot-tear forecast` always runs it)."""
    limit_c: float | None = None
    """Temperature ceiling [°C] to forecast against; None: each servo's Max_Temperature_Limit from its control
    table (70 °C by default), where the firmware cuts torque."""
    warn_minutes: float = 5.0
    """Print one console line when a joint is predicted to reach the limit within this many minutes."""
    warn_interval_s: float = 60.0
    """At most one such line per this many seconds (of the telemetry's clock)."""
    model: Path | None = None
    """Calibrated-model file with the thermal parameters (and their intervals); None: the variant's nominal ones."""
    ambient_c: float | None = None
    """Room temperature [°C]; None: the log's or the twin's, else 25 °C."""
    observe: bool = False
    """TeAR robots: also report `<joint>.minutes_to_limit` and `<joint>.t_steady` as observation features
    (off by default, so recorded datasets keep their shape)."""
    update_interval_s: float = 2.0
    """Seconds between filter updates (and new forecasts); ticks in between only accumulate the load."""
    min_history_s: float = 60.0
    """Telemetry a joint needs before its first forecast."""
    max_age_s: float = 5.0
    """A joint whose last usable reading is older than this has no forecast (stale)."""
    max_gap_s: float = 120.0
    """A gap in a joint's telemetry longer than this restarts its temperature estimate."""
    horizon_min: float = 24 * 60.0
    """Crossings later than this count as "not reached"."""

    def __post_init__(self) -> None:
        if self.model is not None:
            self.model = Path(self.model)
        checks = {
            "warn_minutes": (self.warn_minutes, 0.0),
            "warn_interval_s": (self.warn_interval_s, 0.0),
            "update_interval_s": (self.update_interval_s, MIN_UPDATE_INTERVAL_S),
            "min_history_s": (self.min_history_s, 0.0),
            "max_age_s": (self.max_age_s, 0.0),
            "max_gap_s": (self.max_gap_s, 0.0),
            "horizon_min": (self.horizon_min, 0.0),
        }
        for name, (value, low) in checks.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < low:
                raise ValueError(f"forecast.{name} must be a finite number of at least {low:g}, got {value!r}")
        for name in ("limit_c", "ambient_c"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not math.isfinite(value) or not -20.0 <= value <= 120.0):
                raise ValueError(f"forecast.{name} must be a temperature from -20 to 120 °C, got {value!r}")
