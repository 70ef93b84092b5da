"""The training loop: the SFT loss, AdamW under a cosine schedule to 0, validation on held-out episodes,
checkpoints that resume to the very same weights, and runs that are a deterministic function of their seed."""

import json
import math
import shutil

import draccus
import pytest
import torch
from safetensors.torch import load_file

from lerobot_tear.degradation.profiles import TIER_RECIPES
from lerobot_tear.tear.modeling_tear import TeARAdapter
from lerobot_tear.training.checkpoint import load_training_state
from lerobot_tear.training.config import AdapterOptions, TrainConfig
from lerobot_tear.training.data import DatasetSource, TrainingInputError, from_lerobot_dataset
from lerobot_tear.training.targets import RandomizedTargets
from lerobot_tear.training.trainer import forward_where_gated, sft_loss, train

from . import smooth_demonstrations, write_log, write_so101_dataset

TINY_ADAPTER = AdapterOptions(d_model=16, n_layers=1, n_heads=2, ffn_dim=32)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """6 episodes × 40 frames: 5 episodes (800 tier-augmented samples) train, 1 validates."""
    return write_so101_dataset(tmp_path_factory.mktemp("dataset") / "so101", n_episodes=6, frames=40)


def tiny_run(dataset, output_dir, **overrides) -> TrainConfig:
    repo_id, root = dataset
    settings = {"steps": 20, "batch_size": 64, "save_freq": 10, "val_freq": 5, "val_fraction": 0.2}
    return TrainConfig(
        dataset=DatasetSource(repo_id, root),
        output_dir=output_dir,
        **({"adapter": TINY_ADAPTER} | settings | overrides),
    )


def final_weights(output_dir) -> dict[str, torch.Tensor]:
    return load_file(output_dir / "adapter" / "model.safetensors")


def assert_same_weights(a, b):
    assert a.keys() == b.keys()
    for name in a:
        assert torch.equal(a[name], b[name]), name


# --- the loss and its inputs ------------------------------------------------------------------------


def test_the_loss_is_the_target_l1_plus_the_weighted_identity_l1_on_clean_samples():
    output = torch.tensor([[0.5, 0.0], [0.2, -0.4]])
    target = torch.tensor([[1.0, 0.0], [0.2, -0.4]])
    demo = torch.tensor([[0.5, 0.0], [0.1, -0.2]])
    clean = torch.tensor([False, True])

    loss = sft_loss(output, target, demo, clean, identity_weight=3.0)

    assert loss.target.item() == pytest.approx(0.5 / 4)  # mean over every sample and index
    assert loss.identity.item() == pytest.approx((0.1 + 0.2) / 2)  # mean over the clean sample's indices
    assert loss.total.item() == pytest.approx(0.125 + 3.0 * 0.15)


def test_a_batch_without_clean_samples_has_no_identity_term():
    output, target = torch.zeros(3, 2), torch.ones(3, 2)

    loss = sft_loss(output, target, target, torch.zeros(3, dtype=torch.bool), identity_weight=3.0)

    assert loss.identity.item() == 0.0 and loss.total.item() == pytest.approx(1.0)


def test_input_noise_perturbs_only_the_correctable_action_inputs_within_bounds(
    dataset, tmp_path, monkeypatch
):
    seen = []
    forward = TeARAdapter.forward

    def spy(adapter, state, action, telemetry, **kwargs):
        if adapter.training:
            seen.append(action.clone())
        return forward(adapter, state, action, telemetry, **kwargs)

    monkeypatch.setattr(TeARAdapter, "forward", spy)
    train(tiny_run(dataset, tmp_path / "run", steps=3, input_noise=0.5), progress=False)

    inputs = torch.cat(seen)
    demo = torch.as_tensor(from_lerobot_dataset(*dataset).action, dtype=torch.float32)
    # Only the samples with an open gate reach the network (see the next test), at most the 3 × 64 drawn.
    assert inputs.shape[1] == 6 and 0 < len(inputs) <= 3 * 64 and inputs.abs().max() <= 1.0
    assert torch.isin(inputs[:, 5], demo[:, 5]).all()  # the gripper (pass-through) input is the demonstration
    assert not torch.isin(inputs[:, :5], demo[:, :5]).any()  # every arm input is perturbed
    assert (inputs[:, :5].abs() == 1.0).any()  # and clipped to the action bounds


