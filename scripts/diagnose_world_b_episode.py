"""Where a rectifier's episode leaves the base's in world (b): one paired episode, tick by tick.

    python scripts/diagnose_world_b_episode.py --condition=hot --seed=101000 \
        --policy=checkpoints/act_lift_base --tear=checkpoints/tear_lift_nominal

Runs the episode `seed` of `condition` in world (b) of `lerobot-tear eval` twice through the evaluation's own
`run_episodes` (same twin setting, cube and noise): the frozen base, and the base behind `--method` (TeAR with
`--tear` by default). Prints every `--every` ticks, per arm joint, the base's and the rectified run's
positions, the rectified run's command a (the step its base asked for), what it sent a_f, the correction
a_f − a and the gain a_f / a (where |a| ≥ 0.02), its gate, and both runs' cube heights; then per joint the
first tick the two runs' positions are more than `--diverge_deg` apart, the mean |a_f − a| on ticks where
the base asks the joint to hold (|a| < 0.02) and where it moves, and the mean gain where it moves.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lerobot_tear.control.tick import ControlTick
from lerobot_tear.degradation.physical import physical_capacity_model
from lerobot_tear.evaluation.episodes import EvalWorld, make_base, run_episodes
from lerobot_tear.evaluation.methods import make_rectifier
from lerobot_tear.servo.variant import load_variant
from lerobot_tear.so101 import JOINTS
from lerobot_tear.tear.action_space import GRIPPER_INDEX

HOLD = 0.02
"""|a| below this: the base asks the joint to stay (as scripts/adapter_inversion.py)."""
ARM = [j for j in range(len(JOINTS)) if j != GRIPPER_INDEX]


@dataclass
class TickLog:
    """The ticks of a block's first episode, with that episode's cube height after each (a `TickSink`)."""

    world: EvalWorld
    ticks: list[ControlTick] = field(default_factory=list)
    cube_m: list[float] = field(default_factory=list)

    def begin_episode(self, index: int) -> None: ...

    def write(self, tick: ControlTick) -> None:
        self.ticks.append(tick)
        self.cube_m.append(float(self.world.batch.cube_heights_m()[0]))

    def end_episode(self, index: int) -> None: ...

    def close(self) -> None: ...


def run(
    method: str, condition: str, seed: int, policy: str, adapter: Path | None
) -> tuple[TickLog, bool, int]:
    """One world-(b) episode of `method`; its tick log, success and ticks."""
    world = EvalWorld("physical", condition)
    try:
        log = TickLog(world)
        rectifier = make_rectifier(method, physical_capacity_model(load_variant(world.variant)), adapter)
        result = run_episodes(world, [make_base(policy)], [rectifier], [seed], log)[0]
        return log, result.success, result.ticks
    finally:
        world.close()


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--condition", default="hot")
    parser.add_argument("--seed", type=int, default=101000)
    parser.add_argument("--policy", default="checkpoints/act_lift_base")
    parser.add_argument("--method", default="tear")
    parser.add_argument("--tear", type=Path, default=Path("checkpoints/tear_lift_nominal"))
    parser.add_argument("--every", type=int, default=10)
    parser.add_argument("--diverge_deg", type=float, default=2.0)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    base, base_ok, base_ticks = run("base", args.condition, args.seed, args.policy, None)
    rect, rect_ok, rect_ticks = run(args.method, args.condition, args.seed, args.policy, args.tear)
    scale = np.asarray(base.world.action_space.step_scale)
    print(
        f"{args.condition} seed {args.seed}: base {'lifted' if base_ok else 'failed'} at {base_ticks}, "
        f"{args.method} {'lifted' if rect_ok else 'failed'} at {rect_ticks}"
    )
    n = min(len(base.ticks), len(rect.ticks))
    pos_b = np.stack([t.record.position for t in base.ticks[:n]])
    pos_r = np.stack([t.record.position for t in rect.ticks[:n]])
    a = np.stack([(t.base_goal - t.record.position) / scale for t in rect.ticks[:n]])
    a_f = np.stack([(t.sent_goal - t.record.position) / scale for t in rect.ticks[:n]])
    gate = np.stack([t.gate for t in rect.ticks[:n]])
    temperature = np.stack([t.record.temperature for t in rect.ticks[:n]])
    names = [JOINTS[j] for j in ARM]
    print("tick | cube base/rect [mm] | per joint: pos base, pos rect, a, a_f, gain, gate | T °C (rect)")
    for i in range(0, n, args.every):
        cells = []
        for j in ARM:
            gain = a_f[i, j] / a[i, j] if abs(a[i, j]) >= HOLD else np.nan
            cells.append(
                f"{JOINTS[j][:6]} {pos_b[i, j]:6.1f} {pos_r[i, j]:6.1f} {a[i, j]:+.2f} {a_f[i, j]:+.2f} "
                f"{gain:4.1f} {gate[i, j]:.2f}"
            )
        print(
            f"{i:3d} | {1000 * base.cube_m[i]:5.1f} {1000 * rect.cube_m[i]:5.1f} | "
            + " | ".join(cells)
            + f" | {temperature[i, ARM].max():.0f}"
        )
    print(
        f"gripper pos base / rect every {args.every}: "
        + " ".join(
            f"{pos_b[i, GRIPPER_INDEX]:.0f}/{pos_r[i, GRIPPER_INDEX]:.0f}" for i in range(0, n, args.every)
        )
    )
    apart = np.abs(pos_r - pos_b) > args.diverge_deg
    hold, moving = np.abs(a) < HOLD, np.abs(a) >= HOLD
    print(
        f"\n| joint | first tick > {args.diverge_deg}° apart | mean abs(a_f − a), hold | mean abs(a_f − a), moving | mean gain, moving |"
    )
    print("|---|---|---|---|---|")
    for j, name in zip(ARM, names):
        first = int(np.argmax(apart[:, j])) if apart[:, j].any() else None
        correction = np.abs(a_f[:, j] - a[:, j])
        print(
            f"| {name} | {first} | {_mean(correction[hold[:, j]])} | {_mean(correction[moving[:, j]])} | "
            f"{_mean(a_f[moving[:, j], j] / a[moving[:, j], j])} |"
        )


def _mean(values: np.ndarray) -> str:
    return f"{values.mean():.3f}" if values.size else "none"


if __name__ == "__main__":
    main()
