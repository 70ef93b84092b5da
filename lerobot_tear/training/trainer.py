"""TeAR's severity-tier supervised training (paper §Training and appendix "Supervised training and telemetry
curriculum"; reference recipe: the TeAR reference code's `thermal_adapters/train_sft_rl_kl_bct.py`, Stage 1).

    data      demonstrations × the tiers of `--tiers` (paper: clean, mild, moderate, severe), targets a* under
              `config.targets`
    each step 256 samples drawn without replacement; action input a_d (+ optional noise, clipped to [−1, 1])
    loss      L1(output, a*) + 3.0 × L1(output[clean], a_d[clean])   (identity term on the noise-free a_d)
    optimiser AdamW(lr 5e-4, weight decay 1e-4), cosine annealing to 0 over `steps`, no warm-up, grad clip 1.0
    bounds    γmax_train while training and for the validation loss; the saved adapter deploys γmax_deploy

The identity term can only matter where the gate is open: on clean telemetry the gate is closed, the output
is the input, and the term is a constant (0 without input noise), as in the reference implementation.

`train(config)` writes into `config.output_dir`: checkpoints (`lerobot_tear.training.checkpoint`), the final
adapter in `adapter/` and `training_report.json`. A run is a deterministic function of its config and data;
`--resume=true` continues one from its last checkpoint to the same final weights.
"""

from __future__ import annotations

import json
import time
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Final, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from lerobot.utils.random_utils import deserialize_rng_state, serialize_rng_state, set_seed
from torch import Tensor
from torch.optim.lr_scheduler import CosineAnnealingLR
from tqdm import tqdm

from lerobot_tear.tear.modeling_tear import TeARAdapter
from lerobot_tear.training.checkpoint import (
    TRAINING_STATE_FILENAME,
    check_resumable,
    last_checkpoint,
    load_training_state,
    resume_advice,
    save_checkpoint,
)
from lerobot_tear.training.config import TrainConfig
from lerobot_tear.training.data import TrainingInputError, load_demonstrations, split_by_episode
from lerobot_tear.training.targets import SupervisedSet, augment_by_tier

ADAPTER_DIR: Final[str] = "adapter"
REPORT_FILENAME: Final[str] = "training_report.json"
TRAIN_LOSS_WINDOW: Final[int] = 100
"""The reported training loss is the mean batch loss of the last this many steps."""
EVAL_CHUNK: Final[int] = 4096
"""Samples per forward pass when computing the validation loss."""


class SftLoss(NamedTuple):
    """The training objective and its two terms (scalars)."""

    total: Tensor
    target: Tensor
    """L1(output, a*) over every sample and index."""
    identity: Tensor
    """L1(output, a_d) over the clean samples' indices (0 when the batch has none)."""


def sft_loss(
    output: Tensor, target: Tensor, demo_action: Tensor, clean: Tensor, identity_weight: float
) -> SftLoss:
    """L1(output, a*) + identity_weight × L1(output[clean], a_d[clean]); tensors [B, A], clean [B]."""
    target_term = F.l1_loss(output, target)
    identity_term = F.l1_loss(output[clean], demo_action[clean]) if clean.any() else output.new_zeros(())
    return SftLoss(target_term + identity_weight * identity_term, target_term, identity_term)


class _Samples(NamedTuple):
    """A `SupervisedSet` as float32 tensors, indexable by rows."""

    state: Tensor
    action: Tensor
    telemetry: Tensor
    target: Tensor
    clean: Tensor

    @classmethod
    def of(cls, samples: SupervisedSet) -> _Samples:
        floats = (samples.state, samples.action, samples.telemetry, samples.target)
        return cls(*(torch.as_tensor(x, dtype=torch.float32) for x in floats), torch.as_tensor(samples.clean))

    def rows(self, index: Tensor | slice) -> _Samples:
        return _Samples(*(tensor[index] for tensor in self))


