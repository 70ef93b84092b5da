"""Benchmark the model-gap workflow: the full effect library on one hour of 30 Hz six-joint telemetry.

    python benchmarks/bench_gap.py [--minutes 60] [--record-minutes 10] [--baseline-s 75] [--out outputs/bench_gap]
                                   [--workers 1]

Records (once, cached in --out) a simulated identification session of `--record-minutes` with the nominal twin
and lays `--minutes / --record-minutes` episodes of it end to end, each with its own seed's sensor noise redrawn
on the readings, so the hour costs one short recording (recording the hour itself took the twin over 25 min
on the loaded 2-core machine); the analysis's cost depends on the rows and episodes it reads, not on how they
were made. It strips the metadata and times `lerobot-tear gap` on it against `--effects=-supply_sag` (so one
effect is to be found), every registered effect a candidate, three selection rounds, 1000 bootstrap draws:
what a user runs. The baseline, timed in the same run on the same machine, is the same analysis of the log's first
`--baseline-s` seconds (the CI acceptance session's length). Reports a Markdown table: wall time, simulated
seconds of free-running replay, the ratio to the baseline and the target (under 2 minutes for an hour).
The analysis caps the blocks it replays (validation 12, test 20, fit 4) and subsamples teacher-forced fits to
20,000 rows, so its cost grows far slower than the data. `--workers 2` is `lerobot-tear gap --workers=2`: the
free-running replays in two processes (one batch's environments split between them: one model's blocks, or a
round's shortlisted models as one batch of their union); the table says how many the figures used.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from lerobot_tear.cli.import_log import write_log
from lerobot_tear.cli.main import main
from lerobot_tear.gap.data import LSB, strip_metadata
from lerobot_tear.telemetry.log import TelemetryLog, read_telemetry_log

TARGET_S = 120.0
"""Issue "model-gap workflow": the full library on one hour of telemetry in under 2 minutes."""
NOISE_LSB = {channel: LSB[channel] for channel in ("load", "current", "voltage")}
"""Readings whose noise each copied episode redraws, one register count (Present_Load 0.1 %, Present_Current 6.5 mA,
Present_Voltage 0.1 V): the episodes are not identical, as no two recordings are."""
ANALYSIS = ("--effects=-supply_sag", "--supply_v=5", "--ambient_c=25", "--progress=false", "--overwrite=true")


def recorded(out: Path, minutes: float, record_minutes: float) -> Path:
    """The stripped `minutes` of telemetry: episodes of one `record_minutes` session, recorded on first use."""
    stripped = out / f"identify_{minutes:g}min_of_{record_minutes:g}.stripped.parquet"
    if not stripped.exists():
        raw = out / f"identify_{record_minutes:g}min.parquet"
        if not raw.exists():
            argv = ["sim-record", "--scenario.type=identify", f"--duration={record_minutes * 60:g}", "--seed=0",
                    f"--out={raw}", "--overwrite=true"]  # fmt: skip
            assert main(argv) == 0, "sim-record failed"
        write_log(strip_metadata(episodes_of(read_telemetry_log(raw), round(minutes / record_minutes))), stripped)
    return stripped


def episodes_of(log: TelemetryLog, count: int) -> TelemetryLog:
    """`count` episodes of `log`'s rows, each with the readings re-rounded after one LSB of fresh noise (seeded)."""
    frames = []
    for k in range(count):
        frame = log.frame.copy()
        rng = np.random.default_rng(k)
        for column in frame.columns:
            channel = column.rsplit(".", 1)[-1]
            if channel in NOISE_LSB and k:
                lsb = NOISE_LSB[channel]
                frame[column] = np.round((frame[column] + rng.normal(0.0, lsb, len(frame))) / lsb) * lsb
        frame["episode_index"] = k
        frames.append(frame)
    return replace(log, frame=pd.concat(frames, ignore_index=True))


def first_seconds(path: Path, seconds: float, out: Path) -> Path:
    log = read_telemetry_log(path)
    t, first = log.frame["timestamp"].to_numpy(), log.frame["episode_index"].to_numpy() == log.frame["episode_index"].iloc[0]
    head = out / f"{path.stem}.first{seconds:g}s.parquet"
    write_log(replace(log, frame=log.frame[first & (t - t[0] < seconds)].reset_index(drop=True)), head)
    return head


def timed(path: Path, out: Path, workers: int) -> dict:
    started = time.perf_counter()
    assert main(["gap", str(path), *ANALYSIS, f"--workers={workers}", f"--out={out}"]) == 0, f"gap failed on {path}"
    wall = time.perf_counter() - started
    result = json.loads((out / "gap.json").read_text())
    return {"wall_s": wall, "replay_s": result["cost"]["free_running_env_seconds"], "rows": result["data"]["rows"],
            "named": [e["label"] for e in result["effects"]], "candidates": len({c["label"] for c in result["candidates"]})}  # fmt: skip


def main_(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--record-minutes", type=float, default=10.0)
    parser.add_argument("--baseline-s", type=float, default=75.0)
    parser.add_argument("--out", type=Path, default=Path("outputs/bench_gap"))
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    session = recorded(args.out, args.minutes, args.record_minutes)
    baseline = timed(first_seconds(session, args.baseline_s, args.out), args.out / "baseline", args.workers)
    full = timed(session, args.out / "full", args.workers)
    print(f"{args.minutes:g} min = {round(args.minutes / args.record_minutes)} episodes of one {args.record_minutes:g} min "
          f"session; --workers={args.workers} for both analyses")
    print("| data | rows | candidates | named | wall [s] | replay [sim s] | wall / baseline |")
    print("|---|---|---|---|---|---|---|")
    for name, entry in ((f"first {args.baseline_s:g} s (baseline)", baseline), (f"{args.minutes:g} min", full)):
        print(f"| {name} | {entry['rows']} | {entry['candidates']} | {', '.join(entry['named']) or '—'} | "
              f"{entry['wall_s']:.0f} | {entry['replay_s']:.0f} | {entry['wall_s'] / baseline['wall_s']:.2f} |")  # fmt: skip
    if args.minutes == 60:
        verdict = "meets" if full["wall_s"] < TARGET_S else "misses"
        print(f"\nOne hour analysed in {full['wall_s']:.0f} s: {verdict} the target of {TARGET_S:.0f} s.")
    else:
        print(f"\nThe target ({TARGET_S:.0f} s) is for 60 min; this run analysed {args.minutes:g} min.")

if __name__ == "__main__":
    main_()
