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
| `tear_lift_motion` | `physical`, `--targets.heat=motion --targets.at_floor=pass --tiers=per_channel --adapter.token_telemetry=severity --adapter.gamma_max_deploy=0.5` (ours: the capacity a step's motion sees on the twin, learnt; docs/results.md "Why the adapter amplifies under heat alone") |
| `tear_lift_nominal_severity` | `nominal`, `--targets.at_floor=pass --tiers=per_channel --adapter.token_telemetry=severity` (the same training fixes with the paper's targets; not shipped) |

All but the `_per_channel`, `_motion` and `_severity` ones use the paper's four tiers (`--tiers=paper`) and tokens.

Each is `lerobot-tear train` (`lerobot_tear.training.train`, the recipes of `lerobot_tear.training.recipes`) with
d_model 32, 2 layers, 4 heads, ffn 64 (like the demo adapter, checkpoints/tear_lift_demo), the recipe's other defaults (batch 256, lr 5e-4 cosine, seed
42). The demonstrations are those of `python scripts/train_lift_base.py` (`lerobot-tear demos`, 100 cool
episodes, seeds 100000-), recorded first if `--dataset_root` holds none.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from lerobot_tear.envs.demos import DemosConfig, ensure_demos
from lerobot_tear.paths import CHECKPOINTS
from lerobot_tear.training.data import DatasetSource
from lerobot_tear.training.recipes import MOTION, PAPER, Recipe
from lerobot_tear.training.targets import NominalTargets, PhysicalTargets, RandomizedTargets
from lerobot_tear.training.trainer import ADAPTER_DIR, train

REPO_ID = DemosConfig.repo_id


ADAPTERS: dict[str, Recipe] = {
    "tear_lift_nominal": PAPER,
    "tear_lift_per_channel": Recipe(tiers="per_channel"),
    "tear_lift_physical": Recipe(PhysicalTargets()),
    "tear_lift_physical_per_channel": Recipe(PhysicalTargets(), tiers="per_channel"),
    "dr_tear_lift": Recipe(RandomizedTargets()),
    "tear_lift_no_telemetry": Recipe(telemetry_inputs=False),
    "tear_lift_motion": MOTION,
    "tear_lift_nominal_severity": Recipe(
        NominalTargets(at_floor="pass"), tiers="per_channel", token_telemetry="severity"
    ),
}
NOT_SHIPPED = frozenset({"tear_lift_physical_per_channel", "tear_lift_nominal_severity"})
"""Recipes trained only with `--only` (screened in docs/results.md), not by default into checkpoints/."""


def train_adapter(name: str, root: Path, steps: int, work_dir: Path, out: Path) -> dict:
    """Train checkpoint `name` of ADAPTERS on the dataset at `root`; returns its training report."""
    config = ADAPTERS[name].train_config(
        DatasetSource(REPO_ID, root),
        steps,
        work_dir / name,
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
    for name in args.only or [name for name in ADAPTERS if name not in NOT_SHIPPED]:
        report = train_adapter(name, args.dataset_root, args.steps, args.work_dir, args.out_root / name)
        tiers = ", ".join(f"{tier} {error:.4f}" for tier, error in report["val_target_error_by_tier"].items())
        print(
            f"{name}: {report['steps']} steps in {report['time_s']:.0f} s, {report['parameter_count']:,} "
            f"parameters, train loss {report['final_train_loss']:.4f}, val {report['final_val_loss']:.4f}; "
            f"val |output - target| by tier: {tiers}; {args.out_root / name}"
        )


if __name__ == "__main__":
    main()