def test_skipping_clean_samples_changes_neither_the_output_nor_the_gradients():
    torch.manual_seed(0)
    adapter = TeARAdapter(state_dim=12, action_dim=6).train()
    for head in (adapter.gain_head, adapter.residual_head):  # non-zero heads so the open rows do change
        torch.nn.init.normal_(head.weight, std=0.5)
    state, action = torch.randn(8, 12), torch.rand(8, 6) * 2 - 1
    telemetry = torch.tensor([40.0, 0.3, 1.0]).repeat(8, 6, 1)  # nominal: the gate is closed
    telemetry[::2, 1, 0] = 70.0  # every other sample has a hot shoulder_lift
    target = torch.zeros(8, 6)

    def output_and_gradients(forward):
        adapter.zero_grad()
        output = forward(adapter, state, action, telemetry)
        (output - target).abs().sum().backward()
        return output.detach(), [p.grad.clone() for p in adapter.parameters() if p.grad is not None]

    full, full_grads = output_and_gradients(TeARAdapter.__call__)
    skipped, skipped_grads = output_and_gradients(forward_where_gated)

    assert torch.equal(skipped[1::2], action[1::2]) and not torch.equal(skipped[::2], action[::2])
    torch.testing.assert_close(skipped, full, rtol=0, atol=1e-6)
    assert len(skipped_grads) == len(full_grads) > 0
    for a, b in zip(skipped_grads, full_grads):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)


# --- a run ----------------------------------------------------------------------------------------------


def test_a_run_writes_checkpoints_the_last_link_the_final_adapter_and_a_report(dataset, tmp_path):
    out = tmp_path / "run"

    report = train(tiny_run(dataset, out, targets=RandomizedTargets()), progress=False)

    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["000010", "000020"]
    assert (out / "last").resolve() == (out / "checkpoints" / "000020").resolve()
    for checkpoint in (out / "checkpoints").iterdir():
        names = {p.name for p in checkpoint.iterdir()}
        assert names == {"config.json", "model.safetensors", "train_config.json", "training_state.pt"}
    adapter = TeARAdapter.from_pretrained(out / "adapter", state_dim=12, action_dim=6)
    assert adapter.config.d_model == 16 and adapter.config.passthrough_indices == (5,)
    assert adapter.config.gamma_max_train == 0.5 and adapter.config.gamma_max_deploy == 0.75
    assert_same_weights(final_weights(out), load_file(out / "last" / "model.safetensors"))

    saved = json.loads((out / "training_report.json").read_text())
    assert saved["steps"] == report.steps == 20
    assert saved["parameter_count"] == adapter.num_parameters()
    assert saved["degradation_model"] == {"type": "randomized", "at_floor": "invert", "n_curves": 64, "seed": 0}
    assert "local/so101_demos" in saved["data_source"] and saved["servo_variant"] == "sts3215_c001"
    assert (saved["train_episodes"], saved["val_episodes"], saved["train_samples"]) == (5, 1, 4 * 5 * 40)
    assert [step for step, _ in saved["val_history"]] == [5, 10, 15, 20]
    assert saved["final_val_loss"] == saved["val_history"][-1][1]
    assert set(saved["val_target_error_by_tier"]) == {"clean", "mild", "moderate", "severe"}
    assert saved["samples_per_s"] > 0 and saved["time_s"] > 0 and saved["resumed_from_step"] is None


def test_the_learning_rate_follows_a_cosine_from_lr_to_0_without_warm_up(dataset, tmp_path):
    out = tmp_path / "run"

    train(tiny_run(dataset, out, save_freq=5), progress=False)

    for step in (5, 10, 15, 20):
        state = load_training_state(out / "checkpoints" / f"{step:06d}")
        (lr,) = {group["lr"] for group in state["optimizer"]["param_groups"]}
        assert lr == pytest.approx(5e-4 * (1 + math.cos(math.pi * step / 20)) / 2, abs=1e-12), step
    assert lr == 0.0  # reached at the last step
    assert state["optimizer"]["param_groups"][0]["weight_decay"] == 1e-4


def test_the_validation_loss_falls_as_the_adapter_learns(dataset, tmp_path):
    report = train(tiny_run(dataset, tmp_path / "run", steps=100, val_freq=10, lr=2e-3), progress=False)

    losses = [loss for _, loss in report.val_history]
    assert losses[-1] < 0.85 * losses[0], losses
    assert report.val_target_error_by_tier["clean"] < report.val_target_error_by_tier["severe"]


# --- determinism and resume -----------------------------------------------------------------------------


def test_a_run_is_a_deterministic_function_of_its_seed(dataset, tmp_path):
    runs = {
        name: train(tiny_run(dataset, tmp_path / name, steps=10, seed=seed), progress=False)
        and tmp_path / name
        for name, seed in (("first", 7), ("again", 7), ("other", 8))
    }

    assert_same_weights(final_weights(runs["first"]), final_weights(runs["again"]))
    assert not torch.equal(
        final_weights(runs["first"])["gain_head.weight"], final_weights(runs["other"])["gain_head.weight"]
    )


