"""Train / validation / test: the data cut into blocks before anything is fitted, the test blocks untouched
until the gap is measured once at the end.

With five or more episodes the blocks are whole episodes; otherwise each episode's measured stretches are cut
into time blocks of `block_s`. Time blocks are grouped by the regime they show (an overload, another
protection acting, fast motion, a loaded hold, motion, rest) and each group is dealt in time order by the
repeating pattern train, validation, test, train, train (60 / 20 / 20 %), so every split samples every regime
the session has at least three blocks of — its steps, holds, a rare stall — rather than one split getting all
of one. An overload (the firmware cutting a stall) is a regime of its own, apart from the other protections:
a session's current limiting in its steps outnumbers its stalls, and dealt together they can leave validation
without a single overload (a 212 s identification session dealt its three stalls to train, test and test). A block is also the unit of
free-running replay (it restarts from the measured state at its first row) and of the bootstrap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_tear.gap.data import GapData, GapInputError
from lerobot_tear.servo.control_table import StatusBit

SPLITS = ("train", "val", "test")
PATTERN = ("train", "val", "test", "train", "train")
"""How the blocks of one regime (or the episodes) are dealt to the splits, in time order."""
REGIMES = ("overload", "protection", "fast motion", "loaded hold", "motion", "rest")
MIN_EPISODES_FOR_EPISODE_SPLIT = 5
MIN_BLOCK_ROWS = 8
"""A measured stretch shorter than this is too short to free-run and score; its rows join no block."""


@dataclass(frozen=True)
class Block:
    index: int
    episode: int
    start: int
    """First row (in the analysis log)."""
    stop: int
    """One past the last row."""
    split: str
    regime: str = ""
    """What the block mostly shows (`REGIMES`), by which the blocks were dealt. Block edges are moved to quiet
    rows nearby (no protection acting, little duty and speed): a block restarts free-running from there."""

    @property
    def rows(self) -> np.ndarray:
        return np.arange(self.start, self.stop)

    def __len__(self) -> int:
        return self.stop - self.start


@dataclass(frozen=True)
class Split:
    blocks: tuple[Block, ...]
    by: str
    """How the data were split, for the report ("5 episodes", "time blocks of 8 s")."""

    def blocks_of(self, split: str) -> list[Block]:
        return [b for b in self.blocks if b.split == split]

    def rows(self, split: str, n_rows: int) -> np.ndarray:
        """[n_rows] bool: the rows of `split`'s blocks."""
        mask = np.zeros(n_rows, dtype=bool)
        for block in self.blocks_of(split):
            mask[block.start : block.stop] = True
        return mask

    def describe(self, period_s: float) -> dict:
        out = {"by": self.by}
        for split in SPLITS:
            blocks = self.blocks_of(split)
            out[split] = {"blocks": len(blocks), "seconds": round(sum(len(b) for b in blocks) * period_s, 1),
                          "episodes": sorted({b.episode for b in blocks})}  # fmt: skip
        return out


def split_data(data: GapData, block_s: float | None = None) -> Split:
    """Cut `data` into blocks and deal them to train / validation / test (see the module docstring)."""
    episodes = data.episode_index
    measured = data.measured_rows
    n_episodes = len(data.episodes)
    period = data.period_s
    if n_episodes >= MIN_EPISODES_FOR_EPISODE_SPLIT and block_s is None:
        stretches = [(e, *_bounds(episodes == e)) for e in range(n_episodes)]
        blocks = [Block(k, e, a, b, PATTERN[k % len(PATTERN)]) for k, (e, a, b) in enumerate(stretches)]
        return Split(tuple(blocks), f"{n_episodes} episodes")
    if block_s is None:
        block_s = float(np.clip(measured.sum() * period / 20.0, 6.0, 60.0))
    rows_per_block = max(MIN_BLOCK_ROWS, int(round(block_s / period)))
    spans: list[tuple[int, int, int]] = []
    for episode in range(n_episodes):
        for start, stop in _measured_stretches(measured & (episodes == episode)):
            n = stop - start
            if n < MIN_BLOCK_ROWS:
                continue
            count = max(1, int(round(n / rows_per_block)))
            edges = np.linspace(start, stop, count + 1).round().astype(int)
            edges[1:-1] = [_quiet_row(data, e, rows_per_block // 4) for e in edges[1:-1]]
            spans += [(episode, int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b - a >= MIN_BLOCK_ROWS]
    regimes = [regime_of(data, a, b) for _, a, b in spans]
    dealt: dict[str, int] = {}
    blocks: list[Block] = []
    for k, ((episode, a, b), regime) in enumerate(zip(spans, regimes)):
        position = dealt.get(regime, 0)
        dealt[regime] = position + 1
        blocks.append(Block(k, episode, a, b, PATTERN[position % len(PATTERN)], regime))
    if not any(b.split == "test" for b in blocks):
        raise GapInputError(
            f"the data give only {len(blocks)} blocks of {block_s:g} s: too little to keep a validation and a test "
            "block apart from training; record longer (a few minutes) or pass a shorter --block_s"
        )
    return Split(tuple(blocks), f"time blocks of {rows_per_block * period:.3g} s")



def _quiet_row(data: GapData, row: int, reach: int) -> int:
    """The row within `reach` of `row` where a block is best started: no protection acting (Status 0), the
    smallest duty and speed. A free-running block restarts from the measured state, which cannot restore a
    tripped protection or its timer."""
    low, high = max(0, row - reach), min(len(data.log), row + reach + 1)
    status = data.channel("status")[low:high]
    busy = np.abs(data.channel("load")[low:high]).max(axis=1) + np.abs(data.channel("vel")[low:high]).max(axis=1) / 100.0
    busy = np.where((status != 0).any(axis=1), np.inf, np.nan_to_num(busy, nan=np.inf))
    return int(low + np.argmin(busy)) if np.isfinite(busy).any() else row


def regime_of(data: GapData, start: int, stop: int) -> str:
    """The rarest regime a block shows, from its measured channels: an overload (Status' overload bit), another
    protection acting (other Status bits, duty at 85 %), fast motion (> 90 deg/s), a loaded hold (a joint at rest
    holding > 10 % duty for half the block), motion, or rest."""
    rows = slice(start, stop)
    load, vel, status = data.channel("load")[rows], data.channel("vel")[rows], data.channel("status")[rows]
    if (np.nan_to_num(status).astype(np.int64) & StatusBit.OVERLOAD).any():
        return "overload"
    if (status != 0).any() or (np.abs(load) >= 0.85).any():
        return "protection"
    if (np.abs(vel) > 90.0).any():
        return "fast motion"
    if ((np.abs(vel) < 2.0) & (np.abs(load) > 0.1)).mean(axis=0).max() >= 0.5:
        return "loaded hold"
    if np.median(np.abs(vel)) > 5.0:
        return "motion"
    return "rest"


def _bounds(mask: np.ndarray) -> tuple[int, int]:
    rows = np.flatnonzero(mask)
    return int(rows[0]), int(rows[-1]) + 1


def _measured_stretches(mask: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous runs of True in `mask` as (start, stop)."""
    edges = np.diff(np.r_[0, mask.astype(int), 0])
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))
