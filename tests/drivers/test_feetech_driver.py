"""FeetechArmDriver on the twin served by the bus emulator: LeRobot's SOFollower and the unmodified Feetech
SDK over a symlinked pty, the twin moving in real time (RealTimeRunner), the calibration found the LeRobot
way (`<id>.json` in `calibration_dir`).
"""

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from lerobot_tear.bus.emulator import FeetechBusEmulator
from lerobot_tear.drivers import ArmCommunicationError
from lerobot_tear.drivers.feetech import FeetechArmDriver
from lerobot_tear.drivers.twin import TWIN_ROBOT_ID
from lerobot_tear.servo.control_table import TELEMETRY_BLOCK
from lerobot_tear.sim.runner import RealTimeRunner
from lerobot_tear.sim.twin import So101Twin
from lerobot_tear.so101 import JOINTS, MOTOR_IDS

from . import (
    assert_positions_match,
    calibrated_twin,
    changes,
    connect,
    connect_error,
    lerobot_positions,
    registers,
    wait_until,
)

pytestmark = pytest.mark.usefixtures("responsive_emulator")

START_C = 30.0
SUPPLY_V = 5.0  # sts3215_c001 on the stock 5 V supply
MULTI_TURN = 0x10  # Phase bit 4, which LeRobot clears


@pytest.fixture
def twin() -> So101Twin:
    twin = calibrated_twin(initial_temperature_c=START_C)
    for registers_ in twin.servos.registers:
        registers_.set("Phase", registers_.get("Phase") | MULTI_TURN)
    return twin


@pytest.fixture
def emulator(twin, tmp_path) -> Iterator[FeetechBusEmulator]:
    with FeetechBusEmulator(twin.devices, link=tmp_path / "so101") as emulator:
        yield emulator


@pytest.fixture
def driver(emulator, twin, twin_calibration_dir) -> Iterator[FeetechArmDriver]:
    """Connected to the resting arm, which then moves in real time (the twin's runner thread) until the end.

    Connecting first keeps the runner's CPU share out of LeRobot's retry-less handshake; the CLI tests
    connect LeRobot to `lerobot-tear emulate` with its runner going."""
    driver = FeetechArmDriver(emulator.port, TWIN_ROBOT_ID, twin_calibration_dir)
    connect(driver)
    with RealTimeRunner(twin):
        yield driver
        if driver.is_connected:
            driver.disconnect()


def settled(driver: FeetechArmDriver, twin: So101Twin) -> bool:
    """The arm holds still: it settles under gravity in the first ~0.2 simulated s after the runner starts."""
    return twin.time > 0.5 and bool(np.all(np.abs(driver.read().velocity) < 2.0))


# --- connect --------------------------------------------------------------------------------------------------


def test_connect_configures_every_motor_as_lerobot_so_follower_does(driver, twin, emulator):
    assert driver.is_connected
    assert Path(emulator.port).is_symlink()
    assert set(registers(twin, "P_Coefficient").values()) == {16}
    assert set(registers(twin, "I_Coefficient").values()) == {0}
    assert set(registers(twin, "D_Coefficient").values()) == {32}
    assert set(registers(twin, "Return_Delay_Time").values()) == {0}
    assert set(registers(twin, "Acceleration").values()) == {254}
    assert set(registers(twin, "Maximum_Acceleration").values()) == {254}
    assert set(registers(twin, "Operating_Mode").values()) == {0}
    assert set(registers(twin, "Phase").values()) == {12}  # multi-turn feedback cleared
    # The gripper gets LeRobot's burn-out limits; the firmware copies Max_Torque_Limit to Torque_Limit.
    assert registers(twin, "Max_Torque_Limit") == {**dict.fromkeys(JOINTS, 1000), "gripper": 500}
    assert registers(twin, "Torque_Limit") == {**dict.fromkeys(JOINTS, 1000), "gripper": 500}
    assert registers(twin, "Protection_Current")["gripper"] == 250
    assert registers(twin, "Overload_Torque") == {**dict.fromkeys(JOINTS, 80), "gripper": 25}
    # configure() runs with torque disabled and re-enables it (torque on, EEPROM locked).
    assert set(registers(twin, "Torque_Enable").values()) == {1}
    assert set(registers(twin, "Lock").values()) == {1}


