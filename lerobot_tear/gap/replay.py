"""The model replayed over the analysis data: free-running over blocks, teacher-forced over every row.

Both wrap the servo model's own replays (`lerobot_tear.sim.replay.free_running`,
`lerobot_tear.servo.replay.teacher_forced`) and evaluate K parameter candidates of one effect in the same
call (`ParameterVector.set_batch`): a free-running batch is K × blocks environments of one batched twin, a
teacher-forced one K leading entries of the same array arithmetic. Different models (a round's shortlisted
candidates) replay as environments of one batch of their union (`lerobot_tear.servo.union`, `free_runs`).

- **Free-running** starts each block from its first measured row and then follows only the logged goals, so
  every later row is the model's own prediction (position, velocity, load, current, voltage, status). The
  first `settle_s` of a block are not scored: the firmware's profile, the winding temperature and the
  friction's stick state are not logged and settle from the restart within it.
- **Teacher-forced** predicts current (from measured duty, speed and voltage), voltage (from the measured
  currents) and temperature (the thermal network driven by the measured currents over each whole episode,
  from its first reading — a simulation of the thermal channel; the free-running blocks are far shorter
  than its time constants, so temperature is always scored this way).
"""

from __future__ import annotations

import atexit
import json
import multiprocessing
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from lerobot_tear.gap.data import GapData
from lerobot_tear.gap.split import Block
from lerobot_tear.servo.calibrated import servo_model_from_dict, servo_model_to_dict
from lerobot_tear.servo.model import OperatingConditions, ServoModel
from lerobot_tear.servo.replay import THERMAL_CHANNEL_HOOKS, teacher_forced, winding_above_case
from lerobot_tear.servo.union import UnionModel, union_of
from lerobot_tear.servo.vector import ParameterVector
from lerobot_tear.sim.replay import free_running, goal_counts_of, replay_codec
from lerobot_tear.sim.twin import TwinConfig
from lerobot_tear.telemetry.log import TelemetryLog

FREE_RUN_CHANNELS = ("pos", "vel", "load", "current", "voltage", "status")
TEACHER_FORCED_CHANNELS = ("current", "voltage", "temperature")
SETTLE_S = 0.3
"""Seconds after a free-running block's restart that are not scored."""
WINDING_CACHE = 8
"""Thermal networks whose winding-above-case estimate a `Replayer` keeps (an array the size of the log each)."""


_POOLS: dict[int, ProcessPoolExecutor] = {}


def worker_pool(workers: int) -> Executor | None:
    """A process pool of `workers` kept for every replay of this process (its workers import the project once,
    which takes seconds); None for one worker (replays run in this process). Shut down when Python exits."""
    if workers <= 1:
        return None
    pool = _POOLS.get(workers)
    if pool is None:
        pool = _POOLS[workers] = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
        atexit.register(pool.shutdown, cancel_futures=True)
    return pool


def clone(model: ServoModel) -> ServoModel:
    """An independent copy of `model` (effects, settings, every parameter and its provenance)."""
    return servo_model_from_dict(servo_model_to_dict(model))


def model_key(model: ServoModel) -> str:
    """A key that is equal for two models with the same effects and parameter values (what the caches use)."""
    described = servo_model_to_dict(model)
    return json.dumps(described["effects"]) + json.dumps({k: v["value"] for k, v in described["parameters"].items()})


def thermal_key(model: ServoModel) -> str:
    """A key equal for two models whose thermal channel gives the same windings from the same currents: the
    variant, the motor and the enabled effects that implement one of `THERMAL_CHANNEL_HOOKS`, with their values.
    A candidate that changes a latency, a friction or a supply keeps its base model's key."""
    described = servo_model_to_dict(model)
    thermal = sorted(e.name for e in model.effects if e.enabled and e.hooks & THERMAL_CHANNEL_HOOKS)
    values = {k: v["value"] for k, v in described["parameters"].items() if k.split(".")[0] in {"motor", *thermal}}
    return json.dumps([described["variant"], {name: described["effects"][name] for name in thermal}, values])


