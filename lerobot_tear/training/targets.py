"""TeAR's supervision: the capacity model the targets invert, and the four-tier telemetry augmentation.

    a*(a_d, τ) = clip(a_d / max(ρ̃(τ), 0.05), −1, 1),  ρ̃_j = ρ_T(T_j)·ρ_C(C_j)·ρ_V(V_j)  (paper eq. sftarget)

Every demonstration frame is replicated once per tier (`--tiers`, `TIER_RECIPES`; the paper's: clean, mild,
moderate, severe), each copy with T, C and V drawn i.i.d. uniform per joint within the tier's ranges.
Pass-through indices (the gripper) get ρ̃ = 1, so their target is the demonstration command. The capacity
model is a registered choice, `--targets.type=...`:

- `nominal`: the paper's linear curves (`NOMINAL`, reference code `env/thermal_model.py`);
- `physical`: derived from the servo model of `variant`, or of a calibrated-model file (`--targets.model=FILE`,
  with `--targets.effects` on top), by `physical_capacity_model`;
- `file`: a calibrated model, JSON as `CapacityModel.to_dict` writes it ({"T": {...}, "C": ..., "V": ...});
- `randomized`: DR-TeAR, each sample assigned one of the triples `sample_curve_set(n_curves, seed)`.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import draccus
import numpy as np

from lerobot_tear.degradation.action_model import compensation_target, supervision_capacity
from lerobot_tear.degradation.curves import NOMINAL, CapacityModel
from lerobot_tear.degradation.physical import physical_capacity_model
from lerobot_tear.degradation.profiles import TRAINING_TIERS, TelemetryBand, clean_mask
from lerobot_tear.degradation.sampler import DR_COUNT, DR_SEED, sample_curve_set
from lerobot_tear.json_files import read_json_object
from lerobot_tear.servo.calibrated import build_servo_model
from lerobot_tear.servo.effect import load_effect_modules
from lerobot_tear.servo.variant import DEFAULT_VARIANT, load_variant
from lerobot_tear.tear.action_space import GRIPPER_INDEX
from lerobot_tear.training.data import Demonstrations, TrainingInputError


@dataclass
class TargetsConfig(draccus.ChoiceRegistry, abc.ABC):
    """Which capacity model ρ̃ the supervision targets invert."""

    @abc.abstractmethod
    def capacity_models(self) -> list[CapacityModel]:
        """The models samples are assigned to, uniformly at random (a single model: every sample)."""

    def describe(self) -> dict[str, Any]:
        """`{"type": name, **options}`, for reports."""
        return {"type": TargetsConfig.get_choice_name(type(self)), **draccus.encode(self)}


@TargetsConfig.register_subclass("nominal")
@dataclass
class NominalTargets(TargetsConfig):
    """The paper's linear curves T 43→75 °C, C 0.60→1.00, V 0.90→0.50 (the reference checkpoints' targets)."""

    def capacity_models(self) -> list[CapacityModel]:
        return [NOMINAL]


@TargetsConfig.register_subclass("physical")
@dataclass
class PhysicalTargets(TargetsConfig):
    """Curves derived from the servo model (kt/R against temperature, supply ratio, current limit)."""

    # Servo variant whose model gives the curves, e.g. sts3215_c018 (--variant only sets the action scaling).
    variant: str = DEFAULT_VARIANT
    # Calibrated servo-model file (e.g. from the model-gap workflow) to derive the curves from instead.
    model: Path | None = None
    # Effects switched or tuned on top, in the --effects syntax of `lerobot-tear effects`.
    effects: str = ""
    # Modules registering effects of your own that the model file names (dotted names or .py paths).
    effect_modules: str = ""

    def __post_init__(self) -> None:
        if self.effect_modules:
            load_effect_modules(self.effect_modules)
        load_variant(self.variant)  # an unknown variant fails here, listing the available ones

    def capacity_models(self) -> list[CapacityModel]:
        try:
            model = build_servo_model(self.variant, self.effects, self.model)
            return [physical_capacity_model(model)]
        except ValueError as error:
            raise TrainingInputError(f"--targets.type=physical: {error}") from None


@TargetsConfig.register_subclass("file")
@dataclass
class FileTargets(TargetsConfig):
    """A calibrated capacity model read from a JSON file."""

    # JSON file {"T": {...}, "C": {...}, "V": {...}} as written by CapacityModel.to_dict.
    path: Path | None = None

    def __post_init__(self) -> None:
        if self.path is None:
            raise ValueError("--targets.type=file needs --targets.path=<calibrated capacity model .json>")

    def capacity_models(self) -> list[CapacityModel]:
        path = Path(self.path)
        data = read_json_object(path, "calibrated capacity model (--targets.path)", TrainingInputError)
        try:
            return [CapacityModel.from_dict(data)]
        except (TypeError, ValueError) as error:
            raise TrainingInputError(f"calibrated capacity model {path}: {error}") from None


@TargetsConfig.register_subclass("randomized")
@dataclass
class RandomizedTargets(TargetsConfig):
    """DR-TeAR: targets spread over sampled curve triples, so no single assumed model is imitated."""

    # Number of curve triples (reference: 64).
    n_curves: int = DR_COUNT
    # Seed of the curve sampler (reference: 0); independent of the training seed.
    seed: int = DR_SEED

    def __post_init__(self) -> None:
        if self.n_curves < 1:
            raise ValueError(f"--targets.n_curves must be at least 1, got {self.n_curves}")

    def capacity_models(self) -> list[CapacityModel]:
        return sample_curve_set(self.n_curves, self.seed)


@dataclass(frozen=True, eq=False)
class SupervisedSet:
    """Tier-augmented supervised samples: M = (number of tiers) × (demonstration frames)."""

    state: np.ndarray
    """[M, 12] robot state."""
    action: np.ndarray
    """[M, 6] demonstration command a_d (the adapter's action input)."""
    telemetry: np.ndarray
    """[M, 6, 3] sampled (T °C, C, V) per joint."""
    target: np.ndarray
    """[M, 6] compensation target a*."""
    clean: np.ndarray
    """[M] bool: nominal telemetry on every joint (`clean_mask`), where the identity loss applies."""
    tier: np.ndarray
    """[M] index into `tiers` of the tier each sample was drawn from."""
    tiers: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.action)


def augment_by_tier(
    demonstrations: Demonstrations,
    models: Sequence[CapacityModel],
    rng: np.random.Generator,
    tiers: Mapping[str, TelemetryBand] = TRAINING_TIERS,
    passthrough_indices: Sequence[int] = (GRIPPER_INDEX,),
) -> SupervisedSet:
    """One copy of every frame per tier, telemetry drawn in the tier, and the target a* under one of `models`
    (`TargetsConfig.capacity_models()`), each sample's drawn uniformly.

    Draw order on `rng`: each tier's telemetry (tier order), then the capacity-model assignment.
    """
    n, n_joints = demonstrations.action.shape
    telemetry = np.concatenate([band.sample(rng, n_joints, batch=n) for band in tiers.values()])
    action = np.tile(demonstrations.action, (len(tiers), 1))
    assignment = rng.integers(len(models), size=len(action))
    capacity = np.empty_like(action)
    for k, model in enumerate(models):
        rows = assignment == k
        capacity[rows] = supervision_capacity(telemetry[rows], model, passthrough_indices)
    return SupervisedSet(
        state=np.tile(demonstrations.state, (len(tiers), 1)),
        action=action,
        telemetry=telemetry,
        target=compensation_target(action, capacity),
        clean=clean_mask(telemetry),
        tier=np.repeat(np.arange(len(tiers)), n),
        tiers=tuple(tiers),
    )