@pytest.mark.parametrize("missing", JOINTS)
def test_connect_fails_naming_the_motor_that_does_not_answer_the_handshake_ping(
    missing, twin_calibration_dir
):
    twin = calibrated_twin()
    present = [device for joint, device in zip(JOINTS, twin.devices) if joint != missing]
    with FeetechBusEmulator(present) as emulator:
        driver = FeetechArmDriver(emulator.port, TWIN_ROBOT_ID, twin_calibration_dir)
        error = connect_error(
            driver, rf"Missing motor IDs:\n(  - \d .*\n)*  - {MOTOR_IDS[missing]} \(expected model: 777\)"
        )
        assert isinstance(error, ArmCommunicationError)
        assert not driver.is_connected


def test_connect_fails_when_the_motors_run_different_firmware(twin_calibration_dir):
    twin = calibrated_twin()
    twin.servos.registers[3].set("Firmware_Minor_Version", 9)  # wrist_flex on 3.9, the others on 3.10
    with FeetechBusEmulator(twin.devices) as emulator:
        driver = FeetechArmDriver(emulator.port, TWIN_ROBOT_ID, twin_calibration_dir)
        error = connect_error(driver, r"Some Motors use different firmware versions:\n.*4: '3\.9'")
        assert isinstance(error, ArmCommunicationError)
        assert not driver.is_connected


def test_a_failed_connect_closes_the_port_so_connect_can_be_retried(twin_calibration_dir):
    twin = calibrated_twin()
    elbow = twin.servos.registers[JOINTS.index("elbow_flex")]
    elbow.set("ID", 13)  # answers to another ID: the handshake misses ID 3
    with FeetechBusEmulator(twin.devices) as emulator:
        driver = FeetechArmDriver(emulator.port, TWIN_ROBOT_ID, twin_calibration_dir)
        connect_error(driver, r"- 3 \(expected model: 777\)")
        assert not driver.is_connected
        elbow.set("ID", 3)  # cable fixed
        connect(driver)
        assert driver.is_connected
        driver.disconnect()


def test_connect_refuses_motors_whose_calibration_registers_differ_from_the_file(twin_calibration_dir):
    twin = calibrated_twin()
    twin.servos.registers[1].set("Min_Position_Limit", 900)  # shoulder_lift recalibrated by someone else
    with FeetechBusEmulator(twin.devices) as emulator:
        driver = FeetechArmDriver(emulator.port, TWIN_ROBOT_ID, twin_calibration_dir)
        error = connect_error(driver, r"calibration registers differ from .*so101_twin\.json")
        assert isinstance(error, ArmCommunicationError)
        assert "lerobot-calibrate --robot.type=so101_follower" in str(error)
        assert not driver.is_connected
        assert set(registers(twin, "Torque_Enable").values()) == {0}


# --- read -----------------------------------------------------------------------------------------------------


def test_one_read_is_one_sync_read_of_the_telemetry_block_answered_by_all_six(driver, emulator):
    before = emulator.stats
    driver.read()
    start, size = TELEMETRY_BLOCK
    assert changes(before, emulator.stats) == {
        "packets": 1,
        "replies": 6,
        "bytes_in": 8 + 6,  # FF FF FE LEN 82 56 15 + six IDs + checksum
        "bytes_out": 6 * (6 + size),  # six status packets carrying registers 56-70
    }
    assert (start, size) == (56, 15)


def test_reading_the_telemetry_registers_one_sync_read_each_costs_seven_times_the_packets(driver, emulator):
    names = ("Present_Position", "Present_Velocity", "Present_Load", "Present_Voltage", "Present_Temperature",
             "Status", "Present_Current")  # fmt: skip
    before = emulator.stats
    for name in names:
        driver.bus.sync_read(name, normalize=False)
    separately = changes(before, emulator.stats)
    before = emulator.stats
    driver.read()
    block = changes(before, emulator.stats)
    assert (separately["packets"], separately["replies"]) == (7, 42)
    assert (block["packets"], block["replies"]) == (1, 6)
    # 6 bytes of framing per reply dominate: one 15-byte block beats seven small reads on the wire too.
    assert separately["bytes_out"] == 6 * sum(6 + size for size in (2, 2, 2, 1, 1, 1, 2)) == 318
    assert block["bytes_out"] == 126
    assert separately["bytes_in"] == 7 * 14


