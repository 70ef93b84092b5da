"""`lerobot-tear replay`: a telemetry log from the real `lerobot-tear sim-record`, a log with the control loop's
columns, and a LeRobot dataset (made with LeRobot's own classes, video camera included) with its log, turned
into `.rrd` files read back with Rerun's reader; serving a saved `.rrd` to a headless Rerun client; bad input."""

import logging
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import rerun_cli

from lerobot_tear.cli.main import main
from lerobot_tear.so101 import JOINTS
from lerobot_tear.telemetry.log import LogMetadata, TelemetryLogWriter, read_telemetry_log
from lerobot_tear.viz.entities import (
    camera_path,
    command_path,
    extra_path,
    fault_path,
    forecast_path,
    gate_path,
    limit_path,
    telemetry_path,
)
from lerobot_tear.viz.rrd import list_recordings, read_rrd

from .conftest import twin_ticks

RERUN = Path(rerun_cli.__file__).with_name("rerun")


@pytest.fixture(autouse=True)
def restore_logging() -> Iterator[None]:
    """main() calls logging.basicConfig, which would leave a root handler on this test's captured stderr."""
    handlers, level = logging.root.handlers[:], logging.root.level
    yield
    logging.root.handlers[:], logging.root.level = handlers, level


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory) -> Path:
    """3 s of the default motion mix from the real sim-record command."""
    path = tmp_path_factory.mktemp("sim") / "mix.parquet"
    assert main(["sim-record", "--duration=3", f"--out={path}"]) == 0
    return path


def test_a_sim_record_log_becomes_one_recording_per_episode_with_the_log_s_values(sim_log, tmp_path, capsys):
    out = tmp_path / "mix.rrd"
    assert main(["replay", str(sim_log), f"--rrd={out}"]) == 0
    assert f"{out}: " in capsys.readouterr().out
    log = read_telemetry_log(sim_log)
    contents = read_rrd(out)
    assert [r.store.recording_id for r in contents.recordings] == [
        f"mix/replay/episode_{e:06d}" for e in log.frame["episode_index"].unique()
    ]
    first = log.episode(int(log.frame["episode_index"].iloc[0]))
    recording = contents.recordings[0]
    for j, joint in enumerate(JOINTS):
        frames, temperature = recording.scalars(telemetry_path("temperature", joint))
        np.testing.assert_array_equal(frames, first.frame["frame_index"])
        np.testing.assert_array_equal(temperature, first.channel("temperature")[:, j])
        _, sent = recording.scalars(command_path(joint, "sent"))
        np.testing.assert_array_equal(sent, first.channel("goal_pos")[:, j])
        seconds, _ = recording.scalars(telemetry_path("load", joint), timeline="timestamp")
        np.testing.assert_allclose(seconds, first.frame["timestamp"], atol=1e-9)
    # the log has no gate or fault columns
    assert not any(path.startswith(("/gate", "/faults")) for path in recording.entity_paths)
    assert "Rectifier" not in contents.blueprints[0].containers
    assert "/arm/upper_arm" in recording.entity_paths
    verify = subprocess.run(
        [str(RERUN), "rrd", "verify", str(out)], capture_output=True, text=True, timeout=120, check=False
    )
    assert verify.returncode == 0, verify.stderr