def forward_where_gated(adapter: TeARAdapter, state: Tensor, action: Tensor, telemetry: Tensor) -> Tensor:
    """`adapter(state, action, telemetry)`, running the network only on samples whose gate is open somewhere.

    Where every index's gate is closed (the clean tier: a quarter of each batch with the paper's tiers) the
    adapter returns its input bit for bit whatever the weights, so those rows carry no gradient; filling
    them in directly gives the same output tensor, loss and gradients for less compute.
    """
    with torch.no_grad():
        gated = adapter.gate(telemetry).gt(0.0).any(dim=1)
    if bool(gated.all()):
        return adapter(state, action, telemetry)
    output = action.clone()
    if bool(gated.any()):
        output[gated] = adapter(state[gated], action[gated], telemetry[gated])
    return output


class Trainer:
    """One run's adapter, optimiser, LR schedule, samples and step; `run()` trains up to `config.steps`.

    Randomness: batch draws use the trainer's own numpy Generator (its `choice` without replacement costs
    O(batch), where the legacy global one shuffles the whole training set every step); the weights'
    initialisation, input noise and dropout use torch's global RNG. All are seeded with `config.seed` and
    their states travel in every checkpoint.
    """

    def __init__(
        self,
        config: TrainConfig,
        train_set: SupervisedSet,
        val_set: SupervisedSet | None,
        data_fingerprint: str,
    ) -> None:
        if config.batch_size > len(train_set):
            raise TrainingInputError(
                f"--batch_size={config.batch_size} exceeds the {len(train_set)} tier-augmented training "
                "samples; lower it or train on more demonstrations"
            )
        self.config = config
        self.data_fingerprint = data_fingerprint
        set_seed(config.seed)
        self._batch_rng = np.random.default_rng(config.seed)
        self.adapter = TeARAdapter(config.adapter.adapter_config()).train()
        self.optimizer = torch.optim.AdamW(
            self.adapter.parameters(), lr=config.lr, weight_decay=config.weight_decay
        )
        self.scheduler = CosineAnnealingLR(self.optimizer, T_max=config.steps)
        self.train_samples = _Samples.of(train_set)
        self.val_set = val_set
        self.val_samples = None if val_set is None else _Samples.of(val_set)
        self.step = 0
        self.recent_losses: deque[float] = deque(maxlen=TRAIN_LOSS_WINDOW)
        self.val_history: list[tuple[int, float]] = []

    def train_step(self) -> float:
        """One optimiser step on a fresh batch; returns its loss."""
        config = self.config
        rows = self._batch_rng.choice(len(self.train_samples.action), config.batch_size, replace=False)
        batch = self.train_samples.rows(torch.from_numpy(rows))
        action = batch.action
        if config.input_noise > 0:
            noisy = (action + config.input_noise * torch.randn_like(action)).clamp(-1.0, 1.0)
            # Pass-through indices stay as they are.
            action = torch.where(self.adapter.passthrough, action, noisy)
        output = forward_where_gated(self.adapter, batch.state, action, batch.telemetry)
        loss = sft_loss(output, batch.target, batch.action, batch.clean, config.identity_weight).total
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.adapter.parameters(), config.grad_clip)
        self.optimizer.step()
        self.scheduler.step()
        self.step += 1
        self.recent_losses.append(loss.item())
        return self.recent_losses[-1]

    @torch.no_grad()
    def predict(self, samples: _Samples) -> Tensor:
        """Adapter output [M, A] in eval mode with the training bound γmax_train (the validation setting)."""
        self.adapter.eval()
        gamma_max = self.adapter.config.gamma_max_train
        chunks = (samples.rows(slice(i, i + EVAL_CHUNK)) for i in range(0, len(samples.action), EVAL_CHUNK))
        outputs = [self.adapter(c.state, c.action, c.telemetry, gamma_max=gamma_max) for c in chunks]
        self.adapter.train()
        return torch.cat(outputs)

    def validation_loss(self) -> float:
        """The training objective on the held-out episodes' samples (no input noise)."""
        samples = self.val_samples
        output = self.predict(samples)
        loss = sft_loss(output, samples.target, samples.action, samples.clean, self.config.identity_weight)
        return loss.total.item()

    def val_target_errors(self) -> dict[str, float]:
        """Mean |output − a*| on the held-out episodes' samples, per tier."""
        error = (self.predict(self.val_samples) - self.val_samples.target).abs().numpy()
        tiers = self.val_set.tier
        return {name: float(error[tiers == k].mean()) for k, name in enumerate(self.val_set.tiers)}

    def run(self, progress: bool = True) -> None:
        """Train to `config.steps`, validating every `val_freq` and checkpointing every `save_freq` steps."""
        config = self.config
        with tqdm(
            total=config.steps,
            initial=self.step,
            desc="training",
            unit="step",
            disable=not progress,
            mininterval=0.5,
        ) as bar:
            while self.step < config.steps:
                self.train_step()
                last = self.step == config.steps
                if self.val_samples is not None and (self.step % config.val_freq == 0 or last):
                    self.val_history.append((self.step, self.validation_loss()))
                bar.update()
                bar.set_postfix(self._postfix(), refresh=False)
                if self.step % config.save_freq == 0 or last:
                    save_checkpoint(config.output_dir, self.step, self.adapter, config, self.state_dict())

    def state_dict(self) -> dict[str, Any]:
        """Everything but the weights that a resumed run needs (see `resume`)."""
        return {
            "step": self.step,
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "rng": serialize_rng_state(),
            "batch_rng": self._batch_rng.bit_generator.state,
            "recent_losses": list(self.recent_losses),
            "val_history": self.val_history,
            "data_fingerprint": self.data_fingerprint,
        }

    def resume(self, checkpoint: Path) -> None:
        """Continue from a checkpoint folder: its weights, optimiser, schedule, RNG states and history."""
        state = load_training_state(checkpoint)
        if state["data_fingerprint"] != self.data_fingerprint:
            raise TrainingInputError(
                f"cannot resume {checkpoint}: the demonstrations differ from those it was trained on "
                "(the dataset or log changed); train into a new --output_dir"
            )
        advice = resume_advice(checkpoint.parent.parent)
        try:
            self.adapter.load_state_dict(TeARAdapter.from_pretrained(checkpoint).state_dict())
        except (ValueError, RuntimeError) as error:  # unreadable weights, or not this run's architecture
            problem = " ".join(str(error).split())
            raise TrainingInputError(
                f"cannot resume: the adapter in {checkpoint} (config.json, model.safetensors) does not load "
                f"into this run's adapter ({problem}); {advice}"
            ) from None
        try:
            self.optimizer.load_state_dict(state["optimizer"])
            self.scheduler.load_state_dict(state["scheduler"])
            deserialize_rng_state(state["rng"])
            self._batch_rng.bit_generator.state = state["batch_rng"]
            self.step = int(state["step"])
            self.recent_losses.extend(float(loss) for loss in state["recent_losses"])
            self.val_history = [(int(step), float(loss)) for step, loss in state["val_history"]]
        except (KeyError, ValueError, TypeError, RuntimeError) as error:  # saved by another run, or altered
            state_file = checkpoint / TRAINING_STATE_FILENAME
            raise TrainingInputError(
                f"cannot resume: {state_file} does not fit this run ({error}); {advice}"
            ) from None

    @property
    def train_loss(self) -> float:
        """Mean batch loss over the last `TRAIN_LOSS_WINDOW` steps."""
        return float(np.mean(self.recent_losses))

    def _postfix(self) -> dict[str, str]:
        postfix = {"loss": f"{self.train_loss:.4f}"}
        if self.val_history:
            postfix["val"] = f"{self.val_history[-1][1]:.4f}"
        return postfix