def test_read_returns_physical_units_of_the_twin_state(driver, twin):
    wait_until(lambda: settled(driver, twin), "the arm to hold still")
    expected_before = lerobot_positions(twin)
    record = driver.read()
    expected_after = lerobot_positions(twin)
    measured = dict(zip(record.joints, record.position))
    # The twin moves on between the two snapshots by at most a few physics steps of a held arm.
    nearest = {
        j: min((expected_before[j], expected_after[j]), key=lambda e: abs(e - measured[j])) for j in JOINTS
    }
    assert_positions_match(measured, nearest, tolerance_deg=0.2)
    assert record.joints == JOINTS
    assert record.voltage == pytest.approx(np.full(6, SUPPLY_V), abs=0.15)
    assert record.temperature == pytest.approx(np.full(6, START_C), abs=1.0)
    assert np.all(np.abs(record.velocity) < 2.0)
    assert np.all(np.abs(record.load) <= 1.0) and np.all(record.current >= 0.0)
    assert np.all(record.status == 0)


def test_a_runner_far_behind_the_clock_still_lets_the_bus_answer_and_stops(
    emulator, twin, twin_calibration_dir
):
    driver = FeetechArmDriver(emulator.port, TWIN_ROBOT_ID, twin_calibration_dir)
    connect(driver)
    runner = RealTimeRunner(twin, speed=1000.0)  # no machine steps the arm a thousand times faster than life
    runner.start()
    try:
        start = twin.time
        records = [driver.read() for _ in range(20)]  # each SYNC_READ must fit between the runner's slices
    finally:
        runner.stop()
    assert all(record.joints == JOINTS for record in records)
    assert twin.time > start
    assert runner.lag_s > 1.0  # it reports how far behind the clock it is
    stopped_at = twin.time
    time.sleep(0.05)
    assert twin.time == stopped_at  # stop() really stopped it (no backlog burst outlives it)
    driver.disconnect()


# --- write_goal -----------------------------------------------------------------------------------------------


def test_write_goal_moves_the_arm_to_the_goal(driver, twin):
    start = driver.read().position[0]
    sent = driver.write_goal({"shoulder_pan": 30.0})
    assert sent == {"shoulder_pan": 30.0}
    driver.read()  # SYNC_WRITE has no reply: a round trip makes sure the emulator has applied it
    assert registers(twin, "Goal_Position")["shoulder_pan"] == int(30.0 * 4095 / 360 + 2048) == 2389
    wait_until(lambda: abs(driver.read().position[0] - 30.0) < 1.0, "shoulder_pan to reach 30°")
    assert abs(start) < 1.0  # it really moved ~30°
    # The twin's exact angle: a position loop stops short where its torque no longer beats the gears'
    # friction (second-generation model: ~1° for the unloaded pan, depending on how it approached).
    assert abs(lerobot_positions(twin)["shoulder_pan"] - 30.0) < 2.0


def test_a_goal_outside_the_calibrated_range_is_clamped_and_reported(driver, twin):
    low, high = (
        twin.servos.registers[0].get("Min_Position_Limit"),
        twin.servos.registers[0].get("Max_Position_Limit"),
    )
    assert (low, high) == (797, 3299)
    sent = driver.write_goal({"shoulder_pan": 250.0, "gripper": -40.0})
    assert sent == {"shoulder_pan": pytest.approx((3299 - 2048) * 360 / 4095), "gripper": 0.0}
    assert sent["shoulder_pan"] == pytest.approx(109.978, abs=1e-3)
    driver.read()  # SYNC_WRITE has no reply: a round trip makes sure the emulator has applied it
    goal = registers(twin, "Goal_Position")
    assert goal["shoulder_pan"] == high
    assert goal["gripper"] == twin.servos.registers[5].get("Min_Position_Limit") == 1935
    wait_until(lambda: driver.read().position[0] > 100.0, "shoulder_pan to swing towards its limit")
    assert registers(twin, "Goal_Position")["shoulder_pan"] == high


