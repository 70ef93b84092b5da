"""Telemetry distributions as data: evaluation stress profiles and the SFT training tiers (`TIER_RECIPES`).

Telemetry is fixed per episode in every simulated evaluation (no thermal dynamics, as in the TeAR reference code's `scripts/eval_transfer_any_base.py`); a
random profile draws each joint independently and uniformly within its band.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Final

import numpy as np
from numpy.typing import ArrayLike

from lerobot_tear.degradation.curves import STRESS_CHANNELS

Range = tuple[float, float]


@dataclass(frozen=True)
class TelemetryBand:
    """Uniform ranges for temperature [°C], current [ratio to rated] and voltage [ratio to rated].

    A range with low == high is a fixed value and consumes no random draws.
    """

    T: Range
    C: Range
    V: Range

    def __post_init__(self) -> None:
        for channel, (low, high) in zip(STRESS_CHANNELS, self.ranges):
            if not low <= high:
                raise ValueError(
                    f"TelemetryBand.{channel} must be (low, high) with low <= high, got {(low, high)}"
                )

    @classmethod
    def fixed(cls, T: float, C: float, V: float) -> TelemetryBand:
        """The same reading on every joint."""
        return cls((T, T), (C, C), (V, V))

    @property
    def ranges(self) -> tuple[Range, Range, Range]:
        return (self.T, self.C, self.V)

    def sample(
        self, rng: np.random.Generator, n_joints: int, batch: int | tuple[int, ...] = ()
    ) -> np.ndarray:
        """Telemetry `[*batch, n_joints, 3]`, every (sample, joint, channel) drawn independently.

        Channels are drawn in order T, C, V, each as one block, like the reference's
        `np.random.uniform(lo, hi, 7)` per channel.
        """
        if n_joints < 1:
            raise ValueError(f"n_joints must be >= 1, got {n_joints!r}")
        shape = ((batch,) if isinstance(batch, int) else tuple(batch)) + (n_joints,)
        columns = [
            np.full(shape, low) if low == high else rng.uniform(low, high, shape) for low, high in self.ranges
        ]
        return np.stack(columns, axis=-1)


STRESS_PROFILES: Final[Mapping[str, TelemetryBand]] = MappingProxyType(
    {
        "cool": TelemetryBand(T=(20, 42), C=(0.10, 0.50), V=(0.92, 1.00)),
        "hot": TelemetryBand(T=(56, 75), C=(0.10, 0.50), V=(0.92, 1.00)),
        "stall": TelemetryBand(T=(20, 42), C=(0.85, 1.05), V=(0.92, 1.00)),
        "brownout": TelemetryBand(T=(20, 42), C=(0.10, 0.50), V=(0.45, 0.68)),
        "all_moderate": TelemetryBand(T=(43, 55), C=(0.60, 0.85), V=(0.70, 0.88)),
        "all_severe": TelemetryBand(T=(56, 75), C=(0.85, 1.05), V=(0.45, 0.68)),
        "T_mod": TelemetryBand.fixed(T=58.0, C=0.30, V=1.00),
        "TC_mod": TelemetryBand.fixed(T=55.0, C=0.75, V=1.00),
        "TV_mod": TelemetryBand.fixed(T=55.0, C=0.30, V=0.72),
        "TCV_mod": TelemetryBand.fixed(T=55.0, C=0.75, V=0.72),
        "healthy": TelemetryBand.fixed(T=30.0, C=0.30, V=0.96),
    }
)
"""Evaluation conditions (reference code `scripts/eval_transfer_any_base.py::CONDITIONS`); `healthy` is the mismatch protocol's."""

TRAINING_TIERS: Final[Mapping[str, TelemetryBand]] = MappingProxyType(
    {
        "clean": TelemetryBand(T=(20, 42), C=(0.10, 0.50), V=(0.92, 1.00)),
        "mild": TelemetryBand(T=(43, 55), C=(0.50, 0.75), V=(0.80, 0.92)),
        "moderate": TelemetryBand(T=(50, 65), C=(0.65, 0.90), V=(0.65, 0.85)),
        "severe": TelemetryBand(T=(60, 75), C=(0.80, 1.05), V=(0.45, 0.70)),
    }
)
"""SFT severity curriculum, one sample per tier per demonstration step (paper Table app_tiers, §4)."""


def channel_subset_tiers(
    tiers: Mapping[str, TelemetryBand], clean: str = "clean"
) -> dict[str, TelemetryBand]:
    """`tiers`, and for every stressed tier each single channel and each pair of channels alone at that tier's
    ranges with the others at the clean tier's: `mild_T`, `mild_TC`, ..., `severe_CV`.

    Ours, not the paper's: the paper's tiers raise T, C and V together, so a hot servo at nominal current and
    supply (Table I's hot, stall, brown and T_mod) lies outside them.
    """
    if clean not in tiers:
        raise ValueError(f"the clean tier {clean!r} is not one of the tiers {list(tiers)}")
    nominal = tiers[clean].ranges
    subsets = [
        channels
        for size in range(1, len(STRESS_CHANNELS))
        for channels in itertools.combinations(range(len(STRESS_CHANNELS)), size)
    ]
    extended = dict(tiers)
    for name, band in tiers.items():
        if name == clean:
            continue
        for channels in subsets:
            ranges = [band.ranges[i] if i in channels else nominal[i] for i in range(len(STRESS_CHANNELS))]
            extended[name + "_" + "".join(STRESS_CHANNELS[i] for i in channels)] = TelemetryBand(*ranges)
    return extended


TIER_RECIPES: Final[Mapping[str, Mapping[str, TelemetryBand]]] = MappingProxyType(
    {
        "paper": TRAINING_TIERS,
        "per_channel": MappingProxyType(channel_subset_tiers(TRAINING_TIERS)),
    }
)
"""The augmentation's tier sets, `lerobot-tear train --tiers=...`: `paper` (the paper's four tiers, T, C and V
drawn together within each) or `per_channel` (ours: those four and the 18 tiers `channel_subset_tiers` adds,
one or two channels stressed, the others clean)."""

CLEAN_MAX_T: Final[float] = 42.0
CLEAN_MAX_C: Final[float] = 0.6
CLEAN_MIN_V: Final[float] = 0.9
"""Strict bounds of a clean training sample (reference trainer's identity-loss mask, reference code `thermal_adapters/train_sft_rl_kl_bct.py`)."""


def clean_mask(telemetry: ArrayLike) -> np.ndarray:
    """Samples `[...]` whose telemetry `[..., n_joints, 3]` is nominal on every joint: max T < 42 ∧
    max C < 0.6 ∧ min V > 0.9, the mask of the SFT identity loss."""
    readings = np.asarray(telemetry, dtype=float)
    if readings.ndim < 2 or readings.shape[-1] != 3:
        raise ValueError(f"telemetry must be [..., n_joints, 3] (T, C, V), got shape {readings.shape}")
    T, C, V = (readings[..., i] for i in range(3))
    return (T.max(axis=-1) < CLEAN_MAX_T) & (C.max(axis=-1) < CLEAN_MAX_C) & (V.min(axis=-1) > CLEAN_MIN_V)
