"""The TeAR robots' `--robot.forecast.*`: off by default (datasets and logs keep their shape); on, the
telemetry log gains `<joint>.minutes_to_limit`, `.t_steady`, `.forecast_status`, and with `observe` the
observation gains the forecast of the previous tick."""

import numpy as np
from lerobot.robots import make_robot_from_config

import lerobot_robot_tear  # noqa: F401  (what LeRobot's plugin discovery imports)
from lerobot_tear.health.config import ForecastConfig
from lerobot_tear.processor.settings import TeARSettings
from lerobot_tear.robots.config import TelemetryRecordingConfig
from lerobot_tear.robots.so101_tear_sim import SO101TearSimConfig
from lerobot_tear.so101 import JOINTS
from lerobot_tear.telemetry.log import read_telemetry_log

POSITIONS = [f"{joint}.pos" for joint in JOINTS]


def run(tmp_path, ticks: int, **fields):
    log_path = tmp_path / "session.parquet"
    robot = make_robot_from_config(SO101TearSimConfig(
        tear=TeARSettings(enabled=False), telemetry=TelemetryRecordingConfig(log=log_path), **fields))  # fmt: skip
    robot.connect()
    try:
        observations = []
        for _ in range(ticks):
            observation = robot.get_observation()
            robot.send_action({key: observation[key] for key in POSITIONS})
            observations.append(observation)
    finally:
        robot.disconnect()
    return robot, observations, read_telemetry_log(log_path)


def test_without_the_flag_nothing_changes_shape(tmp_path):
    robot, _, log = run(tmp_path, 3)
    assert not any("minutes_to_limit" in key for key in robot.observation_features)
    assert log.extra_channels == ()


def test_a_hot_twin_past_a_user_ceiling_is_forecast_at_it_in_the_log_and_the_observation(tmp_path):
    forecast = ForecastConfig(enabled=True, observe=True, limit_c=55.0, min_history_s=1.0, update_interval_s=0.5)
    robot, observations, log = run(tmp_path, 60, initial_temperature_c=60.0, forecast=forecast)
    assert {f"{joint}.{name}" for joint in JOINTS for name in ("minutes_to_limit", "t_steady")} <= set(robot.observation_features)
    assert log.extra_channels == ("minutes_to_limit", "t_steady", "forecast_status", "forecast_c", "limit_c")
    minutes = log.channel("minutes_to_limit")
    assert np.isnan(minutes[:30]).all()  # 1 s at 30 Hz before the first forecast
    np.testing.assert_array_equal(minutes[-1], 0.0)  # 60 °C read against a 55 °C ceiling: already there
    assert (log.channel("forecast_status")[-1] == 0).all()
    assert np.isfinite(log.channel("t_steady")[-1]).all()
    assert observations[-1]["shoulder_lift.minutes_to_limit"] == 0.0  # the previous tick's forecast
    assert np.isnan(observations[0]["shoulder_lift.t_steady"])
