"""`lerobot-tear eval`: paired evaluation of the frozen base, TeAR and the baselines on the SO-101 lift task,
in the layout of the TeAR paper's Table I and its model-mismatch study (§RQ4).

Studies (both on the lift env; the base is the scripted `LiftExpert` or a LeRobot checkpoint, `--policy.path`):
- the table: every method under the eight conditions of Table I, in world (a) `action` (the paper's
  protocol) and world (b) `physical` (`evaluation.conditions`), `episodes` paired episodes per evaluation
  seed; success mean ± std over seeds, bootstrap 95 % intervals, Δ over the base, and the nominal check
  (every method's cool trajectories against the base's, bit for bit).
- the mismatch study (world a only): the deployment curves are the eight held-out curve triples
  (`sample_curve_set(8, 20260909, linear/exponential/sigmoid/polynomial)`, the paper's curve seed) instead of
  the nominal curves TeAR was trained on, under hot, T_mod, TC_mod and TCV_mod; the gains TeAR − base and
  TeAR − assumed inverse with 95 % curve-bootstrap intervals.
- the sweep (`--sweep=true`): TeAR with other deployment bounds (α, γmax) and step scales, as the mean
  stressed gain over the base per grid cell (the paper's bound-selection heatmap, its appendix "Selection of
  correction bounds"); the cells the table already runs are taken from its jobs.

One job is one (study, world, condition, method, evaluation seed) block of episodes (`episodes.run_block`,
which steps them together on one batched twin, `So101LiftBatch`, each exactly as it would run alone), run by `--executor` (local worker processes by default, or Ray). Every finished job writes itself to
`<out>/jobs/` (atomically), so Ctrl-C keeps it and a rerun with the same flags skips it; a job that fails on
every attempt is named with its traceback and nothing finished is lost. `results.json`, `table.md` and
`figures/*.png` are rewritten at the end; a few episodes are saved as Rerun recordings in `rrd/`
(`--rrd_conditions`, `--rrd_methods`; open one with `rerun <file>` or `lerobot-tear replay`).
"""

from __future__ import annotations

import json
import logging
import math
import os
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from lerobot_tear.degradation.sampler import HELDOUT_COUNT, HELDOUT_FAMILIES, HELDOUT_SEED, sample_curve_set
from lerobot_tear.envs.task import HORIZON_TICKS
from lerobot_tear.evaluation.conditions import CONDITIONS, NOMINAL_CONDITION, STRESSED, WORLDS
from lerobot_tear.evaluation.episodes import make_base, run_block
from lerobot_tear.evaluation.executor import ExecutorConfig, Job, JobsFailed, LocalExecutorConfig
from lerobot_tear.evaluation.methods import ADAPTER_METHODS, METHODS, check_methods
from lerobot_tear.evaluation.policies import PolicyConfig
from lerobot_tear.evaluation.statistics import curve_bootstrap, paired_gain, seed_rates
from lerobot_tear.paths import CHECKPOINTS
from lerobot_tear.tear.configuration_tear import TeARConfig
from lerobot_tear.tear.modeling_tear import CONFIG_FILENAME
from lerobot_tear.validation import check_output_dir

logger = logging.getLogger(__name__)

MISMATCH_CONDITIONS: Final[tuple[str, ...]] = ("hot", "T_mod", "TC_mod", "TCV_mod")
"""The stress profiles of the paper's mismatch study (§RQ4)."""
MISMATCH_METHODS: Final[tuple[str, ...]] = ("base", "tear", "dr_tear", "inverse", "oracle")
EPISODE_SEED_STRIDE: Final[int] = 1000
"""Episode k of evaluation seed s has seed s·1000 + k: the same for every method (pairing)."""
RESULTS_JSON: Final = "results.json"
TABLE_MD: Final = "table.md"


