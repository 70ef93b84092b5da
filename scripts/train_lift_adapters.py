"""Train the small adapters the evaluation compares, on the lift demonstrations the ACT base learns from.

    python scripts/train_lift_adapters.py                         # the five shipped, 3000 steps each, into checkpoints/
    python scripts/train_lift_adapters.py --only=tear_lift_physical --steps=500 --out_root=outputs/adapters

| checkpoint | targets (`lerobot-tear train --targets.type=`) |
|---|---|
| `tear_lift_nominal` | `nominal`: the paper's recipe, the nominal capacity curves inverted |
| `tear_lift_per_channel` | `nominal`, `--tiers=per_channel`: also single- and two-channel stress tiers (ours) |
| `tear_lift_physical` | `physical`: the capacity the servo model computes for the 5 V SO-101 (sts3215_c001) |
| `tear_lift_physical_per_channel` | `physical`, `--tiers=per_channel` (ours; screened at 1000 steps in docs/results.md "Why TeAR harms in world (b), measured"; not shipped) |
| `dr_tear_lift` | `randomized`: DR-TeAR, a random capacity-curve triple per sample (64 triples, seed 0) |
| `tear_lift_no_telemetry` | `nominal`, `--adapter.telemetry_inputs=false`: the no-telemetry baseline |
| `tear_lift_motion` | `physical`, `--targets.heat=motion --targets.at_floor=pass --tiers=per_channel --adapter.token_telemetry=severity` (ours: the capacity a step's motion sees on the twin, learnt; docs/results.md "Why the adapter amplifies under heat alone") |
| `tear_lift_nominal_severity` | `nominal`, `--targets.at_floor=pass --tiers=per_channel --adapter.token_telemetry=severity` (the same training fixes with the paper's targets; not shipped) |

All but the `_per_channel`, `_motion` and `_severity` ones use the paper's four tiers (`--tiers=paper`) and tokens.

Each is `lerobot-tear train` (`lerobot_tear.training.train`) with d_model 32, 2 layers, 4 heads, ffn 64 (like
the demo adapter, checkpoints/tear_lift_demo), the recipe's other defaults (batch 256, lr 5e-4 cosine, seed
42). The demonstrations are those of `python scripts/train_lift_base.py` (`lerobot-tear demos`, 100 cool
episodes, seeds 100000-), recorded first if `--dataset_root` holds none.
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from lerobot_tear.envs.demos import DemosConfig, ensure_demos
from lerobot_tear.paths import CHECKPOINTS
from lerobot_tear.training.config import AdapterOptions, TrainConfig
from lerobot_tear.training.data import DatasetSource
from lerobot_tear.training.targets import NominalTargets, PhysicalTargets, RandomizedTargets, TargetsConfig
from lerobot_tear.training.trainer import ADAPTER_DIR, train

REPO_ID = DemosConfig.repo_id


@dataclass(frozen=True)
class Recipe:
    """What distinguishes one shipped adapter's training run from the others'."""

    targets: TargetsConfig
    telemetry_inputs: bool = True
    tiers: str = "paper"
    token_telemetry: str = "raw"
    shipped: bool = True
    """Trained by default into checkpoints/; a recipe that is not is trained only with `--only`."""


ADAPTERS: dict[str, Recipe] = {
    "tear_lift_nominal": Recipe(NominalTargets()),
    "tear_lift_per_channel": Recipe(NominalTargets(), tiers="per_channel"),
    "tear_lift_physical": Recipe(PhysicalTargets()),
    "tear_lift_physical_per_channel": Recipe(PhysicalTargets(), tiers="per_channel", shipped=False),
    "dr_tear_lift": Recipe(RandomizedTargets()),
    "tear_lift_no_telemetry": Recipe(NominalTargets(), telemetry_inputs=False),
    "tear_lift_motion": Recipe(
        PhysicalTargets(heat="motion", at_floor="pass"), tiers="per_channel", token_telemetry="severity"
    ),
    "tear_lift_nominal_severity": Recipe(
        NominalTargets(at_floor="pass"), tiers="per_channel", token_telemetry="severity", shipped=False
    ),
}


def train_adapter(name: str, root: Path, steps: int, work_dir: Path, out: Path) -> dict:
    """Train checkpoint `name` of ADAPTERS on the dataset at `root`; returns its training report."""
    recipe = ADAPTERS[name]
    config = TrainConfig(
        dataset=DatasetSource(REPO_ID, root),
        targets=recipe.targets,
        tiers=recipe.tiers,
        adapter=AdapterOptions(
            d_model=32,
            n_layers=2,
            n_heads=4,
            ffn_dim=64,
            telemetry_inputs=recipe.telemetry_inputs,
            token_telemetry=recipe.token_telemetry,
        ),
        steps=steps,
        output_dir=work_dir / name,
        save_freq=steps,
        val_freq=max(1, steps // 5),
    )
    train(config)
    if out.exists():
        shutil.rmtree(out)
    shutil.copytree(config.output_dir / ADAPTER_DIR, out)
    return json.loads((config.output_dir / "training_report.json").read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset_root", type=Path, default=Path("outputs/data/so101_lift"))
    parser.add_argument("--episodes", type=int, default=100, help="demonstrations to record if none are there")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--only", choices=sorted(ADAPTERS), action="append", help="train only these")
    parser.add_argument("--work_dir", type=Path, default=Path("outputs/train/lift_adapters"))
    parser.add_argument("--out_root", type=Path, default=CHECKPOINTS)
    args = parser.parse_args()
    ensure_demos(args.dataset_root, args.episodes)
    for name in args.only or [name for name, recipe in ADAPTERS.items() if recipe.shipped]:
        report = train_adapter(name, args.dataset_root, args.steps, args.work_dir, args.out_root / name)
        tiers = ", ".join(f"{tier} {error:.4f}" for tier, error in report["val_target_error_by_tier"].items())
        print(
            f"{name}: {report['steps']} steps in {report['time_s']:.0f} s, {report['parameter_count']:,} "
            f"parameters, train loss {report['final_train_loss']:.4f}, val {report['final_val_loss']:.4f}; "
            f"val |output - target| by tier: {tiers}; {args.out_root / name}"
        )


if __name__ == "__main__":
    main()
