"""Benchmark of the twin and the servo model: simulation speed, batches, replay, and what a bus tick costs.

    python benchmarks/bench_twin.py                        # ~10 minutes; prints a Markdown report
    python benchmarks/bench_twin.py --sim-seconds=30 --ticks=300 --replay-hours=0.25
    python benchmarks/bench_twin.py --baseline=none        # skip the baseline implementation
    python benchmarks/bench_twin.py --before=9e18fac       # also the batched model before the speed work

Speeds are ratios against a baseline in the same run (each implementation first drives a throwaway twin the
same way, so numba's one-time compile or cache load is not timed): the servo model as it was at `--baseline` (default the
last commit of the scalar, per-servo implementation), exported from git into a temporary folder and run in a
subprocess on the same scenario. `--before` adds a second reference (e.g. the batched model before a speed
change), measured the same way for the single twin and the batch.

1. Real-time factor of one twin with the full servo model at a 30 Hz control rate, pinned to one core,
   driving the default motion mix through the twin arm driver (lock-step), against the baseline and MuJoCo
   alone stepping the same scene.
2. A batch of 16 twins on one core, every one driven at 30 Hz with its own goals (`write_goals`, `telemetry`):
   aggregate real-time factor, against 16 baseline twins stepped one after another.
3. Replay of one hour of 30 Hz six-joint telemetry (a recorded mix session tiled to an hour): teacher-forced
   (electrical, supply, thermal channels; one core) and free-running (60 s segments as one batch per
   process, both cores). The baseline can only simulate the hour afresh: its time is extrapolated from (1).
4. Wire bytes and bus transactions per control tick for reading positions and telemetry over the emulated
   bus, three ways: this project's one SYNC_READ of registers 56-70, LeRobot's sync_read of each register
   separately, and the TeAR reference reader's one READ per register per servo.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BASELINE = "e62a79a"
"""The last commit of the scalar servo model (one Python loop per servo, a fixed EffectSet)."""
CONTROL_HZ = 30
TELEMETRY_REGISTERS = ("Present_Position", "Present_Velocity", "Present_Load", "Present_Voltage",
                       "Present_Temperature", "Present_Current")  # fmt: skip
REFERENCE_READER_REGISTERS = ((62, 1), (63, 1), (69, 2))
"""The TeAR reference's SO-101 reader: voltage, temperature, current, one READ each, per servo."""

SINGLE_TWIN = """
import json, sys, time, numpy as np, os
os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
from lerobot_tear.drivers.twin import TwinArmDriver
from lerobot_tear.sim.scenarios import MixScenario
from lerobot_tear.sim.scenarios.script import Script
from lerobot_tear.sim.twin import So101Twin, TwinConfig

def drive(seconds):
    twin = So101Twin(TwinConfig())
    scenario = MixScenario()
    scenario.configure(twin.effects)
    if sys.argv[2] == "python":  # this implementation's Python step (the compiled step switched off)
        twin.servos.compiled = False
        twin.servos.refresh()
    try:  # the baseline's driver steps the twin inside read()
        driver = TwinArmDriver(twin, control_dt=1.0 / 30)
        tick = lambda: None
    except TypeError:  # today the control loop's clock does
        from lerobot_tear.control.clock import LockstepClock
        driver = TwinArmDriver(twin)
        clock = LockstepClock(twin, 1.0 / 30)
        clock.start()
        tick = clock.tick
    driver.connect()
    script = Script(scenario, twin, np.random.default_rng(0))
    start = time.process_time()
    for _ in range(round(seconds * 30)):
        tick()
        record = driver.read()
        driver.write_goal(driver.goal_for(script.command(record.timestamp)))
    return twin, time.process_time() - start

drive(1.0)  # warms up: numba's one-time compile or cache load is not timed
twin, wall = drive(float(sys.argv[1]))
print(json.dumps({"factor": twin.time / wall, "us_per_step": wall / (twin.time / twin.dt) * 1e6}))
"""


