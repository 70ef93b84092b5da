"""TeAR inside LeRobot's unmodified tools: `lerobot-record` with the scripted teleoperator and `lerobot-rollout`
with a small ACT and a small Diffusion policy, on `so101_tear_sim` (straight on the twin, and through the bus
emulator, where LeRobot's SOFollower and the Feetech SDK run as on a real arm), TeAR switched on.

Each run checks what LeRobot stored and the telemetry log beside it against each other, and TeAR's two
promises: under nominal telemetry the goals sent are the policy's (or operator's) bit for bit; under hot
telemetry (a twin pre-heated to 60 °C, past the gate's 55 °C full opening) they differ. The twin runs in
lock-step at 10 Hz, so each tick is 0.1 s of simulated time however slowly the loaded machine runs it.
"""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from lerobot_tear.so101 import JOINTS
from lerobot_tear.tear.normalization import TelemetryNormalization
from lerobot_tear.telemetry.dataset import dataset_episode_logs, read_dataset_telemetry
from lerobot_tear.viz.entities import camera_path, command_path, gate_path
from lerobot_tear.viz.rrd import read_rrd

from . import BIN, SUBPROCESS_ENV, console, dataset_frames
from .policies import IMAGE, save_act, save_adapter, save_diffusion

pytestmark = pytest.mark.slow

FPS = "10"
HOT_C = "60"
ARM = slice(0, JOINTS.index("gripper"))  # the gripper passes through TeAR by default


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("checkpoints")
    return {
        "act": save_act(folder / "act"),
        "diffusion": save_diffusion(folder / "diffusion"),
        "adapter": save_adapter(folder / "adapter"),
    }


def sim_flags(bus: str, cameras: tuple[str, ...], *, hot: bool, adapter: Path) -> list[str]:
    spec = ", ".join(f"{name}: {{width: {IMAGE}, height: {IMAGE}}}" for name in cameras)
    flags = [
        "--robot.type=so101_tear_sim",
        f"--robot.bus={bus}",
        f"--robot.fps={FPS}",
        f"--robot.tear.adapter={adapter}",
        f"--robot.cameras={{{spec}}}",
    ]
    return flags + ([f"--robot.initial_temperature_c={HOT_C}"] if hot else [])


def dataset_flags(root: Path, repo: str, *, episodes: int, seconds: float) -> list[str]:
    return [
        f"--dataset.repo_id=local/{repo}",
        f"--dataset.root={root}",
        f"--dataset.num_episodes={episodes}",
        f"--dataset.episode_time_s={seconds}",
        "--dataset.reset_time_s=0.5",
        f"--dataset.fps={FPS}",
        "--dataset.single_task=sweep",
        "--dataset.push_to_hub=false",
        "--dataset.video=false",
        "--play_sounds=false",
    ]


def assert_telemetry_beside_the_dataset(root: Path) -> tuple[dict, object]:
    """The log beside the dataset has one row per dataset frame, with the same keys, the dataset's action as
    its base goal and its observation.state as its positions. Returns (frames, log)."""
    frames, log = dataset_frames(root), read_dataset_telemetry(root)
    assert len(frames["action"]) > 0
    keys = np.stack([log.frame["episode_index"], log.frame["frame_index"]], axis=1)
    np.testing.assert_array_equal(keys, np.stack([frames["episode_index"], frames["frame_index"]], axis=1))
    # LeRobot stores float32; the log keeps float64 of the very same values.
    np.testing.assert_array_equal(log.channel("base_goal_pos").astype(np.float32), frames["action"])
    np.testing.assert_array_equal(log.channel("pos").astype(np.float32), frames["observation.state"])
    assert sorted(dataset_episode_logs(root)) == sorted(set(frames["episode_index"].tolist()))
    assert log.metadata.rectifier.startswith("tear:") and log.metadata.servo_variant == "sts3215_c001"
    assert not log.channel("fault").any()
    return frames, log


