"""World (b) with an inverse that, as the step probe measured, sees no motion lost to heat.

    python scripts/eval_heat_blind_inverse.py --base_jobs=outputs/eval/wb_oracle/jobs --seeds 101 202 303

`scripts/probe_step_capacity.py` found that on world (b)'s heated twin a step executes as on the cool arm,
while a sagging supply does cost motion, close to what `physical_capacity_model` predicts. This runs the
evaluation's own episodes (`run_episodes`, paired with the base by seed) with the assumed-model inverse of
that capacity model with its temperature curve replaced by 1 up to the overheat cut (where the firmware
unloads the motor, kept at the floor): the inverse of the capacity the probe measured, not a trained
adapter. It prints per condition the lifts of the base (read from an earlier run's job files of the same
seeds) and of this inverse, and Δ over the seven stressed conditions with its paired-bootstrap 95 % interval.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from lerobot_tear.degradation.physical import motion_capacity_model
from lerobot_tear.evaluation.conditions import STRESSED
from lerobot_tear.evaluation.episodes import EvalWorld, copies, make_base, run_episodes
from lerobot_tear.evaluation.statistics import paired_gain
from lerobot_tear.servo.variant import load_variant
from lerobot_tear.tear.baselines import SO101_PASSTHROUGH, AssumedInverseRectifier
from lerobot_tear.tear.rectifier import GuardedRectifier


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--base_jobs", type=Path, required=True, help="an eval run's jobs/ with the base's blocks"
    )
    parser.add_argument("--policy", default="checkpoints/act_lift_base")
    parser.add_argument("--seeds", type=int, nargs="+", default=[101])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--variant", default="sts3215_c001")
    args = parser.parse_args()
    torch.set_num_threads(1)
    model = motion_capacity_model(load_variant(args.variant))
    all_base: list[bool] = []
    all_inverse: list[bool] = []
    print("| condition | base | heat-blind inverse |\n|---|---|---|")
    for condition in STRESSED:
        base_ok, inverse_ok = [], []
        for seed in args.seeds:
            seeds = [1000 * seed + k for k in range(args.episodes)]
            job = args.base_jobs / f"table__physical__{condition}__base__s{seed}.json"
            saved = json.loads(job.read_text())
            if saved["kwargs"]["seeds"] != seeds:
                raise SystemExit(f"{job} holds episodes {saved['kwargs']['seeds']}, not {seeds}")
            base_ok += [episode["success"] for episode in saved["episodes"]]
            world = EvalWorld("physical", condition, variant=args.variant)
            try:
                rectifier = GuardedRectifier(
                    AssumedInverseRectifier(model), passthrough_indices=SO101_PASSTHROUGH
                )
                results = run_episodes(
                    world, copies(make_base(args.policy), len(seeds)), copies(rectifier, len(seeds)), seeds
                )
            finally:
                world.close()
            inverse_ok += [result.success for result in results]
        all_base += base_ok
        all_inverse += inverse_ok
        print(f"| {condition} | {sum(base_ok)}/{len(base_ok)} | {sum(inverse_ok)}/{len(inverse_ok)} |")
    gain = paired_gain(all_inverse, all_base)
    low, high = gain["ci95_pp"]
    print(
        f"Δ over the stressed conditions: {gain['delta_pp']:+.1f} pp [{low:+.1f}, {high:+.1f}] (paired bootstrap)"
    )


if __name__ == "__main__":
    main()
