"""`lerobot-tear demos`: expert lift demonstrations as a LeRobot v3 dataset, telemetry beside it, seeds kept,
failures skipped, nothing corrupted by Ctrl-C, resumable."""

import json
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

from lerobot_tear.cli.args import parse_config
from lerobot_tear.cli.main import main as lerobot_tear
from lerobot_tear.envs.configs import dataset_features
from lerobot_tear.envs.demos import DemosConfig, DemosError, record_demos
from lerobot_tear.envs.expert import LiftExpert
from lerobot_tear.so101 import JOINTS
from lerobot_tear.telemetry.dataset import dataset_episode_logs, read_dataset_telemetry

POSITIONS = [f"{joint}.pos" for joint in JOINTS]


def demos_config(root: Path, *flags: str) -> DemosConfig:
    return parse_config(DemosConfig, [f"--root={root}", *flags], "lerobot-tear demos")


@pytest.fixture(scope="module")
def two_demos(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("demos") / "lift"
    assert lerobot_tear(["demos", f"--root={root}", "--episodes=2", "--first_seed=7"]) == 0
    return root


def test_the_dataset_has_the_lift_features_and_one_frame_per_tick_of_each_successful_episode(two_demos):
    dataset = LeRobotDataset("local/so101_lift", root=two_demos)
    assert dataset.num_episodes == 2 and dataset.fps == 30
    for key, spec in dataset_features().items():
        assert dataset.meta.features[key]["names"] == spec["names"]
    seeds = json.loads((two_demos / "demos.json").read_text())
    assert [episode["seed"] for episode in seeds["episodes"]] == [7, 8] and seeds["skipped"] == []
    lengths = [episode["frames"] for episode in seeds["episodes"]]
    assert lengths == [dataset.meta.episodes[i]["length"] for i in range(2)]
    assert all(100 < length < 250 for length in lengths)  # the expert lifts in 150-180 ticks (docs/lift-task.md)
    last = dataset.hf_dataset.with_format("numpy")[-1]
    assert last["observation.environment_state"][2] > 0.05  # the cube is up at the last frame


def test_the_telemetry_beside_the_dataset_is_the_same_ticks(two_demos):
    frames = LeRobotDataset("local/so101_lift", root=two_demos).hf_dataset.with_format("numpy")[:]
    assert sorted(dataset_episode_logs(two_demos)) == [0, 1]
    log = read_dataset_telemetry(two_demos).frame
    assert log["episode_index"].tolist() == frames["episode_index"].tolist()
    assert log["frame_index"].tolist() == frames["frame_index"].tolist()
    position = log[[f"{joint}.pos" for joint in JOINTS]].to_numpy()
    np.testing.assert_allclose(position, frames["observation.state"], atol=1e-4)
    temperature = log[[f"{joint}.temperature" for joint in JOINTS]].to_numpy()
    assert np.all((20 < temperature) & (temperature < 40))  # the cool arm, idle ≈ 28 °C


def test_failed_expert_episodes_are_skipped_and_too_many_stop_the_recording(tmp_path):
    config = demos_config(tmp_path / "lift", "--episodes=1", "--max_failures=1", "--env.episode_length=15")
    with pytest.raises(DemosError, match=r"failed 2 episodes \(seeds \[100000, 100001\]\)"):
        record_demos(config)  # no lift takes 15 ticks
    seeds = json.loads((tmp_path / "lift" / "demos.json").read_text())
    assert seeds["episodes"] == [] and seeds["skipped"] == [100000, 100001]
    assert LeRobotDataset.resume("local/so101_lift", root=tmp_path / "lift").meta.total_episodes == 0


def test_ctrl_c_keeps_the_saved_episodes_and_resume_goes_on_from_the_next_seed(tmp_path, monkeypatch):
    root = tmp_path / "lift"
    act = LiftExpert.act
    calls = {"n": 0}

    def interrupted_in_the_second_episode(self, observation):
        calls["n"] += 1
        if calls["n"] == 250:
            raise KeyboardInterrupt
        return act(self, observation)

    monkeypatch.setattr(LiftExpert, "act", interrupted_in_the_second_episode)
    with pytest.raises(KeyboardInterrupt):
        record_demos(demos_config(root, "--episodes=3"))
    assert LeRobotDataset("local/so101_lift", root=root).num_episodes == 1
    assert sorted(dataset_episode_logs(root)) == [0]
    monkeypatch.setattr(LiftExpert, "act", act)

    result = record_demos(demos_config(root, "--episodes=1", "--resume=true"))
    assert (result.saved, result.total) == (1, 2)
    seeds = json.loads((root / "demos.json").read_text())["episodes"]
    assert [(episode["episode_index"], episode["seed"]) for episode in seeds] == [(0, 100000), (1, 100001)]
    assert sorted(dataset_episode_logs(root)) == [0, 1]
    assert LeRobotDataset("local/so101_lift", root=root).num_episodes == 2


def test_resume_refuses_other_settings_and_a_new_recording_refuses_a_used_folder(two_demos, tmp_path, capsys):
    with pytest.raises(DemosError, match="initial_temperature_c: recorded None, given 60"):
        record_demos(demos_config(two_demos, "--first_seed=7", "--resume=true", "--env.initial_temperature_c=60"))
    assert lerobot_tear(["demos", f"--root={two_demos}"]) == 2
    assert "exists and is not empty; pass --resume=true" in capsys.readouterr().err
    assert lerobot_tear(["demos", f"--root={tmp_path / 'empty'}", "--resume=true"]) == 2
    assert "holds no demonstrations recorded by lerobot-tear demos" in capsys.readouterr().err