@dataclass
class EvalConfig:
    """A paired evaluation (`lerobot-tear eval`)."""

    # The frozen base: the scripted lift expert (default) or --policy.path=<a LeRobot checkpoint> (state and
    # cube-pose inputs; no cameras here).
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    # Worlds: action (the paper's protocol) and/or physical (the twin's servo model degrades the arm).
    worlds: list[str] = field(default_factory=lambda: list(WORLDS))
    # Table I conditions to run (cool is the nominal check).
    conditions: list[str] = field(default_factory=lambda: list(CONDITIONS))
    # Methods (base, tear, dr_tear, inverse, oracle, mrac, no_telemetry); adapters without a checkpoint are skipped.
    methods: list[str] = field(default_factory=lambda: list(METHODS))
    # TeAR adapter (nominal-curve targets), a folder `lerobot-tear train` wrote; default the paper's recipe
    # trained on the lift demonstrations.
    tear: Path | None = CHECKPOINTS / "tear_lift_nominal"
    # DR-TeAR adapter (randomised curve sets).
    dr_tear: Path | None = None
    # No-telemetry adapter (`lerobot-tear train --adapter.telemetry_inputs=false`).
    no_telemetry: Path | None = None
    # Evaluation seeds (the paper: 101, 202, 303); each runs `episodes` paired episodes per cell.
    seeds: list[int] = field(default_factory=lambda: [101, 202, 303])
    # Episodes per evaluation seed and cell (the paper: 5 in the mismatch study, 20 per condition elsewhere).
    episodes: int = 5
    # Longest episode [control ticks at 30 Hz].
    horizon: int = HORIZON_TICKS
    # Run the model-mismatch study too.
    mismatch: bool = True
    # Held-out curve triples of the mismatch study (the paper: 8).
    mismatch_curves: int = HELDOUT_COUNT
    # The first of them (numbered from 0): the study runs mismatch_curves triples from mismatch_first on, so
    # --mismatch_first=4 --mismatch_curves=4 runs the second half (both halves' jobs can share one --out).
    mismatch_first: int = 0
    # Also sweep TeAR's deployment bounds (α, γmax) and the step scale over the stressed conditions (the paper's
    # bound-selection grid, its appendix "Selection of correction bounds"), as gain over the base at each scale.
    sweep: bool = False
    # Residual bounds α of the sweep (the paper's default 0.30).
    sweep_alpha: list[float] = field(default_factory=lambda: [0.1, 0.3, 0.5])
    # Gain bounds γmax of the sweep (the paper's default 0.75).
    sweep_gamma_max: list[float] = field(default_factory=lambda: [0.5, 0.75, 1.0])
    # Step scales of the sweep, as multiples of the saturation step (1 = 20.9° on the 5 V twin).
    sweep_step_scale: list[float] = field(default_factory=lambda: [1.0])
    # A reduced run in a few minutes: one seed, 2 episodes per cell, 2 mismatch curves.
    quick: bool = False
    # Where results go (results.json, table.md, figures/, jobs/).
    out: Path = Path("outputs/eval")
    # Conditions and methods whose first episode (first evaluation seed) is saved as <out>/rrd/<world>_<condition>_<method>.rrd.
    rrd_conditions: list[str] = field(default_factory=lambda: ["cool", "hot"])
    rrd_methods: list[str] = field(default_factory=lambda: ["base", "tear"])
    # Where jobs run: --executor.type=local (worker processes; --executor.workers=1 in this process) or
    # --executor.type=ray --executor.address=<cluster>.
    executor: ExecutorConfig = field(default_factory=LocalExecutorConfig)
    # Progress bar.
    progress: bool = True

    def __post_init__(self) -> None:
        if self.quick:
            self.seeds, self.episodes, self.mismatch_curves = (
                self.seeds[:1],
                min(self.episodes, 2),
                min(self.mismatch_curves, 2),
            )
        for name, values, known in (
            ("worlds", self.worlds, WORLDS),
            ("conditions", self.conditions, CONDITIONS),
        ):
            unknown = [v for v in values if v not in known]
            if unknown or not values or len(set(values)) != len(values):
                raise ValueError(
                    f"{name}={values!r}: give each of {list(known)} at most once (unknown: {unknown})"
                )
        check_methods(self.methods)
        for name, values, known in (
            ("rrd_conditions", self.rrd_conditions, CONDITIONS),
            ("rrd_methods", self.rrd_methods, METHODS),
        ):
            if any(v not in known for v in values):
                raise ValueError(
                    f"{name}={values!r}: choose among {list(known)} (or give [] for no recordings)"
                )
        for name in ("episodes", "horizon"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}={value!r} must be a positive whole number")
        if not self.seeds or any(s < 0 for s in self.seeds) or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds={self.seeds!r} must be distinct whole numbers >= 0")
        if not 1 <= self.mismatch_curves <= HELDOUT_COUNT:
            raise ValueError(f"mismatch_curves={self.mismatch_curves!r} must be in 1..{HELDOUT_COUNT}")
        if not 0 <= self.mismatch_first <= HELDOUT_COUNT - self.mismatch_curves:
            raise ValueError(
                f"mismatch_first={self.mismatch_first!r} with mismatch_curves={self.mismatch_curves}: the "
                f"triples run are {self.mismatch_first}..{self.mismatch_first + self.mismatch_curves - 1}, "
                f"there are {HELDOUT_COUNT} (0..{HELDOUT_COUNT - 1})"
            )
        for name, high in (("sweep_alpha", 1.0), ("sweep_gamma_max", 1.0), ("sweep_step_scale", math.inf)):
            values = getattr(self, name)
            if not values or any(not 0 < v <= high for v in values) or len(set(values)) != len(values):
                bound = (
                    "positive numbers" if high == math.inf else f"numbers in (0, {high:g}] (TeAR's bounds)"
                )
                raise ValueError(f"{name}={values!r} must be distinct {bound}")
        if self.sweep and self.tear is None:
            raise ValueError("sweep=true sweeps TeAR's bounds: give --tear=<adapter folder>")
        for method in ADAPTER_METHODS:
            path = getattr(self, method)
            if path is not None and not Path(path).is_dir():
                raise ValueError(
                    f"--{method}={path}: no such adapter folder (give what `lerobot-tear train` wrote)"
                )
        self.out = Path(self.out)
        check_output_dir("out", self.out)

    def adapter(self, method: str) -> str | None:
        path = getattr(self, method, None) if method in ADAPTER_METHODS else None
        return None if path is None else str(path)

    def mismatch_triples(self) -> range:
        """The indices of the held-out curve triples the mismatch study runs."""
        return range(self.mismatch_first, self.mismatch_first + self.mismatch_curves)

    def runnable(self, methods: list[str] | tuple[str, ...]) -> list[str]:
        """The methods that can run: adapters need their checkpoint."""
        return [m for m in methods if m not in ADAPTER_METHODS or getattr(self, m) is not None]

    def tear_bounds(self) -> tuple[float, float] | None:
        """The (α, γmax) the `--tear` adapter deploys with (its config.json), or None without an adapter."""
        if self.tear is None:
            return None
        adapter = TeARConfig.load(Path(self.tear) / CONFIG_FILENAME)
        return (adapter.alpha, adapter.gamma_max_deploy)


