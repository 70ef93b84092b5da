"""How far predictions are from the measurements: residual sums per block, joint and channel, and what the
analysis computes from them (NRMSE, costs, log-likelihoods, bootstrap intervals).

NRMSE of a channel is ‖y − ŷ‖ / ‖y − ȳ‖ pooled over the joints (and blocks) scored, ȳ each joint's mean over
the scored rows; the normaliser is floored at three register counts per sample, so a channel that hardly
moves (a steady supply voltage) is judged against its resolution rather than against nothing. The status
channel's "NRMSE" is the share of protection flags (overcurrent, overload, overheat, voltage) that disagree:
|measured Δ predicted| / |measured ∪ predicted| (0 when neither has any).

Sums are kept per block so the test gap's bootstrap resamples blocks (the unit the data were split in) and
the paired before/after difference keeps its correlation.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from lerobot_tear.gap.data import CHANNELS, LSB, GapData
from lerobot_tear.gap.replay import FreeRun
from lerobot_tear.gap.split import Block
from lerobot_tear.servo.control_table import StatusBit

SCORED_CHANNELS = (*CHANNELS, "status")
PROTECTION_BITS = int(StatusBit.OVERCURRENT | StatusBit.OVERLOAD | StatusBit.OVERHEAT | StatusBit.VOLTAGE)
FLOOR_COUNTS = 3.0
"""The NRMSE normaliser is at least this many register counts per sample."""


@dataclass(frozen=True)
class Scores:
    """Residual sums of K predictions over some blocks: arrays [K, blocks, joints, channels] (`n`: no K)."""

    sq: np.ndarray
    """Σ residual² (status: disagreeing flags)."""
    dev: np.ndarray
    """Σ (y − ȳ)² (status: flags in either)."""
    n: np.ndarray
    """[blocks, joints, channels] scored samples."""

    @property
    def k(self) -> int:
        return self.sq.shape[0]

    def index(self, channel: str) -> int:
        return SCORED_CHANNELS.index(channel)

    def has(self, channel: str) -> bool:
        return bool(self.n[..., self.index(channel)].sum() > 0)

    def nrmse(self, channel: str, blocks: np.ndarray | None = None) -> np.ndarray:
        """[K] pooled over joints (and the given block rows, with repeats: a bootstrap sample)."""
        c = self.index(channel)
        sq, dev, n = self._take(blocks)
        num = sq[..., c].sum(axis=(1, 2))
        den = self._floored(dev[..., c].sum(axis=(1, 2)), n[..., c].sum(), channel)
        return np.sqrt(num / den) if den.all() else np.full(self.k, np.nan)

    def nrmse_joints(self, channel: str) -> np.ndarray:
        """[K, joints] per joint (NaN where a joint has no scored sample)."""
        c = self.index(channel)
        num, n = self.sq[..., c].sum(axis=1), self.n[..., c].sum(axis=0)
        den = self._floored(self.dev[..., c].sum(axis=1), n, channel)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, np.sqrt(num / den), np.nan)

    def rms(self, channel: str) -> np.ndarray:
        """[K, joints] root-mean-square residual in the channel's unit."""
        c = self.index(channel)
        n = self.n[..., c].sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sqrt(self.sq[..., c].sum(axis=1) / n)

    def cost(self, channels: tuple[str, ...] | list[str], blocks: np.ndarray | None = None) -> np.ndarray:
        """[K] mean NRMSE over the channels that have scored samples (NaN if none)."""
        values = [self.nrmse(c, blocks) for c in channels if self.has(c)]
        return np.mean(values, axis=0) if values else np.full(self.k, np.nan)

    def squared(self, channels: tuple[str, ...] | list[str], sigma: np.ndarray) -> np.ndarray:
        """[K] Σ (residual / σ)² over `channels`, σ [joints, channels] (the log-likelihood's data term)."""
        idx = [self.index(c) for c in channels if self.has(c) and c != "status"]
        return (self.sq[..., idx].sum(axis=1) / sigma[:, idx] ** 2).sum(axis=(1, 2))

    def samples(self, channels: tuple[str, ...] | list[str]) -> int:
        idx = [self.index(c) for c in channels if self.has(c) and c != "status"]
        return int(self.n[..., idx].sum())

    def pick(self, k: int) -> Scores:
        return Scores(self.sq[k : k + 1], self.dev[k : k + 1], self.n)

    def _take(self, blocks: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if blocks is None:
            return self.sq, self.dev, self.n
        return self.sq[:, blocks], self.dev[:, blocks], self.n[blocks]

    @staticmethod
    def _floored(dev: np.ndarray, n: np.ndarray, channel: str) -> np.ndarray:
        if channel == "status":
            return np.where(dev > 0, dev, 1.0)
        return np.maximum(dev, n * (FLOOR_COUNTS * LSB[channel]) ** 2)


def concat(parts: list[Scores]) -> Scores:
    """Scores over the blocks of several parts (same K)."""
    return Scores(np.concatenate([p.sq for p in parts], axis=1), np.concatenate([p.dev for p in parts], axis=1),
                  np.concatenate([p.n for p in parts], axis=0))  # fmt: skip


def score(
    data: GapData,
    blocks: list[Block],
    free_run: FreeRun | None = None,
    teacher_forced: dict[str, np.ndarray] | None = None,
    *,
    channels: tuple[str, ...] = SCORED_CHANNELS,
    forced: tuple[str, ...] = (),
) -> Scores:
    """Residual sums over `blocks`: free-running channels from `free_run` (run over exactly these blocks),
    temperature (and, without a free run, current and voltage) from `teacher_forced` predictions of every row,
    and so are the `forced` channels even where the free run has them."""
    k = _k(free_run, teacher_forced)
    n_blocks, n_joints = len(blocks), len(data.joints)
    shape = (k, n_blocks, n_joints, len(SCORED_CHANNELS))
    sq, dev = np.zeros(shape), np.zeros(shape)
    n = np.zeros(shape[1:])
    for channel in channels:
        c = SCORED_CHANNELS.index(channel)
        source = _source(channel, blocks, None if channel in forced else free_run, teacher_forced)
        if source is None:
            continue
        rows, block, prediction = source
        if channel == "status":
            _status_sums(data, rows, block, prediction, sq[..., c], dev[..., c], n[..., c])
            continue
        measured = data.channel(channel)[rows]
        ok = data.scored[channel][rows] & np.isfinite(measured)
        if not ok.any():
            continue
        with warnings.catch_warnings():  # a joint with no scored row here has no mean (its sums stay 0)
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(np.where(ok, measured, np.nan), axis=0)
        # a prediction missing where the data are measured (a diverged candidate) makes its sums NaN: never better
        residual = np.where(ok[None], prediction - measured[None], 0.0)
        deviation = np.where(ok, measured - mean, 0.0)
        for b in range(n_blocks):
            in_block = block == b
            sq[:, b, :, c] = (residual[:, in_block] ** 2).sum(axis=1)
            dev[:, b, :, c] = (deviation[in_block] ** 2).sum(axis=0)
            n[b, :, c] = ok[in_block].sum(axis=0)
    return Scores(sq, dev, n)


def _k(free_run: FreeRun | None, teacher_forced: dict | None) -> int:
    if free_run is not None:
        return next(iter(free_run.channels.values())).shape[0]
    return next(iter(teacher_forced.values())).shape[0]


def _source(channel, blocks, free_run, teacher_forced):
    """(rows, block of each row, prediction [K, rows, joints]) of `channel`, or None: free-running channels
    from the free run (its settled rows), temperature — and without a free run current and voltage — from
    the teacher-forced predictions over every row of the blocks."""
    if free_run is not None and channel in free_run.channels:
        keep = free_run.scored
        return free_run.rows[keep], free_run.block[keep], free_run.channels[channel][:, keep]
    if teacher_forced is not None and channel in teacher_forced:
        rows = np.concatenate([b.rows for b in blocks])
        block = np.concatenate([np.full(len(b), k) for k, b in enumerate(blocks)])
        return rows, block, teacher_forced[channel][:, rows]
    return None


def _status_sums(data, rows, block, prediction, sq, dev, n) -> None:
    if not any(data.is_usable(j, "status") for j in data.joints):
        return
    measured = data.channel("status")[rows].astype(np.int64) & PROTECTION_BITS
    predicted = np.nan_to_num(prediction).astype(np.int64) & PROTECTION_BITS
    usable = np.array([data.is_usable(j, "status") for j in data.joints])
    differ = _popcount(measured[None] ^ predicted) * usable
    either = _popcount(measured[None] | predicted) * usable
    for b in range(sq.shape[1]):
        in_block = block == b
        sq[:, b] = differ[:, in_block].sum(axis=1)
        dev[:, b] = either[:, in_block].sum(axis=1)
        n[b] = in_block.sum() * usable


def _popcount(bits: np.ndarray) -> np.ndarray:
    return np.unpackbits(bits.astype(np.uint8)[..., None], axis=-1).sum(axis=-1)