def test_the_control_loop_s_columns_are_shown_when_the_log_has_them(sim_log, tmp_path):
    """A CSV log (as recorded elsewhere) with `<joint>.base_goal_pos`, `.gate` and `.fault` beside the format's."""
    log = read_telemetry_log(sim_log)
    frame = log.frame.copy()
    n = len(frame)
    for joint in JOINTS:
        frame[f"{joint}.base_goal_pos"] = frame[f"{joint}.goal_pos"] + 1.5
        frame[f"{joint}.gate"] = np.linspace(0.0, 1.0, n)
        frame[f"{joint}.fault"] = 0
    frame.loc[5:7, "wrist_flex.fault"] = 3  # out_of_range on three ticks
    frame["operator_note"] = "x"
    csv = tmp_path / "loop.csv"
    with csv.open("w") as file:
        file.write("# lerobot_tear.servo_variant=sts3215_c001\n")
        frame.to_csv(file, index=False)
    out = tmp_path / "loop.rrd"
    with pytest.warns(UserWarning, match=r"ignoring columns .*\['operator_note'\]"):  # only the unknown one
        assert main(["replay", str(csv), f"--rrd={out}"]) == 0
    recording = read_rrd(out).recordings[0]
    rows = frame["episode_index"] == frame["episode_index"].iloc[0]
    _, base = recording.scalars(command_path("elbow_flex", "base"))
    np.testing.assert_array_equal(base, frame.loc[rows, "elbow_flex.base_goal_pos"])
    _, gate = recording.scalars(gate_path("gripper"))
    np.testing.assert_array_equal(gate, frame.loc[rows, "gripper.gate"])
    marked, codes = recording.scalars(fault_path("wrist_flex"))
    np.testing.assert_array_equal(marked, frame.loc[5:7, "frame_index"])
    np.testing.assert_array_equal(codes, [3, 3, 3])
    _, texts = recording.column("/events", "TextLog:text")
    assert ["wrist_flex: telemetry out_of_range, command passed through unchanged"] in texts


def test_a_log_with_the_forecast_columns_draws_the_forecast_path_and_limit_line_as_the_live_view(sim_log, tmp_path):
    """The forecast's columns (`lerobot_tear.health.live.LOGGED_CHANNELS`), declared by the log's extra channels."""
    frame = read_telemetry_log(sim_log).frame.copy()
    channels = ("minutes_to_limit", "forecast_c", "limit_c")
    for j, joint in enumerate(JOINTS):
        frame[f"{joint}.minutes_to_limit"] = np.inf
        frame[f"{joint}.forecast_c"] = np.linspace(40.0, 45.0, len(frame)) + j
        frame[f"{joint}.limit_c"] = 70.0 - j
    csv = tmp_path / "forecast.csv"
    with csv.open("w") as file:
        file.write(f"# lerobot_tear.servo_variant=sts3215_c001\n# lerobot_tear.extra_channels={','.join(channels)}\n")
        frame.to_csv(file, index=False)
    out = tmp_path / "forecast.rrd"
    assert main(["replay", str(csv), f"--rrd={out}"]) == 0
    contents = read_rrd(out)
    recording = contents.recordings[0]
    rows = frame["episode_index"] == frame["episode_index"].iloc[0]
    for joint in ("shoulder_lift", "gripper"):
        _, forecast = recording.scalars(forecast_path(joint))
        np.testing.assert_allclose(forecast, frame.loc[rows, f"{joint}.forecast_c"])
        _, limit = recording.scalars(limit_path(joint))
        np.testing.assert_array_equal(limit, frame.loc[rows, f"{joint}.limit_c"])
    assert extra_path("minutes_to_limit", "elbow_flex") in recording.entity_paths  # the rest: the Extras tab
    assert "Extras" in contents.blueprints[0].containers


