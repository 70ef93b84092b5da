"""`lerobot-tear gap DATA... [--model MODEL] [--out DIR] [--json FILE]`: compare what the arm measured with what
the twin predicts, name the physical effect the model is missing, fit it and show the gap on held-out data.

    # A telemetry log recorded on the arm (or by sim-record), against the nominal twin:
    lerobot-tear gap outputs/session.parquet --out=outputs/gap
    # A LeRobot dataset recorded with a TeAR robot (its telemetry is read from beside it):
    lerobot-tear gap outputs/my_dataset
    # Another tool's CSV through a column mapping (the public SO-101 load sweep, its loaded arm, which held
    # the upright pose), starting from a twin without the payload it does not know about:
    lerobot-tear gap data/so101_load_sweep/so101_load_sweep_100_500_800g.csv --mapping=so101_load_sweep \\
        --arm=right --reference_pose=load_sweep --episodes='[1]' --out=outputs/gap_sweep
    # Hide an effect from the starting model (a test: the workflow must name it), or start from an earlier run:
    lerobot-tear gap sag.parquet --effects=-supply_sag --json=outputs/gap.json
    lerobot-tear gap more.parquet --model=outputs/gap/calibrated_model.json

DATA are positional: one or more telemetry logs (.parquet/.csv), a LeRobot dataset folder (with --telemetry),
or an external CSV (with --mapping). The flags come after DATA or before it, LeRobot style (--key=value).
Writes DIR/report.md (with DIR/residuals.png), DIR/gap.json (or --json FILE), DIR/comparison.rrd (measured
against the model before and after, on the test data: `rerun DIR/comparison.rrd`) and DIR/calibrated_model.json,
which --model of sim-record, emulate, train and gap loads. docs/gap.md explains the method and the report.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from lerobot_tear.cli.args import parse_config


@dataclass
class GapConfig:
    # Starting model: a calibrated-model file (from an earlier gap run or your own); default the nominal twin.
    model: Path | None = None
    # Effects switched or changed on the starting model, `lerobot-tear effects` syntax (e.g. -supply_sag).
    effects: str = ""
    # Effects to test, comma-separated (default every registered effect), e.g. --candidates=latency,controller_gain.
    candidates: str = ""
    # Modules that register effects of your own (dotted names or .py paths, comma-separated): candidates too.
    effect_modules: str = ""
    # Servo variant (sts3215_c001 7.4 V, sts3215_c018 12 V); default the model file's, the logs', else estimated.
    variant: str | None = None
    # Folder of the report, figure, JSON and calibrated model.
    out: Path = Path("outputs/gap")
    # Write the JSON here instead of DIR/gap.json.
    json: Path | None = None
    # Column mapping of an external CSV: a shipped name (so101_load_sweep) or a mapping .json.
    mapping: str | None = None
    # The arm of an external CSV that names several (the load sweep: right = loaded, left = control).
    arm: str | None = None
    # The telemetry log of a LeRobot dataset given as DATA (default: the one a TeAR robot saved beside it).
    telemetry: Path | None = None
    # The pose the arm held, for logs with relative positions or joints they never report (e.g. load_sweep).
    reference_pose: str | None = None
    # Operating conditions the logs do not state (default: their metadata, else estimated from the data).
    supply_v: float | None = None
    ambient_c: float | None = None
    # Episodes to analyse (default all), e.g. --episodes='[0,2]'.
    episodes: list[int] | None = None
    # An effect is accepted only if it cuts its channels' validation free-running NRMSE by this share.
    margin: float = 0.05
    # At most this many effects are added (greedy forward selection).
    max_terms: int = 3
    # Length of the time blocks the data are split into when there are fewer than five episodes [s].
    block_s: float | None = None
    # Block-bootstrap resamples of the test gap's intervals.
    bootstrap: int = 1000
    # Processes for free-running replays (1: in this process).
    workers: int = 1
    # Physics step of the replayed twin [s] (default the twin's).
    timestep: float | None = None
    seed: int = 0
    # Replace outputs that already exist.
    overwrite: bool = False
    # Progress bars.
    progress: bool = True

    def __post_init__(self) -> None:
        if not 0.0 < self.margin < 1.0:
            raise ValueError(f"--margin={self.margin}: give a share between 0 and 1, e.g. 0.05")
        if self.max_terms < 0:
            raise ValueError(f"--max_terms={self.max_terms}: give 0 or more")
        if self.workers < 1:
            raise ValueError(f"--workers={self.workers}: give 1 or more")


def main(argv: Sequence[str], prog: str = "lerobot-tear gap") -> int:
    data_paths, flags = split_positional(GapConfig, argv)
    config = parse_config(GapConfig, flags, prog, doc=__doc__)
    result, paths = run(config, data_paths)
    print(summary(result.to_dict(), paths))
    return 0


def split_positional(config_class: type, argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """DATA arguments apart from the flags: a token that is no flag and no flag's value (`--out DIR`)."""
    booleans = {f.name for f in dataclasses.fields(config_class) if typing.get_type_hints(config_class)[f.name] is bool}
    positional, flags = [], []
    argv = list(argv)
    i = 0
    while i < len(argv):
        token = argv[i]
        if token.startswith("-"):
            flags.append(token)
            name = token.lstrip("-")
            if "=" not in name and name not in booleans | {"h", "help"} and i + 1 < len(argv) and not argv[i + 1].startswith("--"):
                flags.append(argv[i + 1])
                i += 1
        else:
            positional.append(token)
        i += 1
    return positional, flags


