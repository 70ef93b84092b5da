"""Offline check: what gain an adapter applies at chosen telemetry, against what its targets ask for there.

An adapter that has learnt its targets multiplies a demonstration step a by about a*/a, the target's gain
(1/ρ̃ under the capacity model, 1 where the arm loses nothing). This compares the two on demonstration
frames with one telemetry reading (T °C, C, V) set on every joint, without running the twin:

    readings = gain_check(adapter, demonstrations, models, [(62.0, 0.1, 1.0), (30.0, 0.3, 0.96)])

Both gains are medians of a_f/a (or a*/a) over the arm joints' commands with |a| ≥ `min_step`, where the
ratio is well defined (pass-through indices, the gripper, are left out). Seconds on a CPU for 2000 frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from lerobot_tear.degradation.curves import CapacityModel
from lerobot_tear.tear.modeling_tear import TeARAdapter
from lerobot_tear.training.data import Demonstrations
from lerobot_tear.training.targets import supervision_target

MIN_STEP = 0.1
"""|a| from which a command's gain a_f/a enters the median (smaller steps make the ratio noisy)."""


@dataclass(frozen=True)
class GainReading:
    """An adapter's median gain at one telemetry reading, beside its targets'."""

    telemetry: tuple[float, float, float]
    """(T °C, C, V) set on every joint."""
    adapter_gain: float
    """Median a_f/a with the deployed bound γmax_deploy."""
    adapter_gain_train_bound: float
    """The same with the training bound γmax_train (what the training loss saw)."""
    target_gain: float
    """Median a*/a of the targets (over every model given, for DR-TeAR's many)."""
    gate: float
    """The gate on the arm joints at this reading (0: the adapter passes the command through)."""


def gain_check(
    adapter: TeARAdapter,
    demonstrations: Demonstrations,
    models: Sequence[CapacityModel],
    readings: Sequence[tuple[float, float, float]],
    *,
    frames: int = 2000,
    seed: int = 0,
    min_step: float = MIN_STEP,
    at_floor: str = "invert",
) -> list[GainReading]:
    """One `GainReading` per reading in `readings`, on `frames` demonstration frames drawn with `seed`;
    the targets as training builds them (`supervision_target`, `at_floor` as `--targets.at_floor`)."""
    if not models:
        raise ValueError("give at least one capacity model (TargetsConfig.capacity_models())")
    n_frames, n_joints = demonstrations.action.shape
    if adapter.config.action_dim != n_joints:
        raise ValueError(
            f"the adapter rectifies {adapter.config.action_dim} action indices, the demonstrations have {n_joints}"
        )
    rows = np.random.default_rng(seed).choice(n_frames, min(frames, n_frames), replace=False)
    state, action = demonstrations.state[rows], demonstrations.action[rows]
    passthrough = adapter.config.passthrough_indices
    arm = [j for j in range(n_joints) if j not in passthrough]
    moving = np.abs(action[:, arm]) >= min_step
    if not moving.any():
        raise ValueError(f"no demonstration command reaches |a| >= {min_step}; lower min_step")
    adapter = adapter.eval()
    results = []
    for reading in readings:
        telemetry = np.tile(np.asarray(reading, dtype=float), (len(rows), n_joints, 1))
        inputs = [torch.as_tensor(x, dtype=torch.float32) for x in (state, action, telemetry)]
        with torch.no_grad():
            deployed = adapter(*inputs).numpy().astype(float)
            trained = adapter(*inputs, gamma_max=adapter.config.gamma_max_train).numpy().astype(float)
            gate = adapter.gate(inputs[2]).numpy()[:, arm].mean()
        targets = [supervision_target(action, telemetry, model, passthrough, at_floor) for model in models]
        results.append(
            GainReading(
                telemetry=tuple(float(x) for x in reading),
                adapter_gain=_median_gain(deployed, action, arm, moving),
                adapter_gain_train_bound=_median_gain(trained, action, arm, moving),
                target_gain=float(np.median([_median_gain(t, action, arm, moving) for t in targets])),
                gate=float(gate),
            )
        )
    return results


def _median_gain(output: np.ndarray, action: np.ndarray, arm: list[int], moving: np.ndarray) -> float:
    return float(np.median((output[:, arm] / np.where(moving, action[:, arm], 1.0))[moving]))