@pytest.mark.parametrize(
    ("goal", "message"),
    [
        ({"elbow_flex": float("nan")}, r"goal for elbow_flex is nan"),
        ({"shoulder_pan": 10.0, "wrist_flex": float("inf")}, r"goal for wrist_flex is inf"),
        ({"elbow": 10.0}, r"unknown joints \['elbow'\]"),
    ],
)
def test_a_non_finite_goal_or_an_unknown_joint_is_refused_before_anything_is_sent(
    driver, twin, emulator, goal, message
):
    goals_before = registers(twin, "Goal_Position")
    before = emulator.stats
    with pytest.raises(ValueError, match=message):
        driver.write_goal(goal)
    assert changes(before, emulator.stats) == {}
    assert registers(twin, "Goal_Position") == goals_before


# --- failures and disconnect ----------------------------------------------------------------------------------


def test_a_motor_that_stops_answering_fails_the_read_naming_it_after_the_retries(driver, twin, emulator):
    driver.read()
    elbow = twin.servos.registers[JOINTS.index("elbow_flex")]
    elbow.set("ID", 13)  # elbow_flex no longer answers to ID 3
    before = emulator.stats
    tries = driver.num_read_retries + 1
    with pytest.raises(
        ArmCommunicationError, match=rf"elbow_flex \(ID 3\) did not answer .* after {tries} tries"
    ) as error:
        driver.read()
    elbow.set("ID", 3)  # so that disconnect() can switch its torque off
    assert "cable" in str(error.value)
    moved = changes(before, emulator.stats)
    assert moved["packets"] == tries == 3  # one SYNC_READ and LeRobot's two retries
    assert moved["unknown_id"] == tries
    assert moved["replies"] == tries * 5  # the other five motors answer every time


class LateReplies:
    """A servo (a BusDevice) whose next status packet comes `delay_s` late."""

    def __init__(self, device) -> None:
        self.device, self.delay_s = device, 0.0

    @property
    def servo_id(self) -> int:
        return self.device.servo_id

    def read(self, address: int, length: int) -> bytes:
        return self.device.read(address, length)

    def write(self, address: int, data: bytes) -> None:
        self.device.write(address, data)

    def answers_writes(self) -> bool:
        return self.device.answers_writes()

    def error_byte(self) -> int:  # taken for every status packet, so this delays the next one
        delay, self.delay_s = self.delay_s, 0.0
        time.sleep(delay)
        return self.device.error_byte()


def test_a_reply_that_comes_after_the_timeout_does_not_corrupt_the_next_read(twin_calibration_dir):
    twin = calibrated_twin(initial_temperature_c=START_C)
    pan = LateReplies(twin.devices[0])
    with FeetechBusEmulator([pan, *twin.devices[1:]]) as emulator:
        driver = FeetechArmDriver(emulator.port, TWIN_ROBOT_ID, twin_calibration_dir)
        connect(driver)
        expected = driver.read()
        driver.bus.port_handler.setPacketTimeout(6)  # the window LeRobot gives an acknowledgement, in ms
        pan.delay_s = driver.bus.port_handler.packet_timeout / 1000 + 0.1  # the reply comes after it
        replies = emulator.stats.replies
        with pytest.raises(
            ArmCommunicationError, match=r"shoulder_pan \(ID 1\) did not acknowledge Torque_Enable=0"
        ):
            driver.set_torque(False, num_retry=0)
        wait_until(lambda: emulator.stats.replies > replies, "the late acknowledgement")
        # The SDK would take that 6-byte acknowledgement for shoulder_pan's 15-byte telemetry block.
        record = driver.read()
        for channel in ("position", "velocity", "load", "current", "voltage", "temperature", "status"):
            np.testing.assert_array_equal(
                getattr(record, channel), getattr(expected, channel), err_msg=channel
            )
        driver.disconnect()