def test_resuming_a_stopped_run_ends_with_the_same_weights_as_the_uninterrupted_run(dataset, tmp_path):
    # Input noise, dropout and DR targets use every random stream a run has.
    recipe = {
        "input_noise": 0.1,
        "adapter": AdapterOptions(16, 1, 2, 32, dropout=0.1),
        "targets": RandomizedTargets(),
    }
    uninterrupted, stopped = tmp_path / "uninterrupted", tmp_path / "stopped"
    train(tiny_run(dataset, uninterrupted, **recipe), progress=False)
    train(tiny_run(dataset, stopped, **recipe), progress=False)
    # As if the process had died right after saving step 10.
    shutil.rmtree(stopped / "checkpoints" / "000020")
    shutil.rmtree(stopped / "adapter")
    (stopped / "last").unlink()
    (stopped / "last").symlink_to("checkpoints/000010")

    report = train(tiny_run(dataset, stopped, resume=True, val_freq=2, **recipe), progress=False)

    assert report.resumed_from_step == 10 and report.steps == 20
    assert_same_weights(final_weights(stopped), final_weights(uninterrupted))
    state = load_training_state(stopped / "last")
    assert {"py_rng_state", "np_rng_state_values", "torch_rng_state"} <= set(state["rng"])


def test_resuming_refuses_settings_that_would_train_differently(dataset, tmp_path):
    out = tmp_path / "run"
    train(tiny_run(dataset, out, steps=10), progress=False)

    with pytest.raises(TrainingInputError, match=r"settings changed \(steps: checkpoint 10, now 30\)"):
        train(tiny_run(dataset, out, steps=30, resume=True), progress=False)


def test_a_checkpoint_saved_before_the_tiers_flag_existed_resumes_as_the_papers_tiers(dataset, tmp_path):
    out = tmp_path / "run"
    train(tiny_run(dataset, out, steps=10), progress=False)
    saved_config = out / "last" / "train_config.json"
    flags = json.loads(saved_config.read_text())
    del flags["tiers"]
    saved_config.write_text(json.dumps(flags))

    assert train(tiny_run(dataset, out, steps=10, resume=True), progress=False).resumed_from_step == 10
    with pytest.raises(TrainingInputError, match=r"tiers: checkpoint 'paper', now 'per_channel'"):
        train(tiny_run(dataset, out, steps=10, tiers="per_channel", resume=True), progress=False)


def test_resuming_refuses_demonstrations_that_changed(tmp_path):
    positions, goals, episode_index = smooth_demonstrations(n_episodes=3, frames=40)
    log = write_log(tmp_path / "demos.parquet", positions, goals, episode_index)
    config = TrainConfig(log=log, output_dir=tmp_path / "run", steps=10, batch_size=64, adapter=TINY_ADAPTER)
    train(config, progress=False)
    log.unlink()
    write_log(log, positions, goals + 1.0, episode_index)

    with pytest.raises(TrainingInputError, match=r"the demonstrations differ from those it was trained on"):
        train(TrainConfig(**{**vars(config), "resume": True}), progress=False)


def test_a_new_run_never_overwrites_an_existing_one_and_resume_needs_a_checkpoint(dataset, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")

    with pytest.raises(FileExistsError, match=r"already holds a run; pass --resume=true to continue it"):
        train(tiny_run(dataset, out), progress=False)
    with pytest.raises(FileNotFoundError, match=r"nothing to resume in .*run: it has no last checkpoint"):
        train(tiny_run(dataset, out, resume=True), progress=False)


def test_per_channel_tiers_are_a_flag_and_the_report_names_them_with_an_error_for_each(dataset, tmp_path):
    repo_id, root = dataset
    flags = [f"--dataset.repo_id={repo_id}", f"--dataset.root={root}", f"--output_dir={tmp_path / 'run'}"]
    config = draccus.parse(TrainConfig, args=[*flags, "--tiers=per_channel", "--val_fraction=0.2"])
    config.adapter, config.steps, config.batch_size = TINY_ADAPTER, 2, 64

    train(config, progress=False)

    saved = json.loads((tmp_path / "run" / "training_report.json").read_text())
    assert saved["tiers"] == "per_channel"
    assert list(saved["val_target_error_by_tier"]) == list(TIER_RECIPES["per_channel"])
    assert saved["train_samples"] == 22 * 5 * 40


def test_a_batch_larger_than_the_augmented_data_is_refused(dataset, tmp_path):
    with pytest.raises(
        TrainingInputError, match=r"--batch_size=1000 exceeds the 800 tier-augmented training"
    ):
        train(tiny_run(dataset, tmp_path / "run", batch_size=1000), progress=False)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"log": "also.parquet"}, r"either as --dataset\.repo_id=\.\.\. .* or as --log=path"),
        ({"steps": 0}, r"--steps=0 must be a positive integer"),
        ({"lr": -1.0}, r"--lr=-1\.0 must be a finite number > 0"),
        ({"val_fraction": 1.0}, r"--val_fraction=1\.0 must be in \[0, 1\)"),
        ({"tiers": "single"}, r"--tiers='single' is not one of \['paper', 'per_channel'\]"),
    ],
)
def test_bad_settings_are_refused_naming_the_flag(dataset, tmp_path, overrides, message):
    with pytest.raises(ValueError, match=message):
        tiny_run(dataset, tmp_path, **overrides)