@dataclass(frozen=True)
class TrainingReport:
    """What `training_report.json` records about a finished run."""

    steps: int
    final_train_loss: float
    """Mean batch loss of the last `TRAIN_LOSS_WINDOW` steps."""
    final_val_loss: float | None
    val_target_error_by_tier: dict[str, float] | None
    """Mean |output − a*| on the held-out episodes per tier, with the training bound γmax_train."""
    val_history: list[tuple[int, float]]
    time_s: float
    """Wall time of this `train` call (data preparation included)."""
    samples_per_s: float
    """Training samples per second of this call's training loop (validation and checkpoints included)."""
    resumed_from_step: int | None
    degradation_model: dict[str, Any]
    tiers: str
    """The augmentation's tier set (`--tiers`)."""
    data_source: str
    servo_variant: str
    train_episodes: int
    val_episodes: int
    train_samples: int
    parameter_count: int
    seed: int

    def save(self, path: Path) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=2) + "\n")


def train(config: TrainConfig, *, progress: bool = True) -> TrainingReport:
    """Run (or, with `config.resume`, continue) a training run; returns its report."""
    started = time.perf_counter()
    checkpoint = _prepare_output_dir(config)
    models = config.targets.capacity_models()
    demonstrations = load_demonstrations(config.dataset, config.log, config.variant)
    train_demos, val_demos = split_by_episode(demonstrations, config.val_fraction, config.seed)
    train_rng, val_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(config.seed).spawn(2))
    passthrough = config.adapter.adapter_config().passthrough_indices  # targets keep ρ = 1 where TeAR passes
    tiers = config.training_tiers
    at_floor = config.targets.at_floor
    train_set = augment_by_tier(train_demos, models, train_rng, tiers, passthrough, at_floor)
    val_set = (
        None if val_demos is None else augment_by_tier(val_demos, models, val_rng, tiers, passthrough, at_floor)
    )
    trainer = Trainer(config, train_set, val_set, demonstrations.fingerprint())
    if checkpoint is not None:
        trainer.resume(checkpoint)
    first_step, loop_started = trainer.step, time.perf_counter()
    trainer.run(progress)
    loop_time = time.perf_counter() - loop_started
    trainer.adapter.save_pretrained(config.output_dir / ADAPTER_DIR)
    report = TrainingReport(
        steps=trainer.step,
        final_train_loss=trainer.train_loss,
        final_val_loss=trainer.val_history[-1][1] if trainer.val_history else None,
        val_target_error_by_tier=None if val_set is None else trainer.val_target_errors(),
        val_history=trainer.val_history,
        time_s=time.perf_counter() - started,
        samples_per_s=(trainer.step - first_step) * config.batch_size / loop_time,
        resumed_from_step=first_step if checkpoint is not None else None,
        degradation_model=config.targets.describe(),
        tiers=config.tiers,
        data_source=demonstrations.source,
        servo_variant=demonstrations.variant,
        train_episodes=len(train_demos.episodes),
        val_episodes=0 if val_demos is None else len(val_demos.episodes),
        train_samples=len(train_set),
        parameter_count=trainer.adapter.num_parameters(),
        seed=config.seed,
    )
    report.save(config.output_dir / REPORT_FILENAME)
    return report


def _prepare_output_dir(config: TrainConfig) -> Path | None:
    """The checkpoint to resume (None for a new run); refuses to overwrite an existing run.

    A new run's folder is made by its first checkpoint, so a run that fails or is stopped before it saved
    anything leaves no empty folder behind.
    """
    output_dir = Path(config.output_dir)
    if config.resume:
        checkpoint = last_checkpoint(output_dir)
        check_resumable(checkpoint, config)
        return checkpoint
    if output_dir.exists() and any(output_dir.iterdir()):
        raise FileExistsError(
            f"{output_dir} already holds a run; pass --resume=true to continue it, "
            "or choose another --output_dir"
        )
    return None