def episode_seeds(seed: int, episodes: int) -> list[int]:
    return [seed * EPISODE_SEED_STRIDE + k for k in range(episodes)]


def plan(config: EvalConfig) -> list[Job]:
    """Every job of the evaluation, the table's first."""
    jobs = []
    policy = None if config.policy.path is None else str(config.policy.path)

    def block(name: str, world: str, condition: str, method: str, seed: int, **extra: Any) -> Job:
        """One job: `config.episodes` paired episodes of evaluation seed `seed` for one method and condition."""
        kwargs = dict(
            world=world,
            condition=condition,
            method=method,
            seeds=episode_seeds(seed, config.episodes),
            adapter=config.adapter(method),
            horizon=config.horizon,
            policy_path=policy,
            device=config.policy.device,
            **extra,
        )
        return Job(name, run_block, kwargs)

    for world in config.worlds:
        for condition in config.conditions:
            for method in config.runnable(config.methods):
                for seed in config.seeds:
                    extra = {}
                    if (
                        seed == config.seeds[0]
                        and condition in config.rrd_conditions
                        and method in config.rrd_methods
                    ):
                        extra["rrd"] = str(config.out / "rrd" / f"{world}_{condition}_{method}.rrd")
                    jobs.append(block(f"table/{world}/{condition}/{method}/s{seed}", world, condition, method, seed, **extra))
    if config.mismatch:
        curves = sample_curve_set(HELDOUT_COUNT, HELDOUT_SEED, HELDOUT_FAMILIES)
        for index in config.mismatch_triples():
            curve = curves[index]
            for condition in MISMATCH_CONDITIONS:
                for method in config.runnable([m for m in MISMATCH_METHODS if m in config.methods]):
                    for seed in config.seeds:
                        name = f"mismatch/c{index}/{condition}/{method}/s{seed}"
                        jobs.append(block(name, "action", condition, method, seed, curves=curve.to_dict()))
    if config.sweep:
        for (world, condition, scale, alpha, gamma), prefix in sweep_sources(config).items():
            if prefix.startswith("sweep/"):
                method = "base" if alpha is None else "tear"
                for seed in config.seeds:
                    jobs.append(block(f"{prefix}/s{seed}", world, condition, method, seed,
                                      alpha=alpha, gamma_max=gamma, step_scale=scale))  # fmt: skip
    return jobs


SweepKey = tuple[str, str, float, float | None, float | None]
"""A sweep cell's block: (world, condition, step scale, α, γmax); α = γmax = None is the base."""


def sweep_sources(config: EvalConfig) -> dict[SweepKey, str]:
    """The job-name prefix (without `/s<seed>`) holding each sweep cell's episodes (stressed conditions only).

    The cells the table runs anyway, the base and TeAR at its adapter's own bounds at step scale 1, are read
    from the table's jobs (the same episodes bit for bit), not run twice."""
    own = config.tear_bounds() if "tear" in config.runnable(config.methods) else None
    bounds = [(None, None)] + [(a, g) for a in config.sweep_alpha for g in config.sweep_gamma_max]
    sources: dict[SweepKey, str] = {}
    for world in config.worlds:
        for condition in [c for c in config.conditions if c in STRESSED]:
            for scale in config.sweep_step_scale:
                for alpha, gamma in bounds:
                    if scale == 1.0 and alpha is None:
                        prefix = f"table/{world}/{condition}/base"
                    elif scale == 1.0 and (alpha, gamma) == own:
                        prefix = f"table/{world}/{condition}/tear"
                    else:
                        prefix = f"sweep/{world}/{condition}/{_sweep_cell(scale, alpha, gamma)}"
                    sources[(world, condition, scale, alpha, gamma)] = prefix
    return sources


