"""TeAR's severity-tier supervised training: demonstrations → tier-augmented targets → a trained adapter.

    from lerobot_tear.training import TrainConfig, train
    report = train(TrainConfig(dataset=DatasetSource("user/so101_pick"), targets=RandomizedTargets()))

Modules: `data` (LeRobot datasets and telemetry logs → adapter inputs), `targets` (capacity-model choice and
tier augmentation), `config` (`TrainConfig`), `trainer` (the loop, loss and report), `checkpoint` (resumable
checkpoints), `recipes` (the shipped adapters' named recipes), `gain_check` (an adapter's gain against its
targets' at chosen telemetry, offline). The command line is `lerobot-tear train` (`lerobot_tear.cli.train`).
"""

from lerobot_tear.training.config import AdapterOptions, TrainConfig
from lerobot_tear.training.data import DatasetSource, Demonstrations, TrainingInputError
from lerobot_tear.training.targets import (
    FileTargets,
    NominalTargets,
    PhysicalTargets,
    RandomizedTargets,
    TargetsConfig,
)
from lerobot_tear.training.trainer import TrainingReport, train

__all__ = [
    "AdapterOptions",
    "DatasetSource",
    "Demonstrations",
    "FileTargets",
    "NominalTargets",
    "PhysicalTargets",
    "RandomizedTargets",
    "TargetsConfig",
    "TrainConfig",
    "TrainingInputError",
    "TrainingReport",
    "train",
]
