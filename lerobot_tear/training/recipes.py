"""Named training recipes: what distinguishes the shipped adapters' `lerobot-tear train` runs from each other.

    config = MOTION.train_config(DatasetSource("local/so101_lift", root), steps=3000, output_dir=run)

`PAPER` is the paper's recipe (nominal-curve targets, its four tiers, raw telemetry tokens, γmax 0.50 in
training and 0.75 deployed). `MOTION` is ours, for an arm whose heat costs a step no motion below the overheat
cut (the twin, docs/results.md "Why the adapter amplifies under heat alone"): the servo model's capacity with
`--targets.heat=motion`, no correction asked at the protection cut, per-channel tiers, severity-coordinate
tokens, and the reach it was trained with deployed (γmax 0.50: at 0.75 a learnt "no correction", gain 1.00
with the training bound, becomes a damping of 0.93 that costs the slow ACT base its heated lifts).
Every shipped adapter is small: d_model 32, 2 layers, 4 heads, ffn 64.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lerobot_tear.training.config import AdapterOptions, TrainConfig
from lerobot_tear.training.data import DatasetSource
from lerobot_tear.training.targets import NominalTargets, PhysicalTargets, TargetsConfig


@dataclass(frozen=True)
class Recipe:
    """Targets, tiers and adapter options of one training run; the rest is the trainer's defaults."""

    targets: TargetsConfig = field(default_factory=NominalTargets)
    tiers: str = "paper"
    token_telemetry: str = "raw"
    telemetry_inputs: bool = True
    gamma_max_deploy: float = AdapterOptions.gamma_max_deploy

    def train_config(
        self, dataset: DatasetSource, steps: int, output_dir: Path, d_model: int = 32, **fields: Any
    ) -> TrainConfig:
        """The run's TrainConfig with a small adapter (d_model, 2 layers, 4 heads, ffn 2·d_model)."""
        adapter = AdapterOptions(
            d_model=d_model,
            n_layers=2,
            n_heads=4,
            ffn_dim=2 * d_model,
            token_telemetry=self.token_telemetry,
            telemetry_inputs=self.telemetry_inputs,
            gamma_max_deploy=self.gamma_max_deploy,
        )
        return TrainConfig(
            dataset=dataset,
            targets=self.targets,
            tiers=self.tiers,
            adapter=adapter,
            steps=steps,
            output_dir=output_dir,
            **fields,
        )


PAPER = Recipe()
MOTION = Recipe(
    targets=PhysicalTargets(heat="motion", at_floor="pass"),
    tiers="per_channel",
    token_telemetry="severity",
    gamma_max_deploy=AdapterOptions.gamma_max_train,
)