# --- a LeRobot dataset with its telemetry log ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> tuple[Path, Path, list[list]]:
    """Two episodes (20 and 15 frames) recorded as LeRobot records them (a video camera; `action` is the
    base goal), with the twin's telemetry log beside them; the log misses episode 1's last 5 frames."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path_factory.mktemp("data") / "so101_pick"
    names = [f"{joint}.pos" for joint in JOINTS]
    features = {
        "action": {"dtype": "float32", "shape": (6,), "names": names},
        "observation.state": {"dtype": "float32", "shape": (6,), "names": names},
        "observation.images.front": {
            "dtype": "video",
            "shape": (24, 32, 3),
            "names": ["height", "width", "channels"],
        },
    }
    recorded = LeRobotDataset.create(
        "local/so101_pick", fps=30, features=features, root=root, use_videos=True
    )
    episodes = [twin_ticks(20, camera=True), twin_ticks(15, episode_index=1, camera=True, seed=1)]
    log_path = root.with_name("so101_pick.telemetry.parquet")
    with TelemetryLogWriter(log_path, LogMetadata()) as log:
        for ticks in episodes:
            for tick in ticks:
                recorded.add_frame({
                    "action": tick.base_goal.astype(np.float32),
                    "observation.state": tick.record.position.astype(np.float32),
                    "observation.images.front": tick.images["front"],
                    "task": "pick",
                })  # fmt: skip
                if not (tick.episode_index == 1 and tick.frame_index >= 10):
                    log.append(
                        tick.record,
                        tick.sent_goal,
                        episode_index=tick.episode_index,
                        frame_index=tick.frame_index,
                    )
            recorded.save_episode()
    recorded.finalize()
    return root, log_path, episodes


def test_a_dataset_and_its_log_become_recordings_with_camera_frames_and_the_dataset_s_action(
    dataset, tmp_path, capsys
):
    root, log_path, episodes = dataset
    out = tmp_path / "pick.rrd"
    assert main(["replay", str(root), f"--telemetry={log_path}", f"--rrd={out}"]) == 0
    assert (
        "episode 1: 5 of 15 frames have no row in the telemetry log (frames 10-14)" in capsys.readouterr().err
    )
    contents = read_rrd(out)
    assert [r.store.recording_id for r in contents.recordings] == [
        "so101_pick/replay/episode_000000",
        "so101_pick/replay/episode_000001",
    ]
    second = contents.recordings[1]
    frames, base = second.scalars(command_path("shoulder_lift", "base"))
    np.testing.assert_array_equal(frames, np.arange(15))  # every frame has the dataset's action
    np.testing.assert_allclose(base, [t.base_goal[1] for t in episodes[1]], rtol=1e-6)  # stored as float32
    frames, temperature = second.scalars(telemetry_path("temperature", "shoulder_lift"))
    np.testing.assert_array_equal(frames, np.arange(10))  # telemetry only where the log has it
    np.testing.assert_array_equal(temperature, [t.record.temperature[1] for t in episodes[1][:10]])
    seconds, _ = second.scalars(command_path("shoulder_lift", "base"), timeline="timestamp")
    # the log's clock
    np.testing.assert_allclose(seconds[:10], [t.timestamp for t in episodes[1][:10]], atol=1e-9)
    assert np.all(np.diff(seconds) > 0)
    images, _ = second.column(camera_path("front"), "EncodedImage:blob")
    np.testing.assert_array_equal(images, np.arange(15))
    views = {view.origin for view in contents.blueprints[0].views}
    assert {
        "/cameras/front",
        "/arm",
        "/telemetry/temperature",
        "/command/gripper",
        "/health/gripper",
    } <= views


def test_chosen_episodes_without_images(dataset, tmp_path):
    root, log_path, _ = dataset
    out = tmp_path / "one.rrd"
    assert (
        main(
            [
                "replay",
                str(root),
                f"--telemetry={log_path}",
                "--episodes=[1]",
                "--images=false",
                f"--rrd={out}",
            ]
        )
        == 0
    )
    (recording,) = read_rrd(out).recordings
    assert recording.store.recording_id == "so101_pick/replay/episode_000001"
    assert not any(path.startswith("/cameras") for path in recording.entity_paths)


# --- a saved .rrd --------------------------------------------------------------------------------------------------


def test_a_saved_rrd_is_served_to_viewers_until_stopped(sim_log, tmp_path, free_port):
    saved = tmp_path / "mix.rrd"
    assert main(["replay", str(sim_log), f"--rrd={saved}"]) == 0
    port, client_port = free_port(), free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "lerobot_tear.cli.main", "replay", str(saved), "--mode=serve", f"--port={port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    received = tmp_path / "received.rrd"
    try:
        line = ""
        while "serving at" not in line:
            line = server.stdout.readline()
            assert line or server.poll() is None, server.stderr.read()
        url = re.search(r"serving at (rerun\+http://\S+/proxy)", line).group(1)
        assert url == f"rerun+http://127.0.0.1:{port}/proxy"
        client = subprocess.Popen(
            [str(RERUN), "--connect", url, "--save", str(received), "--port", str(client_port)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            expected = {s.recording_id for s in list_recordings(saved)}
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not (received.exists() and expected <= _ids(received)):
                time.sleep(0.5)
        finally:
            client.send_signal(signal.SIGINT)
            client.wait(30)
        server.send_signal(signal.SIGTERM)
        assert server.wait(60) == 0  # stopping the server is how serving ends, not an error
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
    assert {s.recording_id for s in list_recordings(saved)} <= _ids(received)


def _ids(path: Path) -> set[str]:
    try:
        return {s.recording_id for s in list_recordings(path)}
    except ValueError:
        return set()  # not written far enough yet


@pytest.mark.skipif(
    bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")), reason="needs a headless machine"
)
def test_without_a_display_spawning_a_viewer_fails_with_what_to_do_instead(
    sim_log, tmp_path, free_port, capsys
):
    saved = tmp_path / "mix.rrd"
    assert main(["replay", str(sim_log), f"--rrd={saved}"]) == 0
    capsys.readouterr()
    assert main(["replay", str(saved), f"--port={free_port()}"]) == 2
    error = capsys.readouterr().err
    assert "the Rerun viewer did not start" in error and "mode=serve" in error


# --- bad input ------------------------------------------------------------------------------------------------------


def test_bad_input_is_one_line_and_exit_code_2(sim_log, dataset, tmp_path, capsys):
    root, log_path, _ = dataset
    damaged = tmp_path / "damaged.rrd"
    damaged.write_bytes(b"RRF2" + bytes(range(256)) * 4)
    taken = tmp_path / "taken.rrd"
    taken.write_bytes(b"x")
    (tmp_path / "empty").mkdir()
    cases = {
        (str(tmp_path / "nothing.parquet"),): "nothing.parquet does not exist",
        (str(damaged),): "is not a readable Rerun recording",
        (str(root),): "give its telemetry log too, --telemetry=",
        (
            str(tmp_path / "empty"),
            f"--telemetry={log_path}",
        ): "is not a LeRobot dataset: it has no meta/info.json",
        (str(root), f"--telemetry={log_path}", "--episodes=[0,7]"): "has no episodes [7]; it has [0, 1]",
        (str(sim_log), "--telemetry=x.parquet"): "--telemetry is for dataset replays",
        (str(sim_log), "--episodes=[-1]"): "episodes are indices from 0",
        (str(sim_log), f"--rrd={taken}"): "taken.rrd already exists",
        (str(damaged), "--mode=save"): "is already an .rrd",
        (str(sim_log), "--mode=bogus"): "display mode 'bogus' is unknown",
        (str(sim_log), "--url=http://x"): "is not a Rerun gRPC address",
        (): "give the file or dataset to replay",
    }
    for args, message in cases.items():
        assert main(["replay", *args]) == 2, args
        error = capsys.readouterr().err
        assert message in error and error.count("\n") == 1 and "Traceback" not in error, (args, error)
    assert taken.read_bytes() == b"x" and not (tmp_path / "nothing.rrd").exists()


def test_fault_codes_outside_the_rectifier_s_reasons_are_refused(sim_log, tmp_path, capsys):
    frame = read_telemetry_log(sim_log).frame.copy()
    for joint in JOINTS:
        frame[f"{joint}.fault"] = 0
    frame.loc[3, "gripper.fault"] = 9
    bad = tmp_path / "bad_fault.csv"
    frame.to_csv(bad, index=False)
    assert main(["replay", str(bad)]) == 2
    assert "the fault columns must hold codes [0, 1, 2, 3, 4]" in capsys.readouterr().err


def test_a_log_missing_columns_is_refused_before_anything_is_written(tmp_path, capsys):
    broken = tmp_path / "broken.csv"
    pd.DataFrame({"timestamp": [0.0], "episode_index": [0], "frame_index": [0]}).to_csv(broken, index=False)
    assert main(["replay", str(broken)]) == 2
    assert "is missing required columns" in capsys.readouterr().err
    assert not (tmp_path / "broken.rrd").exists() and not (tmp_path / "broken.rrd.parts").exists()
