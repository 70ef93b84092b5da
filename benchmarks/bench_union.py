"""Benchmark a wave of the model-gap workflow's candidates: K models replayed in turn against one batch of their union.

    python benchmarks/bench_union.py [--seconds 120] [--out outputs/bench_union]

Records (once, cached in --out) a `--seconds` identification session with the nominal twin and replays it
free-running, in this process (`--workers=1`, the CLI's default), through the models of a selection round's
validation wave (the current model, a supply sag added, copper and torque-constant coefficients refitted, a
sensor offset added, a latency added): first each model as its own batch, one after another (the workflow
before the union), then all of them as environments of one batch of their union (`Replayer.free_runs`). Both
predict the same numbers to the bit (checked here and in tests/gap/test_replay_union.py); the table gives
wall times and the union's speed-up over the models in turn, measured in the same run.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from lerobot_tear.cli.main import main
from lerobot_tear.gap.data import prepare, read_sources
from lerobot_tear.gap.replay import Replayer
from lerobot_tear.gap.split import Block
from lerobot_tear.servo.model import ServoModel

WAVE = ("", "supply_sag:r_ohm=0.3", "copper_tempco:alpha_per_k=0.005", "kt_derating:beta_per_k=-0.002",
        "+sensor_bias,sensor_bias:voltage_v=-0.2", "+latency,latency:delay_s=0.03")  # fmt: skip


def main_(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--out", type=Path, default=Path("outputs/bench_union"))
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / f"identify_{args.seconds:g}s.parquet"
    if not log.exists():
        argv = ["sim-record", "--scenario.type=identify", f"--duration={args.seconds:g}", "--seed=0", f"--out={log}"]
        assert main(argv) == 0, "sim-record failed"
    data = prepare(read_sources([str(log)]), supply_v=5.0, ambient_c=25.0)
    replayer = Replayer(data)
    block = [Block(0, 0, 0, len(data.log), "val")]
    models = [ServoModel("sts3215_c001", spec) for spec in WAVE]
    replayer.free_run(models[0], block)  # warm-up: imports, the position tables, the compiled step
    started = time.perf_counter()
    in_turn = [replayer.free_run(model, block) for model in models]
    turn_s = time.perf_counter() - started
    started = time.perf_counter()
    union = replayer.free_runs([(model, block) for model in models])
    union_s = time.perf_counter() - started
    for alone, together in zip(in_turn, union):
        for channel, values in alone.channels.items():
            assert np.array_equal(values, together.channels[channel], equal_nan=True), channel
    print(f"{len(models)} models x one {args.seconds:g} s block, free-running, one process; predictions bitwise equal")
    print("| replay | wall [s] | speed-up |")
    print("|---|---:|---:|")
    print(f"| each model its own batch, in turn (baseline) | {turn_s:.1f} | 1.00 |")
    print(f"| one batch of their union | {union_s:.1f} | {turn_s / union_s:.2f} |")


if __name__ == "__main__":
    main_()