def _sweep_cell(scale: float, alpha: float | None, gamma: float | None) -> str:
    return f"x{scale:g}/base" if alpha is None else f"x{scale:g}/a{alpha:g}_g{gamma:g}"


def _job_path(out: Path, name: str) -> Path:
    return out / "jobs" / (name.replace("/", "__") + ".json")


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(text)
    os.replace(temporary, path)


def saved_block(*, job_file: str, **kwargs: Any) -> list[dict[str, Any]]:
    """`run_block(**kwargs)`, its episodes also written to `job_file` as soon as they are done (atomically),
    by the worker itself: an interrupted run keeps every finished job."""
    episodes = run_block(**kwargs)
    _write_atomic(Path(job_file), json.dumps({"kwargs": kwargs, "episodes": episodes}))
    return episodes


def run_jobs(config: EvalConfig, jobs: list[Job]) -> dict[str, list[dict[str, Any]]]:
    """Run every job not finished before (same name and arguments) on the executor; each saves itself."""
    results: dict[str, list[dict[str, Any]]] = {}
    todo = []
    for job in jobs:
        path = _job_path(config.out, job.name)
        if path.exists():
            saved = json.loads(path.read_text())
            if saved.get("kwargs") == json.loads(json.dumps(dict(job.kwargs))):
                results[job.name] = saved["episodes"]
                continue
        todo.append(Job(job.name, saved_block, {**job.kwargs, "job_file": str(path)}))
    if len(todo) < len(jobs):
        logger.info("%d of %d jobs finished before in %s: kept", len(jobs) - len(todo), len(jobs), config.out)
    try:
        results |= config.executor.run(todo, progress=config.progress, desc="eval jobs")
    except JobsFailed as failure:
        raise EvalJobsFailed(
            f"{failure}\nThe {len(results) + len(failure.completed)} finished jobs are kept in {config.out / 'jobs'}; "
            "fix the cause and run the same command again to run the failed ones"
        ) from failure
    return results


class EvalJobsFailed(RuntimeError):
    """Some evaluation jobs failed on every attempt (named in the message); the finished ones are saved."""


# --- summaries ----------------------------------------------------------------------------------------------


def _by_seed(
    results: dict[str, list[dict[str, Any]]], prefix: str, seeds: list[int]
) -> dict[int, list[bool]]:
    return {
        seed: [e["success"] for e in results[f"{prefix}/s{seed}"]]
        for seed in seeds
        if f"{prefix}/s{seed}" in results
    }


def _flat(
    results: dict[str, list[dict[str, Any]]], prefix: str, seeds: list[int], key: str = "success"
) -> list[Any]:
    return [e[key] for seed in seeds for e in results.get(f"{prefix}/s{seed}", [])]


def _stressed_gain(
    results: dict[str, list[dict[str, Any]]], world: str, method: str, stressed: list[str], seeds: list[int]
) -> dict[str, Any]:
    """The mean gain over the base across `stressed` conditions [pp]: per seed, then mean ± std over seeds, and
    a bootstrap interval over the pooled paired episodes."""
    rate = lambda m, c, s: np.mean(_flat(results, f"table/{world}/{c}/{m}", s))  # noqa: E731
    per_seed = [np.mean([100 * (rate(method, c, [s]) - rate("base", c, [s])) for c in stressed]) for s in seeds]
    pooled_m = [x for c in stressed for x in _flat(results, f"table/{world}/{c}/{method}", seeds)]
    pooled_b = [x for c in stressed for x in _flat(results, f"table/{world}/{c}/base", seeds)]
    return {
        "delta_pp": float(np.mean(per_seed)),
        "std_over_seeds_pp": float(np.std(per_seed, ddof=1)) if len(per_seed) > 1 else 0.0,
        "ci95_pp": paired_gain(pooled_m, pooled_b)["ci95_pp"] if pooled_m else [float("nan")] * 2,
    }


