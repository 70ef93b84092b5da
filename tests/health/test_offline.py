"""The forecast over recorded and imported logs: what it can forecast, what it refuses and why."""

import math
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lerobot_tear.health.offline import CannotForecast, forecast_log
from lerobot_tear.servo.model import ServoModel
from lerobot_tear.telemetry.external import CheckedLog, read_checked_log
from lerobot_tear.telemetry.quality import assess_quality

SWEEP = Path(__file__).resolve().parents[2] / "data/so101_load_sweep/so101_load_sweep_100_500_800g.csv"


@pytest.fixture(scope="module")
def sweep() -> CheckedLog:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_checked_log(SWEEP, "so101_load_sweep", arm="right")


@pytest.fixture(scope="module")
def sweep_forecast(sweep):
    return forecast_log(sweep, ServoModel("sts3215_c018"), limit_c=65.0)


def test_the_load_sweep_is_forecast_for_its_one_recorded_joint_in_every_run(sweep_forecast):
    assert [(t.label, t.joint) for t in sweep_forecast.traces] == [
        ("load_g=100", "shoulder_lift"), ("load_g=500", "shoulder_lift"), ("load_g=800", "shoulder_lift")]  # fmt: skip
    assert set(sweep_forecast.unforecastable) == {"shoulder_pan", "elbow_flex", "wrist_flex", "wrist_roll", "gripper"}
    assert "no reading in any row" in sweep_forecast.unforecastable["gripper"][0]
    assert any("stated supply of 12 V" in note for note in sweep_forecast.notes)  # the sweep logs no voltage


def test_the_actual_crossing_is_the_first_reading_at_the_limit(sweep_forecast):
    raw = pd.read_csv(SWEEP)
    loaded = raw[(raw.load_g == 800) & (raw.motor == "right_shoulder_lift")]
    first = loaded.elapsed_s[loaded.temp_c >= 65].min()
    (trace,) = [t for t in sweep_forecast.traces if t.label == "load_g=800"]
    assert trace.actual_crossing_s == pytest.approx(first)
    assert math.isinf(sweep_forecast.traces[0].actual_crossing_s)  # 100 g: never
    assert (trace.status[trace.time_s < 55.0] != 0).all()  # warming up for the first minute


def test_each_row_keeps_where_its_forecast_put_the_case_five_and_fifteen_minutes_on(sweep_forecast):
    # A regression guard, not a validation: the nominal variant's C_case was fitted to the 800 g run's heating.
    (trace,) = [t for t in sweep_forecast.traces if t.label == "load_g=800"]
    assert trace.lead_s == (300.0, 900.0) and trace.lead_c.shape == (len(trace.time_s), 2)
    t = trace.time_s - trace.start_s
    made = (trace.status == 0) & (t >= 600.0) & (t <= 1200.0)
    read = np.isfinite(trace.temperature_c)
    later = np.interp(t[made] + 300.0, t[read], trace.temperature_c[read])
    assert np.abs(trace.lead_c[made, 0] - later).mean() < 1.0  # the readings step by 1 °C


def test_a_log_without_current_cannot_be_forecast_and_says_why(sweep):
    frame = sweep.log.frame.copy()
    frame[[c for c in frame.columns if c.endswith(".current")]] = np.nan
    log = type(sweep.log)(frame, sweep.log.metadata, sweep.log.joints)
    with pytest.raises(CannotForecast, match=r"shoulder_lift: cannot forecast because current: no reading"):
        forecast_log(CheckedLog(log, assess_quality(log)), ServoModel("sts3215_c018"), limit_c=65.0)


def test_a_log_whose_temperature_never_changes_cannot_be_forecast_and_says_why(sweep):
    frame = sweep.log.frame.copy()
    frame["shoulder_lift.temperature"] = np.where(frame["shoulder_lift.temperature"].notna(), 36.0, np.nan)
    log = type(sweep.log)(frame, sweep.log.metadata, sweep.log.joints)
    with pytest.raises(CannotForecast, match="reads the same in every row"):
        forecast_log(CheckedLog(log, assess_quality(log)), ServoModel("sts3215_c018"), limit_c=65.0)
