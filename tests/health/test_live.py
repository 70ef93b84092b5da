"""The forecast inside the control loop: the per-joint channels it adds to every tick, the console warning,
no forecast for a joint whose telemetry is unusable, a forecast that fails never stopping the arm, and the
TeAR robots' `--robot.forecast.*` (log columns, opt-in observation features)."""

import logging
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from lerobot_tear.control.tick import ControlTick
from lerobot_tear.health.config import ForecastConfig
from lerobot_tear.health.forecaster import FORECAST_STATES, OK
from lerobot_tear.health.live import LOGGED_CHANNELS, RERUN_CHANNELS, ForecastHook

from . import AMBIENT, crossing_s, one_node_model

JOINTS = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper")


def hook(background=False, **settings) -> ForecastHook:
    config = ForecastConfig(enabled=True, **settings)
    return ForecastHook(one_node_model(), JOINTS, config, limit_c=55.0, ambient_c=AMBIENT, background=background)


def ticks(records):
    zeros = np.zeros(len(JOINTS))
    return [ControlTick(0, k, r, zeros, zeros, zeros, np.zeros(len(JOINTS), dtype=np.uint8)) for k, r in enumerate(records)]


def test_every_tick_gets_the_forecast_channels_and_one_warning_per_interval(heating_hold, caplog):
    forecast = hook(warn_minutes=30.0, warn_interval_s=300.0)
    with caplog.at_level(logging.WARNING, logger="lerobot_tear.health.live"):
        channels = [forecast(tick) for tick in ticks(heating_hold)]
    assert all(set(c) == {*LOGGED_CHANNELS, *RERUN_CHANNELS} for c in channels)
    first = next(k for k, c in enumerate(channels) if c["forecast_status"][1] == OK)
    assert 60 <= first <= 65  # min_history_s of telemetry first
    assert np.isnan(channels[first - 1]["minutes_to_limit"]).all()
    assert channels[first - 1]["forecast_status"][1] == FORECAST_STATES.index("warming_up")
    # 55 °C is reached 27.3 min into the hold (closed form); at 20 min about 7.3 remain
    left = (crossing_s(35.0, 0.5, 55.0) - heating_hold[-1].timestamp) / 60.0
    assert channels[-1]["minutes_to_limit"][1] == pytest.approx(left, rel=0.15)
    assert channels[-1]["t_steady"][1] == pytest.approx(62.5, abs=1.5)
    assert channels[-1]["limit_c"][1] == 55.0
    assert 50.0 < channels[-1]["forecast_c"][1] < 62.5  # where the case will be 5 minutes on
    warnings = [r.getMessage() for r in caplog.records]
    assert 3 <= len(warnings) <= 5  # 19 minutes of "within 30 min", one line per 5 minutes at most
    assert warnings[0].startswith("Thermal forecast: shoulder_pan is predicted to reach in ")
    assert "shoulder_lift is predicted to reach in" in warnings[0] and "its 55 °C limit" in warnings[0]


def test_a_joint_whose_temperature_is_missing_or_out_of_range_has_no_forecast(heating_hold):
    forecast = hook()
    for tick in ticks(heating_hold[:300]):
        forecast(tick)
    bad = heating_hold[300].temperature.copy()
    bad[1], bad[2] = np.nan, 300.0
    channels = forecast(ticks([replace(heating_hold[300], temperature=bad)])[0])
    assert np.isnan(channels["minutes_to_limit"][1:3]).all() and np.isnan(channels["t_steady"][1:3]).all()
    assert [FORECAST_STATES[int(code)] for code in channels["forecast_status"][:3]] == ["ok", "missing", "out_of_range"]
    assert np.isfinite(channels["t_steady"][0])


def test_a_forecast_that_fails_is_switched_off_and_never_stops_the_loop(heating_hold, caplog, monkeypatch):
    forecast = hook()

    def broken(*args, **kwargs):
        raise FloatingPointError("singular covariance")

    monkeypatch.setattr(forecast.forecaster, "update", broken)
    with caplog.at_level(logging.ERROR, logger="lerobot_tear.health.live"):
        for tick in ticks(heating_hold[:3]):
            channels = forecast(tick)
    assert np.isnan(channels["minutes_to_limit"]).all()
    assert [r.getMessage() for r in caplog.records] == [
        "The actuator-health forecast failed and is switched off for this session: singular covariance"
    ]


def test_the_warning_horizon_and_interval_are_checked():
    with pytest.raises(ValueError, match="forecast.warn_interval_s"):
        ForecastConfig(warn_interval_s=-1.0)


def test_in_the_background_the_loop_only_queues_and_the_worker_forecasts_every_reading(heating_hold):
    background, inline = hook(background=True), hook()
    try:
        for tick in ticks(heating_hold[:200]):
            background(tick)
            inline(tick)
            deadline = time.monotonic() + 30.0  # a loaded machine: let the worker keep up, or it drops (by design)
            while background._queue and time.monotonic() < deadline:
                time.sleep(0.001)
    finally:
        background.close()
    assert background._worker is None and all(t.name != "thermal-forecast" for t in threading.enumerate())
    np.testing.assert_array_equal(background.latest.minutes_to_limit, inline.latest.minutes_to_limit)


def test_the_limit_is_each_servos_control_table_value_and_a_bad_one_falls_back_with_a_notice(caplog):
    from lerobot_tear.drivers.twin import TwinArmDriver
    from lerobot_tear.health.live import control_table_limits_c
    from lerobot_tear.sim.twin import So101Twin
    from lerobot_tear.so101 import JOINTS

    twin = So101Twin()
    twin.servos.registers[JOINTS.index("shoulder_lift")].set("Max_Temperature_Limit", 60)
    twin.servos.registers[JOINTS.index("gripper")].set("Max_Temperature_Limit", 0)  # not a limit the firmware keeps
    driver = TwinArmDriver(twin)
    with caplog.at_level(logging.WARNING, logger="lerobot_tear.health.live"):
        unread = control_table_limits_c(driver, JOINTS, 70.0)  # not connected: the bus cannot be read
        driver.connect()
        try:
            limits = control_table_limits_c(driver, JOINTS, 70.0)
        finally:
            driver.disconnect()
    assert unread.tolist() == [70.0] * 6
    assert limits.tolist() == [70.0, 60.0, 70.0, 70.0, 70.0, 70.0]
    notices = [r.getMessage() for r in caplog.records]
    assert len(notices) == 2 and "could not read" in notices[0] and "gripper (0)" in notices[1]
