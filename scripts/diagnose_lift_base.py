"""How a lift base policy uses its inputs, measured offline on the demonstrations it imitates.

    python scripts/diagnose_lift_base.py checkpoints/act_lift_base [--dataset_root=outputs/data/so101_lift]

For every demonstration frame the policy predicts its action chunk from the recorded observation (teacher
forcing); the script prints the chunk's mean absolute error against the expert's next actions [deg, gripper
0-100] by episode second and by the cube's distance, and how much of the expert's spread across episodes (the cube's placement) the
policy reproduces at the first frame, where every episode starts from the same arm pose and only
`observation.environment_state` tells the episodes apart. A policy that ignores the cube pose predicts the
same chunk for every episode at frame 0 (ratio 0); one that follows it, the expert's spread (ratio 1).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch

from lerobot_tear.evaluation.policies import LeRobotPolicy

FAR_X_M = 0.20
"""Cube centres at least this far in front of the arm [m]: the far third of the lift task's [0.16, 0.22] m."""


def load_frames(dataset_root: Path) -> dict[str, np.ndarray]:
    """The dataset's frames as arrays: state, environment_state, action, episode and frame index."""
    table = pq.read_table(sorted((dataset_root / "data").rglob("*.parquet")))
    return {
        "state": np.stack(table["observation.state"].to_numpy(zero_copy_only=False)).astype(np.float32),
        "env": np.stack(table["observation.environment_state"].to_numpy(zero_copy_only=False)).astype(
            np.float32
        ),
        "action": np.stack(table["action"].to_numpy(zero_copy_only=False)).astype(np.float32),
        "episode": table["episode_index"].to_numpy(),
        "frame": table["frame_index"].to_numpy(),
    }


def predicted_chunks(policy: LeRobotPolicy, state: np.ndarray, env: np.ndarray) -> np.ndarray:
    """The policy's action chunk [n, chunk, 6] for each (state, environment_state), in dataset units."""
    chunks = []
    with torch.inference_mode():
        for start in range(0, len(state), 512):
            batch = {
                "observation.state": torch.from_numpy(state[start : start + 512]),
                "observation.environment_state": torch.from_numpy(env[start : start + 512]),
            }
            normalized = policy.policy.predict_action_chunk(policy.preprocessor(batch))
            n, chunk, dim = normalized.shape
            chunks.append(
                policy.postprocessor(normalized.reshape(n * chunk, dim)).reshape(n, chunk, dim).numpy()
            )
    return np.concatenate(chunks)


def expert_chunks(frames: dict[str, np.ndarray], chunk: int) -> tuple[np.ndarray, np.ndarray]:
    """The expert's next `chunk` actions per frame, and a mask of those inside the frame's episode."""
    n = len(frames["action"])
    index = np.arange(n)[:, None] + np.arange(chunk)[None, :]
    inside = (index < n) & (frames["episode"][np.minimum(index, n - 1)] == frames["episode"][:, None])
    return frames["action"][np.minimum(index, n - 1)], inside


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("policy", type=Path)
    parser.add_argument("--dataset_root", type=Path, default=Path("outputs/data/so101_lift"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    frames = load_frames(args.dataset_root)
    policy = LeRobotPolicy(args.policy, "cpu")
    predicted = predicted_chunks(policy, frames["state"], frames["env"])
    expert, inside = expert_chunks(frames, predicted.shape[1])
    error = np.abs(predicted - expert).mean(axis=2)  # [n, chunk], mean over the six joints
    second = frames["frame"] // 30
    print(
        f"{args.policy}: teacher-forced chunk error |predicted - expert| by episode second (mean of 6 joints)"
    )
    for s in np.unique(second):
        rows = second == s
        print(f"  {s:2d}-{s + 1:2d} s: {error[rows][inside[rows]].mean():6.2f}   ({rows.sum()} frames)")
    far = frames["env"][:, 0] >= FAR_X_M
    print(
        f"  by the cube's distance (its centre x at each frame; x >= {FAR_X_M} m is the far third of the range):"
    )
    for name, rows in ((f"x <  {FAR_X_M} m", ~far), (f"x >= {FAR_X_M} m", far)):
        print(f"    {name:12s} {error[rows][inside[rows]].mean():6.2f}   ({rows.sum()} frames)")
    first = frames["frame"] == 0
    spread_expert = expert[first].std(axis=0)  # [chunk, 6] across episodes
    spread_policy = predicted[first].std(axis=0)
    joints = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper")
    print("  frame 0, last chunk step: spread across episodes of the predicted / the expert's action")
    for j, name in enumerate(joints):
        print(f"    {name:14s} {spread_policy[-1, j]:6.2f} / {spread_expert[-1, j]:6.2f}")


if __name__ == "__main__":
    main()