def run(config: GapConfig, data_paths: Sequence[str]):
    """Read, check, analyse and write; every input is checked (and existing outputs refused) before the analysis."""
    from lerobot_tear.gap.analysis import GapSettings, analyse
    from lerobot_tear.gap.data import GapInputError, prepare, read_sources
    from lerobot_tear.gap.report import output_paths, write_outputs
    from lerobot_tear.servo.calibrated import build_servo_model, load_servo_model
    from lerobot_tear.servo.effect import load_effect_modules
    from lerobot_tear.servo.effects import EffectSet
    from lerobot_tear.servo.variant import DEFAULT_VARIANT

    paths = output_paths(config.out, config.json)
    existing = [str(p) for p in paths.values() if p.exists()]
    if existing and not config.overwrite:
        raise FileExistsError(f"{', '.join(existing)} already exist; choose another --out (and --json) or pass --overwrite")
    if config.mapping is not None and not any(str(p).lower().endswith(".csv") for p in data_paths):
        raise GapInputError(f"--mapping={config.mapping} reads an external CSV; none of the DATA is a .csv")
    if config.effect_modules:
        load_effect_modules(config.effect_modules)
    candidates = tuple(name.strip() for name in config.candidates.split(",") if name.strip())
    unknown = [name for name in candidates if name not in EffectSet.names()]
    if unknown:
        raise GapInputError(f"--candidates names unknown effects {', '.join(unknown)}; the registered ones are "
                            f"{', '.join(EffectSet.names())} (your own: register them with --effect_modules=your.module)")
    sources = read_sources(data_paths, mapping=config.mapping, arm=config.arm, telemetry=config.telemetry)
    variant = config.variant or (load_servo_model(config.model).variant.name if config.model else None)
    data = prepare(sources, variant=variant, supply_v=config.supply_v, ambient_c=config.ambient_c,
                   reference_pose=config.reference_pose, episodes=config.episodes)  # fmt: skip
    model = build_servo_model(
        data.conditions.variant if config.model is None else (config.variant or DEFAULT_VARIANT),
        config.effects, config.model,
    )  # fmt: skip
    description = f"{config.model}" if config.model else "the nominal twin"
    if config.effects:
        description += f" with --effects={config.effects}"
    settings = GapSettings(margin=config.margin, max_terms=config.max_terms, block_s=config.block_s,
                           bootstrap=config.bootstrap, seed=config.seed, candidates=candidates)  # fmt: skip
    result = analyse(data, model, settings, timestep=config.timestep, progress=config.progress,
                     start_description=description, workers=config.workers)  # fmt: skip
    return result, write_outputs(result, paths)


def summary(contract: dict, paths: dict[str, Path]) -> str:
    """What a user reads in the terminal: the noise check, the named effects, the test gap, where the files are."""
    lines = [f"Noise check: {contract['noise_check']['message']}."]
    delay = contract["delay"]
    lines.append(f"Delay beyond the model's: {delay['delay_s'] * 1000:.1f} ms "
                 f"(95 % {delay['interval_95_s'][0] * 1000:.1f} … {delay['interval_95_s'][1] * 1000:.1f} ms)")  # fmt: skip
    if contract["effects"]:
        for effect in contract["effects"]:
            params = ", ".join(f"{name.split('.', 1)[1]} = {p['value']:.4g} {p['unit']} "
                               f"[{p['interval_95'][0]:.4g} … {p['interval_95'][1]:.4g}]" if p["interval_95"] else
                               f"{name.split('.', 1)[1]} = {p['value']:.4g} {p['unit']}"
                               for name, p in effect["params"].items())  # fmt: skip
            lines.append(f"Named: {effect['label']} ({effect['action']}): {params}; validation gain "
                         f"{effect['validation_gain']:.1%} in {', '.join(effect['channels'])}")  # fmt: skip
    else:
        lines.append("Named: nothing.")
    lines.append(f"Unexplained: {contract['unexplained']['description']}")
    gap = contract["gap"]
    cells = [f"{c} {gap['before'][c]['nrmse']:.3g} → {gap['after'][c]['nrmse']:.3g}"
             for c in gap.get("before", {}) if gap["before"][c]["nrmse"] is not None and gap["after"][c]["nrmse"] is not None]  # fmt: skip
    lines.append("Test NRMSE before → after: " + ", ".join(cells))
    if contract["not_testable"]:
        lines.append("Not testable: " + ", ".join(n["name"] for n in contract["not_testable"]) + " (reasons in the report)")
    lines.append("")
    lines += [f"{key:>7}: {path}" for key, path in paths.items()]
    return "\n".join(lines)
