"""Train the ACT base policy for the lift task with LeRobot's own `lerobot-train`; ship it in checkpoints/.

    python scripts/train_lift_base.py                    # 100 demos, 500 steps, -> checkpoints/act_lift_base
    python scripts/train_lift_base.py --steps=200 --out=outputs/act_small

1. Records the demonstrations unless `--dataset_root` holds them: `lerobot-tear demos` (100 scripted-expert
   episodes on the cool 5 V twin, seeds 100000-, apart from lerobot-eval's seeds from 1000).
2. Runs, in a fresh interpreter (offline, one thread per op: faster on a small shared CPU),

       lerobot-train --dataset.repo_id=local/so101_lift --dataset.root=outputs/data/so101_lift \\
           --policy.type=act --policy.device=cpu --policy.push_to_hub=false \\
           --policy.pretrained_backbone_weights=null --policy.dim_model=64 --policy.n_heads=4 \\
           --policy.dim_feedforward=256 --policy.n_encoder_layers=2 --policy.n_decoder_layers=1 \\
           --policy.use_vae=false --policy.chunk_size=20 --policy.n_action_steps=1 \\
           --policy.temporal_ensemble_coeff=0.01 \\
           --policy.optimizer_lr=5e-4 \\
           --policy.normalization_mapping='{"VISUAL": "MEAN_STD", "STATE": "MEAN_STD", "ENV": "MEAN_STD", "ACTION": "MEAN_STD"}' \\
           --batch_size=64 --steps=STEPS --save_freq=STEPS --num_workers=1 \\
           --output_dir=outputs/train/act_lift_base

   ACT with the joint positions and the cube pose as inputs, no cameras. `normalization_mapping` adds ENV:
   ACT's default maps only VISUAL, STATE and ACTION, so LeRobot's normalizer passes
   `observation.environment_state` through raw (IDENTITY for an unmapped feature type), and the cube's
   position, which varies by ~1.7 cm (std) across episodes, reaches the network as a signal ~60x smaller than
   the normalised joints: the first base trained without it reproduced ~13 % of the expert's spread of
   shoulder_pan across cube placements at the first frame (`scripts/diagnose_lift_base.py`) and lifted 4/20.
   A deterministic expert needs no CVAE (`use_vae=false`); 20-step chunks (2/3 s at 30 Hz), a new one every
   tick, blended by ACT's temporal ensembling (`temporal_ensemble_coeff=0.01`, the ACT paper's Algorithm 2
   and default, Zhao et al. 2023; it requires `n_action_steps=1`); a 64-wide trunk (172 K parameters). Both
   are inference settings: training is the same with them as without. Executing 10 of each chunk's 20 steps
   instead, the same weights lift 4/16 far cubes (x >= 0.20 m, seeds 5000-5059), 1 step per chunk without
   ensembling 4/16, with ensembling 13/16 (checkpoints/act_lift_base/README.md). 500 steps (the shipped
   base; ensembled it lifts 19/20 cool on seeds 1000-1019, checkpoints/act_lift_base/README.md): 4-5 min on the shared 2-core machine at a load average of 4-6;
   LeRobot's data loading, not the model, takes most of each step. ACT's optimiser keeps its learning rate
   constant (no scheduler), so the checkpoint at step N of a longer run is the run with `--steps=N` (the
   shipped one is step 500 of a run stopped there).
3. Copies the last checkpoint's `pretrained_model` (config.json, model.safetensors, processor files) to `--out`.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

from lerobot_tear.envs.demos import DemosConfig, ensure_demos
from lerobot_tear.paths import CHECKPOINTS

REPO_ID = DemosConfig.repo_id
ACT_FLAGS = [
    "--policy.type=act",
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
    "--policy.pretrained_backbone_weights=null",
    "--policy.dim_model=64",
    "--policy.n_heads=4",
    "--policy.dim_feedforward=256",
    "--policy.n_encoder_layers=2",
    "--policy.n_decoder_layers=1",
    "--policy.use_vae=false",
    "--policy.chunk_size=20",
    "--policy.n_action_steps=1",
    "--policy.temporal_ensemble_coeff=0.01",
    "--policy.optimizer_lr=5e-4",
    '--policy.normalization_mapping={"VISUAL": "MEAN_STD", "STATE": "MEAN_STD", "ENV": "MEAN_STD", "ACTION": "MEAN_STD"}',
    "--batch_size=64",
    "--num_workers=1",
]
"""The ACT base's flags of `lerobot-train` (see the module docstring for why each)."""
SHIPPED_FILES = ("config.json", "model.safetensors")
"""Besides the processor files (`policy_preprocessor*`, `policy_postprocessor*`), what `--out` gets."""


def train_command(dataset_root: Path, steps: int, output_dir: Path, save_freq: int | None = None) -> list[str]:
    """`lerobot-train`'s command line; a checkpoint every `save_freq` steps (default: only the last)."""
    return [
        str(Path(sys.executable).with_name("lerobot-train")),
        f"--dataset.repo_id={REPO_ID}",
        f"--dataset.root={dataset_root}",
        *ACT_FLAGS,
        f"--steps={steps}",
        f"--save_freq={save_freq or steps}",
        f"--log_freq={max(1, steps // 20)}",
        f"--output_dir={output_dir}",
    ]


def ship(pretrained_model: Path, out: Path) -> None:
    """The files LeRobot's `from_pretrained` and processor loading read, copied to `out`."""
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for path in pretrained_model.iterdir():
        if path.name in SHIPPED_FILES or path.name.startswith(("policy_preprocessor", "policy_postprocessor")):
            shutil.copy2(path, out / path.name)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset_root", type=Path, default=Path("outputs/data/so101_lift"))
    parser.add_argument("--episodes", type=int, default=100, help="demonstrations to record if none are there")
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--save_freq", type=int, default=None, help="also keep every N-th step's checkpoint")
    parser.add_argument("--output_dir", type=Path, default=Path("outputs/train/act_lift_base"))
    parser.add_argument("--out", type=Path, default=CHECKPOINTS / "act_lift_base")
    args = parser.parse_args()
    ensure_demos(args.dataset_root, args.episodes)
    if args.output_dir.exists():
        shutil.rmtree(args.output_dir)  # lerobot-train refuses an existing run folder without --resume
    environment = os.environ | {"HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    subprocess.run(train_command(args.dataset_root, args.steps, args.output_dir, args.save_freq), check=True, env=environment)
    ship(args.output_dir / "checkpoints" / "last" / "pretrained_model", args.out)
    print(f"ACT base: {args.out}")


if __name__ == "__main__":
    main()
