"""The actuator-health forecast in an unmodified `lerobot-record` session of `so101_tear_sim`: the forecast's
columns in the telemetry logs (the session's and the one beside the dataset), the one-line console warning,
and the per-joint forecast and limit in the Rerun recording.

The twin starts at 60 °C and the user ceiling is 58 °C: a joint is then already at it, which the forecast
must say (0 minutes) and warn about; how well it predicts a crossing still ahead is the benchmark's
(benchmarks/bench_forecast.py) and tests/health's business.
"""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_tear.so101 import JOINTS
from lerobot_tear.telemetry.dataset import read_dataset_telemetry
from lerobot_tear.telemetry.log import read_telemetry_log
from lerobot_tear.viz.entities import forecast_path, limit_path
from lerobot_tear.viz.rrd import read_rrd

from . import console

pytestmark = pytest.mark.slow

FPS = "10"


def test_lerobot_record_with_the_forecast_logs_its_columns_warns_and_fills_the_rerun_panel(tmp_path):
    root, log_path, rrd = tmp_path / "dataset", tmp_path / "session.parquet", tmp_path / "session.rrd"
    result = console(
        "lerobot-record",
        "--robot.type=so101_tear_sim",
        f"--robot.fps={FPS}",
        "--robot.tear.enabled=false",
        "--robot.initial_temperature_c=60",
        "--robot.forecast.enabled=true",
        "--robot.forecast.limit_c=58",
        "--robot.forecast.min_history_s=1",
        "--robot.forecast.update_interval_s=0.5",
        "--robot.forecast.warn_minutes=5",
        f"--robot.telemetry.log={log_path}",
        "--robot.display.mode=save",
        f"--robot.display.rrd={rrd}",
        "--teleop.type=so101_scripted",
        f"--teleop.fps={FPS}",
        "--dataset.repo_id=local/forecast",
        f"--dataset.root={root}",
        "--dataset.num_episodes=1",
        "--dataset.episode_time_s=4",
        "--dataset.reset_time_s=0.5",
        f"--dataset.fps={FPS}",
        "--dataset.single_task=hold",
        "--dataset.push_to_hub=false",
        "--dataset.video=false",
        "--play_sounds=false",
    )
    output = result.stdout + result.stderr
    warnings = [line for line in output.splitlines() if "Thermal forecast: " in line]
    assert len(warnings) == 1, output[-3000:]  # rate-limited: one line per minute of the twin's clock
    assert "is at its 58 °C limit" in warnings[0] and "lighten its load or let it cool" in warnings[0]
    for log in (read_telemetry_log(log_path), read_dataset_telemetry(root)):
        assert log.extra_channels == ("minutes_to_limit", "t_steady", "forecast_status", "forecast_c", "limit_c")
        minutes, status = log.channel("minutes_to_limit"), log.channel("forecast_status")
        assert np.isnan(minutes[status != 0]).all()  # no forecast: NaN, never a number
        assert (minutes[status == 0] >= 0).all() and (status[-1] == 0).all()
    session = read_telemetry_log(log_path)
    assert (session.channel("minutes_to_limit")[-1] == 0.0).any()
    recording = read_rrd(rrd).recordings[0]
    for joint in JOINTS:
        assert {forecast_path(joint), limit_path(joint)} <= recording.entity_paths
        _, limit = recording.scalars(limit_path(joint))
        assert np.all(limit == 58.0)
