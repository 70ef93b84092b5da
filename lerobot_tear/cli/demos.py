"""`lerobot-tear demos`: scripted-expert lift demonstrations on the twin, as a LeRobot v3 dataset.

    lerobot-tear demos --root=data/so101_lift --episodes=50
    # On a heated arm on a sagging supply, seeds from 200000:
    lerobot-tear demos --root=data/so101_lift_hot --episodes=20 --first_seed=200000 \\
        --env.initial_temperature_c=65 --env.effects=supply_sag:r_ohm=0.5
    # Ten more episodes into the same dataset (same flags, from the seed after the last one tried):
    lerobot-tear demos --root=data/so101_lift --episodes=10 --resume=true

Episode attempt k uses seed first_seed + k (default 100000, apart from lerobot-eval's seeds from 1000 and
the trials' from 0). Failed expert episodes are skipped, not saved, and listed in <root>/demos.json with the
seed of every saved episode. The telemetry of each episode is stored beside the dataset
(<root>/telemetry/episode_<index>.parquet), as `lerobot-tear record` stores it. Ctrl-C keeps every saved
episode; `--resume=true` goes on. Train on the dataset with `lerobot-train --dataset.root=<root>` or
`lerobot-tear train --dataset.repo_id=<repo_id> --dataset.root=<root>`.
"""

from __future__ import annotations

from collections.abc import Sequence

from lerobot_tear.cli.args import parse_config
from lerobot_tear.envs.demos import DemosConfig, record_demos


def main(argv: Sequence[str], prog: str = "lerobot-tear demos") -> int:
    config = parse_config(DemosConfig, argv, prog, doc=__doc__)
    try:
        result = record_demos(config)
    except KeyboardInterrupt:
        raise KeyboardInterrupt(
            f"every episode saved so far is kept in {config.root}; continue with the same flags and --resume=true"
        ) from None
    skipped = f", {len(result.skipped)} failed expert episodes skipped (seeds {result.skipped})" if result.skipped else ""
    print(f"Saved {result.saved} episodes ({result.frames} frames){skipped}.")
    print(f"Dataset: {result.root} ({result.total} episodes); telemetry: {result.root / 'telemetry'}")
    return 0
