"""`lerobot-tear train` end to end on a tiny local LeRobot dataset (train, stop, `--resume`), its --help, and
the errors bad inputs give."""

import json
import re
import shutil

import numpy as np
import pandas as pd
import pytest
from safetensors.torch import load_file

# The synthetic SO-101 demonstrations of the training tests (tests/training/__init__.py).
from training import smooth_demonstrations, write_dataset, write_log, write_so101_dataset

from lerobot_tear.cli import train as train_command
from lerobot_tear.cli.main import main
from lerobot_tear.tear.modeling_tear import TeARAdapter
from lerobot_tear.training.data import TrainingInputError

from .test_cli import restore_logging  # noqa: F401  (main() configures logging; the fixture undoes it)

TINY_RUN = [
    "--steps=4",
    "--batch_size=32",
    "--adapter.d_model=16",
    "--adapter.n_layers=1",
    "--adapter.n_heads=2",
    "--adapter.ffn_dim=32",
    "--save_freq=2",
    "--val_freq=2",
]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_so101_dataset(tmp_path_factory.mktemp("dataset") / "so101", n_episodes=3, frames=20)


def test_train_then_stop_then_resume_gives_the_adapter_of_an_uninterrupted_run(dataset, tmp_path, capsys):
    repo_id, root = dataset
    out = tmp_path / "run"
    source = [f"--dataset.repo_id={repo_id}", f"--dataset.root={root}"]

    assert (
        main(
            [
                "train",
                *source,
                "--targets",
                "randomized",
                "--targets.n_curves=4",
                f"--output_dir={out}",
                *TINY_RUN,
            ]
        )
        == 0
    )

    printed = capsys.readouterr().out
    assert re.search(
        r"Trained 4 steps \(.* samples/s, .* s\) on 2 episodes of LeRobot dataset local/", printed
    )
    assert f"Adapter: {out / 'adapter'}" in printed
    report = json.loads((out / "training_report.json").read_text())
    assert report["degradation_model"] == {"type": "randomized", "at_floor": "invert", "n_curves": 4, "seed": 0}
    assert TeARAdapter.from_pretrained(out / "adapter").config.d_model == 16
    uninterrupted = load_file(out / "adapter" / "model.safetensors")

    # Stopped right after step 2; `--output_dir --resume` is all it takes to continue (flags come from last).
    shutil.rmtree(out / "checkpoints" / "000004")
    (out / "last").unlink()
    (out / "last").symlink_to("checkpoints/000002")
    assert main(["train", f"--output_dir={out}", "--resume"]) == 0

    assert json.loads((out / "training_report.json").read_text())["resumed_from_step"] == 2
    resumed = load_file(out / "adapter" / "model.safetensors")
    assert all(np.array_equal(resumed[name], uninterrupted[name]) for name in uninterrupted)


def test_help_shows_examples_and_every_flag(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["train", "--help"])

    assert exit_.value.code == 0
    help_ = capsys.readouterr().out
    assert (
        "lerobot-tear train --dataset.repo_id=user/so101_pick --output_dir=outputs/train/tear_pick" in help_
    )
    assert "lerobot-tear train --output_dir=outputs/train/tear_pick --resume" in help_
    for flag in (
        "--log",
        "--targets.type",
        "--adapter.d_model",
        "--identity_weight",
        "--input_noise",
        "--resume",
    ):
        assert flag in help_, flag


def test_a_dataset_without_observation_state_and_action_is_refused_naming_what_it_has(tmp_path):
    key, spec = "observation.environment_state", {"dtype": "float32", "shape": (2,), "names": ["x", "y"]}
    repo_id, root = write_dataset(
        tmp_path / "other", {key: np.zeros((2, 2))}, np.zeros(2, dtype=int), {key: spec}
    )
    argv = [f"--dataset.repo_id={repo_id}", f"--dataset.root={root}", f"--output_dir={tmp_path / 'run'}"]

    # The command raises; `lerobot-tear` (cli.main) prints a TrainingInputError as one line of error.
    with pytest.raises(
        TrainingInputError,
        match=r"has no 'observation\.state' feature; TeAR trains on observation\.state = the SO-101 joint "
        r"positions .*The dataset has: observation\.environment_state \(2,\)",
    ):
        train_command.main(argv)


def test_a_log_with_missing_columns_is_one_line_of_error_and_exit_code_2(tmp_path, capsys):
    positions, goals, episode_index = smooth_demonstrations(n_episodes=2, frames=5)
    log = write_log(tmp_path / "log.parquet", positions, goals, episode_index)
    frame = pd.read_parquet(log).drop(columns=["elbow_flex.goal_pos"])
    frame.to_csv(tmp_path / "partial.csv", index=False)

    assert main(["train", f"--log={tmp_path / 'partial.csv'}", f"--output_dir={tmp_path / 'run'}"]) == 2

    error = capsys.readouterr().err
    assert error.startswith("lerobot-tear train: error: ") and "Traceback" not in error
    assert "partial.csv is missing required columns:\n  - elbow_flex.goal_pos" in error


def test_a_missing_calibrated_model_file_is_one_line_of_error_and_exit_code_2(dataset, tmp_path, capsys):
    repo_id, root = dataset
    missing = tmp_path / "my_arm.json"
    argv = [f"--dataset.repo_id={repo_id}", f"--dataset.root={root}", "--targets.type=file"]

    assert main(["train", *argv, f"--targets.path={missing}", f"--output_dir={tmp_path / 'run'}"]) == 2

    error = capsys.readouterr().err
    assert error.startswith("lerobot-tear train: error: ")
    assert f"calibrated capacity model (--targets.path) {missing} not found" in error


def test_giving_no_demonstrations_names_both_ways_to_give_them(capsys):
    assert main(["train"]) == 2
    assert "--dataset.repo_id=... (a LeRobot dataset) or as --log=path" in capsys.readouterr().err


def test_a_run_resumed_from_another_working_directory_finds_its_data(tmp_path, monkeypatch):
    data, elsewhere = tmp_path / "data", tmp_path / "elsewhere"
    elsewhere.mkdir()
    data.mkdir()
    write_log(data / "demos.parquet", *smooth_demonstrations(n_episodes=3, frames=20))
    monkeypatch.chdir(data)
    assert main(["train", "--log=demos.parquet", "--output_dir=../run", *TINY_RUN]) == 0
    run = tmp_path / "run"
    shutil.rmtree(run / "checkpoints" / "000004")  # stopped right after step 2
    (run / "last").unlink()
    (run / "last").symlink_to("checkpoints/000002")

    monkeypatch.chdir(elsewhere)
    assert main(["train", f"--output_dir={run}", "--resume"]) == 0

    assert json.loads((run / "training_report.json").read_text())["resumed_from_step"] == 2
    assert list(elsewhere.iterdir()) == []