def summarize_table(config: EvalConfig, results: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Per world: per condition and method the success statistics, Δ over the base, the stressed mean Δ ± σ
    over seeds, and the nominal check."""
    methods = config.runnable(config.methods)
    stressed = [c for c in config.conditions if c in STRESSED]
    worlds: dict[str, Any] = {}
    for world in config.worlds:
        cells: dict[str, dict[str, Any]] = {}
        for condition in config.conditions:
            base = _flat(results, f"table/{world}/{condition}/base", config.seeds)
            cells[condition] = {}
            for method in methods:
                prefix = f"table/{world}/{condition}/{method}"
                cell = seed_rates(_by_seed(results, prefix, config.seeds))
                cell["mean_gate"] = float(np.mean(_flat(results, prefix, config.seeds, "mean_gate")))
                if method != "base":
                    cell |= paired_gain(_flat(results, prefix, config.seeds), base)
                cells[condition][method] = cell
        summary = {"cells": cells, "stressed_gain": {}, "nominal_check": {}}
        for method in [m for m in methods if m != "base"]:
            if stressed:  # a run of the cool condition alone has no stressed gain to report
                summary["stressed_gain"][method] = _stressed_gain(results, world, method, stressed, config.seeds)
            if NOMINAL_CONDITION in config.conditions:
                ours = _flat(
                    results, f"table/{world}/{NOMINAL_CONDITION}/{method}", config.seeds, "trajectory_sha256"
                )
                base = _flat(
                    results, f"table/{world}/{NOMINAL_CONDITION}/base", config.seeds, "trajectory_sha256"
                )
                summary["nominal_check"][method] = {
                    "identical": sum(a == b for a, b in zip(ours, base)),
                    "episodes": len(base),
                }
        worlds[world] = summary
    return worlds


def summarize_mismatch(config: EvalConfig, results: dict[str, list[dict[str, Any]]]) -> dict[str, Any] | None:
    """Success per curve triple and method over the mismatch conditions, and the curve-bootstrap gains."""
    if not config.mismatch:
        return None
    methods = config.runnable([m for m in MISMATCH_METHODS if m in config.methods])
    per_curve = {
        method: [
            100
            * float(
                np.mean(
                    [
                        x
                        for c in MISMATCH_CONDITIONS
                        for x in _flat(results, f"mismatch/c{i}/{c}/{method}", config.seeds)
                    ]
                )
            )
            for i in config.mismatch_triples()
        ]
        for method in methods
    }
    gains = {}
    for method in [m for m in methods if m != "base"]:
        gains[f"{method}-base"] = curve_bootstrap(np.subtract(per_curve[method], per_curve["base"]))
    if "tear" in methods and "inverse" in methods:
        gains["tear-inverse"] = curve_bootstrap(np.subtract(per_curve["tear"], per_curve["inverse"]))
    return {
        "conditions": list(MISMATCH_CONDITIONS),
        "curve_seed": HELDOUT_SEED,
        "triples": list(config.mismatch_triples()),
        "success_pct": {m: float(np.mean(v)) for m, v in per_curve.items()},
        "per_curve_pct": per_curve,
        "gains": gains,
    }


def summarize_sweep(config: EvalConfig, results: dict[str, list[dict[str, Any]]]) -> dict[str, Any] | None:
    """Per world and step scale, on the (α, γmax) grid (rows α, columns γmax): TeAR's mean stressed gain
    over the base [pp] (the paper's bound-selection heatmap), its std over evaluation seeds and bootstrap
    95 % interval over the paired episodes, each cell's success per condition beside the base's, and, when
    the grid holds the adapter's own bounds at step scale 1, each cell's paired gain over that cell (does
    any cell beat the default?)."""
    if not config.sweep:
        return None
    stressed = [c for c in config.conditions if c in STRESSED]
    sources = sweep_sources(config)

    def outcomes(world: str, scale: float, bounds: tuple[float | None, float | None]) -> SeedOutcomes:
        return {
            seed: {c: _flat(results, sources[(world, c, scale, *bounds)], [seed]) for c in stressed}
            for seed in config.seeds
        }

    keys = ("gain_pp", "std_over_seeds_pp", "ci95_pp", "success_pct", "base_success_pct", "minus_default_pp")
    out: dict[str, Any] = {key: {world: {} for world in config.worlds} for key in keys}
    grid = [[(a, g) for g in config.sweep_gamma_max] for a in config.sweep_alpha]
    own = config.tear_bounds()
    has_default = 1.0 in config.sweep_step_scale and any(own in row for row in grid)
    for world in config.worlds:
        default = _pooled(outcomes(world, 1.0, own)) if has_default else None
        for scale in config.sweep_step_scale:
            base = outcomes(world, scale, (None, None))
            cell_outcomes = {bounds: outcomes(world, scale, bounds) for row in grid for bounds in row}
            cells = {bounds: _sweep_gain(cell, base) for bounds, cell in cell_outcomes.items()}
            label = f"{scale:g}"
            for key in ("gain_pp", "std_over_seeds_pp", "ci95_pp"):
                out[key][world][label] = [[cells[bounds][key] for bounds in row] for row in grid]
            out["success_pct"][world][label] = {
                c: [[cells[bounds]["success_pct"][c] for bounds in row] for row in grid] for c in stressed
            }
            out["base_success_pct"][world][label] = _success_pct(base)
            out["minus_default_pp"][world][label] = (
                None
                if default is None
                else [[paired_gain(_pooled(cell_outcomes[b]), default) for b in row] for row in grid]
            )
    return {
        "alpha": config.sweep_alpha,
        "gamma_max": config.sweep_gamma_max,
        "step_scale": config.sweep_step_scale,
        "conditions": stressed,
        "episodes_per_cell": len(stressed) * len(config.seeds) * config.episodes,
        "default": None if own is None else {"alpha": own[0], "gamma_max": own[1]},
        **out,
    }


SeedOutcomes = dict[int, dict[str, list[bool]]]
"""Episode outcomes of one sweep cell: evaluation seed → condition → success per paired episode."""


def _pooled(outcomes: SeedOutcomes) -> list[bool]:
    """A cell's episodes in one list, seed by seed and condition by condition: paired across cells."""
    return [x for by_condition in outcomes.values() for episodes in by_condition.values() for x in episodes]


def _success_pct(outcomes: SeedOutcomes) -> dict[str, float]:
    conditions = next(iter(outcomes.values()))
    return {c: 100 * float(np.mean([x for by_c in outcomes.values() for x in by_c[c]])) for c in conditions}


def _sweep_gain(cell: SeedOutcomes, base: SeedOutcomes) -> dict[str, Any]:
    """One sweep cell against the base over the stressed conditions: the gain pooled over all paired
    episodes (as Table I's Δ) with its bootstrap interval, its std over evaluation seeds (None with one
    seed), and the cell's success per condition."""
    pooled = paired_gain(_pooled(cell), _pooled(base))
    seed_gains = [
        100 * float(np.mean([np.mean(by_c[c]) - np.mean(base[seed][c]) for c in by_c]))
        for seed, by_c in cell.items()
    ]
    return {
        "gain_pp": pooled["delta_pp"],
        "std_over_seeds_pp": float(np.std(seed_gains, ddof=1)) if len(seed_gains) > 1 else None,
        "ci95_pp": pooled["ci95_pp"],
        "success_pct": _success_pct(cell),
    }


def skipped_methods(config: EvalConfig) -> list[str]:
    return [m for m in config.methods if m not in config.runnable(config.methods)]


def markdown(summary: dict[str, Any]) -> str:
    """Table I's layout per world (rows: methods; columns: the conditions, then Δ ± σ), the nominal check,
    and the mismatch study."""
    config = summary["config"]
    lines = [
        (
            f"Lift success (%) on the SO-101 twin, base {summary['base_policy']}; {len(config['seeds'])} "
            f"evaluation seed(s) {config['seeds']} × {config['episodes']} paired episodes per cell. Δ: mean "
            "stressed-condition gain over the base [pp] ± std over evaluation seeds, [bootstrap 95 % interval "
            "over paired episodes]."
        ),
    ]
    for world, table in summary["table"].items():
        conditions = list(table["cells"])
        lines += [
            "",
            f"### World {WORLDS[world]}",
            "",
            "| Method | " + " | ".join(conditions) + " | Δ (↑) ± σ |",
            "|---|" + "---|" * (len(conditions) + 1),
        ]
        for method in summary["methods"]:
            cells = [f"{table['cells'][c][method]['success_pct']:.0f}" for c in conditions]
            gain = table["stressed_gain"].get(method)
            delta = (
                "—"
                if gain is None
                else (
                    f"{gain['delta_pp']:+.1f} ± {gain['std_over_seeds_pp']:.1f} [{gain['ci95_pp'][0]:+.1f}, {gain['ci95_pp'][1]:+.1f}]"
                )
            )
            lines.append(f"| {METHODS[method]} | " + " | ".join(cells) + f" | {delta} |")
        if table["nominal_check"]:
            checks = ", ".join(
                f"{METHODS[m]} {v['identical']}/{v['episodes']}" for m, v in table["nominal_check"].items()
            )
            lines += [
                "",
                f"Nominal check (cool trajectories identical to the base's, bit for bit): {checks}.",
            ]
    mismatch = summary.get("mismatch")
    if mismatch:
        conditions = ", ".join(mismatch["conditions"])
        lines += [
            "",
            f"### Model mismatch (world a, {_triples(mismatch['triples'])}, {conditions})",
            "",
            "| Method | success (%) |",
            "|---|---|",
        ]
        lines += [f"| {METHODS[m]} | {v:.1f} |" for m, v in mismatch["success_pct"].items()]
        lines += [
            "",
            "| Paired gain | mean (pp) | curve-bootstrap 95 % | curves positive |",
            "|---|---|---|---|",
        ]
        for name, gain in mismatch["gains"].items():
            low, high = gain["ci95_pp"]
            lines.append(
                f"| {name} | {gain['mean_pp']:+.1f} | [{low:+.1f}, {high:+.1f}] | {gain['positive_curves']}/{gain['curves']} |"
            )
    if summary.get("sweep"):
        lines += markdown_sweep(summary["sweep"])
    if summary["skipped"]:
        lines += ["", f"Skipped (no checkpoint given): {', '.join(METHODS[m] for m in summary['skipped'])}."]
    return "\n".join(lines)


def _triples(indices: list[int]) -> str:
    """Which held-out curve triples a mismatch study ran, numbered from 0 as in its job names."""
    span = f"triple {indices[0]}" if len(indices) == 1 else f"triples {indices[0]}–{indices[-1]}"
    return f"{len(indices)} of the {HELDOUT_COUNT} held-out curve triples ({span}, numbered from 0)"


def markdown_sweep(sweep: dict[str, Any]) -> list[str]:
    """The sweep's grids, one per world and step scale: gain ± std over seeds (with several) [bootstrap 95 %]
    per cell, the adapter's own bounds in bold, each cell's size and the base's success under it; then the
    best cell against the adapter's own bounds and the cells whose paired interval against it excludes 0."""
    default = sweep["default"] and (sweep["default"]["alpha"], sweep["default"]["gamma_max"])
    lines = []
    for world, by_scale in sweep["gain_pp"].items():
        for scale, grid in by_scale.items():
            base = ", ".join(f"{c} {v:.0f} %" for c, v in sweep["base_success_pct"][world][scale].items())
            lines += [
                "",
                f"### Sweep, world {WORLDS[world].split(':')[0]}, step scale ×{scale}: TeAR − base (pp)",
                "",
                (
                    f"Mean stressed gain over the base (± std over evaluation seeds) [bootstrap 95 % over "
                    f"{sweep['episodes_per_cell']} paired episodes per cell: "
                    f"{', '.join(sweep['conditions'])}]; "
                    f"rows α, columns γmax; bold: the adapter's own bounds. Base success: {base}."
                ),
                "",
                "| α \\ γmax | " + " | ".join(f"{g:g}" for g in sweep["gamma_max"]) + " |",
                "|---|" + "---|" * len(sweep["gamma_max"]),
            ]
            for i, alpha in enumerate(sweep["alpha"]):
                cells = []
                for j, gamma in enumerate(sweep["gamma_max"]):
                    low, high = sweep["ci95_pp"][world][scale][i][j]
                    std = sweep["std_over_seeds_pp"][world][scale][i][j]
                    spread = "" if std is None else f" ± {std:.1f}"
                    text = f"{grid[i][j]:+.1f}{spread} [{low:+.1f}, {high:+.1f}]"
                    cells.append(f"**{text}**" if (alpha, gamma) == default else text)
                lines.append(f"| {alpha:g} | " + " | ".join(cells) + " |")
            against = sweep["minus_default_pp"][world][scale]
            if against is not None:
                lines += ["", _against_default(sweep, against, own_scale=scale == "1")]
    return lines


def _against_default(sweep: dict[str, Any], against: list[list[dict[str, Any]]], own_scale: bool) -> str:
    """One sentence: the best cell against the adapter's own bounds at ×1 (that cell itself left out on the ×1
    grid, `own_scale`), and the cells whose paired interval against it excludes 0."""
    own = (sweep["default"]["alpha"], sweep["default"]["gamma_max"]) if own_scale else None
    cells = [
        (gain, f"({alpha:g}, {gamma:g})")
        for alpha, row in zip(sweep["alpha"], against)
        for gamma, gain in zip(sweep["gamma_max"], row)
        if (alpha, gamma) != own
    ]
    if not cells:
        return "The grid holds only the adapter's own bounds."
    best, name = max(cells, key=lambda cell: cell[0]["delta_pp"])
    low, high = best["ci95_pp"]
    apart = [f"{n} {g['delta_pp']:+.1f}" for g, n in cells if g["ci95_pp"][0] > 0 or g["ci95_pp"][1] < 0]
    return (
        f"Against the adapter's own bounds at step scale ×1 (paired, the same episodes): best other cell "
        f"{name} "
        f"{best['delta_pp']:+.1f} pp [{low:+.1f}, {high:+.1f}]; cells whose interval excludes 0: "
        f"{', '.join(apart) if apart else 'none'}."
    )


def plot(summary: dict[str, Any], folder: Path) -> list[Path]:
    """Bar charts: success per condition and method for each world; the mismatch gains per curve triple; the
    sweep's heatmap per world and step scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    methods = summary["methods"]
    for world, table in summary["table"].items():
        conditions = list(table["cells"])
        figure, axes = plt.subplots(figsize=(10, 3.6))
        width = 0.8 / len(methods)
        for k, method in enumerate(methods):
            values = [table["cells"][c][method]["success_pct"] for c in conditions]
            axes.bar(np.arange(len(conditions)) + k * width, values, width, label=METHODS[method])
        axes.set_xticks(np.arange(len(conditions)) + 0.4 - width / 2, conditions)
        axes.set_ylabel("success (%)")
        axes.set_ylim(0, 105)
        axes.set_title(f"Lift success, world {WORLDS[world]}", fontsize=9)
        axes.legend(fontsize=7, ncol=len(methods), loc="lower center", bbox_to_anchor=(0.5, 1.08))
        written.append(_save(figure, folder / f"success_{world}.png"))
    mismatch = summary.get("mismatch")
    if mismatch:
        figure, axes = plt.subplots(figsize=(7, 3.2))
        base = np.asarray(mismatch["per_curve_pct"]["base"])
        others = [m for m in mismatch["per_curve_pct"] if m != "base"]
        width = 0.8 / max(1, len(others))
        for k, method in enumerate(others):
            gain = np.asarray(mismatch["per_curve_pct"][method]) - base
            axes.bar(np.arange(len(base)) + k * width, gain, width, label=METHODS[method])
        axes.axhline(0.0, color="black", linewidth=0.8)
        axes.set_xticks(np.arange(len(base)) + 0.4 - width / 2, [f"curve {i}" for i in mismatch["triples"]])
        axes.set_ylabel("success − base (pp)")
        axes.set_title("Model mismatch: gain over the base per held-out curve triple", fontsize=9)
        axes.legend(fontsize=7)
        written.append(_save(figure, folder / "mismatch.png"))
    sweep = summary.get("sweep")
    if sweep:
        for world, by_scale in sweep["gain_pp"].items():
            for scale, grid in by_scale.items():
                written.append(_save(_sweep_heatmap(sweep, world, scale, np.asarray(grid)),
                                     folder / f"sweep_{world}_x{scale}.png"))  # fmt: skip
    return written


def _sweep_heatmap(sweep: dict[str, Any], world: str, scale: str, grid: np.ndarray) -> Any:
    """The paper's bound-selection heatmap (its appendix "Selection of correction bounds"): gain per
    (α, γmax), the adapter's own bounds outlined; colours centred on zero (red: harm, green: a gain)."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    figure, axes = plt.subplots(figsize=(4.4, 3.6))
    reach = max(1.0, float(np.abs(grid).max()))
    image = axes.imshow(grid, cmap="RdYlGn", origin="lower", vmin=-reach, vmax=reach)
    for (i, j), value in np.ndenumerate(grid):
        axes.text(j, i, f"{value:+.1f}", ha="center", va="center", fontsize=8)
    default = sweep["default"]
    if default and default["alpha"] in sweep["alpha"] and default["gamma_max"] in sweep["gamma_max"]:
        i, j = sweep["alpha"].index(default["alpha"]), sweep["gamma_max"].index(default["gamma_max"])
        axes.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, edgecolor="black", linewidth=2))
    axes.set_xticks(range(len(sweep["gamma_max"])), [f"{g:g}" for g in sweep["gamma_max"]])
    axes.set_yticks(range(len(sweep["alpha"])), [f"{a:g}" for a in sweep["alpha"]])
    axes.set_xlabel("γmax")
    axes.set_ylabel("α")
    axes.set_title(
        f"TeAR − base, stressed mean (pp), {sweep['episodes_per_cell']} paired episodes per cell\n"
        f"world {WORLDS[world].split(':')[0]}, step scale ×{scale}",
        fontsize=8,
    )
    figure.colorbar(image, ax=axes)
    return figure


