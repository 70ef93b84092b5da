"""Check that coarser physics steps (and control rates) reproduce the twin's load-sweep hold closely enough.

    python scripts/compare_sweep_timestep.py                        # 800 g, 30 min, steps 2 / 10 / 20 ms at 5 Hz
    python scripts/compare_sweep_timestep.py --payload_kg=0.5 --runs=2:5,10:5,10:1   # step [ms]:control rate [Hz]

`tests/sim/test_twin_physics.py` holds the public SO-101 load sweep (Minko82/xlerobot-pro-data, A2/actuator_load)
for 30 simulated minutes per payload with a coarser physics step than the twin's default, to keep CI short. This
runs the same hold at each step and control rate and compares, against the default step, the servo model's own (unquantised) case
temperature of shoulder_lift and elbow_flex over the whole hold, and the mean Present_Load and Present_Current
of shoulder_lift over 10-300 s. The test's tolerances are 3 K on temperature and 0.03 duty: a coarser step is
admissible only if it moves the temperatures by well under the registers' 1 °C resolution (0.2 K here).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from lerobot_tear.control.clock import LockstepClock
from lerobot_tear.control.loop import ControlLoop
from lerobot_tear.control.sinks import TelemetryLogSink
from lerobot_tear.control.sources import ScenarioSource
from lerobot_tear.control.step import ControlStep
from lerobot_tear.control.tick import ControlTick
from lerobot_tear.drivers.twin import TwinArmDriver
from lerobot_tear.sim.scenarios import HoldScenario
from lerobot_tear.sim.session import SessionConfig
from lerobot_tear.sim.twin import So101Twin
from lerobot_tear.telemetry.log import LogMetadata, read_telemetry_log

JOINTS_COMPARED = {"shoulder_lift": 1, "elbow_flex": 2}


class CaseTemperatureSink:
    """Records the servo model's case temperature [°C] of every servo on each control tick."""

    def __init__(self, twin: So101Twin) -> None:
        self.twin = twin
        self.times: list[float] = []
        self.case_c: list[np.ndarray] = []

    def begin_episode(self, episode_index: int) -> None:
        pass

    def write(self, tick: ControlTick) -> None:
        self.times.append(tick.timestamp)
        self.case_c.append(self.twin.servos.case_c[0].copy())

    def end_episode(self, episode_index: int) -> None:
        pass

    def close(self) -> None:
        pass


def hold(payload_kg: float, step_s: float, fps: int, seconds: float, out: Path) -> tuple[np.ndarray, np.ndarray, Path]:
    """The test's sweep hold at physics step `step_s`, the servos updated every step (or at the twin's default
    interval, if longer); returns (times, case temperatures, log)."""
    config = SessionConfig(
        variant="sts3215_c018", supply_v=12.0, ambient_c=24.4, initial_temperature_c=33.0, duration=seconds, fps=fps,
        out=out, scenario=HoldScenario(pose="load_sweep", payload_kg=payload_kg, lever_m=0.186),
        timestep=step_s, servo_interval_s=max(step_s, SessionConfig.servo_interval_s),
    )  # fmt: skip
    model = config.servo_model()
    config.scenario.configure(model.effects)
    twin = So101Twin(config, servo_model=model)
    driver = TwinArmDriver(twin)
    temperatures = CaseTemperatureSink(twin)
    log = TelemetryLogSink(out, LogMetadata(ambient_temperature_c=config.ambient_c, servo_variant=model.variant.name))
    loop = ControlLoop(
        ControlStep(driver, sinks=[log, temperatures]),
        ScenarioSource(config.scenario, np.random.default_rng(config.seed)),
        LockstepClock(twin, 1.0 / config.fps),
    )
    with driver:
        loop.run(round(seconds * config.fps), progress=True, description=f"{step_s * 1000:g} ms step, {fps} Hz")
    return np.array(temperatures.times), np.array(temperatures.case_c), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--payload_kg", type=float, default=0.8)
    parser.add_argument("--seconds", type=float, default=1800.0)
    parser.add_argument(
        "--runs", default="2:5,10:5,20:5", help="physics step [ms]:control rate [Hz] of each run; the first is the reference"
    )
    args = parser.parse_args()
    settings = [(float(ms) / 1000, int(hz)) for ms, hz in (run.split(":") for run in args.runs.split(","))]
    with tempfile.TemporaryDirectory() as folder:
        runs = {
            (step, fps): hold(args.payload_kg, step, fps, args.seconds, Path(folder) / f"{step}_{fps}.parquet")
            for step, fps in settings
        }
        t_ref, case_ref, _ = runs[settings[0]]
        print(f"{args.payload_kg} kg, {args.seconds:.0f} s; reference: {settings[0][0] * 1000:g} ms step, {settings[0][1]} Hz")
        for (step, fps), (t, case, log) in runs.items():
            frame = read_telemetry_log(log)
            window = (frame.frame["timestamp"].to_numpy() > 10) & (frame.frame["timestamp"].to_numpy() < 300)
            load = frame.channel("load")[window, 1].mean()
            current = frame.channel("current")[window, 1].mean()
            cells = []
            for joint, k in JOINTS_COMPARED.items():
                deviation = np.abs(np.interp(t_ref, t, case[:, k]) - case_ref[:, k]).max()
                cells.append(f"{joint} max |ΔT_case| {deviation:.3f} K (final {case[-1, k]:.2f} °C)")
            print(f"  {step * 1000:>4g} ms, {fps} Hz: " + "; ".join(cells) + f"; shoulder_lift load {load:.4f}, current {current * 1000:.1f} mA")


if __name__ == "__main__":
    main()
