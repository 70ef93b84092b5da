"""`TrainConfig`: every flag of `lerobot-tear train`, defaulting to the paper's recipe (reference code `thermal_adapters/train_sft_rl_kl_bct.py`, Stage 1)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Final

from lerobot_tear.degradation.profiles import TIER_RECIPES, TelemetryBand
from lerobot_tear.servo.variant import load_variant
from lerobot_tear.so101 import JOINTS
from lerobot_tear.tear.action_space import GRIPPER_INDEX, STATE_DIM
from lerobot_tear.tear.configuration_tear import TeARConfig
from lerobot_tear.training.data import DatasetSource
from lerobot_tear.training.targets import FileTargets, NominalTargets, TargetsConfig
from lerobot_tear.validation import check_output_dir

_PAPER: Final[dict[str, Any]] = {f.name: f.default for f in fields(TeARConfig) if f.default is not MISSING}
"""TeARConfig's defaults, the paper's reference adapter."""

RESUME_FREE_FIELDS: Final[frozenset[str]] = frozenset({"output_dir", "resume", "save_freq", "val_freq"})
"""Fields that do not change the trained weights, so a resumed run may set them differently."""


@dataclass
class AdapterOptions:
    """Architecture and correction bounds of the adapter to train (`--adapter.d_model=64`, ...)."""

    # Token width of the Transformer trunk.
    d_model: int = _PAPER["d_model"]
    # Pre-LayerNorm encoder layers.
    n_layers: int = _PAPER["n_layers"]
    # Attention heads; must divide d_model.
    n_heads: int = _PAPER["n_heads"]
    # Feed-forward width of each encoder layer.
    ffn_dim: int = _PAPER["ffn_dim"]
    # Dropout inside the encoder layers while training (paper: 0).
    dropout: float = _PAPER["dropout"]
    # Bound α of the additive residual.
    alpha: float = _PAPER["alpha"]
    # Gain-deviation bound γmax while training (and for the validation loss).
    gamma_max_train: float = _PAPER["gamma_max_train"]
    # γmax the saved adapter deploys with (eval mode).
    gamma_max_deploy: float = _PAPER["gamma_max_deploy"]
    # What a token carries of its telemetry: raw (the paper's: T in °C, C, V) or severity (ours: the gate's
    # coordinates, 0 at its onset and 1 where it is fully open, so no channel outweighs the others).
    token_telemetry: str = _PAPER["token_telemetry"]
    # False trains the no-telemetry baseline: same network, telemetry hidden, gate always open.
    telemetry_inputs: bool = _PAPER["telemetry_inputs"]

    def __post_init__(self) -> None:
        self.adapter_config()  # TeARConfig names any bad value

    def adapter_config(self) -> TeARConfig:
        """The SO-101 adapter: 12-D state, 6 action indices, the gripper passed through."""
        return TeARConfig(
            state_dim=STATE_DIM, action_dim=len(JOINTS), passthrough_indices=(GRIPPER_INDEX,), **asdict(self)
        )


@dataclass
class TrainConfig:
    """One TeAR training run. Give the demonstrations as a LeRobot dataset or as a telemetry log."""

    # LeRobot dataset of SO-101 demonstrations: --dataset.repo_id=user/name [--dataset.root=folder].
    dataset: DatasetSource = field(default_factory=DatasetSource)
    # Or a telemetry log (.parquet / .csv) whose pos and goal_pos columns are the demonstrations.
    log: Path | None = None
    # Servo variant for the action and state scaling; default: the log's recorded variant, else sts3215_c001.
    variant: str | None = None
    # Fraction of the episodes (whole episodes, at least one) held out for the validation loss; 0: none.
    val_fraction: float = 0.1
    # Capacity model the targets invert: nominal, physical, file or randomized (--targets.type=randomized).
    targets: TargetsConfig = field(default_factory=NominalTargets)
    # Telemetry tiers each frame is copied into: paper (clean, mild, moderate, severe, T, C and V stressed
    # together) or per_channel (ours: also each channel and each pair alone at every stressed tier).
    tiers: str = "paper"
    # Adapter architecture and bounds; default: the paper's adapter (401,154 parameters on the SO-101).
    adapter: AdapterOptions = field(default_factory=AdapterOptions)
    # Optimiser steps; the learning rate follows a cosine to 0 over them, without warm-up.
    steps: int = 30_000
    # Tier-augmented samples per step, drawn without replacement.
    batch_size: int = 256
    # AdamW learning rate (default betas and eps); 0 after the last step.
    lr: float = 5e-4
    # AdamW weight decay.
    weight_decay: float = 1e-4
    # Gradient-norm clip.
    grad_clip: float = 1.0
    # Weight of the identity loss L1(output, a_d) on clean samples, added to L1(output, a*).
    identity_weight: float = 3.0
    # Std of Gaussian noise on the action input (targets keep the noise-free action); paper: 0 or 0.15.
    input_noise: float = 0.0
    # Seed of the weights' initialisation, the telemetry draws, the batches and the validation split.
    seed: int = 42
    # Run folder: checkpoints/, last, adapter/ and training_report.json.
    output_dir: Path = Path("outputs/train/tear")
    # Save a checkpoint every this many steps (and at the last step).
    save_freq: int = 5_000
    # Compute the validation loss every this many steps (and at the last step).
    val_freq: int = 1_000
    # Continue the run in output_dir from its last checkpoint, exactly as if it had not stopped.
    resume: bool = False

    def __post_init__(self) -> None:
        if (self.dataset.repo_id is None) == (self.log is None):
            raise ValueError(
                "give the demonstrations either as --dataset.repo_id=... (a LeRobot dataset) or as "
                "--log=path (a telemetry log), not both and not neither"
            )
        for name in ("steps", "batch_size", "save_freq", "val_freq"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"--{name}={value!r} must be a positive integer")
        for name, positive in (
            ("lr", True),
            ("grad_clip", True),
            ("weight_decay", False),
            ("identity_weight", False),
            ("input_noise", False),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
                raise ValueError(
                    f"--{name}={value!r} must be a finite number {'> 0' if positive else '>= 0'}"
                )
        if self.tiers not in TIER_RECIPES:
            raise ValueError(f"--tiers={self.tiers!r} is not one of {list(TIER_RECIPES)}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"--val_fraction={self.val_fraction!r} must be in [0, 1)")
        if self.variant is not None:
            load_variant(self.variant)  # an unknown variant fails here, listing the available ones
        check_output_dir("output_dir", self.output_dir)
        self._make_paths_absolute()

    @property
    def training_tiers(self) -> Mapping[str, TelemetryBand]:
        """The tier set `--tiers` names (`degradation.profiles.TIER_RECIPES`)."""
        return TIER_RECIPES[self.tiers]

    def _make_paths_absolute(self) -> None:
        """Store every path absolute, so the checkpoints' saved config finds the data from any working
        directory when the run is resumed."""
        self.output_dir = self.output_dir.absolute()
        if self.log is not None:
            self.log = self.log.absolute()
        if self.dataset.root is not None:
            self.dataset.root = self.dataset.root.absolute()
        if isinstance(self.targets, FileTargets):
            self.targets.path = self.targets.path.absolute()