def assert_nominal_passes_through_bit_for_bit(log) -> None:
    """Wherever the telemetry is nominal (T <= 42 °C, C <= 0.60, V >= 0.90: the gate's closed band), the goal
    sent is the one asked for, bit for bit. A cool arm can still leave the band for a tick: a big step's current
    surge sags the 5 V supply below 0.90 (the servo model's supply_sag), and TeAR then rightly acts."""
    tcv = TelemetryNormalization.load("sts3215_c001").normalize(
        log.channel("temperature"), log.channel("current"), log.channel("voltage")
    )
    nominal = (tcv[..., 0] <= 42.0) & (tcv[..., 1] <= 0.60) & (tcv[..., 2] >= 0.90)
    # A cool arm: most ticks in the band (how many depends on the policy's steps: a random Diffusion policy's
    # jumps between its action bounds surge the current on ~10% of them).
    assert np.all(log.channel("temperature") < 42.0) and nominal.mean() > 0.5
    sent, base, gate = log.channel("goal_pos"), log.channel("base_goal_pos"), log.channel("gate")
    np.testing.assert_array_equal(sent[nominal], base[nominal])
    assert not gate[nominal].any()
    np.testing.assert_array_equal(sent[gate == 0], base[gate == 0])  # nothing corrected without a gate


def assert_hot_is_rectified(log) -> None:
    assert np.all(log.channel("temperature") >= 55.0)  # the gate is fully open
    sent, base = log.channel("goal_pos"), log.channel("base_goal_pos")
    assert np.all(log.channel("gate")[:, ARM] == 1.0)
    # Most commands change; some cannot: a step beyond the servo's saturation (|a| = 1, e.g. the first move
    # from the rest pose) that TeAR would amplify stays at full drive.
    assert np.mean(sent[:, ARM] != base[:, ARM]) > 0.75
    assert np.abs(sent - base)[:, ARM].max() > 1.0  # degrees, not rounding
    np.testing.assert_array_equal(sent[:, -1], base[:, -1])  # the gripper passes through


def test_lerobot_discovers_the_tear_types_without_any_flag():
    help_text = console("lerobot-rollout", "--help").stdout
    for name in ("so101_tear_follower", "so101_tear_sim", "tear_wrapper", "so101_scripted"):
        assert name in help_text, name


def test_lerobot_record_with_a_scripted_operator_and_tear_on_a_nominal_twin(checkpoints, tmp_path):
    root = tmp_path / "record_nominal"
    console(
        "lerobot-record",
        *sim_flags("twin", ("front",), hot=False, adapter=checkpoints["adapter"]),
        "--teleop.type=so101_scripted",
        f"--teleop.fps={FPS}",
        *dataset_flags(root, "record_nominal", episodes=2, seconds=2),
    )
    frames, log = assert_telemetry_beside_the_dataset(root)
    assert set(frames["episode_index"].tolist()) == {0, 1}
    assert_nominal_passes_through_bit_for_bit(log)


@pytest.mark.realtime
def test_lerobot_record_through_the_emulated_bus_on_a_hot_twin_and_interrupted(checkpoints, tmp_path):
    """Ctrl-C during the second episode: the dataset and the log beside it both end with the first one."""
    root = tmp_path / "record_hot"
    args = [
        *sim_flags("emulator", ("front",), hot=True, adapter=checkpoints["adapter"]),
        "--teleop.type=so101_scripted",
        f"--teleop.fps={FPS}",
        *dataset_flags(root, "record_hot", episodes=3, seconds=3),
    ]
    output = tmp_path / "lerobot-record.log"  # a file, not a pipe: nobody reads a pipe while it records
    with output.open("w") as log_file:
        process = subprocess.Popen(
            [str(BIN / "lerobot-record"), *args],
            stdout=log_file,
            stderr=subprocess.STDOUT,
            env=SUBPROCESS_ENV,
        )
        first = root / "telemetry" / "episode_000000.parquet"
        deadline = time.monotonic() + 600
        while not first.exists() and process.poll() is None:
            assert time.monotonic() < deadline, "the first episode was never saved"
            time.sleep(0.2)
        process.send_signal(signal.SIGINT)
        process.wait(timeout=300)
    assert first.exists(), output.read_text()[-3000:]
    frames, log = assert_telemetry_beside_the_dataset(root)
    assert set(frames["episode_index"].tolist()) == {0}
    assert not (root / "telemetry" / "episode_000001.parquet").exists()
    assert_hot_is_rectified(log)


def rollout(policy: Path, root: Path, *flags: str) -> None:
    console(
        "lerobot-rollout",
        f"--policy.path={policy}",
        "--strategy.type=episodic",
        "--device=cpu",
        f"--fps={FPS}",
        "--return_to_initial_position=false",
        *flags,
        *dataset_flags(root, f"rollout_{root.name}", episodes=1, seconds=4),
    )