def _save(figure: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    temporary = path.with_name(path.stem + ".tmp.png")
    figure.tight_layout()
    figure.savefig(temporary, dpi=120)
    plt.close(figure)
    os.replace(temporary, path)
    return path


def run(config: EvalConfig) -> dict[str, Any]:
    """Run (or resume) the evaluation and write results.json, table.md and the figures; returns the summary."""
    for method in skipped_methods(config):
        logger.warning("skipping %s: no checkpoint given (--%s=<adapter folder>)", METHODS[method], method)
    started = time.monotonic()
    base = make_base(
        None if config.policy.path is None else str(config.policy.path), device=config.policy.device
    )
    jobs = plan(config)
    results = run_jobs(config, jobs)
    summary = {
        "config": json.loads(json.dumps(asdict(config), default=str)),
        "base_policy": "LiftExpert (scripted)" if config.policy.path is None else base.policy.name,
        "methods": config.runnable(config.methods),
        "skipped": skipped_methods(config),
        "table": summarize_table(config, results),
        "mismatch": summarize_mismatch(config, results),
        "sweep": summarize_sweep(config, results),
        "machine": f"{platform.node()} ({os.cpu_count()} cores, load {os.getloadavg()[0]:.1f})",
        "jobs": len(jobs),
        "episodes": sum(len(v) for v in results.values()),
        "seconds": round(time.monotonic() - started, 1),
    }
    _write_atomic(config.out / RESULTS_JSON, json.dumps(summary, indent=1))
    _write_atomic(config.out / TABLE_MD, markdown(summary) + "\n")
    summary["figures"] = [str(p) for p in plot(summary, config.out / "figures")]
    return summary