def run_single(code_root: Path, seconds: float, step: str = "default") -> dict[str, float]:
    """One twin at 30 Hz on one core, in a subprocess importing `lerobot_tear` from `code_root` (`step="python"`:
    with the servo bank's compiled step switched off). `-P`: without it `python -c` puts the working directory
    first on the path, and run from the repository root every implementation would import this checkout."""
    env = {**os.environ, "PYTHONPATH": str(code_root), "MUJOCO_GL": "egl"}
    args = [sys.executable, "-P", "-c", SINGLE_TWIN, str(seconds), step]
    out = subprocess.run(args, env=env, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


BATCH = """
import json, os, sys
os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
sys.path.insert(0, sys.argv[3])
from bench_twin import batch_factor
print(json.dumps(batch_factor(int(sys.argv[1]), float(sys.argv[2]), python_step=sys.argv[4] == "python")))
"""


def run_batch(code_root: Path, n_envs: int, seconds: float, step: str = "default") -> dict[str, float]:
    """`batch_factor` on one core, in a subprocess importing `lerobot_tear` from `code_root`."""
    env = {**os.environ, "PYTHONPATH": str(code_root), "MUJOCO_GL": "egl"}
    args = [sys.executable, "-P", "-c", BATCH, str(n_envs), str(seconds), str(Path(__file__).parent), step]
    out = subprocess.run(args, env=env, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def export_baseline(commit: str, folder: Path) -> Path:
    """The package as it was at `commit`, exported with `git archive` (the worktree is not touched)."""
    archive = folder / f"{commit}.tar"
    subprocess.run(["git", "-C", str(REPO), "archive", "--format=tar", "-o", str(archive), commit], check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(folder / commit, filter="data")
    return folder / commit


def mujoco_alone(seconds: float) -> float:
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(REPO / "sim_assets/so101/scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home"))
    steps = round(seconds / model.opt.timestep)
    start = time.process_time()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return seconds / (time.process_time() - start)


def batch_factor(n_envs: int, seconds: float, *, python_step: bool = False) -> dict[str, float]:
    """`n_envs` twins stepped together at 30 Hz, each with its own goals and telemetry every tick
    (`python_step`: with the servo bank's compiled step switched off)."""
    from lerobot_tear.drivers.twin import lerobot_configuration
    from lerobot_tear.sim.scenarios import MixScenario
    from lerobot_tear.sim.twin import So101Twin, TwinConfig
    from lerobot_tear.so101 import JOINTS

    def drive(seconds: float) -> tuple[So101Twin, float]:
        twin = So101Twin(TwinConfig(), n_envs=n_envs)
        MixScenario().configure(twin.effects)
        bank = twin.servos
        if python_step:
            bank.compiled = False
            bank.refresh()
        for env in range(n_envs):
            for joint, registers in zip(JOINTS, bank.tables_of(env)):
                registers.set_many(lerobot_configuration(joint))
                registers.set("Torque_Enable", 1)
        rng = np.random.default_rng(0)
        amplitude = rng.uniform(100, 300, size=(n_envs, 6))
        frequency = rng.uniform(0.1, 0.6, size=(n_envs, 6))
        centre = np.array([2048, 1700, 2400, 2048, 2048, 2300])
        steps_per_tick = round(1 / CONTROL_HZ / twin.dt)
        start = time.process_time()
        for tick in range(round(seconds * CONTROL_HZ)):
            bank.telemetry()
            t = tick / CONTROL_HZ
            bank.write_goals(np.rint(centre + amplitude * np.sin(2 * np.pi * frequency * t)))
            twin.step(steps_per_tick)
        return twin, time.process_time() - start

    drive(0.5)  # warms up: numba's one-time compile or cache load is not timed
    twin, wall = drive(seconds)
    return {"aggregate_factor": n_envs * twin.time / wall, "us_per_env_step": wall / (n_envs * twin.time / twin.dt) * 1e6}


def hour_log(folder: Path, hours: float) -> Path:
    """A recorded two-minute mix session, tiled to `hours` of one continuous 30 Hz episode."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from lerobot_tear.sim.session import SessionConfig, record_session

    short = record_session(SessionConfig(duration=120, seed=1, out=folder / "short.parquet"), progress=False)
    table = pq.read_table(short)
    frame = table.to_pandas()
    copies = max(1, round(hours * 3600 / 120))
    period = 1 / CONTROL_HZ
    tiled = pd.concat([frame] * copies, ignore_index=True)
    tiled["timestamp"] = np.arange(len(tiled)) * period
    tiled["episode_index"] = 0
    tiled["frame_index"] = np.arange(len(tiled))
    out = folder / "hour.parquet"
    pq.write_table(pa.Table.from_pandas(tiled, schema=table.schema, preserve_index=False), out)
    return out


def replay_times(log_path: Path) -> dict[str, float]:
    from lerobot_tear.servo.model import ServoModel
    from lerobot_tear.servo.replay import teacher_forced
    from lerobot_tear.sim.replay import free_running
    from lerobot_tear.telemetry.log import read_telemetry_log

    log = read_telemetry_log(log_path)
    model = ServoModel("sts3215_c001")
    start = time.perf_counter()
    teacher_forced(log, model)
    forced = time.perf_counter() - start
    start = time.perf_counter()
    free_running(log, segment_s=60.0, workers=2)
    free = time.perf_counter() - start
    return {"rows": len(log), "hours": len(log) / CONTROL_HZ / 3600, "teacher_forced_s": forced, "free_running_s": free}


def bus_costs(ticks: int) -> list[dict[str, float]]:
    from lerobot_tear.bus.emulator import FeetechBusEmulator
    from lerobot_tear.drivers.feetech import FeetechArmDriver
    from lerobot_tear.drivers.twin import TWIN_ROBOT_ID, read_calibration, write_calibration
    from lerobot_tear.paths import CALIBRATION
    from lerobot_tear.sim.runner import RealTimeRunner
    from lerobot_tear.sim.twin import So101Twin, TwinConfig

    twin = So101Twin(TwinConfig())
    write_calibration(twin, read_calibration(CALIBRATION / f"{TWIN_ROBOT_ID}.json"))
    rows = []
    with TemporaryDirectory() as folder, RealTimeRunner(twin), FeetechBusEmulator(twin.devices, link=Path(folder) / "so101") as bus:
        driver = FeetechArmDriver(str(Path(folder) / "so101"), TWIN_ROBOT_ID, CALIBRATION)
        driver.connect()
        lerobot_bus = driver.bus
        ids = [m.id for m in lerobot_bus.motors.values()]

        def one_sync_read() -> None:
            driver.read()

        def lerobot_per_register() -> None:
            for name in TELEMETRY_REGISTERS:
                lerobot_bus.sync_read(name, normalize=False, num_retry=2)

        def reference_reads() -> None:
            lerobot_bus.sync_read("Present_Position", num_retry=2)  # positions, as any policy needs
            handler, port = lerobot_bus.packet_handler, lerobot_bus.port_handler
            for motor_id in ids:
                for address, size in REFERENCE_READER_REGISTERS:
                    (handler.read1ByteTxRx if size == 1 else handler.read2ByteTxRx)(port, motor_id, address)

        for label, read in (
            ("one SYNC_READ of registers 56-70 (this project)", one_sync_read),
            ("LeRobot sync_read per register (6 registers)", lerobot_per_register),
            ("TeAR reference: positions + one READ per register per servo", reference_reads),
        ):
            bus.reset_stats()
            durations = []
            for _ in range(ticks):
                start = time.perf_counter()
                read()
                durations.append(time.perf_counter() - start)
            stats = bus.stats
            rows.append(
                {
                    "label": label,
                    "transactions": stats.packets / ticks,
                    "bytes": (stats.bytes_in + stats.bytes_out) / ticks,
                    "median_ms": statistics.median(durations) * 1e3,
                    "wire_ms_1mbaud": (stats.bytes_in + stats.bytes_out) / ticks * 10e-3,
                }
            )
        driver.disconnect()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sim-seconds", type=float, default=60.0)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--ticks", type=int, default=300)
    parser.add_argument("--replay-hours", type=float, default=1.0)
    parser.add_argument("--baseline", default=BASELINE, help="git commit of the baseline implementation, or 'none'")
    parser.add_argument("--before", default=None, help="git commit of a second reference (single twin and batch)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each measurement, interleaved; the fastest is kept")
    parser.add_argument("--skip", default="", help="parts to leave out, comma-separated: replay, bus")
    args = parser.parse_args()
    skip = {part.strip() for part in args.skip.split(",") if part.strip()}
    print(f"Machine load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (figures are provisional "
          "unless the machine was otherwise idle)\n")

    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        # Every measurement is repeated `--repeat` times, the implementations interleaved, and the fastest run of
        # each kept: on a shared machine the least disturbed run is the closest to the implementation's own cost.
        runs: dict[str, list[dict[str, float]]] = {}

        def measure(name: str, run: Callable[[], dict[str, float]]) -> None:
            runs.setdefault(name, []).append(run())

        baseline_root = export_baseline(args.baseline, folder) if args.baseline != "none" else None
        before_root = export_baseline(args.before, folder) if args.before else None
        quarter = args.sim_seconds / 4
        for _ in range(args.repeat):
            if baseline_root:
                measure("baseline", lambda: run_single(baseline_root, args.sim_seconds))
            if before_root:
                measure("before", lambda: run_single(before_root, args.sim_seconds))
                measure("before_batch", lambda: run_batch(before_root, args.batch, quarter))
            measure("single", lambda: run_single(REPO, args.sim_seconds))
            measure("batch", lambda: run_batch(REPO, args.batch, quarter))
            measure("python_single", lambda: run_single(REPO, args.sim_seconds, "python"))
            measure("python_batch", lambda: run_batch(REPO, args.batch, quarter, "python"))
        best = {name: max(results, key=lambda r: r.get("factor", r.get("aggregate_factor"))) for name, results in runs.items()}
        baseline, before, before_batch = best.get("baseline"), best.get("before"), best.get("before_batch")
        single, batch, python_single, python_batch = best["single"], best["batch"], best["python_single"], best["python_batch"]
        all_cores = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(all_cores)})  # one core for the in-process measurement
        alone = mujoco_alone(args.sim_seconds)
        os.sched_setaffinity(0, all_cores)

        print(f"## Twin speed (one core, {CONTROL_HZ} Hz control, default mix, {args.sim_seconds:.0f} simulated s)\n")
        print("| what | × real time | µs per 2 ms physics step | vs baseline |")
        print("|---|---:|---:|---:|")
        print(f"| twin: MuJoCo + six STS3215 models + arm driver | {single['factor']:.1f} | {single['us_per_step']:.0f} | "
              f"{single['factor'] / baseline['factor']:.2f}× |" if baseline else
              f"| twin: MuJoCo + six STS3215 models + arm driver | {single['factor']:.1f} | {single['us_per_step']:.0f} | – |")  # fmt: skip
        if baseline:
            print(f"| baseline ({args.baseline}): scalar per-servo model | {baseline['factor']:.1f} | {baseline['us_per_step']:.0f} | 1.00× |")
        print(f"| this implementation with the Python step (`compiled = False`) | {python_single['factor']:.1f} | "
              f"{python_single['us_per_step']:.0f} | compiled {single['factor'] / python_single['factor']:.2f}× faster |")
        if before:
            print(f"| before ({args.before}) | {before['factor']:.1f} | {before['us_per_step']:.0f} | "
                  f"this one {single['factor'] / before['factor']:.2f}× faster |")
        print(f"| MuJoCo alone, same scene, no servo model | {alone:.1f} | {1e6 * 0.002 / alone:.0f} | – |")
        print()
        print(f"## Batch of {args.batch} twins (one core, each driven at {CONTROL_HZ} Hz with its own goals)\n")
        print("| what | aggregate × real time | µs per environment step | vs baseline |")
        print("|---|---:|---:|---:|")
        ratio = f"{batch['aggregate_factor'] / baseline['factor']:.2f}×" if baseline else "–"
        print(f"| {args.batch} environments on one MjModel, one servo bank | {batch['aggregate_factor']:.1f} | "
              f"{batch['us_per_env_step']:.0f} | {ratio} |")
        if baseline:
            print(f"| baseline: {args.batch} single twins one after another | {baseline['factor']:.1f} | {baseline['us_per_step']:.0f} | 1.00× |")
        print(f"| the same with the Python step (`compiled = False`) | {python_batch['aggregate_factor']:.1f} | "
              f"{python_batch['us_per_env_step']:.0f} | compiled {batch['aggregate_factor'] / python_batch['aggregate_factor']:.2f}× faster |")
        if before_batch:
            print(f"| before ({args.before}): {args.batch} environments | {before_batch['aggregate_factor']:.1f} | "
                  f"{before_batch['us_per_env_step']:.0f} | this one {batch['aggregate_factor'] / before_batch['aggregate_factor']:.2f}× faster |")
        print()

        if "replay" in skip:
            return
        replay = replay_times(hour_log(folder, args.replay_hours))
        hour_s = replay["hours"] * 3600
        print(f"## Replay of {replay['hours']:.2f} h of {CONTROL_HZ} Hz six-joint telemetry ({replay['rows']} rows)\n")
        print("| what | seconds | target |")
        print("|---|---:|---:|")
        print(f"| teacher-forced: electrical + supply + thermal (one process) | {replay['teacher_forced_s']:.2f} | < 1 s per hour |")
        print(f"| free-running: 60 s segments, one batch per process, 2 processes | {replay['free_running_s']:.1f} | < 120 s per hour |")
        if baseline:
            print(f"| baseline: simulate the hour once with one scalar twin (extrapolated) | {hour_s / baseline['factor']:.0f} | – |")
        print()

    if "bus" in skip:
        return
    print(f"## Bus cost per control tick (positions + telemetry of 6 servos, {args.ticks} ticks)\n")
    print("| read | transactions | wire bytes | wire time at 1 Mbaud [ms] | host time on the pty [ms, median] |")
    print("|---|---:|---:|---:|---:|")
    for row in bus_costs(args.ticks):
        print(
            f"| {row['label']} | {row['transactions']:.0f} | {row['bytes']:.0f} | "
            f"{row['wire_ms_1mbaud']:.2f} | {row['median_ms']:.2f} |"
        )


if __name__ == "__main__":
    main()