def test_lerobot_rollout_of_act_with_both_cameras_on_a_hot_twin_saved_to_rerun(checkpoints, tmp_path):
    root, rrd = tmp_path / "act_hot", tmp_path / "act_hot.rrd"
    flags = sim_flags("twin", ("front", "wrist"), hot=True, adapter=checkpoints["adapter"])
    rollout(checkpoints["act"], root, *flags, "--robot.display.mode=save", f"--robot.display.rrd={rrd}")
    _, log = assert_telemetry_beside_the_dataset(root)
    assert_hot_is_rectified(log)
    # The session in Rerun: what was asked and what was sent, the gate, the cameras, the twin in 3D.
    (recording,) = read_rrd(rrd).recordings
    assert recording.store.recording_id.startswith("so101_twin-")
    paths = recording.entity_paths
    assert {camera_path("front"), camera_path("wrist"), "/arm/upper_arm"} <= paths
    for j, joint in enumerate(JOINTS[:5]):
        _, gate = recording.scalars(gate_path(joint))
        _, base = recording.scalars(command_path(joint, "base"))
        _, sent = recording.scalars(command_path(joint, "sent"))
        assert np.all(gate == 1.0) and np.any(sent != base)
        # Every tick of the session is in the view; the dataset's frames are among them.
        assert set(log.channel("goal_pos")[:, j]) <= set(sent)


@pytest.mark.realtime
def test_lerobot_rollout_of_diffusion_through_the_emulated_bus_on_a_nominal_twin(checkpoints, tmp_path):
    root = tmp_path / "diffusion_nominal"
    rollout(
        checkpoints["diffusion"],
        root,
        *sim_flags("emulator", ("front",), hot=False, adapter=checkpoints["adapter"]),
    )
    _, log = assert_telemetry_beside_the_dataset(root)
    assert_nominal_passes_through_bit_for_bit(log)


def base_policy_actions(policy_dir: Path, root: Path, cameras: tuple[str, ...]) -> np.ndarray:
    """What the base policy itself answers to each recorded frame, replayed offline through LeRobot's own
    pipeline (the images are stored losslessly, so the replay sees exactly what the rollout saw)."""
    import torch
    from lerobot.datasets import LeRobotDataset
    from lerobot.policies.act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.policies.utils import prepare_observation_for_inference

    policy = ACTPolicy.from_pretrained(policy_dir).eval()
    preprocessor, postprocessor = make_pre_post_processors(policy.config, pretrained_path=str(policy_dir))
    dataset = LeRobotDataset(root.name, root=root)
    actions = []
    for index in range(len(dataset)):
        frame = dataset[index]
        if frame["frame_index"] == 0:
            policy.reset()
        observation = {"observation.state": frame["observation.state"].numpy()}
        for camera in cameras:
            image = frame[f"observation.images.{camera}"]
            observation[f"observation.images.{camera}"] = (
                (image * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
            )
        with torch.inference_mode():
            batch = prepare_observation_for_inference(
                observation, torch.device("cpu"), "sweep", "so101_tear_sim"
            )
            actions.append(postprocessor(policy.select_action(preprocessor(batch))).squeeze(0).numpy())
    return np.stack(actions)


def test_a_tear_wrapper_checkpoint_runs_under_unmodified_lerobot_rollout(checkpoints, tmp_path):
    """`lerobot-tear wrap` an ACT policy; LeRobot's rollout loads the folder as it loads any policy, and the
    robot only publishes its telemetry (--robot.tear.enabled=false). What LeRobot records is then the
    wrapper's action: the base policy's, rectified on the hot arm."""
    from lerobot_tear.cli.main import main

    wrapper = tmp_path / "act_tear"
    assert (
        main(
            [
                "wrap",
                f"--base={checkpoints['act']}",
                f"--adapter={checkpoints['adapter']}",
                f"--out={wrapper}",
            ]
        )
        == 0
    )
    root = tmp_path / "wrapped_hot"
    flags = sim_flags("twin", ("front", "wrist"), hot=True, adapter=checkpoints["adapter"])
    rollout(wrapper, root, *flags, "--robot.tear.enabled=false")
    frames, log = dataset_frames(root), read_dataset_telemetry(root)
    assert log.metadata.rectifier == "none"  # the robot did not rectify: the wrapper did
    np.testing.assert_array_equal(log.channel("goal_pos"), log.channel("base_goal_pos"))
    base = base_policy_actions(checkpoints["act"], root, ("front", "wrist"))
    rectified = frames["action"]
    assert np.mean(rectified[:, ARM] != base[:, ARM]) > 0.75
    np.testing.assert_array_equal(rectified[:, -1], base[:, -1])