@dataclass(frozen=True)
class FreeRun:
    """Free-running predictions over some blocks: `channels[name]` is [K, n, joints] for the rows `rows`."""

    rows: np.ndarray
    """Analysis-log rows predicted, block after block."""
    block: np.ndarray
    """[n] the position (in the blocks asked for) of each row's block."""
    scored: np.ndarray
    """[n] False for the rows within `settle_s` of a block's restart."""
    channels: dict[str, np.ndarray]
    diverged: np.ndarray
    """[K, blocks] the model diverged in that block (its rows are NaN)."""

    def part(self, k: int) -> FreeRun:
        """The predictions of the `k`-th block only (as if it had been replayed alone)."""
        mine = self.block == k
        return FreeRun(self.rows[mine], np.zeros(int(mine.sum()), dtype=self.block.dtype), self.scored[mine],
                       {c: v[:, mine] for c, v in self.channels.items()}, self.diverged[:, k : k + 1])  # fmt: skip

    @staticmethod
    def joined(parts: Sequence[FreeRun]) -> FreeRun:
        """One free run over the blocks of `parts` (one block each, same K), in their order."""
        return FreeRun(
            np.concatenate([p.rows for p in parts]), np.concatenate([np.full(len(p.rows), k) for k, p in enumerate(parts)]),
            np.concatenate([p.scored for p in parts]),
            {c: np.concatenate([p.channels[c] for p in parts], axis=1) for c in parts[0].channels},
            np.concatenate([p.diverged for p in parts], axis=1),
        )  # fmt: skip


