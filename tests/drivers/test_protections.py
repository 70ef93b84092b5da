"""The STS3215 protections on the twin, provoked and watched at the register level (the servos' control
tables) and through the bus (FeetechArmDriver and LeRobot's FeetechMotorsBus over the emulator).

Overheat: case temperature at Max_Temperature_Limit (70 °C) sets Status bit 0x04 and, with
Unloading_Condition bit 2 (default 44), cuts torque. Overload: demanded duty above Overload_Torque for
Protection_Time (2 s) sets bit 0x20 and limits the output to Protective_Torque (20 %) until torque is
re-enabled. Simulated time is advanced explicitly; nothing waits on the wall clock.
"""

from collections.abc import Iterator

import numpy as np
import pytest

from lerobot_tear.bus.emulator import FeetechBusEmulator
from lerobot_tear.drivers.feetech import FeetechArmDriver
from lerobot_tear.drivers.twin import TWIN_ROBOT_ID, TwinArmDriver
from lerobot_tear.servo.control_table import StatusBit
from lerobot_tear.sim.twin import So101Twin, TwinConfig
from lerobot_tear.so101 import JOINTS

from . import LockStepArm, advance, applied, calibrated_twin, connect, registers

HOT_C = 71.0  # one above Max_Temperature_Limit
COLD_C = 30.0
LIFT, ELBOW, GRIPPER = JOINTS.index("shoulder_lift"), JOINTS.index("elbow_flex"), JOINTS.index("gripper")
INTO_THE_TABLE = {"shoulder_lift": 100.0, "elbow_flex": 0.0}
"""From the folded home pose: swing the arm forward and down. It lands on the table near shoulder_lift 22°
and the shoulder keeps pushing at full duty (the goal is ~78° further)."""


def lock_step(temperature_c: float) -> LockStepArm:
    """A twin at `temperature_c` whose every read is a 0.1 s lock-step tick."""
    driver = TwinArmDriver(So101Twin(TwinConfig(initial_temperature_c=temperature_c)))
    driver.connect()
    return LockStepArm(driver, 0.1)


@pytest.fixture
def bus_arm(
    request, twin_calibration_dir, responsive_emulator
) -> Iterator[tuple[So101Twin, FeetechArmDriver]]:
    """A twin at `request.param` °C behind the emulator and a connected FeetechArmDriver. No physics step has
    run yet, so the protections have not acted before connect()."""
    twin = calibrated_twin(initial_temperature_c=request.param)
    with FeetechBusEmulator(twin.devices) as emulator:
        driver = FeetechArmDriver(emulator.port, TWIN_ROBOT_ID, twin_calibration_dir)
        connect(driver)
        yield twin, driver
        if driver.is_connected:
            driver.disconnect()


# --- overheat -------------------------------------------------------------------------------------------------


def test_a_servo_at_its_temperature_limit_reports_overheat_and_cuts_its_torque():
    cold, hot = lock_step(COLD_C), lock_step(HOT_C)
    start = {name: driver.read() for name, driver in (("cold", cold), ("hot", hot))}
    assert set(start["hot"].status) == {0}  # nothing sampled before the first firmware step
    for _ in range(10):  # one simulated second
        cold_record, hot_record = cold.read(), hot.read()
    assert set(registers(hot.twin, "Status").values()) == {StatusBit.OVERHEAT}
    assert set(registers(hot.twin, "Torque_Enable").values()) == {0}
    assert set(registers(hot.twin, "Present_Load").values()) == {0}
    assert hot.twin.servos.duty[0].tolist() == [0.0] * 6
    assert set(hot_record.status) == {StatusBit.OVERHEAT}
    assert hot_record.temperature == pytest.approx(np.full(6, HOT_C), abs=1.0)
    # Released, the folded forearm drops under gravity; the cold arm holds it, a few degrees down: the gears'
    # friction grows with the torque the motor transmits (BAM's directional efficiency, gear_efficiency), so
    # they hold nothing until the position loop's error builds that torque (phase 1's load-proportional band
    # held the forearm with no error; the cold elbow now settles ~3° below its start).
    assert hot_record.position[ELBOW] - start["hot"].position[ELBOW] > 5.0
    assert abs(cold_record.position[ELBOW] - start["cold"].position[ELBOW]) < 4.0
    assert set(registers(cold.twin, "Status").values()) == {0}
    assert set(registers(cold.twin, "Torque_Enable").values()) == {1}


def test_torque_enabled_again_on_a_hot_servo_is_cut_at_the_next_firmware_step():
    hot = lock_step(HOT_C)
    hot.read()
    hot.read()
    elbow = hot.twin.devices[ELBOW]
    elbow.write_value("Torque_Enable", 1)
    assert elbow.registers.get("Torque_Enable") == 1
    hot.twin.step()
    assert elbow.registers.get("Torque_Enable") == 0


