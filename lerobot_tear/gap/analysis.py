"""The model-gap analysis: from measured data and a starting servo model to named effects and a measured gap.

`analyse(data, model, settings)` runs, in this order (the report follows it):

1. **Split** the data into train / validation / test blocks (`lerobot_tear.gap.split`); the test blocks are
   not scored until step 8 (their predictions are computed earlier, in batches with other blocks, and kept).
2. **Conditions**: an ambient temperature the data do not state is fitted to the training temperatures
   (teacher-forced thermal replay of the starting model), before any effect.
3. **Delay and alignment** (`lerobot_tear.gap.align`): the command-to-response delay beyond the model's,
   and a position offset between goal and position columns, which is removed if consistent.
4. **Noise check**: the starting model replayed on its own simulated data (its free-running prediction
   of the validation blocks, treated as measurements) must leave only noise-level residuals; that floor is
   reported before anything is named, and a channel the replay cannot reproduce is not used to name.
5. **Diagnostics** (`lerobot_tear.gap.diagnose`): residuals by joint, channel and regime on train and
   validation data.
6. **Candidates** (`lerobot_tear.gap.candidates`): every registered effect; those the data cannot test are
   set aside with the reason.
7. **Greedy forward selection**, at most `max_terms` rounds. Each candidate is fitted on training data and
   screened cheaply: teacher-forced for electrical, supply, thermal and sensing effects, free-running on a
   few training blocks its regressor ranks highest for the others. The best `shortlist` (training cost
   down by at least `screen_gain`, BIC lower) are refitted by output error on training blocks and replayed
   free-running on the validation blocks; one is accepted only if it **cuts the validation error of the
   channels it claims by at least `margin`** and **raises the validation log-likelihood** of all channels
   (σ per joint and channel from the current model's training residuals). Near-aliased pairs are checked
   against each other on validation data. When nothing passes: "no further named effect; remaining residual
   is unexplained", with the structure of what is left.
8. **Test gap**, once: the starting and the final model on the untouched test blocks, NRMSE per channel with
   block-bootstrap 95 % intervals (paired: the same resampled blocks for before and after).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from typing import TypeVar

import numpy as np
from scipy import special
from tqdm import tqdm

from lerobot_tear.gap import align, diagnose
from lerobot_tear.gap.candidates import Candidate, candidates as all_candidates, per_joint, profile_of
from lerobot_tear.gap.data import CHANNELS, LSB, GapData
from lerobot_tear.gap.fit import Fit, effective_samples, fit
from lerobot_tear.gap.replay import FREE_RUN_CHANNELS, FreeRun, Replayer, clone, model_key
from lerobot_tear.gap.score import PROTECTION_BITS, SCORED_CHANNELS, Scores, score
from lerobot_tear.gap.split import Block, Split, split_data
from lerobot_tear.gap.statics import STATIC_CHANNELS, HoldBalance
from lerobot_tear.servo.effects import LIBRARY_ORDER
from lerobot_tear.servo.model import ServoModel

logger = logging.getLogger(__name__)
T = TypeVar("T")

TF_CHANNELS = ("current", "voltage", "temperature")
FREE_RUNNING_GRID = 4
"""Points across a parameter's bounds a free-running screen evaluates (one batch)."""
REFIT_FACTORS = (0.25, 0.5, 2.0, 4.0)
"""A free-running screen of an effect the model has on also tries its value times these (`fit`'s `factors`)."""
STATIC_ENGINE = "static_hold"
"""The engine of effects whose torque shows in a hold's load and current (`lerobot_tear.gap.statics`)."""
LIKELIHOOD_CHANNELS = CHANNELS
SHORTLIST_SHARE = 0.3
"""Only candidates whose screening gain is at least this share of the best one's of the same engine go on to
validation."""
NOISE_FLOOR_LIMIT = 0.25
"""A channel whose self-replay NRMSE exceeds this (and `FLOOR_SHARE_OF_GAP` of the data's) is not reproducible
by the replay itself."""
FLOOR_SHARE_OF_GAP = 0.5
ALIAS_SHARE = 0.8
"""A near-alias that passes validation with at least this share of the accepted effect's log-likelihood gain is
reported as not separable from it on this data."""
READ_AS_REGISTER = ("current", "voltage")
"""Teacher-forced channels a fit compares as their register would read them (`expected_reading`): an effect on
them spans a count or a few (a supply sag of 0.05 V on 0.1 V counts). Temperature is fitted continuous: its
1 °C count with 0.15 °C of noise would make the cost a staircase, and thermal effects are only tested on
readings that span at least 2 °C."""
MIN_CHANGE_COUNTS = 0.5
"""An accepted effect changes the validation prediction of one of its channels by at least this RMS, in register
counts: a smaller change cannot be told from the readings' rounding (on a 75 s session a temperature offset of
0.034 °C, a thirtieth of Present_Temperature's 1 °C count, passed the 5 % margin)."""
UNCLAIMED_WORSENING = 0.25
"""An effect is refused if it makes any channel's validation NRMSE this share worse."""
MIN_THERMAL_SPAN_OF_TAU = 0.5
"""The case's thermal RC is testable only on an episode at least this share of its time constant long (a 75 s
session refitted it to c 62 J/K, R 17 K/W against a truth of 45 J/K, 28 K/W and passed validation)."""


@dataclass(frozen=True)
class GapSettings:
    """The analysis's knobs (the CLI's flags of the same names)."""

    margin: float = 0.05
    """An accepted effect cuts the validation free-running NRMSE of its channels by at least this share."""
    screen_gain: float = 0.02
    """A screened candidate must cut the training cost by at least this share to be shortlisted."""
    max_terms: int = 3
    shortlist: int = 3
    screen_windows: int = 2
    """Training windows a free-running screen replays (those its regressor ranks highest)."""
    fit_windows: int = 4
    """Training windows an output-error refit replays."""
    window_s: float = 5.0
    """Length of those windows; each restarts from the measured state."""
    fit_blocks: int = 4
    """Training blocks the likelihood's σ, the delay and the diagnostics use."""
    max_val_blocks: int = 12
    max_test_blocks: int = 20
    block_s: float | None = None
    bootstrap: int = 1000
    seed: int = 0
    max_tf_rows: int = 20000
    """Training rows a teacher-forced fit uses (evenly subsampled beyond it)."""
    candidates: tuple[str, ...] = ()
    """Effects to test (default: every registered one); the others are reported as left out."""


@dataclass
class Screen:
    candidate: Candidate
    fit: Fit | None
    train_gain: float
    delta_bic: float
    engine_note: str = ""
    excitation: float = 0.0

    def to_dict(self) -> dict:
        out = {"train_gain": _round(self.train_gain), "delta_bic": _round(self.delta_bic), "excitation": _round(self.excitation)}
        if self.engine_note:
            out["note"] = self.engine_note
        if self.fit is not None and len(self.fit.values):
            out["values"] = [_round(v) for v in self.fit.values]
        return out


@dataclass
class Validation:
    fit: Fit | None
    model: ServoModel
    values: np.ndarray
    intervals: np.ndarray
    gain: float
    """Relative cut of the validation NRMSE averaged over the candidate's channels."""
    log_likelihood_gain: float
    """Nats per sample, all channels."""
    channel_gains: dict[str, float]
    nrmse_before: dict[str, float]
    nrmse_after: dict[str, float]
    passed: bool
    reason: str

    def to_dict(self) -> dict:
        return {
            "gain": _round(self.gain), "log_likelihood_gain": _round(self.log_likelihood_gain),
            "channel_gains": {k: _round(v) for k, v in self.channel_gains.items()},
            "nrmse_before": {k: _round(v) for k, v in self.nrmse_before.items()},
            "nrmse_after": {k: _round(v) for k, v in self.nrmse_after.items()},
            "passed": self.passed, "reason": self.reason,
        }  # fmt: skip


@dataclass
class Accepted:
    candidate: Candidate
    validation: Validation
    round: int
    parameters: list[dict]
    derived: dict | None
    aliases: list[dict] = field(default_factory=list)