def test_disconnect_disables_torque(driver, twin, emulator):
    assert set(registers(twin, "Torque_Enable").values()) == {1}
    driver.disconnect()
    assert not driver.is_connected
    assert set(registers(twin, "Torque_Enable").values()) == {0}
    assert set(registers(twin, "Lock").values()) == {0}


def test_set_torque_names_a_motor_that_does_not_acknowledge(driver, twin):
    elbow = twin.servos.registers[JOINTS.index("elbow_flex")]
    elbow.set("ID", 13)
    with pytest.raises(
        ArmCommunicationError, match=r"elbow_flex \(ID 3\) did not acknowledge Torque_Enable=0"
    ):
        driver.set_torque(False)
    assert registers(twin, "Torque_Enable") == {
        **dict.fromkeys(JOINTS, 1),
        "shoulder_pan": 0,
        "shoulder_lift": 0,
    }
    elbow.set("ID", 3)


def test_disconnect_closes_the_port_even_when_a_motor_does_not_answer(driver, twin):
    twin.servos.registers[JOINTS.index("wrist_roll")].set("ID", 15)
    with pytest.raises(ArmCommunicationError, match=r"wrist_roll \(ID 5\)"):
        driver.disconnect()
    assert not driver.is_connected


# --- the port disappears ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("use", "transaction"),
    [
        (lambda driver: driver.read(), "the telemetry SYNC_READ of every motor"),
        (lambda driver: driver.write_goal({"elbow_flex": 10.0}), "the Goal_Position SYNC_WRITE to elbow_flex"),
        (lambda driver: driver.set_torque(False), r"writing Torque_Enable=0 to shoulder_pan \(ID 1\)"),
    ],
)
def test_a_vanished_port_is_an_arm_communication_error_and_the_same_driver_reconnects(
    twin, tmp_path, twin_calibration_dir, use, transaction
):
    link = tmp_path / "so101"
    emulator = FeetechBusEmulator(twin.devices, link=link)
    emulator.start()
    driver = FeetechArmDriver(str(link), TWIN_ROBOT_ID, twin_calibration_dir)
    connect(driver)
    emulator.stop()  # as a USB cable pulled out: the device behind the port is gone
    with pytest.raises(ArmCommunicationError, match=rf"serial port {link} failed during {transaction}") as error:
        use(driver)
    assert "USB cable" in str(error.value) and "connect() again" in str(error.value)
    assert not driver.is_connected
    with FeetechBusEmulator(twin.devices, link=link):  # plugged back in
        connect(driver)
        assert driver.read().joints == JOINTS
        driver.disconnect()


@pytest.mark.parametrize(
    ("goal", "message"),
    [
        ({"elbow_flex": "abc"}, r"goal for elbow_flex is 'abc'; a goal is a number"),
        ({"shoulder_pan": 1.0, "gripper": None}, r"goal for gripper is None; a goal is a number"),
    ],
)
def test_a_goal_that_is_no_number_is_refused_naming_the_joint(driver, emulator, goal, message):
    before = emulator.stats
    with pytest.raises(ValueError, match=message):
        driver.write_goal(goal)
    assert changes(before, emulator.stats) == {}


def test_a_disconnected_driver_refuses_to_be_used_and_a_connected_one_to_connect(driver):
    from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

    with pytest.raises(DeviceAlreadyConnectedError):
        driver.connect()
    driver.disconnect()
    for use in (driver.read, lambda: driver.write_goal({"gripper": 10.0}), driver.disconnect):
        with pytest.raises(DeviceNotConnectedError, match="FeetechArmDriver is not connected"):
            use()


def test_a_control_table_register_is_read_from_every_motor_over_the_bus(driver, twin):
    twin.servos.registers[JOINTS.index("shoulder_lift")].set("Max_Temperature_Limit", 60)
    limits = driver.read_register("Max_Temperature_Limit")  # STS3215 memory table: EEPROM address 13
    assert limits == {joint: 60 if joint == "shoulder_lift" else 70 for joint in JOINTS}
