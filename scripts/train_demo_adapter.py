"""Train the small TeAR adapter `lerobot-tear demo` ships (checkpoints/tear_lift_demo/), on LiftExpert demos.

    python scripts/train_demo_adapter.py                       # 30 demos, 3000 steps, d_model 32
    python scripts/train_demo_adapter.py --episodes=10 --steps=500 --out=outputs/tear_lift_small

1. Records `episodes` scripted-expert lift episodes on the cool 5 V twin with `lerobot-tear demos` (seeds
   1000, 1001, ...; the demo's trials use seeds from 0, so the adapter never saw their cube placements): a
   LeRobot dataset whose `observation.state` and `action` are the demonstrations.
2. Trains with the project's training (`lerobot-tear train`) the recipe `MOTION` of checkpoints/tear_lift_motion
   (`lerobot_tear.training.recipes`): the servo model's capacity with heat costing nothing below the overheat
   cut (what a step's motion loses on the twin), no correction asked at the cut, per-channel tiers,
   severity-coordinate tokens, deployed with the reach it was trained with (γmax 0.5); a small adapter so the
   checkpoint stays a few hundred KB. `--recipe=paper` trains the paper's (nominal-curve targets, its four
   tiers, raw tokens, γmax 0.75 deployed), the demo adapter shipped before.
3. Copies the trained adapter folder to `--out`.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from lerobot_tear.envs.demos import DemosConfig, ensure_demos
from lerobot_tear.paths import CHECKPOINTS
from lerobot_tear.training.data import DatasetSource
from lerobot_tear.training.recipes import MOTION, PAPER
from lerobot_tear.training.trainer import ADAPTER_DIR, train


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--first_seed", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--d_model", type=int, default=32)
    parser.add_argument("--recipe", choices=["motion", "paper"], default="motion")
    parser.add_argument("--work_dir", type=Path, default=Path("outputs/train/tear_lift_demo"))
    parser.add_argument("--out", type=Path, default=CHECKPOINTS / "tear_lift_demo")
    args = parser.parse_args()
    args.work_dir.mkdir(parents=True, exist_ok=True)
    demos = args.work_dir / "demos"
    ensure_demos(demos, args.episodes, args.first_seed)
    config = {"motion": MOTION, "paper": PAPER}[args.recipe].train_config(
        DatasetSource(DemosConfig.repo_id, demos),
        args.steps,
        args.work_dir / "run",
        d_model=args.d_model,
        save_freq=args.steps,
        val_freq=max(1, args.steps // 5),
    )
    report = train(config)
    if args.out.exists():
        shutil.rmtree(args.out)
    shutil.copytree(config.output_dir / ADAPTER_DIR, args.out)
    print(
        f"{report.steps} steps, train loss {report.final_train_loss:.4f}, val {report.final_val_loss}; "
        f"adapter: {args.out}"
    )


if __name__ == "__main__":
    main()