@dataclass
class GapResult:
    """Everything the analysis found; `to_dict()` is the JSON contract (docs: `lerobot-tear gap`)."""

    data: GapData
    split: Split
    start_model: ServoModel
    model: ServoModel
    accepted: list[Accepted]
    screens: list[tuple[int, Screen]]
    validations: list[tuple[int, Candidate, Validation]]
    not_testable: dict[str, str]
    delay: align.Delay
    offset: align.Offset
    noise: dict
    diagnostics: dict
    gap: dict
    unexplained: dict
    ambient: dict
    cost: dict
    start_description: str = ""
    test_predictions: dict = field(default_factory=dict)
    """For the report and Rerun: the test blocks' rows and the before/after predictions."""

    def to_dict(self) -> dict:
        period = self.data.period_s
        candidates = []
        for round_, screen in self.screens:
            entry = {"name": screen.candidate.effect, "label": screen.candidate.label, "round": round_,
                     "engine": screen.candidate.engine, "action": screen.candidate.action,
                     "sharing": screen.candidate.sharing, "channels": list(screen.candidate.fitted_channels()),
                     "screen": screen.to_dict()}  # fmt: skip
            validation = next((v for r, c, v in self.validations if r == round_ and c == screen.candidate), None)
            if validation is not None:
                entry["validation"] = validation.to_dict()
            entry["accepted"] = any(a.candidate == screen.candidate and a.round == round_ for a in self.accepted)
            candidates.append(entry)
        return {
            "format": "lerobot_tear.gap",
            "version": 1,
            "effects": [
                {
                    "name": a.candidate.effect,
                    "label": a.candidate.label,
                    "action": a.candidate.action,
                    "sharing": a.candidate.sharing,
                    "settings": dict(a.candidate.settings),
                    "params": {p["name"]: {k: v for k, v in p.items() if k != "name"} for p in a.parameters},
                    **({"derived": a.derived} if a.derived else {}),
                    "channels": list(a.candidate.fitted_channels()),
                    "validation_gain": _round(a.validation.gain),
                    "validation_log_likelihood_gain": _round(a.validation.log_likelihood_gain),
                    "validation_nrmse": {"before": a.validation.nrmse_before, "after": a.validation.nrmse_after},
                    "round": a.round,
                    "aliases": a.aliases,
                }
                for a in self.accepted
            ],
            "gap": self.gap,
            "unexplained": self.unexplained,
            "candidates": candidates,
            "not_testable": [{"name": n, "reason": r} for n, r in self.not_testable.items()],
            "delay": self.delay.to_dict(),
            "alignment": self.offset.to_dict(),
            "noise_check": self.noise,
            "diagnostics": self.diagnostics,
            "data": {
                "sources": [s.name for s in self.data.sources],
                "episodes": [{"index": e.index, "source": e.source, "original_index": e.original_index, "label": e.label}
                             for e in self.data.episodes],  # fmt: skip
                "rows": int(self.data.measured_rows.sum()),
                "seconds": round(float(self.data.measured_rows.sum()) * period, 1),
                "conditions": self.data.conditions.to_dict(),
                "ambient_fit": self.ambient,
                "split": self.split.describe(period),
                "notes": list(self.data.notes),
                "quality": {s.name: [f.to_dict() for f in s.checked.quality.findings] for s in self.data.sources},
            },
            "model": {"start": self.start_description, "variant": self.model.variant.name},
            "cost": self.cost,
        }