@pytest.mark.parametrize("bus_arm", [HOT_C], indirect=True)
def test_overheat_through_the_bus_shows_in_the_telemetry_block_and_fails_lerobot_reads(bus_arm):
    twin, driver = bus_arm
    assert set(registers(twin, "Torque_Enable").values()) == {1}  # LeRobot's configure() enabled it
    before = driver.read()
    advance(twin, 0.5)
    record = driver.read()
    assert set(record.status) == {StatusBit.OVERHEAT}  # the SYNC_READ block carries Status (register 65)
    assert set(record.load) == {0.0}
    assert record.position[ELBOW] - before.position[ELBOW] > 2.0  # the forearm starts to fall
    # LeRobot's sync_read ignores the error byte, its read() raises on it.
    assert driver.bus.sync_read("Torque_Enable", num_retry=2) == dict.fromkeys(JOINTS, 0)
    with pytest.raises(RuntimeError, match=r"Overheat"):
        driver.bus.read("Present_Temperature", "elbow_flex", num_retry=2)
    # The arm can still be released: the motors apply the writes, their status just reports the overheat.
    driver.disconnect()
    assert not driver.is_connected
    assert set(registers(twin, "Lock").values()) == {0}


# --- overload -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bus_arm", [COLD_C], indirect=True)
def test_pushing_the_arm_into_the_table_trips_overload_after_the_protection_time(bus_arm):
    twin, driver = bus_arm
    driver.read()
    driver.write_goal(INTO_THE_TABLE)
    applied(driver.bus)
    records = []
    for _ in range(30):  # 3 simulated seconds, one read every 0.1 s
        advance(twin, 0.1)
        records.append(driver.read())
    times = np.arange(1, 31) * 0.1  # simulated seconds since the goal was sent
    lift_load = np.array([r.load[LIFT] for r in records])
    tripped = np.array([bool(r.status[LIFT] & StatusBit.OVERLOAD) for r in records])
    over = np.abs(lift_load) > 0.80  # Overload_Torque 80 % (LeRobot leaves the arm joints' default)
    assert over.any() and tripped.any()
    first_over, first_trip = times[over.argmax()], times[tripped.argmax()]
    assert 1.9 <= first_trip - first_over <= 2.1  # Protection_Time 200 × 10 ms, within a read interval
    assert np.all(tripped[tripped.argmax() :])  # latched while the arm keeps pushing
    # The output is held at Protective_Torque 20 % while the trip lasts; pushing toward higher positions, the
    # STS3215 reports it negative (bit 10 set).
    assert lift_load[tripped] == pytest.approx(np.full(tripped.sum(), -0.2), abs=0.0015)
    assert twin.servos.duty[0, LIFT] == pytest.approx(0.2)
    assert records[-1].position[LIFT] < 30.0  # on the table, far from the goal
    assert [int(r.status[ELBOW]) for r in records] == [0] * 30  # elbow never over 80 % for 2 s
    with pytest.raises(RuntimeError, match=r"Overload"):
        driver.bus.read("Present_Load", "shoulder_lift", num_retry=2)

    # Re-enabling torque clears the trip; the goal is then the present position, so nothing pushes.
    driver.set_torque(False)
    driver.set_torque(True)
    advance(twin, 0.1)
    assert driver.read().status[LIFT] == 0
    driver.write_goal({"shoulder_lift": 0.0})  # reachable: the shoulder lifts at full duty again
    applied(driver.bus)
    advance(twin, 0.1)
    record = driver.read()
    assert record.status[LIFT] == 0
    assert abs(record.load[LIFT]) > 0.5


def test_the_gripper_with_lerobots_limits_trips_at_a_quarter_duty_squeezing_its_own_jaws():
    driver = lock_step(COLD_C)
    gripper = driver.twin.devices[GRIPPER]
    assert (gripper.registers.get("Overload_Torque"), gripper.registers.get("Max_Torque_Limit")) == (25, 500)
    driver.read()
    # Past the calibrated range (the driver would clamp it): the jaws close on each other and keep pushing.
    gripper.write_value("Min_Position_Limit", 0)
    gripper.write_value("Goal_Position", 1800)
    records = [driver.read() for _ in range(25)]  # 2.5 s
    load = np.array([r.load[GRIPPER] for r in records])
    status = np.array([r.status[GRIPPER] for r in records])
    # Max_Torque_Limit 500 caps the squeeze at half duty, twice the 25 % overload threshold (closing drives
    # toward lower positions: the STS3215 reports that duty positive).
    assert load[3:19] == pytest.approx(np.full(16, 0.5))
    assert set(status[:19]) == {0}  # up to 1.9 s
    assert set(status[21:]) == {StatusBit.OVERLOAD}  # from 2.1 s on
    assert load[21:] == pytest.approx(np.full(4, 0.2))  # Protective_Torque 20 %
    assert set(records[-1].status[:GRIPPER]) == {0}

    gripper.write_value("Torque_Enable", 0)
    gripper.write_value("Torque_Enable", 1)
    assert driver.read().status[GRIPPER] == 0
