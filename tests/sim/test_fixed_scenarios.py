"""Speed work must not change the numbers: three short fixed scenarios, pinned to what main produced.

The reference arrays in `data/fixed_scenarios.npz` were produced by the servo model and twin of commit
42b3524 (main at 9e18fac plus the Present_Load sign and the 12 V parameters, before the speed-ups of the
servo bank, the coupling and the sensor sampling), by running this module as a script. This is a regression guard, not a validation of the physics: it says an
implementation change left every output where it was (to float rounding, and to one register LSB where a
reading sits on a rounding edge). A deliberate physics change (a parameter, an effect's law) changes these
numbers too; then regenerate the file with the new physics and say so in the commit:

    python tests/sim/test_fixed_scenarios.py      # rewrites tests/sim/data/fixed_scenarios.npz

1. `driven_twin`: one twin, the default variant, the default motion mix through the twin arm driver at
   30 Hz in lock-step (what `sim-record` does): LeRobot-unit telemetry, joint angles, temperatures.
2. `batch_twin`: three arms on one MuJoCo model (12 V variant), each with its own 30 Hz goals, with the
   payload and the effects that are off by default switched on (latency, backlash, thermal friction,
   sensor bias, ambient drift, controller gain): every telemetry register of every servo each tick.
3. `bank_alone`: the servo bank without a rigid body, joints moved along a prescribed path, servos
   stalled into the current limit until the over-current, overload and overheat protections act, one
   released (torque off) and one shorted (Torque_Enable 2) half-way: every output of every step.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from lerobot_tear.control.clock import LockstepClock
from lerobot_tear.drivers.twin import TwinArmDriver, lerobot_configuration
from lerobot_tear.servo.model import OperatingConditions, ServoBank, ServoModel
from lerobot_tear.sim.scenarios import MixScenario
from lerobot_tear.sim.scenarios.script import Script
from lerobot_tear.sim.twin import So101Twin, TwinConfig
from lerobot_tear.so101 import JOINTS

REFERENCE = Path(__file__).parent / "data" / "fixed_scenarios.npz"
CONTROL_DT = 1.0 / 30
OFF_BY_DEFAULT = (
    "payload:mass_kg=0.5,lever_m=0.15,latency:delay_s=0.03,backlash,thermal_friction,"
    "sensor_bias:position_deg=0.4,current_a=0.02,temperature_c=1.5,ambient_drift:rate_k_per_h=20,"
    "controller_gain:p_scale=1.2"
)
"""The batch scenario's effects on top of the 12 V variant's nominal set (the fastest-drifting room
allowed)."""


def driven_twin(seconds: float = 3.0) -> dict[str, np.ndarray]:
    twin = So101Twin(TwinConfig(seed=3))
    scenario = MixScenario()
    scenario.configure(twin.effects)
    driver = TwinArmDriver(twin)
    clock = LockstepClock(twin, CONTROL_DT)
    clock.start()
    driver.connect()
    script = Script(scenario, twin, np.random.default_rng(0))
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("telemetry", "q", "case_c", "winding_c", "current_a")}
    for _ in range(round(seconds / CONTROL_DT)):
        clock.tick()
        record = driver.read()
        rows["telemetry"].append(np.concatenate([record.position, record.velocity, record.load, record.current,
                                                 record.voltage, record.temperature]))  # fmt: skip
        rows["q"].append(twin.joint_positions())
        rows["case_c"].append(twin.servos.case_c[0].copy())
        rows["winding_c"].append(twin.servos.winding_c[0].copy())
        rows["current_a"].append(twin.servos.motor_current_a[0].copy())
        driver.write_goal(driver.goal_for(script.command(record.timestamp)))
    return {f"driven_twin.{k}": np.array(v) for k, v in rows.items()}


def batch_twin(seconds: float = 2.0, n_envs: int = 3) -> dict[str, np.ndarray]:
    twin = So101Twin(TwinConfig(variant="sts3215_c018", effects=OFF_BY_DEFAULT, seed=5), n_envs=n_envs)
    bank = twin.servos
    for env in range(n_envs):
        for joint, registers in zip(JOINTS, bank.tables_of(env)):
            registers.set_many(lerobot_configuration(joint))
            registers.set("Torque_Enable", 1)
    rng = np.random.default_rng(7)
    amplitude = rng.uniform(100, 400, size=bank.shape)
    frequency = rng.uniform(0.3, 1.5, size=bank.shape)
    centre = np.array([2048, 1500, 2400, 2048, 2048, 2300])
    steps = round(CONTROL_DT / twin.dt)
    rows: dict[str, list[np.ndarray]] = {"registers": [], "q": [], "case_c": [], "v_bus": []}
    for tick in range(round(seconds / CONTROL_DT)):
        telemetry = bank.telemetry()
        rows["registers"].append(np.stack(list(telemetry.values())))
        rows["q"].append(np.stack([twin.joint_positions(env) for env in range(n_envs)]))
        rows["case_c"].append(bank.case_c.copy())
        rows["v_bus"].append(np.broadcast_to(bank.v_bus, (n_envs, 1)).copy())
        bank.write_goals(np.rint(centre + amplitude * np.sin(2 * np.pi * frequency * tick * CONTROL_DT)))
        twin.step(steps)
    return {f"batch_twin.{k}": np.array(v) for k, v in rows.items()}


def bank_alone(steps: int = 400, dt: float = 0.002) -> dict[str, np.ndarray]:
    model = ServoModel("sts3215_c001", "supply_sag:r_ohm=0.6,latency:delay_s=0.01")
    bank = ServoBank(model, n_envs=2, conditions=OperatingConditions(supply_v=[5.0, 6.0], ambient_c=[22.0, 30.0]), seed=11)
    for registers in bank.registers:  # protections that act within the run: current, overload, heat
        registers.set_many({"Protection_Current": 120, "Over_Current_Protection_Time": 10, "Protection_Time": 30,
                            "Overload_Torque": 40})  # fmt: skip
        registers.write(40, b"\x01")
    bank.registers[6 + 5].set("Max_Temperature_Limit", 35)
    goals = np.array([[2048 + 900, 2048 - 700, 2048 + 40, 2048 - 5, 3000, 1000],
                      [2048 - 900, 2048 + 300, 2048 + 10, 2048, 1500, 2600]])  # fmt: skip
    bank.write_goals(goals)
    time = np.arange(steps) * dt
    path = 0.3 * np.sin(2 * np.pi * 0.8 * time)[:, None, None] * np.linspace(-1.0, 1.0, 6)
    speed = 0.3 * 2 * np.pi * 0.8 * np.cos(2 * np.pi * 0.8 * time)[:, None, None] * np.linspace(-1.0, 1.0, 6)
    load = np.broadcast_to(np.linspace(-0.5, 0.5, 6), bank.shape)
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("drive", "state", "registers")}
    for k in range(steps):
        if k == steps // 2:
            bank.registers[1].set("Torque_Enable", 0)
            bank.registers[6 + 2].set("Torque_Enable", 2)
        q = np.broadcast_to(path[k], bank.shape).copy()
        qd = np.broadcast_to(speed[k], bank.shape).copy()
        drive = bank.step(dt, q, qd, load.copy())
        rows["drive"].append(np.stack([np.broadcast_to(x, bank.shape) for x in (
            drive.torque_nm, drive.friction_nm, drive.damping_nm_s_per_rad, drive.torque_slope_nm_s_per_rad)]))  # fmt: skip
        rows["state"].append(np.stack([bank.duty, bank.motor_current_a, bank.sensed_current_a, bank.winding_c,
                                       bank.case_c, np.broadcast_to(bank.v_bus, bank.shape)]))  # fmt: skip
        if k % 20 == 0:
            rows["registers"].append(np.stack(list(bank.telemetry().values())))
    return {f"bank_alone.{k}": np.array(v) for k, v in rows.items()}


SCENARIOS = (driven_twin, batch_twin, bank_alone)


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    with np.load(REFERENCE) as stored:
        return dict(stored)


@pytest.mark.parametrize("scenario", SCENARIOS, ids=lambda s: s.__name__)
def test_the_scenario_reproduces_mains_numbers(scenario, reference: dict[str, np.ndarray]) -> None:
    for name, values in scenario().items():
        expected = reference[name]
        assert values.shape == expected.shape, name
        if name.endswith("registers"):
            differ = values != expected
            assert np.abs(values - expected).max(initial=0) <= 1, f"{name}: a register moved by more than one LSB"
            assert differ.mean() < 0.002, f"{name}: {differ.sum()} of {differ.size} registers differ by one LSB"
        else:
            np.testing.assert_allclose(values, expected, rtol=1e-7, atol=1e-9, err_msg=name)


if __name__ == "__main__":
    arrays: dict[str, np.ndarray] = {}
    for make in SCENARIOS:
        arrays |= make()
    REFERENCE.parent.mkdir(exist_ok=True)
    np.savez_compressed(REFERENCE, **arrays)
    print(f"wrote {REFERENCE} ({', '.join(f'{k} {v.shape}' for k, v in arrays.items())})", file=sys.stderr)