class Analysis:
    """One run of the workflow (see the module docstring); `run()` returns the `GapResult`."""

    def __init__(self, data: GapData, model: ServoModel, settings: GapSettings = GapSettings(), *,
                 timestep: float | None = None, progress: bool = False, start_description: str = "",
                 workers: int = 1) -> None:  # fmt: skip
        self.data = data
        self.start = clone(model)
        self.model = clone(model)
        self.settings = settings
        self.replayer = Replayer(data, timestep=timestep, seed=settings.seed, progress=False, workers=workers)
        self.timestep = timestep
        self.progress = progress
        self.rng = np.random.default_rng(settings.seed)
        self.start_description = start_description
        self._free_runs: dict[tuple[str, Block], FreeRun] = {}
        self._round_sigma: dict[tuple[str, ...], np.ndarray] = {}
        """The selection round's likelihood σ, keyed by the channels taken teacher-forced (`_sigma_of`)."""
        self._tf: dict[str, dict[str, np.ndarray]] = {}
        self._excitation: dict[Candidate, float] = {}
        self._hold_balance: HoldBalance | None = None
        self._rest_balance: HoldBalance | None = None
        self._static: dict[tuple[bool, str], dict[str, np.ndarray]] = {}
        self._nested: set[tuple[str, str]] = set()
        self._refitted_with: dict[int, list] = {}
        """id of a joint validation (`_jointly_refitted`) → the earlier entries refitted with it and their values."""
        """(kept, alias): near-aliases that both passed validation, told apart by `_nesting_winner`."""

    # --- the run -----------------------------------------------------------------------------------------------
    def run(self) -> GapResult:
        started = time.perf_counter()
        settings, data = self.settings, self.data
        self.split = split_data(data, settings.block_s)
        train = self.split.blocks_of("train")
        self.val_blocks = _spread(self.split.blocks_of("val"), settings.max_val_blocks)
        self.test_blocks = _spread(self.split.blocks_of("test"), settings.max_test_blocks)
        self.train_rows = self.split.rows("train", len(data.log))
        self.val_rows = self.split.rows("val", len(data.log))
        self._steps = tqdm(total=4, desc="gap", unit="step", disable=not self.progress, leave=False)
        ambient = self._fit_ambient()
        self.original = (self.data, self.replayer)
        self.fit_blocks = _spread(train, settings.fit_blocks)
        # one batch for the delay, noise check and diagnostics, and the test gap's "before" (not scored until step 8)
        self._free_run(self.model, self.fit_blocks + self.val_blocks + self.test_blocks)
        baseline_train = self._free_run(self.model, self.fit_blocks)
        delay = align.estimate_delay(self.data, baseline_train, rng=self.rng)
        offset = align.estimate_offset(self.data, baseline_train, rng=self.rng)
        if offset.applied:
            self._set_data(align.remove_offset(self.data, offset))
        self._step("noise check")
        noise = self._noise_check()
        self._step("diagnostics")
        diagnostics = self._diagnostics(noise)
        candidate_list, not_testable = all_candidates(self.model, self.data)
        if settings.candidates:
            left_out = {c.effect for c in candidate_list if c.effect not in settings.candidates}
            candidate_list = [c for c in candidate_list if c.effect in settings.candidates]
            not_testable |= {name: f"left out of this run (--candidates={','.join(settings.candidates)})" for name in left_out}
        candidate_list, unexcited = self._excited(candidate_list)
        not_testable |= unexcited
        self.delay = delay
        self.failed: dict[str, str] = {}
        accepted, screens, validations = self._select(candidate_list, noise)
        not_testable |= self.failed
        self._step("test gap")
        static = [a.candidate for a in accepted if a.candidate.engine == STATIC_ENGINE]
        gap, test_predictions = self._test_gap(bool(static), any(_forced_channels(a.candidate) for a in accepted),
                                               any(c.profile.rest_torque_free for c in static))  # fmt: skip
        unexplained = self._unexplained(noise, accepted)
        self._steps.close()
        cost = {"free_running_env_seconds": round(self.replayer.env_seconds, 1),
                "wall_s": round(time.perf_counter() - started, 2)}  # fmt: skip
        return GapResult(
            self.data, self.split, self.start, self.model, accepted, screens, validations, not_testable, delay,
            offset, noise, diagnostics, gap, unexplained, ambient, cost, self.start_description, test_predictions,
        )  # fmt: skip

    def _step(self, name: str) -> None:
        self._steps.set_postfix_str(name)
        self._steps.update(1)

    def _set_data(self, data: GapData) -> None:
        self.data = data
        self.replayer = replace_data(self.replayer, data)
        self._free_runs.clear()
        self._tf.clear()
        self._hold_balance = self._rest_balance = None
        self._static.clear()

    # --- replay with caches --------------------------------------------------------------------------------------
    @staticmethod
    def _key(model: ServoModel) -> str:
        return model_key(model)

    def _free_run(self, model: ServoModel, blocks: list[Block]) -> FreeRun:
        """`model`'s free run over `blocks`, from the cache of each block's prediction: the blocks not replayed yet
        with this model run in one batch (a block's prediction does not depend on its batch, `Replayer.free_run`),
        so the noise check, diagnostics and validation reuse what the delay estimate and earlier rounds ran."""
        key = self._key(model)
        missing = list(dict.fromkeys(b for b in blocks if (key, b) not in self._free_runs))
        if missing:
            run = self.replayer.free_run(model, missing)
            self._free_runs |= {(key, b): run.part(k) for k, b in enumerate(missing)}
        return FreeRun.joined([self._free_runs[key, b] for b in blocks])

    def _prefetch(self, requests: list[tuple[ServoModel, list[Block]]]) -> None:
        """Fill the free-run cache for several models at once: every model's missing blocks in one batch of their
        union, split between the `--workers` processes (`Replayer.free_runs`)."""
        missing: dict[str, tuple[ServoModel, list[Block]]] = {}
        for model, blocks in requests:
            key = self._key(model)
            todo = [b for b in blocks if (key, b) not in self._free_runs and b not in missing.get(key, (None, []))[1]]
            if todo:
                missing.setdefault(key, (model, []))[1].extend(todo)
        runs = self.replayer.free_runs(list(missing.values()))
        for (key, (_, blocks)), run in zip(missing.items(), runs):
            self._free_runs |= {(key, b): run.part(k) for k, b in enumerate(blocks)}

    def _teacher_forced(self, model: ServoModel) -> dict[str, np.ndarray]:
        key = self._key(model)
        if key not in self._tf:
            self._tf[key] = self.replayer.teacher_forced(model)
        return self._tf[key]

    def _scores(self, model: ServoModel, blocks: list[Block], forced: tuple[str, ...] = ()) -> Scores:
        """`model`'s scores over `blocks`: free-running, except temperature and the `forced` channels, which are
        teacher-forced (`TF_CHANNELS` for an effect screened teacher-forced, see `_forced_channels`)."""
        run, tf = self._free_run(model, blocks), self._teacher_forced(model)
        return score(self.data, blocks, run, tf, forced=forced)

    @property
    def hold_balance(self) -> HoldBalance:
        if self._hold_balance is None:
            self._hold_balance = HoldBalance(self.data, self.replayer.twin)
        return self._hold_balance

    def _balance(self, rest: bool) -> HoldBalance:
        """The static torque balance of the holds, with each joint's torque of rest fitted on the training holds
        (`rest`, for an effect whose profile has `rest_torque_free`) or at the gears' back-driven edge."""
        if not rest:
            return self.hold_balance
        if self._rest_balance is None:
            self._rest_balance = HoldBalance(self.data, self.replayer.twin, rest_fitted_on=self.train_rows)
        return self._rest_balance

    def _static_prediction(self, model: ServoModel, rest: bool = False) -> dict[str, np.ndarray]:
        key = (rest, self._key(model))
        if key not in self._static:
            self._static[key] = self._balance(rest).predict(model)
        return self._static[key]

    def _static_scores(self, model: ServoModel, blocks: list[Block], data: GapData | None = None, *,
                       reach: ServoModel | None = None, rest: bool = False) -> Scores:  # fmt: skip
        """Load and current of the held rows of `blocks` from the static torque balance (`lerobot_tear.gap.statics`),
        on the rows whose pose offers `reach`'s payload its lever (the same rows for a before and an after), with
        each joint's torque of rest fitted on the training holds with `rest`."""
        data = data or self.data
        balance = (self._balance(rest) if data is self.data
                   else HoldBalance(data, self.replayer.twin, rest_fitted_on=self.train_rows if rest else None))  # fmt: skip
        held = balance.reachable(reach or model)[:, None]
        restricted = replace(data, scored={c: m & held if c in STATIC_CHANNELS else m for c, m in data.scored.items()})
        prediction = self._static_prediction(model, rest) if data is self.data else balance.predict(model)
        return score(restricted, blocks, teacher_forced=prediction, channels=STATIC_CHANNELS)

    # --- 2. conditions -------------------------------------------------------------------------------------------
    def _fit_ambient(self) -> dict:
        conditions = self.data.conditions
        if not conditions.estimated("ambient_c") or not any(self.data.is_usable(j, "temperature") for j in self.data.joints):
            return {}
        rows = self.train_rows

        def cost(ambient: float) -> float:
            prediction = self.replayer.with_ambient(ambient).teacher_forced(self.model)["temperature"][0]
            r = (prediction - self.data.channel("temperature"))[rows] * self.data.scored["temperature"][rows]
            return float(np.nansum(r**2))

        grid = np.arange(10.0, 40.01, 2.5)
        costs = np.array([cost(a) for a in grid])
        k = int(np.argmin(costs))
        best = float(grid[k])
        if 0 < k < len(grid) - 1:
            a, b, c = costs[k - 1 : k + 2]
            if a - 2 * b + c > 0:
                best = float(grid[k] + 0.5 * (a - c) / (a - 2 * b + c) * (grid[1] - grid[0]))
        flat = np.ptp(costs) < 1e-9 * max(costs.max(), 1e-12)
        if flat:
            return {"ambient_c": conditions.ambient_c, "note": "the temperature readings do not depend on the ambient "
                    "under the starting model; kept at 25 °C"}  # fmt: skip
        self._set_data(replace(self.data, conditions=replace(conditions, ambient_c=best, origin={
            **conditions.origin, "ambient_c": "estimated: fitted to the training temperatures (teacher-forced thermal replay)"})))  # fmt: skip
        return {"ambient_c": round(best, 2), "grid_c": grid.tolist()}

    # --- 4. noise check ------------------------------------------------------------------------------------------
    def _noise_check(self) -> dict:
        """Replay the model on its own prediction of the validation blocks (other sensor noise), see the docstring."""
        blocks = self.val_blocks
        run = self._free_run(self.model, blocks)
        tf = self._teacher_forced(self.model)
        synthetic = self.data.log.frame.copy()
        for channel in FREE_RUN_CHANNELS:
            values = synthetic[[f"{j}.{channel}" for j in self.data.joints]].to_numpy(dtype=float)
            predicted = run.channels[channel][0]
            values[run.rows] = np.where(np.isfinite(predicted), predicted, values[run.rows])
            synthetic[[f"{j}.{channel}" for j in self.data.joints]] = values
        temperature = np.rint(tf["temperature"][0])
        synthetic[[f"{j}.temperature" for j in self.data.joints]] = temperature
        synthetic_data = self.data.with_log(replace(self.data.log, frame=synthetic.astype(self.data.log.frame.dtypes)))
        replayer = replace_data(self.replayer, synthetic_data, seed=self.settings.seed + 1000)
        replayed = score(synthetic_data, blocks, replayer.free_run(self.model, blocks), replayer.teacher_forced(self.model))
        self.replayer.env_seconds += replayer.env_seconds
        measured = self._scores(self.model, blocks)
        floor = {c: _float(replayed.nrmse(c)[0]) for c in SCORED_CHANNELS if measured.has(c)}
        gap = {c: _float(measured.nrmse(c)[0]) for c in SCORED_CHANNELS if measured.has(c)}
        floor_joints = {c: replayed.nrmse_joints(c)[0] for c in CHANNELS}
        gap_joints = {c: measured.nrmse_joints(c)[0] for c in CHANNELS}
        # a channel counts as unreproducible when its self-replay error is large in itself and not far below the
        # data's gap: in a hold the normaliser is a few register counts, so a floor above the limit can still be
        # small against a gap many times larger (a missing payload's duty)
        unreproducible = [c for c, v in floor.items() if c != "status" and np.isfinite(v) and v > NOISE_FLOOR_LIMIT
                          and not v < FLOOR_SHARE_OF_GAP * gap.get(c, np.inf)]  # fmt: skip
        self.floor, self.floor_joints, self.gap_joints = floor, floor_joints, gap_joints
        self.excluded_channels = tuple(unreproducible)
        passed = not unreproducible
        message = (
            "the starting model replayed on its own simulated data leaves noise-level residuals in every channel"
            if passed else
            f"the replay does not reproduce the starting model's own data in {', '.join(unreproducible)} (NRMSE above "
            f"{NOISE_FLOOR_LIMIT} and over half the data's); those channels are reported but not used to name effects"
        )  # fmt: skip
        return {"passed": passed, "message": message, "floor_nrmse": floor, "data_nrmse": gap,
                "floor_nrmse_by_joint": {c: _joint_dict(self.data.joints, v) for c, v in floor_joints.items()},
                "data_nrmse_by_joint": {c: _joint_dict(self.data.joints, v) for c, v in gap_joints.items()},
                "blocks": len(blocks)}  # fmt: skip

    # --- 5. diagnostics ------------------------------------------------------------------------------------------
    def _residuals(self, model: ServoModel, blocks: list[Block],
                   forced: tuple[str, ...] = ()) -> tuple[np.ndarray, dict[str, np.ndarray]]:  # fmt: skip
        """Free-running residuals [rows, joints] per channel (temperature and the `forced` ones teacher-forced)."""
        run = self._free_run(model, blocks)
        tf = self._teacher_forced(model)
        rows = run.rows
        out = {}
        for channel in CHANNELS:
            measured = self.data.channel(channel)[rows]
            from_tf = channel == "temperature" or channel in forced or channel not in run.channels
            predicted = tf[channel][0][rows] if from_tf else run.channels[channel][0]
            ok = self.data.scored[channel][rows] & (run.scored[:, None] | from_tf)
            out[channel] = np.where(ok, predicted - measured, np.nan)
        return rows, out

    def _diagnostics(self, noise: dict) -> dict:
        blocks = self.fit_blocks + self.val_blocks
        rows, residuals = self._residuals(self.model, blocks)
        table = diagnose.by_regime(self.data, rows, residuals)
        scores = self._scores(self.model, blocks)
        nrmse = {c: scores.nrmse_joints(c)[0] for c in CHANNELS}
        where = diagnose.disagreements(table, self.floor_joints, nrmse, self.data.joints)
        return {
            "blocks": len(blocks),
            "nrmse_by_joint": {c: _joint_dict(self.data.joints, v) for c, v in nrmse.items()},
            "rms_by_regime": table,
            "where": [w.to_dict() for w in where],
        }

    # --- 6. excitation -------------------------------------------------------------------------------------------
    def _excited(self, candidates: list[Candidate]) -> tuple[list[Candidate], dict[str, str]]:
        """Candidates whose regressor shows the data never exercise them are not testable, with the reason."""
        keep, not_testable = [], {}
        temperature = self.data.channel("temperature")[self.data.measured_rows]
        span = float(np.nanmax(np.ptp(temperature, axis=0))) if temperature.size else 0.0
        for candidate in candidates:
            profile = candidate.profile
            scored = self._fit_channels(candidate, candidate.engine)
            if candidate.engine == STATIC_ENGINE and not self.hold_balance.rows[self.train_rows].any():
                not_testable[candidate.effect] = ("the training data have no hold (the whole arm at rest for "
                                                  "a second): its torque shows in a held load and current")  # fmt: skip
                continue
            if not scored:
                not_testable[candidate.label if profile.separate_parameters else candidate.effect] = (
                    f"every channel it changes ({', '.join(candidate.fitted_channels())}) is one the replay cannot "
                    "reproduce on this data (see the noise check)"
                )  # fmt: skip
                continue
            if profile.regressor is not None:
                x = np.abs(np.nan_to_num(profile.regressor(self.data)))[self.train_rows]
                self._excitation[candidate] = float(x.mean()) if x.size else 0.0
                if not x.size or float(x.max()) == 0.0:
                    not_testable[candidate.effect] = f"the training data never show {profile.regressor_name}"
                    continue
            if "temperature" in profile.requires and span < 2.0 and candidate.effect in (
                "thermal_rc", "thermal_coupling", "ambient_drift", "thermal_friction",
            ):  # fmt: skip
                not_testable[candidate.effect] = (
                    f"the temperature readings span {span:.0f} °C (1 °C steps): too little heating or cooling to fit it"
                )
                continue
            if candidate.effect == "thermal_rc":
                effect = self.model.effects["thermal_rc"]
                tau_s = float(np.mean(effect.parameters()["c_case_j_per_k"]) * np.mean(effect.parameters()["r_case_ambient_k_per_w"]))
                longest = max(float(np.ptp(self.data.time_s[self.data.episode_index == e])) for e in range(len(self.data.episodes)))
                if longest < MIN_THERMAL_SPAN_OF_TAU * tau_s:
                    not_testable[candidate.effect] = (
                        f"the longest episode lasts {longest:.0f} s, under {MIN_THERMAL_SPAN_OF_TAU:g} of the case's thermal time "
                        f"constant ({tau_s / 60:.0f} min): its heating curve cannot be told from the readings' 1 °C steps"
                    )
                    continue
            keep.append(candidate)
        return keep, not_testable

    # --- 7. selection --------------------------------------------------------------------------------------------
    def _sigmas(self, model: ServoModel) -> dict[tuple[str, ...], np.ndarray]:
        """[joints, channels] residual scales of `model` on the training blocks (the likelihood's σ), keyed by the
        channels taken teacher-forced: free-running, except temperature and those channels, whose scale is the
        teacher-forced residual's over every training block (a candidate is weighed by the error of the
        prediction it is fitted and scored on). Both keys, () and TF_CHANNELS, from one scoring pass."""
        scores = self._scores(model, self.fit_blocks)
        tf_scores = score(self.data, self.split.blocks_of("train"), teacher_forced=self._teacher_forced(model),
                          channels=TF_CHANNELS)  # fmt: skip
        sigmas = {}
        for forced in ((), TF_CHANNELS):
            sigma = np.zeros((len(self.data.joints), len(SCORED_CHANNELS)))
            for c, channel in enumerate(SCORED_CHANNELS):
                if channel == "status":
                    sigma[:, c] = 1.0
                    continue
                source = tf_scores if channel == "temperature" or channel in forced else scores
                sigma[:, c] = _residual_scale(source, channel)
            sigmas[forced] = sigma
        return sigmas

    def _select(self, candidates: list[Candidate], noise: dict):
        settings = self.settings
        accepted: list[Accepted] = []
        screens: list[tuple[int, Screen]] = []
        validations: list[tuple[int, Candidate, Validation]] = []
        pending = list(candidates)
        previous: dict[Candidate, Screen] = {}
        for round_ in range(1, settings.max_terms + 1):
            self._round_sigma = self._sigmas(self.model)
            round_screens = []
            for candidate in tqdm(pending, desc=f"round {round_}: screening", unit="candidate",
                                  disable=not self.progress, leave=False):  # fmt: skip
                earlier = previous.get(candidate)
                if earlier is not None and candidate.engine == "free_running" and earlier.train_gain < settings.screen_gain / 2:
                    # a free-running screen that showed nothing before is not repeated (the cheap teacher-forced ones are)
                    round_screens.append(replace(earlier, engine_note="not rescreened: no gain in the previous round"))
                    continue
                screen = self._guarded(candidate, lambda: self._screen(candidate, self._sigma_of(candidate)))
                if screen is not None and not self._finite(screen):
                    self.failed[candidate.label] = ("every parameter value tried gave non-finite predictions (NaN or "
                                                    "infinite) on this data: check its hooks' return values")  # fmt: skip
                    screen = None
                if screen is not None:
                    round_screens.append(screen)
            pending = [c for c in pending if c.label not in self.failed]
            previous = {s.candidate: s for s in round_screens}
            screens += [(round_, s) for s in round_screens]
            ranked = sorted((s for s in round_screens if s.train_gain >= settings.screen_gain and s.delta_bic < 0),
                            key=lambda s: -s.train_gain)  # fmt: skip
            # each engine's gains are shares of its own cost (the free run's, the teacher-forced or the static
            # balance's), so a candidate is compared with the best of its engine: on the 20 min hold a free-running
            # screen of gear_efficiency that failed validation (training gain 74 %) kept the static screen of
            # kt_derating (20 %, the truth within 8 %) from validation
            best: dict[str, float] = {}
            for entry in ranked:
                best.setdefault(entry.candidate.engine, entry.train_gain)
            ranked = [s for s in ranked if s.train_gain >= max(settings.screen_gain, SHORTLIST_SHARE * best[s.candidate.engine])]
            shortlist = ranked[: settings.shortlist]
            refits = [self._guarded(s.candidate, lambda: self._refit(s, self._sigma_of(s.candidate))) for s in shortlist]
            # every shortlisted model's validation replay at once (side by side with --workers of 2 or more)
            self._prefetch([(r[0], self.val_blocks) for s, r in zip(shortlist, refits)
                            if r is not None and s.candidate.engine != STATIC_ENGINE])  # fmt: skip
            results = []
            for screen, refit in tqdm(list(zip(shortlist, refits)), desc=f"round {round_}: validating", unit="candidate",
                                      disable=not self.progress, leave=False):  # fmt: skip
                sigma = self._sigma_of(screen.candidate)
                validation = None if refit is None else self._guarded(screen.candidate, lambda: self._validate(screen, sigma, refit))
                if validation is None:
                    continue
                validations.append((round_, screen.candidate, validation))
                results.append((screen, validation))
            pending = [c for c in pending if c.label not in self.failed]
            passing = [(s, v) for s, v in results if v.passed]
            for k, (screen, validation) in enumerate(results if accepted else []):
                joint = self._jointly_refitted(screen, validation, accepted, self._sigma_of(screen.candidate))
                if joint is not None:  # it stands for the candidate's validation from here on (report, aliases)
                    at = next(i for i, entry in enumerate(validations) if entry[2] is validation)
                    validations[at] = (round_, screen.candidate, joint)
                    results[k] = (screen, joint)
                    passing.append((screen, joint))
            if not passing:
                break
            # ranked by the one yardstick they share: the validation log-likelihood of all channels. Their claimed-
            # channel gains average different channel sets, so an effect that also improves the channels it claims
            # besides its main one scores lower than an offset confined to that channel (a hidden supply sag cut
            # the voltage error 42 % and the current's and load's too, a voltage offset only the voltage's 38 %,
            # yet the offset's 38 % beat the sag's mean 30 %)
            screen, validation = self._nesting_winner(max(passing, key=lambda sv: sv[1].log_likelihood_gain), passing)
            candidate = screen.candidate
            for entry, values, fitted in self._refitted_with.pop(id(validation), []):
                entry.validation = replace(entry.validation, model=validation.model, values=np.asarray(values), fit=fitted,
                                           intervals=fitted.intervals if fitted is not None else entry.validation.intervals)  # fmt: skip
                entry.parameters = self._parameters(entry.candidate, entry.validation)
            alias_refits = {s.candidate: self._refit(s, self._sigma_of(s.candidate))
                            for s in self._unvalidated_aliases(candidate, round_screens, results)}
            # replayed side by side: the near-aliases' validations, and the accepted model's training blocks (the next
            # round's σ) and test blocks (the test gap's "after" if no later round accepts another effect)
            self._prefetch([(refit[0], self.val_blocks) for c, refit in alias_refits.items() if c.engine != STATIC_ENGINE]
                           + [(validation.model, (self.fit_blocks if round_ < settings.max_terms else []) + self.test_blocks)])  # fmt: skip
            aliases = self._aliases(candidate, round_screens, results, round_, validations, alias_refits)
            self.model = validation.model
            entry = Accepted(candidate, validation, round_, self._parameters(candidate, validation), None, aliases)
            entry.derived = self._derived(candidate)
            accepted.append(entry)
            pending = [c for c in pending if c.effect != candidate.effect]
            refinement = per_joint(candidate, self.model, self.data)
            if refinement is not None:
                pending.append(refinement)
        return accepted, screens, validations

    def _jointly_refitted(self, screen: Screen, validation: Validation, accepted: list[Accepted],
                          sigma: np.ndarray) -> Validation | None:  # fmt: skip
        """`screen`'s candidate validated again with the free-running parameters accepted in earlier rounds refitted
        on top of it (their entries are updated if it is accepted, `_refitted_with`), for a candidate that cut its claimed
        channels by the margin and was refused for what it did to the others. An earlier term absorbs part of an
        effect the model still lacks: with a controller gain and a supply sag both hidden, the gain fitted first
        came out 0.492 (truth 0.5), weak enough to stand in for part of the sag, and the sag on top of it made
        the free-running position 79 % worse."""
        earlier = [a for a in accepted if a.candidate.engine == "free_running" and a.candidate.parameters]
        if validation.passed or validation.gain < self.settings.margin or not earlier:
            return None
        model, kept, refitted = validation.model, self.model, []
        try:
            for entry in earlier:
                self.model = model
                model, values, fitted = self._refit(Screen(entry.candidate, entry.validation.fit, 0.0, 0.0),
                                                    self._sigma_of(entry.candidate))  # fmt: skip
                refitted.append((entry, values, fitted))
        finally:
            self.model = kept
        joint = self._validate(screen, sigma, (model, validation.values, validation.fit))
        if not joint.passed:
            return None
        labels = ", ".join(entry.candidate.label for entry in earlier)
        joint = replace(joint, reason=f"{joint.reason} ({labels} refitted with it)")
        self._refitted_with[id(joint)] = refitted
        return joint

    def _nesting_winner(self, best: tuple[Screen, Validation],
                        passing: list[tuple[Screen, Validation]]) -> tuple[Screen, Validation]:  # fmt: skip
        """Of near-aliases screened by different engines that both pass validation, the one that leaves the other
        nothing to explain: `best` (by the validation log-likelihood) gives way to such a near-alias that still
        passes on top of it while `best` does not pass on top of the alias. Each engine's log-likelihood is of its
        own prediction, so it cannot rank such a pair: with copper's coefficient hidden on the 20 min hold, the
        torque constant's derating at its bound (−0.003 1/K, static balance) mimicked copper's rise of the held duty
        and won by 0.071 to 0.029 nats/sample (teacher-forced), and copper, whose current per duty a torque
        constant cannot change, was named after it. Near-aliases of one engine are ranked by the log-likelihood
        alone (a voltage offset still passes on top of a fitted supply sag by a sliver of rounding, and the sag
        does not on top of the offset: the nesting test would name the offset)."""
        screen, validation = best
        for other, other_validation in passing:
            a, b = screen.candidate.effect, other.candidate.effect
            if a == b or (b not in profile_of(a).aliases and a not in profile_of(b).aliases):
                continue
            if screen.candidate.engine == other.candidate.engine:
                continue
            if not self._passes_on_top(other_validation, screen.candidate) and self._passes_on_top(validation, other.candidate):
                logger.info("%s and %s both pass; %s is kept: %s does not pass on top of it, it passes on top of %s",
                            a, b, b, a, a)  # fmt: skip
                self._nested.add((b, a))
                return other, other_validation
        return best

    def _passes_on_top(self, first: Validation, candidate: Candidate) -> bool:
        """Whether `candidate`, screened, refitted and validated against the model `first` validated, passes."""
        kept = self.model
        self.model = first.model
        try:
            sigma = self._sigma_of(candidate)
            screen = self._guarded(candidate, lambda: self._screen(candidate, sigma))
            validation = None if screen is None or screen.fit is None and len(candidate.parameters) else (
                self._guarded(candidate, lambda: self._validate(screen, sigma)))  # fmt: skip
            return bool(validation is not None and validation.passed)
        finally:
            self.model = kept

    def _sigma_of(self, candidate: Candidate) -> np.ndarray:
        """This round's likelihood σ for `candidate`: teacher-forced in `TF_CHANNELS` if it is screened so, and in
        the held load and current from the rest-fitted torque balance for an effect whose profile has
        `rest_torque_free` (weighed by the free run's error of a hold, whose load rests anywhere in the friction
        band, the torque constant's derating cut the held load error by half and the training cost by 0.04 %)."""
        if candidate.engine == STATIC_ENGINE and candidate.profile.rest_torque_free:
            key = ("static_hold",)
            if key not in self._round_sigma:
                self._round_sigma[key] = self._static_sigma(self._round_sigma[()])
            return self._round_sigma[key]
        return self._round_sigma[_forced_channels(candidate)]

    def _static_sigma(self, sigma: np.ndarray) -> np.ndarray:
        """`sigma` with its load and current replaced by the current model's residual scale in the rest-fitted
        static torque balance of the training holds."""
        scores = self._static_scores(self.model, self.split.blocks_of("train"), rest=True)
        out = sigma.copy()
        for channel in STATIC_CHANNELS:
            out[:, SCORED_CHANNELS.index(channel)] = _residual_scale(scores, channel)
        return out

    def _guarded(self, candidate: Candidate, step: Callable[[], T]) -> T | None:
        """`step()` (a screen or validation of `candidate`); for an effect outside the library, an exception is
        recorded as the reason it could not be tested (None returned) and the run goes on with the others.

        A user's effect runs its own code in the replay's hooks; one that raises must not stop the analysis of
        every other candidate. An exception of a library effect is a bug of ours and keeps its traceback."""
        if candidate.effect in LIBRARY_ORDER:
            return step()
        try:
            return step()
        except Exception as error:  # noqa: BLE001 (any failure of the user's code is reported, see above)
            reason = f"its hooks failed on this data: {type(error).__name__}: {error}"
            logger.warning("%s: %s; the analysis goes on without it", candidate.label, reason)
            self.failed[candidate.label] = reason
            return None

    @staticmethod
    def _finite(screen: Screen) -> bool:
        """Whether any value the screen tried gave a finite prediction (its best cost is finite)."""
        return screen.fit is None and np.isfinite(screen.train_gain) or screen.fit is not None and np.isfinite(screen.fit.cost)

    def _fit_channels(self, candidate: Candidate, engine: str) -> tuple[str, ...]:
        if engine == STATIC_ENGINE:
            # predicted from the measured pose and temperature, not free-running: the noise check's verdict on
            # the free run's load and current does not apply to them
            return tuple(c for c in candidate.fitted_channels() if c in STATIC_CHANNELS
                         and any(self.data.is_usable(j, c) for j in self.data.joints))  # fmt: skip
        channels = [c for c in candidate.fitted_channels() if c not in self.excluded_channels and c != "status"]
        if engine == "teacher_forced":
            return tuple(c for c in channels if c in TF_CHANNELS)
        return tuple(channels)

    def _evaluator(self, candidate: Candidate, model: ServoModel, engine: str, blocks: list[Block] | None,
                   sigma: np.ndarray):  # fmt: skip
        """`evaluate(Z)` for `fit`, the current model's residual vector on the same samples, the channels scored and
        the log row of each residual (what `fit` sums per row before it estimates their variance)."""
        channels = self._fit_channels(candidate, engine)
        vector = candidate.vector(model)
        data = self.data
        if engine in ("teacher_forced", STATIC_ENGINE):
            static = engine == STATIC_ENGINE
            rest = static and candidate.profile.rest_torque_free
            balance = self._balance(rest)
            rows = np.flatnonzero(self.train_rows & balance.reachable(model) if static else self.train_rows)
            if len(rows) > self.settings.max_tf_rows:
                rows = rows[np.linspace(0, len(rows) - 1, self.settings.max_tf_rows).astype(int)]

            noise = sensor_noise_counts(model)
            # a teacher-forced prediction replays only the episodes of the rows it is scored on (static: every row)
            episodes = np.unique(data.episode_index[rows]).tolist()
            local = np.searchsorted(self.replayer.episode_rows(episodes), rows)

            def residual_of(prediction: dict[str, np.ndarray], at: np.ndarray = local) -> np.ndarray:
                """Residual vectors [K, n] of `prediction`, whose rows `at` are the scored `rows`."""
                parts = []
                for channel in channels:
                    c = SCORED_CHANNELS.index(channel)
                    measured = data.channel(channel)[rows]
                    ok = data.scored[channel][rows].T  # [joints, rows]: each joint's series contiguous
                    # compared as the register would read it: a sag of a fraction of Present_Voltage's 0.1 V count
                    # fitted against the continuous prediction comes out 8 % high (see `expected_reading`)
                    predicted = prediction[channel][:, at]
                    if channel in READ_AS_REGISTER:
                        predicted = expected_reading(predicted, LSB[channel], noise[channel])
                    r = ((predicted - measured[None]) / sigma[None, None, :, c]).transpose(0, 2, 1)
                    parts.append(r[:, ok])
                return np.concatenate(parts, axis=1) if parts else np.zeros((next(iter(prediction.values())).shape[0], 0))

            def rows_of() -> np.ndarray:
                """The log row of each entry of `residual_of`'s vectors, in the same order."""
                return np.concatenate([np.broadcast_to(rows, (len(data.joints), len(rows)))[data.scored[c][rows].T]
                                       for c in channels] or [np.zeros(0, dtype=int)])  # fmt: skip

            if static:
                predict, at = balance.predict, rows
            else:
                predict, at = partial(self.replayer.teacher_forced, episodes=episodes), local

            def evaluate(z: np.ndarray) -> np.ndarray:
                values = vector.from_optimizer(z) if len(vector) else None
                prediction = predict(model, vector, values) if len(vector) else predict(model)
                return residual_of(prediction, at)

            current = self._static_prediction(self.model, rest) if static else self._teacher_forced(self.model)
            return evaluate, residual_of(current, rows)[0], channels, rows_of()

        def residual_of_run(run: FreeRun, tf: dict[str, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
            """The residual vectors [K, n] and the log row of each entry [n]."""
            parts, row_parts = [], []
            keep = run.scored
            rows = run.rows[keep]
            for channel in channels:
                c = SCORED_CHANNELS.index(channel)
                measured = data.channel(channel)[rows]
                ok = data.scored[channel][rows].T  # [joints, rows]: each joint's series contiguous
                if channel == "temperature":
                    if tf is None:
                        continue
                    predicted = tf["temperature"][:, rows]
                else:
                    predicted = run.channels[channel][:, keep]
                r = ((predicted - measured[None]) / sigma[None, None, :, c]).transpose(0, 2, 1)
                parts.append(r[:, ok])
                row_parts.append(np.broadcast_to(rows, ok.shape)[ok])
            if not parts:
                return np.zeros((run.channels["pos"].shape[0], 0)), np.zeros(0, dtype=int)
            return np.concatenate(parts, axis=1), np.concatenate(row_parts)

        thermal = "temperature" in channels

        def evaluate(z: np.ndarray) -> np.ndarray:
            values = vector.from_optimizer(z) if len(vector) else None
            run = self.replayer.free_run(model, blocks, vector, values) if len(vector) else self.replayer.free_run(model, blocks)
            tf = (self.replayer.teacher_forced(model, vector, values) if len(vector) else self.replayer.teacher_forced(model)) if thermal else None
            r = residual_of_run(run, tf)[0]
            return np.where(np.isfinite(r).all(axis=1, keepdims=True), r, np.nan)

        base, rows = residual_of_run(self._free_run(self.model, blocks), self._teacher_forced(self.model) if thermal else None)
        return evaluate, base[0], channels, rows

    def _start_values(self, candidate: Candidate, model: ServoModel) -> np.ndarray:
        vector = candidate.vector(model)
        values = vector.values()
        if candidate.effect == "latency" and candidate.action == "add" and self.delay.significant and self.delay.delay_s > 0:
            values = np.clip(np.full(len(values), self.delay.delay_s), vector.lower, vector.upper)
        return values

    def _screen(self, candidate: Candidate, sigma: np.ndarray) -> Screen:
        model = candidate.model(self.model)
        engine = candidate.engine
        blocks = None
        if engine == "free_running":
            blocks = self._windows(candidate, self.settings.screen_windows)
        evaluate, base, channels, rows = self._evaluator(candidate, model, engine, blocks, sigma)
        base_cost = 0.5 * float(np.sum(base**2))
        vector = candidate.vector(model)
        if not channels or base_cost <= 0:
            return Screen(candidate, None, 0.0, 0.0, "no channel to score", self._excitation.get(candidate, 0.0))
        if len(vector):
            cheap = engine in ("teacher_forced", STATIC_ENGINE)
            factors = REFIT_FACTORS if candidate.action == "refit" and not cheap else ()
            result = fit(evaluate, vector, self._start_values(candidate, model), log_rows=rows,
                         grid=7 if cheap else FREE_RUNNING_GRID, iterations=6 if cheap else 0, factors=factors)  # fmt: skip
            cost = result.cost
        else:
            r = evaluate(np.zeros((1, 0)))[0]
            cost, result = 0.5 * float(np.sum(r**2)) if np.isfinite(r).all() else np.inf, None
        n_eff = effective_samples(base)
        p = len(vector)
        ratio = cost / base_cost if base_cost > 0 else 1.0
        delta_bic = n_eff * np.log(max(ratio, 1e-300)) + p * np.log(max(n_eff, 1.0)) if np.isfinite(ratio) else np.inf
        return Screen(candidate, result, 1.0 - ratio, float(delta_bic), excitation=self._excitation.get(candidate, 0.0))

    def _windows(self, candidate: Candidate, count: int) -> list[Block]:
        """`count` training windows of `window_s` where the candidate's regressor is strongest (one per block, the
        blocks evenly spread when it has none): where a free-running screen or fit looks."""
        train = self.split.blocks_of("train")
        length = max(2 * self.replayer.settle_rows, int(round(self.settings.window_s / self.data.period_s)))
        regressor = candidate.profile.regressor
        if regressor is None:
            return [replace(b, stop=min(b.stop, b.start + length)) for b in _spread(train, count)]
        x = np.abs(np.nan_to_num(regressor(self.data)))
        joints = [j for j, joint in enumerate(self.data.joints) if any(self.data.is_usable(joint, c) for c in candidate.channels)]
        energy = x[:, joints].sum(axis=1) if joints else np.zeros(len(x))
        # a window restarts from the measured state, which does not hold the firmware's protection timers: where a
        # protection acts, the replay cannot time it, and its load and current residual (a wrist in overload:
        # 0.35 duty, 0.67 A RMS whatever the candidate) drowns what the candidate changes (a hidden 60 ms delay
        # cut the other joints' position error 1.2 → 0.07° and was not seen). Effects that claim the status
        # channel (the protections themselves) look there; the others avoid it where the block allows.
        protected = np.zeros(len(energy))
        if "status" not in candidate.channels and any(self.data.is_usable(j, "status") for j in self.data.joints):
            status = np.nan_to_num(self.data.channel("status")).astype(np.int64)
            protected = ((status & PROTECTION_BITS) != 0).any(axis=1).astype(float)
        best = []
        for block in train:
            n = len(block)
            if n <= length:
                clear = not protected[block.start : block.stop].any()
                best.append((clear, float(energy[block.start : block.stop].sum()), block))
                continue
            cumulative = np.r_[0.0, np.cumsum(energy[block.start : block.stop])]
            hit = np.r_[0.0, np.cumsum(protected[block.start : block.stop])]
            # the window starts a little before its strongest stretch, so the restart settles first
            sums = cumulative[length:] - cumulative[:-length]
            clear = (hit[length:] - hit[:-length]) == 0
            if clear.any():
                sums = np.where(clear, sums, -np.inf)
            first = int(np.argmax(sums))
            window = replace(block, start=block.start + first, stop=block.start + first + length)
            best.append((bool(clear.any()), float(sums[first]), window))
        best.sort(key=lambda entry: (not entry[0], -entry[1]))  # clear of protection first, then the strongest
        return sorted((b for _, _, b in best[:count]), key=lambda b: b.start)

    def _refit(self, screen: Screen, sigma: np.ndarray) -> tuple[ServoModel, np.ndarray, Fit | None]:
        """The candidate's model at its final values (with the values and their fit): a free-running screen's
        refitted by output error, the others' as screened."""
        candidate = screen.candidate
        model = candidate.model(self.model)
        vector = candidate.vector(model)
        values = screen.fit.values if screen.fit is not None else np.zeros(0)
        fitted = screen.fit
        if len(vector) and candidate.engine == "free_running":
            # a teacher-forced fit of an electrical, supply, thermal or sensing effect is an exact output of its
            # equations from measured inputs, so it stands; a free-running screen only scanned a coarse grid on
            # two windows, so it is refined by output error on more (free-running windows of a teacher-forced
            # effect are dominated by the motion's own mismatch and bias it, e.g. supply sag at a stall)
            blocks = self._windows(candidate, self.settings.fit_windows)
            evaluate, _, _, rows = self._evaluator(candidate, model, "free_running", blocks, sigma)
            # its first steps reach the screen's neighbouring grid points: the free-running cost has steps (a
            # backlash, a gain held by friction), and a refit that only looked near the grid point stayed there
            # (backlash 1.00° against 1.5°; on the load sweep a controller gain of 0.63, the grid point, against
            # the ~0.5 its droop per duty says)
            fitted = fit(evaluate, vector, values, log_rows=rows, grid=0, iterations=4, first_step=1.0 / (FREE_RUNNING_GRID - 1))
            values = fitted.values
        if len(vector):
            vector.set_fitted(values, fitted.intervals, data=[s.name for s in self.data.sources],
                              method=f"model-gap workflow: {candidate.engine.replace('_', '-')} screen, "
                                     "output-error refit on training blocks")  # fmt: skip
        return model, values, fitted

    def _validate(self, screen: Screen, sigma: np.ndarray,
                  refit: tuple[ServoModel, np.ndarray, Fit | None] | None = None) -> Validation:  # fmt: skip
        """Score the refitted candidate (`_refit`, unless given) against the current model on the validation blocks."""
        candidate = screen.candidate
        model, values, fitted = refit or self._refit(screen, sigma)
        intervals = fitted.intervals if fitted is not None else np.zeros((0, 2))
        static = candidate.engine == STATIC_ENGINE
        rest = static and candidate.profile.rest_torque_free
        if static:
            # a hold's torque is scored where it shows, in the held load and current (`lerobot_tear.gap.statics`)
            before = self._static_scores(self.model, self.val_blocks, reach=model, rest=rest)
            after = self._static_scores(model, self.val_blocks, rest=rest)
            channels = [c for c in self._fit_channels(candidate, STATIC_ENGINE) if after.has(c)]
        elif forced := _forced_channels(candidate):
            # scored on the prediction it was fitted on: a hold's free run rests elsewhere in the gears' friction
            # band than the data (the model that made a 20 min hold replays its held current 0.058 A high), so an
            # electrical effect's change of current per duty shows only teacher-forced (see docs/gap.md)
            before, after = self._scores(self.model, self.val_blocks, forced), self._scores(model, self.val_blocks, forced)
            channels = [c for c in self._fit_channels(candidate, candidate.engine) if after.has(c)]
        else:
            before, after = self._scores(self.model, self.val_blocks), self._scores(model, self.val_blocks)
            channels = [c for c in candidate.fitted_channels() if c not in self.excluded_channels and after.has(c)]
        nrmse_before = {c: _float(before.nrmse(c)[0]) for c in SCORED_CHANNELS if before.has(c)}
        nrmse_after = {c: _float(after.nrmse(c)[0]) for c in SCORED_CHANNELS if after.has(c)}
        gains = {c: 1.0 - nrmse_after[c] / nrmse_before[c] if nrmse_before[c] > 0 else 0.0 for c in channels}
        cost_before, cost_after = before.cost(channels)[0], after.cost(channels)[0]
        gain = 1.0 - cost_after / cost_before if np.isfinite(cost_after) and cost_before > 0 else -np.inf
        likelihood_channels = list(channels) if static else [c for c in LIKELIHOOD_CHANNELS if c not in self.excluded_channels]
        samples = max(1, before.samples(likelihood_channels))
        ll_gain = -0.5 * float(after.squared(likelihood_channels, sigma)[0] - before.squared(likelihood_channels, sigma)[0]) / samples
        if not np.isfinite(ll_gain):
            ll_gain = -np.inf
        worse = [c for c, g in gains.items() if g < -self.settings.margin]
        # a channel it does not claim (or one the noise check set aside) must not get much worse either: on the
        # real load sweep a controller gain at its bound cut the load error and multiplied the position's by 40
        worse += [c for c in nrmse_after if c not in gains and c != "status" and nrmse_before.get(c)
                  and nrmse_after[c] > (1 + UNCLAIMED_WORSENING) * nrmse_before[c]]  # fmt: skip
        change = self._change_in_counts(self.model, model, channels, static, _forced_channels(candidate), rest)
        resolved = bool(change) and max(change.values()) >= MIN_CHANGE_COUNTS
        passed = gain >= self.settings.margin and ll_gain > 0 and not worse and resolved
        if passed:
            reason = f"validation error of {', '.join(channels)} down {gain:.1%}, log-likelihood up {ll_gain:.3g} nats/sample"
        elif not np.isfinite(gain):
            reason = "the model diverged on validation data with the fitted values"
        elif gain < self.settings.margin:
            reason = f"validation error of its channels down only {gain:.1%} (needs {self.settings.margin:.0%})"
        elif ll_gain <= 0:
            reason = f"validation log-likelihood of all channels does not rise ({ll_gain:.3g} nats/sample)"
        elif worse:
            reason = f"makes {', '.join(worse)} worse on validation data"
        else:
            reason = (f"changes the prediction of {', '.join(channels)} by under {MIN_CHANGE_COUNTS:g} register count "
                      f"(RMS {max(change.values(), default=0.0):.2g}): below what the readings resolve")
        return Validation(fitted, model, np.asarray(values), np.asarray(intervals), float(gain), float(ll_gain), gains,
                          nrmse_before, nrmse_after, bool(passed), reason)  # fmt: skip

    def _change_in_counts(self, before: ServoModel, after: ServoModel, channels: list[str], static: bool = False,
                          forced: tuple[str, ...] = (), rest: bool = False) -> dict[str, float]:  # fmt: skip
        """RMS change of the validation predictions from `before` to `after` per channel, in register counts (of the
        static torque balance on held rows with `static`, its torque of rest fitted with `rest`; teacher-forced in
        the `forced` channels)."""
        if static:
            rows = np.concatenate([b.rows for b in self.val_blocks])
            rows = rows[self.hold_balance.reachable(after)[rows]]
            old = {c: v[0][rows] for c, v in self._static_prediction(before, rest).items()}
            new = {c: v[0][rows] for c, v in self._static_prediction(after, rest).items()}
        else:
            _, old = self._residuals(before, self.val_blocks, forced)
            _, new = self._residuals(after, self.val_blocks, forced)
        out = {}
        for channel in (c for c in channels if c in CHANNELS):
            difference = (new[channel] - old[channel])[np.isfinite(new[channel]) & np.isfinite(old[channel])]
            out[channel] = float(np.sqrt(np.mean(difference**2)) / LSB[channel]) if difference.size else 0.0
        return out

    @staticmethod
    def _alias_screens(chosen: Candidate, screens: list[Screen]) -> list[Screen]:
        """The best screen of each near-alias of `chosen` that was screened (in the profile's order)."""
        by_effect: dict[str, Screen] = {}
        for s in screens:
            if s.candidate.effect not in by_effect or s.train_gain > by_effect[s.candidate.effect].train_gain:
                by_effect[s.candidate.effect] = s
        return [by_effect[alias] for alias in profile_of(chosen.effect).aliases if alias in by_effect]

    def _unvalidated_aliases(self, chosen: Candidate, screens: list[Screen], results) -> list[Screen]:
        """The near-aliases of `chosen` that `_aliases` validates: screened with a gain but not validated yet."""
        validated = {s.candidate for s, _ in results}
        return [s for s in self._alias_screens(chosen, screens)
                if s.candidate not in validated and s.fit is not None and s.train_gain > 0]  # fmt: skip

    def _aliases(self, chosen: Candidate, screens: list[Screen], results, round_, validations,
                 refits: dict[Candidate, tuple[ServoModel, np.ndarray, Fit | None]]) -> list[dict]:  # fmt: skip
        """For each near-alias of the accepted effect: did the validation data tell them apart? (`refits`: the
        `_refit` of each of `_unvalidated_aliases`.)"""
        profile = profile_of(chosen.effect)
        out = []
        validated = {s.candidate: v for s, v in results}
        chosen_validation = validated[chosen]
        regime = profile.separating_regime
        for screen in self._alias_screens(chosen, screens):
            alias = screen.candidate.effect
            validation = validated.get(screen.candidate)
            if validation is None and screen.candidate in refits:
                validation = self._validate(screen, self._sigma_of(screen.candidate), refits[screen.candidate])
                validations.append((round_, screen.candidate, validation))
            out.append(_alias_entry(chosen, alias, chosen_validation, validation, screen.train_gain,
                                    regime or profile_of(alias).separating_regime, (chosen.effect, alias) in self._nested))  # fmt: skip
        # the same effect with other settings (a payload hung from another joint) is a near-alias too
        for screen, validation in results:
            if screen.candidate.effect == chosen.effect and screen.candidate != chosen:
                out.append(_alias_entry(chosen, screen.candidate.label, chosen_validation, validation, screen.train_gain, regime))
        return out

    def _parameters(self, candidate: Candidate, validation: Validation) -> list[dict]:
        vector = candidate.vector(validation.model)
        out = []
        for k, entry in enumerate(vector.entries):
            out.append({"name": entry.name, "value": _round(validation.values[k]), "unit": entry.spec.unit,
                        "interval_95": [_round(v) for v in validation.intervals[k]] if len(validation.intervals) else None,
                        # what the fit's residuals are worth in independent samples: the interval rests on it
                        "effective_samples": round(validation.fit.n_eff, 1) if validation.fit is not None else None,
                        "at_bound": bool(validation.fit.at_bound[k]) if validation.fit is not None else False})  # fmt: skip
        return out

    def _derived(self, candidate: Candidate) -> dict | None:
        derive = candidate.profile.derived
        if derive is None:
            return None
        effect = self.model.effects[candidate.effect]
        values = {k: float(np.mean(v)) for k, v in effect.parameters().items()}
        name, value, unit = derive(values)
        provenance = effect.provenance(candidate.parameters[0].split(".", 1)[1].split("[")[0])
        interval = None
        if provenance.interval_95 is not None:
            low, high = np.asarray(provenance.interval_95, dtype=float).reshape(-1, 2)[0]
            scale = value / values[candidate.parameters[0].split(".", 1)[1]] if values[candidate.parameters[0].split(".", 1)[1]] else 0.0
            interval = [_round(low * scale), _round(high * scale)]
        derived = {"name": name, "value": _round(value), "unit": unit, "interval_95": interval}
        if candidate.engine == STATIC_ENGINE and self.hold_balance.rows.any():
            # what the held load identifies: the torque the payload puts on each measured joint in the held poses
            # (a weight hung from elbow_flex loads shoulder_lift by its moment arm about shoulder_lift)
            torque = self.hold_balance.load_torque(self.model) - self.hold_balance.load_torque(self.start)
            derived["on_measured_joints_nm"] = {
                joint: _round(float(np.nanmean(torque[:, j]))) for j, joint in enumerate(self.data.joints)
                if self.data.is_usable(joint, "load")
            }  # fmt: skip
        return derived

    # --- 8. test gap ---------------------------------------------------------------------------------------------
    def _test_gap(self, static: bool = False, forced: bool = False, rest: bool = False) -> tuple[dict, dict]:
        """The test blocks' NRMSE before and after, free-running (and, with `static`, the held rows' torque balance,
        with each joint's torque of rest fitted on the training holds with `rest`; with `forced`, the teacher-forced
        current, voltage and temperature an electrical effect was accepted on)."""
        blocks = self.test_blocks
        data, replayer = self.original
        if replayer is self.replayer:  # the data were not realigned: both models replay the same test data
            self._prefetch([(self.start, blocks), (self.model, blocks)])
            start_run = self._free_run(self.start, blocks)
        else:
            start_run = replayer.free_run(self.start, blocks)
            self.replayer.env_seconds += replayer.env_seconds
        start_tf = replayer.teacher_forced(self.start)
        before, after = score(data, blocks, start_run, start_tf), self._scores(self.model, blocks)
        rng = np.random.default_rng(self.settings.seed + 7)
        draws = [rng.integers(0, len(blocks), len(blocks)) for _ in range(self.settings.bootstrap)]
        out = {"blocks": len(blocks), "seconds": round(sum(len(b) for b in blocks) * self.data.period_s, 1),
               "normaliser": "per joint: ‖y − ȳ‖ over the scored rows, at least 3 register counts per sample; pooled over joints",
               **_gap_table(before, after, SCORED_CHANNELS, draws)}  # fmt: skip
        out["per_block"] = self._per_block(before, after)
        if static:
            static_before = self._static_scores(self.start, blocks, data, reach=self.model, rest=rest)
            static_after = self._static_scores(self.model, blocks, rest=rest)
            out["static_hold"] = {
                "description": "load and current of the held test rows from the static torque balance at the measured "
                               "pose (the free-running replay of a hold does not see a held weight)"
                               + (", each joint's torque of rest above the gears' back-driven edge fitted on the "
                                  "training holds" if rest else ""),
                **_gap_table(static_before, static_after, STATIC_CHANNELS, draws),
            }  # fmt: skip
        if forced:
            out["teacher_forced"] = {
                "description": "current, voltage and temperature of the test rows predicted from the measured duty, "
                               "speed and currents (the prediction a teacher-forced effect was fitted and validated on)",
                **_gap_table(score(data, blocks, teacher_forced=start_tf, channels=TF_CHANNELS),
                             score(self.data, blocks, teacher_forced=self._teacher_forced(self.model), channels=TF_CHANNELS),
                             TF_CHANNELS, draws),
            }  # fmt: skip
        return out, {"blocks": blocks, "before_data": data, "before_run": start_run, "before_tf": start_tf,
                     "after_run": self._free_run(self.model, blocks), "after_tf": self._teacher_forced(self.model)}

    def _per_block(self, before: Scores, after: Scores) -> list[dict]:
        out = []
        for k, block in enumerate(self.test_blocks):
            entry = {"block": block.index, "episode": block.episode, "regime": block.regime,
                     "start_s": round(float(self.data.time_s[block.start]), 2)}  # fmt: skip
            for channel in CHANNELS:
                if before.n[k, :, SCORED_CHANNELS.index(channel)].sum() > 0:
                    entry[channel] = [_round(before.nrmse(channel, np.array([k]))[0]), _round(after.nrmse(channel, np.array([k]))[0])]
            out.append(entry)
        return out

    def _unexplained(self, noise: dict, accepted: list[Accepted]) -> dict:
        blocks = self.val_blocks
        rows, residuals = self._residuals(self.model, blocks)
        scores = self._scores(self.model, blocks)
        items = []
        for channel in CHANNELS:
            if channel in self.excluded_channels or not scores.has(channel):
                continue
            per_joint = scores.nrmse_joints(channel)[0]
            floor = self.floor_joints.get(channel, np.zeros(len(self.data.joints)))
            for j, joint in enumerate(self.data.joints):
                value, f = per_joint[j], np.nan_to_num(floor[j])
                if np.isfinite(value) and value > max(2.0 * f, f + 0.05):
                    statements = diagnose.describe_structure(self.data, rows, residuals[channel], joint, channel)
                    items.append({"joint": joint, "channel": channel, "nrmse": _round(value), "floor_nrmse": _round(f),
                                  "structure": statements})  # fmt: skip
        items.sort(key=lambda i: -(i["nrmse"] - i["floor_nrmse"]))
        if not items:
            description = "none: the remaining validation residual is at the replay's noise floor in every channel"
        else:
            head = "no further named effect; remaining residual is unexplained: "
            parts = []
            for item in items[:4]:
                structure = "; ".join(item["structure"]) or "no simple structure"
                parts.append(f"{item['joint']} {item['channel']} (NRMSE {item['nrmse']:.3g}, floor {item['floor_nrmse']:.3g}): {structure}")
            description = head + " | ".join(parts)
        return {"value": bool(items), "description": description, "residuals": items[:12]}


def analyse(data: GapData, model: ServoModel, settings: GapSettings = GapSettings(), **kwargs) -> GapResult:
    """Run the model-gap workflow on `data` from `model` (see the module docstring)."""
    return Analysis(data, model, settings, **kwargs).run()


def sensor_noise_counts(model: ServoModel) -> dict[str, float]:
    """The model's sensor noise [register counts] of the channels in `READ_AS_REGISTER`."""
    sensors = model.sensors
    return {"current": float(sensors.current_noise_counts), "voltage": float(sensors.voltage_noise_counts)}


def expected_reading(value: np.ndarray, lsb: float, noise_counts: float) -> np.ndarray:
    """The mean register reading of a continuous `value`: E[round(value/lsb + ε)]·lsb with ε ~ N(0, noise_counts²).

    A register rounds to its count, so a quantity that stays within a count or two of one operating point is
    read with an error fixed by where that point falls between counts, not with zero-mean noise. Fitting the
    continuous value to such readings is biased: a hidden 0.15 Ω supply sag of 0.04–0.1 V on 5 V (Present_Voltage
    counts 0.1 V) fitted at 0.160 Ω on the first 35 s of a session, and readings synthesised by rounding the true
    sag of the same currents give the same 0.16 (our check), unrounded ones 0.150. The expected reading is
    smooth in `value` (the noise dithers the steps), so the fits stay smooth."""
    counts = np.asarray(value, dtype=float) / lsb
    if noise_counts <= 0:
        return np.rint(counts) * lsb
    centre = np.rint(np.nan_to_num(counts))
    reach = int(np.ceil(4.0 * noise_counts)) + 1
    mean = np.zeros_like(counts)
    below = special.ndtr((centre - reach - 0.5 - counts) / noise_counts)  # P(reading below the lowest level's count)
    for k in range(-reach, reach + 1):
        level = centre + k
        # a level's upper edge is the next one's lower edge (half-integers, exact): each edge's CDF computed once
        upper = special.ndtr((level + 0.5 - counts) / noise_counts)
        mean += level * (upper - below)
        below = upper
    return np.where(np.isfinite(counts), mean, np.nan) * lsb


def replace_data(replayer: Replayer, data: GapData, seed: int | None = None) -> Replayer:
    """A replayer like `replayer` over other data (same twin settings)."""
    twin = replayer.twin
    other = Replayer(data, timestep=twin.timestep, scene=twin.scene, seed=twin.seed if seed is None else seed,
                     workers=replayer.workers)
    other.progress = replayer.progress
    return other


def _alias_entry(chosen: Candidate, alias: str, chosen_validation: Validation, validation: Validation | None,
                 alias_train_gain: float, regime: str, nested: bool = False) -> dict:  # fmt: skip
    """Whether the validation data told `chosen` from its near-alias `alias`, by the selection's yardstick (the
    validation log-likelihood of all channels), or with `nested` by `Analysis._nesting_winner` (both passed; the
    alias did not on top of `chosen`, which did on top of the alias)."""
    alias_gain = validation.gain if validation is not None else min(alias_train_gain, 0.0)
    alias_ll = validation.log_likelihood_gain if validation is not None else 0.0
    chosen_ll = chosen_validation.log_likelihood_gain
    separable = nested or not (validation is not None and validation.passed and alias_ll >= ALIAS_SHARE * chosen_ll)
    scores = f"log-likelihood gain {chosen_ll:.3g} against {_round(alias_ll, 3)} nats/sample"
    told = f"leaves {alias} nothing to explain" if nested else f"explains the validation data where {alias} does not"
    if nested:
        scores += (f"; both passed validation, and {alias} no longer does on top of {chosen.label}, "
                   f"which still does on top of {alias}")
    return {
        "alias": alias, "separable": bool(separable), "validation_gain": _round(chosen_validation.gain),
        "alias_validation_gain": _round(alias_gain), "alias_train_gain": _round(alias_train_gain),
        "validation_log_likelihood_gain": _round(chosen_ll), "alias_validation_log_likelihood_gain": _round(alias_ll),
        "regime": regime,
        "verdict": (f"{chosen.label} {told} ({scores}); separated by {regime}")
        if separable else (f"{chosen.label} and {alias} explain the validation data about as well ({scores}): "
                           f"not separable on this data; record {regime} to tell them apart"),
    }  # fmt: skip


def _residual_scale(scores: Scores, channel: str) -> np.ndarray:
    """[joints] RMS residual of `scores`' first prediction in `channel`, at least half a register count (one where
    a joint has no scored sample): a likelihood σ."""
    c = SCORED_CHANNELS.index(channel)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(scores.sq[0, ..., c].sum(axis=0) / scores.n[..., c].sum(axis=0))
    return np.maximum(np.nan_to_num(rms, nan=LSB[channel]), 0.5 * LSB[channel])


def _forced_channels(candidate: Candidate) -> tuple[str, ...]:
    """The channels `candidate` is weighed and validated on teacher-forced: `TF_CHANNELS` if it is screened so."""
    return TF_CHANNELS if candidate.engine == "teacher_forced" else ()


def _gap_table(before: Scores, after: Scores, channels: tuple[str, ...], draws: list[np.ndarray]) -> dict:
    """NRMSE before and after per channel with paired block-bootstrap 95 % intervals (the same `draws` for both)."""
    out: dict[str, dict] = {"before": {}, "after": {}, "ratio": {}}
    for channel in channels:
        if not before.has(channel):
            continue
        b0, a0 = _float(before.nrmse(channel)[0]), _float(after.nrmse(channel)[0])
        boot_b = np.array([before.nrmse(channel, d)[0] for d in draws])
        boot_a = np.array([after.nrmse(channel, d)[0] for d in draws])
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = boot_a / boot_b
        out["before"][channel] = {"nrmse": _round(b0), "interval_95": _interval(boot_b)}
        out["after"][channel] = {"nrmse": _round(a0), "interval_95": _interval(boot_a)}
        out["ratio"][channel] = {"after_over_before": _round(a0 / b0) if b0 else None, "interval_95": _interval(ratio)}
    return out


def _spread(blocks: list[Block], count: int) -> list[Block]:
    """At most `count` of `blocks`, evenly spread over them."""
    if len(blocks) <= count:
        return list(blocks)
    picks = np.linspace(0, len(blocks) - 1, count).round().astype(int)
    return [blocks[k] for k in sorted(set(picks.tolist()))]


def _interval(values: np.ndarray) -> list[float] | None:
    values = values[np.isfinite(values)]
    if not values.size:
        return None
    return [_round(v) for v in np.percentile(values, [2.5, 97.5])]


def _float(value) -> float:
    return float(value) if np.isfinite(value) else float("nan")


def _round(value, digits: int = 6):
    if value is None:
        return None
    value = float(value)
    if not np.isfinite(value):
        return None
    return float(f"{value:.{digits}g}")


def _joint_dict(joints, values) -> dict:
    return {j: _round(v) for j, v in zip(joints, values)}