class Replayer:
    """Replays models over one `GapData` (see the module docstring)."""

    def __init__(self, data: GapData, *, timestep: float | None = None, scene: str = "scene.xml", seed: int = 0,
                 settle_s: float = SETTLE_S, progress: bool = False, workers: int = 1) -> None:  # fmt: skip
        self.data = data
        self.workers = workers
        conditions = data.conditions
        self.twin = TwinConfig(
            variant=conditions.variant, supply_v=conditions.supply_v, ambient_c=conditions.ambient_c,
            timestep=timestep, scene=scene, seed=seed,
        )  # fmt: skip
        self.settle_rows = max(1, int(round(settle_s / self.period_s)))
        self.progress = progress
        self.env_seconds = 0.0
        """Simulated seconds of free-running replay so far, summed over environments (the cost of the analysis)."""
        self._episode_logs: dict = {}
        self._winding: dict[str, np.ndarray] = {}

    @property
    def period_s(self) -> float:
        return self.data.period_s

    @property
    def conditions(self) -> OperatingConditions:
        c = self.data.conditions
        return OperatingConditions(c.supply_v, c.ambient_c)

    def with_ambient(self, ambient_c: float) -> Replayer:
        """This replayer with another ambient temperature (an estimated operating condition)."""
        other = object.__new__(Replayer)
        other.__dict__.update(self.__dict__)
        other.data = replace(self.data, conditions=replace(self.data.conditions, ambient_c=float(ambient_c)))
        other.twin = replace(self.twin, ambient_c=float(ambient_c))
        return other

    def free_run(
        self,
        model: ServoModel,
        blocks: Sequence[Block],
        vector: ParameterVector | None = None,
        candidates: np.ndarray | None = None,
    ) -> FreeRun:
        """Free-run `model` (or K candidates of `vector`'s entries) over `blocks`, each restarted at its start.

        A block's sensor noise is seeded by its number in the split (`Block.index`) and the goals are written at the
        data's period, so its prediction is the same whichever blocks it is replayed with (the analysis caches
        predictions per block)."""
        k = 1 if candidates is None else len(candidates)
        workers = self.workers if k * len(blocks) >= 2 * self.workers else 1
        run = self._replay(model, blocks, vector, candidates, workers, worker_pool(workers))
        self.env_seconds += k * sum(len(b) for b in blocks) * self.period_s
        return run

    def free_runs(self, requests: Sequence[tuple[ServoModel, Sequence[Block]]]) -> list[FreeRun]:
        """`free_run` of several models in as few batches as their effects allow: models that can share a batch
        (`union_of`: their union model, each environment with its own model's parameter row) are environments of
        one batched twin, split between the worker processes; batches that cannot be joined run side by side in the
        worker pool (in turn with one worker). Each model's blocks predict what `free_run` alone predicts."""
        groups = _union_groups([model for model, _ in requests])
        pool = worker_pool(self.workers)
        side_by_side = pool is not None and len(groups) > 1

        def replay(group: tuple[UnionModel | None, list[int]]) -> list[FreeRun]:
            union, members = group
            blocks = [b for m in members for b in requests[m][1]]
            workers = 1 if side_by_side or len(blocks) < self.workers else self.workers
            if union is None:
                return [self._replay(requests[members[0]][0], blocks, None, None, workers, pool)]
            values = np.concatenate([np.repeat(union.rows[k : k + 1], len(requests[m][1]), axis=0) for k, m in enumerate(members)])
            windings = np.concatenate([self.start_winding(*requests[m]) for m in members])  # each block's own model's
            run = self._replay(union.model, blocks, None, None, workers, pool, union.names, values, windings)
            counts = np.cumsum([0] + [len(requests[m][1]) for m in members])
            return [FreeRun.joined([run.part(b) for b in range(counts[k], counts[k + 1])]) for k in range(len(members))]

        if side_by_side:
            with ThreadPoolExecutor(len(groups)) as waiting:  # threads that only wait for the pool's processes
                replayed = list(waiting.map(replay, groups))
        else:
            replayed = [replay(group) for group in groups]
        runs: list[FreeRun | None] = [None] * len(requests)
        for (_, members), group_runs in zip(groups, replayed):
            for m, run in zip(members, group_runs):
                runs[m] = run
        self.env_seconds += sum(len(b) for _, blocks in requests for b in blocks) * self.period_s
        return runs

    def _replay(self, model: ServoModel, blocks: Sequence[Block], vector: ParameterVector | None,
                candidates: np.ndarray | None, workers: int, executor: Executor | None,
                names: Sequence[str] = (), block_values: np.ndarray | None = None,
                start_winding_c: np.ndarray | None = None) -> FreeRun:  # fmt: skip
        """Free-run `model` over `blocks` (K `candidates` of `vector`'s entries, or each block with its own row of
        `block_values` [blocks, len(names)] of the parameters `names`), each block's winding started where
        `start_winding_c` says (default `start_winding(model, blocks)`; a union batch gives each block its own
        model's)."""
        frame = self.data.log.frame
        rows = np.concatenate([b.rows for b in blocks])
        block = np.concatenate([np.full(len(b), k) for k, b in enumerate(blocks)])
        sub = frame.iloc[rows].reset_index(drop=True)
        sub["episode_index"] = block
        sub["frame_index"] = np.concatenate([np.arange(len(b)) for b in blocks])
        log = replace(self.data.log, frame=sub)
        if block_values is not None:
            vector = ParameterVector.from_names(model, list(names))
        elif vector is not None:
            vector = ParameterVector.from_names(model, vector.names)
        k = 1 if candidates is None else len(candidates)
        prediction = free_running(
            log, config=self.twin, servo_model=model, segment_s=1e9, on_divergence="mark", progress=self.progress,
            workers=workers, executor=executor, vector=vector,
            candidates=None if candidates is None else np.asarray(candidates, dtype=float),
            noise_seeds=np.array([b.index for b in blocks]),
            period_s=self.period_s, segment_values=block_values,
            start_winding_c=self.start_winding(model, blocks) if start_winding_c is None else start_winding_c,
            goal_counts=self._goal_counts[rows],
        )  # fmt: skip
        channels = {c: prediction[c] if candidates is not None else prediction[c][None] for c in FREE_RUN_CHANNELS}
        diverged = np.asarray(prediction.diverged).reshape(k, len(blocks))
        offset = np.concatenate([np.arange(len(b)) for b in blocks])
        return FreeRun(rows, block, offset >= self.settle_rows, channels, diverged)

    def start_winding(self, model: ServoModel, blocks: Sequence[Block]) -> np.ndarray:
        """[blocks, joints] the winding temperature [°C] each block restarts from: its first row's case reading plus
        the winding's excess over the case under `model`'s thermal network driven by the measured currents over
        the whole episode (`winding_above_case`; a sub-log of blocks would restart the network at every block).
        K candidates of one free run share their base model's: a free-running candidate's values do not reach the
        thermal network (the effects that do are screened teacher-forced). Cached by `thermal_key`: the models of a
        round differ mostly off the thermal path, and each estimate replays the whole log."""
        key = thermal_key(model)
        if key not in self._winding:
            if len(self._winding) >= WINDING_CACHE:
                self._winding.pop(next(iter(self._winding)))
            self._winding[key] = winding_above_case(self.data.log, model, conditions=self.conditions)
        starts = np.array([b.start for b in blocks])
        return self.data.channel("temperature")[starts] + self._winding[key][starts]

    def teacher_forced(
        self, model: ServoModel, vector: ParameterVector | None = None, candidates: np.ndarray | None = None,
        episodes: Sequence[int] | None = None,
    ) -> dict[str, np.ndarray]:
        """Teacher-forced current, voltage and temperature of every row: [K, rows, joints] per channel.

        With `episodes`, only the rows of those episodes (`episode_rows(episodes)`, in log order): each episode's
        thermal replay starts from its own first reading, so their predictions are those of the whole log's."""
        log = self.data.log if episodes is None else self._episode_log(tuple(episodes))
        if candidates is None:
            prediction = teacher_forced(log, model, conditions=self.conditions)
            return {c: np.asarray(prediction[c])[None] for c in TEACHER_FORCED_CHANNELS}
        batch = clone(model)
        ParameterVector.from_names(batch, vector.names).set_batch(np.asarray(candidates, dtype=float), layout="replay")
        prediction = teacher_forced(log, batch, conditions=self.conditions)
        shape = (len(candidates), len(log), len(self.data.joints))
        return {c: np.broadcast_to(np.asarray(prediction[c]), shape) for c in TEACHER_FORCED_CHANNELS}

    def episode_rows(self, episodes: Sequence[int]) -> np.ndarray:
        """The log rows of `episodes`, in log order (the rows `teacher_forced(..., episodes=)` predicts)."""
        return np.flatnonzero(np.isin(self.data.episode_index, np.asarray(episodes)))

    def _episode_log(self, episodes: tuple[int, ...]) -> TelemetryLog:
        """The log of `episodes` only (kept: a teacher-forced fit replays the same training episodes many times)."""
        if self._episode_logs.get("episodes") != episodes:
            frame = self.data.log.frame.iloc[self.episode_rows(episodes)].reset_index(drop=True)
            self._episode_logs = {"episodes": episodes, "log": replace(self.data.log, frame=frame)}
        return self._episode_logs["log"]

    @cached_property
    def _goal_counts(self) -> np.ndarray:
        """[rows, joints] every row's Goal_Position counts, converted once (every free run replays some of them)."""
        return goal_counts_of(self.data.log, replay_codec())


def _union_groups(models: Sequence[ServoModel]) -> list[tuple[UnionModel | None, list[int]]]:
    """`models` (by index) in groups that share a batch, each with its union (None for a group of one model): every
    model joins the first group whose union it can join (`union_of`), else starts its own."""
    groups: list[list[int]] = []
    for m, model in enumerate(models):
        home = next((g for g in groups if union_of([models[i] for i in g] + [model]) is not None), None)
        if home is None:
            groups.append([m])
        else:
            home.append(m)
    return [(union_of([models[i] for i in g]) if len(g) > 1 else None, g) for g in groups]
