"""TeAR's supervision: the capacity model the targets invert, and the four-tier telemetry augmentation.

    a*(a_d, τ) = clip(a_d / max(ρ̃(τ), 0.05), −1, 1),  ρ̃_j = ρ_T(T_j)·ρ_C(C_j)·ρ_V(V_j)  (paper eq. sftarget)

Every demonstration frame is replicated once per tier (`--tiers`, `TIER_RECIPES`; the paper's: clean, mild,
moderate, severe), each copy with T, C and V drawn i.i.d. uniform per joint within the tier's ranges.
Pass-through indices (the gripper) get ρ̃ = 1, so their target is the demonstration command. The capacity
model is a registered choice, `--targets.type=...`:

- `nominal`: the paper's linear curves (`NOMINAL`, reference code `env/thermal_model.py`);
- `physical`: derived from the servo model of `variant`, or of a calibrated-model file (`--targets.model=FILE`,
  with `--targets.effects` on top), by `physical_capacity_model` (`--targets.heat=torque`) or
  `motion_capacity_model` (`--targets.heat=motion`, ours: heat costs nothing below the overheat cut);
- `file`: a calibrated model, JSON as `CapacityModel.to_dict` writes it ({"T": {...}, "C": ..., "V": ...});
- `randomized`: DR-TeAR, each sample assigned one of the triples `sample_curve_set(n_curves, seed)`.

Where a channel sits at its model's floor (`--targets.at_floor`): `invert` (the paper's eq. sftarget) asks for
clip(a_d/ρ_min), the largest correction; `pass` (ours) asks for a_d itself. For the servo model's curves the
floor is where the STS3215's protection acts (the overheat cut at Max_Temperature_Limit, the protection
current), where no command buys torque the firmware withholds, so amplifying there is no remedy; and a
cliff of targets from "as commanded" to "as much as possible" a degree wide is one a small network blurs
into the temperatures below it (docs/results.md, "Why the adapter amplifies under heat alone").
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Final

import draccus
import numpy as np

from lerobot_tear.degradation.action_model import compensation_target, supervision_capacity
from lerobot_tear.degradation.curves import NOMINAL, CapacityModel
from lerobot_tear.degradation.physical import motion_capacity_model, physical_capacity_model
from lerobot_tear.degradation.profiles import TRAINING_TIERS, TelemetryBand, clean_mask
from lerobot_tear.degradation.sampler import DR_COUNT, DR_SEED, sample_curve_set
from lerobot_tear.json_files import read_json_object
from lerobot_tear.servo.calibrated import build_servo_model
from lerobot_tear.servo.effect import load_effect_modules
from lerobot_tear.servo.model import ServoModel
from lerobot_tear.servo.variant import DEFAULT_VARIANT, load_variant
from lerobot_tear.tear.action_space import GRIPPER_INDEX
from lerobot_tear.training.data import Demonstrations, TrainingInputError

FLOOR_TARGETS: Final[tuple[str, ...]] = ("invert", "pass")
"""What the target asks for where a channel is at its capacity floor (`--targets.at_floor`)."""


def check_floor_target(at_floor: str) -> None:
    """Refuse an `at_floor` that is not one of `FLOOR_TARGETS`, naming the flag and the choices."""
    if at_floor not in FLOOR_TARGETS:
        raise ValueError(f"--targets.at_floor={at_floor!r} is not one of {list(FLOOR_TARGETS)}")


@dataclass
class TargetsConfig(draccus.ChoiceRegistry, abc.ABC):
    """Which capacity model ρ̃ the supervision targets invert."""

    # Where a channel is at its capacity floor (the servo's protection cut): invert (the paper's
    # clip(a/ρ_min)) or pass (ours: the demonstration command, no correction).
    at_floor: str = "invert"

    def __post_init__(self) -> None:
        check_floor_target(self.at_floor)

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


PHYSICAL_HEAT: Final[Mapping[str, Callable[[ServoModel], CapacityModel]]] = MappingProxyType(
    {"torque": physical_capacity_model, "motion": motion_capacity_model}
)
"""`--targets.heat` of the physical targets: the capacity model of the servo model each names."""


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
    # What heat costs: torque (ρ_T = kt/R, the static torque per unit duty) or motion (ours: nothing below the
    # overheat cut, as a step's motion on light loads; motion_capacity_model).
    heat: str = "torque"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.effect_modules:
            load_effect_modules(self.effect_modules)
        load_variant(self.variant)  # an unknown variant fails here, listing the available ones
        if self.heat not in PHYSICAL_HEAT:
            raise ValueError(f"--targets.heat={self.heat!r} is not one of {list(PHYSICAL_HEAT)}")

    def capacity_models(self) -> list[CapacityModel]:
        try:
            model = build_servo_model(self.variant, self.effects, self.model)
            return [PHYSICAL_HEAT[self.heat](model)]
        except ValueError as error:
            raise TrainingInputError(f"--targets.type=physical: {error}") from None


@TargetsConfig.register_subclass("file")
@dataclass
class FileTargets(TargetsConfig):
    """A calibrated capacity model read from a JSON file."""

    # JSON file {"T": {...}, "C": {...}, "V": {...}} as written by CapacityModel.to_dict.
    path: Path | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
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
        super().__post_init__()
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


def supervision_target(
    action: np.ndarray,
    telemetry: np.ndarray,
    model: CapacityModel,
    passthrough_indices: Sequence[int] = (GRIPPER_INDEX,),
    at_floor: str = "invert",
) -> np.ndarray:
    """a* `[..., d]` for demonstration commands `[..., d]` under telemetry `[..., d, 3]`: clip(a/ρ̃, −1, 1)
    (paper eq. sftarget), and with `at_floor="pass"` the command itself where a channel is at its floor."""
    check_floor_target(at_floor)
    target = compensation_target(action, supervision_capacity(telemetry, model, passthrough_indices))
    return np.where(model.at_floor(telemetry), action, target) if at_floor == "pass" else target


def augment_by_tier(
    demonstrations: Demonstrations,
    models: Sequence[CapacityModel],
    rng: np.random.Generator,
    tiers: Mapping[str, TelemetryBand] = TRAINING_TIERS,
    passthrough_indices: Sequence[int] = (GRIPPER_INDEX,),
    at_floor: str = "invert",
) -> SupervisedSet:
    """One copy of every frame per tier, telemetry drawn in the tier, and the target a* under one of `models`
    (`TargetsConfig.capacity_models()`), each sample's drawn uniformly (`supervision_target`).

    Draw order on `rng`: each tier's telemetry (tier order), then the capacity-model assignment.
    """
    n, n_joints = demonstrations.action.shape
    telemetry = np.concatenate([band.sample(rng, n_joints, batch=n) for band in tiers.values()])
    action = np.tile(demonstrations.action, (len(tiers), 1))
    assignment = rng.integers(len(models), size=len(action))
    target = np.empty_like(action)
    for k, model in enumerate(models):
        rows = assignment == k
        target[rows] = supervision_target(action[rows], telemetry[rows], model, passthrough_indices, at_floor)
    return SupervisedSet(
        state=np.tile(demonstrations.state, (len(tiers), 1)),
        action=action,
        telemetry=telemetry,
        target=target,
        clean=clean_mask(telemetry),
        tier=np.repeat(np.arange(len(tiers)), n),
        tiers=tuple(tiers),
    )
