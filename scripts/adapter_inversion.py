"""How closely an adapter undoes world (a)'s degradation, offline, on the demonstrations it was trained on.

    python scripts/adapter_inversion.py checkpoints/tear_lift_nominal checkpoints/dr_tear_lift

In world (a) of `lerobot-tear eval` (the paper's protocol) the deterministic part of the degradation is the
nominal per-joint capacity ρ_j = ρ_T·ρ_C·ρ_V of the episode's telemetry, executed = ρ·a (paper eq.
grouped, one joint per group on the SO-101), and TeAR's target is a* = clip(a / ρ, −1, 1) (eq. sftarget):
an adapter that had learnt its target would execute ρ·a_f ≈ a. For each Table I stressed condition this
draws the condition's telemetry (per frame, from the reference band) for demonstration frames and prints,
over the five arm joints, the mean |ρ·x − a| for x = the base's command (no correction), the assumed-model
inverse (the target itself: what is lost to clipping at ±1) and each adapter; and on "hold" frames
(|a| < 0.02, the arm asked to stay) how far each adapter moves the command, |a_f − a|.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from lerobot_tear.degradation.action_model import compensation_target, supervision_capacity
from lerobot_tear.evaluation.conditions import STRESSED, band
from lerobot_tear.tear.action_space import GRIPPER_INDEX
from lerobot_tear.tear.modeling_tear import TeARAdapter
from lerobot_tear.training.data import from_lerobot_dataset

HOLD = 0.02
"""|a| below this: the base asks the joint to stay where it is."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("adapters", type=Path, nargs="+", help="adapter folders (`lerobot-tear train` output)")
    parser.add_argument("--dataset_root", type=Path, default=Path("outputs/data/so101_lift"))
    parser.add_argument("--frames", type=int, default=2000, help="demonstration frames drawn")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    demos = from_lerobot_dataset("local/so101_lift", args.dataset_root)
    rng = np.random.default_rng(args.seed)
    rows = rng.choice(len(demos), min(args.frames, len(demos)), replace=False)
    state, action = demos.state[rows], demos.action[rows]
    adapters = {path.name: TeARAdapter.from_pretrained(path).eval() for path in args.adapters}
    arm = [j for j in range(action.shape[1]) if j != GRIPPER_INDEX]
    hold = np.abs(action[:, arm]) < HOLD
    print(f"{len(rows)} frames of {demos.source}; hold frames {hold.mean():.0%}")
    print("| condition | base | inverse | " + " | ".join(adapters) + " | " + " | ".join(f"{n} hold" for n in adapters) + " |")
    print("|---" * (3 + 2 * len(adapters)) + "|")
    for condition in STRESSED:
        telemetry = band(condition).sample(rng, action.shape[1], batch=len(rows))
        rho = supervision_capacity(telemetry, passthrough_indices=(GRIPPER_INDEX,))

        def error(command: np.ndarray) -> str:
            return f"{np.abs(rho * command - action)[:, arm].mean():.3f}"

        outputs = {}
        for name, adapter in adapters.items():
            with torch.no_grad():
                tensors = (torch.tensor(x, dtype=torch.float32) for x in (state, action, telemetry))
                outputs[name] = adapter(*tensors).numpy().astype(float)
        cells = [error(action), error(compensation_target(action, rho))]
        cells += [error(out) for out in outputs.values()]
        cells += [f"{np.abs(out - action)[:, arm][hold].mean():.3f}" for out in outputs.values()]
        print(f"| {condition} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
