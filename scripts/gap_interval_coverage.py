"""How often the model-gap workflow's 95 % parameter intervals hold the truth, on simulated data where it is known.

For each case, the 75 s identification session of the acceptance tests (`tests/gap/conftest.py`) is recorded at
several seeds with an effect hidden, its metadata stripped, and analysed with only that effect as the candidate
(one round): whether the fitted parameter's interval holds the value the session was recorded with, and the
interval's half-width relative to the fitted value. The cases are those of `tests/gap/test_acceptance.py` and
`tests/gap/test_hidden_effect.py` with a parameter to fit (the supply sag, latency, controller gain, current offset,
Coulomb and viscous friction, backlash, gear efficiency).

    python scripts/gap_interval_coverage.py --seeds 3,4,5,6 --out outputs/coverage

Each analysis takes about 30–60 s on a quiet machine; sessions are recorded once into `--out` and reused.
"""

from __future__ import annotations

import argparse
import json
import logging
from dataclasses import dataclass
from pathlib import Path

from lerobot_tear.cli.import_log import write_log
from lerobot_tear.cli.main import main as lerobot_tear
from lerobot_tear.gap.analysis import GapSettings, analyse
from lerobot_tear.gap.data import prepare, read_sources, strip_metadata
from lerobot_tear.servo.calibrated import build_servo_model
from lerobot_tear.telemetry.log import read_telemetry_log

IDENTIFY = ("sim-record", "--scenario.type=identify", "--scenario.multisine_s=10", "--duration=75")


@dataclass(frozen=True)
class Case:
    name: str
    recorded_with: str
    """`--effects` of the recording ("" the nominal twin)."""
    analysed_from: str
    """`--effects` of the starting model."""
    effect: str
    parameter: str
    truth: float


CASES = (
    Case("supply_sag", "", "-supply_sag", "supply_sag", "supply_sag.r_ohm", 0.15),
    Case("latency", "+latency,latency:delay_s=0.06", "", "latency", "latency.delay_s", 0.06),
    Case("controller_gain", "+controller_gain,controller_gain:p_scale=0.5", "", "controller_gain",
         "controller_gain.p_scale", 0.5),
    Case("current_offset", "+sensor_bias,sensor_bias:current_a=0.03", "", "sensor_bias", "sensor_bias.current_a", 0.03),
    Case("coulomb_friction", "coulomb_friction:base_nm=0.15", "", "coulomb_friction", "coulomb_friction.base_nm", 0.15),
    Case("viscous_friction", "viscous_friction:b_nm_s_per_rad=0.059", "", "viscous_friction",
         "viscous_friction.b_nm_s_per_rad", 0.059),
    Case("backlash", "+backlash,backlash:gap_deg=1.5", "", "backlash", "backlash.gap_deg", 1.5),
    Case("gear_efficiency", "", "-gear_efficiency", "gear_efficiency", "gear_efficiency.motor_coeff", 0.4),
)


def record(case: Case, seed: int, folder: Path) -> Path:
    """The stripped session of `case` at `seed` (recorded once)."""
    stripped = folder / f"{case.name}_seed{seed}.parquet"
    if not stripped.exists():
        raw = folder / f"{case.name}_seed{seed}.raw.parquet"
        effects = [f"--effects={case.recorded_with}"] if case.recorded_with else []
        if lerobot_tear([*IDENTIFY, f"--seed={seed}", *effects, f"--out={raw}"]) != 0:
            raise RuntimeError(f"sim-record failed for {case.name} at seed {seed}")
        write_log(strip_metadata(read_telemetry_log(raw)), stripped)
        raw.unlink()
    return stripped


def measure(case: Case, path: Path) -> dict:
    """The fitted value and interval of `case.parameter` (from the validation of its candidate, named or not)."""
    data = prepare(read_sources([path]), supply_v=5, ambient_c=25)
    model = build_servo_model(data.conditions.variant, case.analysed_from, None)
    result = analyse(data, model, GapSettings(max_terms=1, bootstrap=20, candidates=(case.effect,)))
    for _, candidate, validation in result.validations:
        names = [entry.name for entry in candidate.vector(validation.model).entries]
        if case.parameter in names:
            k = names.index(case.parameter)
            value, (low, high) = float(validation.values[k]), map(float, validation.intervals[k])
            return {"value": value, "interval_95": [low, high], "named": validation.passed,
                    "covered": low <= case.truth <= high, "half_width_share": (high - low) / 2 / abs(value),
                    "n_eff": validation.fit.n_eff if validation.fit is not None else None}  # fmt: skip
    return {"value": None, "named": False, "covered": False}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="3,4,5,6", help="recording seeds, comma-separated")
    parser.add_argument("--cases", default=",".join(c.name for c in CASES), help="cases, comma-separated")
    parser.add_argument("--out", type=Path, default=Path("outputs/gap_coverage"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    logging.basicConfig(level=logging.WARNING)
    chosen = [c for c in CASES if c.name in args.cases.split(",")]
    rows = []
    with (args.out / "coverage.jsonl").open("a") as log:
        for seed in map(int, args.seeds.split(",")):
            for case in chosen:
                row = {"case": case.name, "seed": seed, "truth": case.truth, **measure(case, record(case, seed, args.out))}
                rows.append(row)
                print(json.dumps(row), file=log, flush=True)
                print(json.dumps(row), flush=True)
    print("\n| case | covered | mean half-width / value |\n|---|---|---|")
    for case in chosen:
        mine = [r for r in rows if r["case"] == case.name and r["value"] is not None]
        widths = [r["half_width_share"] for r in mine]
        print(f"| {case.name} | {sum(r['covered'] for r in mine)}/{len(mine)} | "
              f"{sum(widths) / len(widths):.1%} |" if mine else f"| {case.name} | 0/0 | — |")  # fmt: skip


if __name__ == "__main__":
    main()
