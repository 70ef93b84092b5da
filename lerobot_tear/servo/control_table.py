"""The STS3215 control table: every register's address, size, sign encoding, access and factory default.

Sources: Feetech SMS/STS memory map (Waveshare "ST3215 memory register map-EN.xls" V3.7), LeRobot's
`lerobot/motors/feetech/tables.py` (names and addresses; `tests/servo/test_control_table.py` checks
that both agree) and registers read off SO-101 arms (see `docs/servo-model.md`). Multi-byte values are
little-endian; signed values use sign-magnitude with the sign bit given here, as the firmware does.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Any, Final


class Access(Enum):
    READ_ONLY = "ro"
    READ_WRITE = "rw"


@dataclass(frozen=True)
class Register:
    name: str
    address: int
    size: int
    default: int
    access: Access = Access.READ_WRITE
    sign_bit: int | None = None
    unit: str = ""

    def decode(self, data: bytes | bytearray, start: int = 0) -> int:
        """This register's value (signed where it is signed) from `data`, a copy of the table from `start`."""
        offset = self.address - start
        return decode_sign_magnitude(int.from_bytes(data[offset : offset + self.size], "little"), self.sign_bit)


RO = Access.READ_ONLY

MODEL_NUMBER_STS3215: Final = 777
FIRMWARE_VERSION: Final = (3, 10)  # 3.10 is what LeRobot users are told to flash (lerobot#1010).

REGISTERS: Final[tuple[Register, ...]] = (
    # --- EEPROM -------------------------------------------------------------------------------
    Register("Firmware_Major_Version", 0, 1, FIRMWARE_VERSION[0], RO),
    Register("Firmware_Minor_Version", 1, 1, FIRMWARE_VERSION[1], RO),
    Register("Model_Number", 3, 2, MODEL_NUMBER_STS3215, RO),
    Register("ID", 5, 1, 1),
    Register("Baud_Rate", 6, 1, 0),  # 0 = 1 Mbaud
    Register("Return_Delay_Time", 7, 1, 250, unit="2 µs"),
    Register("Response_Status_Level", 8, 1, 1),  # 0: answer READ and PING only
    Register("Min_Position_Limit", 9, 2, 0, unit="step"),
    Register("Max_Position_Limit", 11, 2, 4095, unit="step"),
    Register("Max_Temperature_Limit", 13, 1, 70, unit="°C"),
    Register("Max_Voltage_Limit", 14, 1, 80, unit="0.1 V"),  # variant-specific, see servo variants
    Register("Min_Voltage_Limit", 15, 1, 40, unit="0.1 V"),
    Register("Max_Torque_Limit", 16, 2, 1000, unit="0.1 %"),
    Register("Phase", 18, 1, 12),  # 12 read on SO-101 arms; bit 4 = multi-turn angle feedback
    Register("Unloading_Condition", 19, 1, 44),  # bits 2, 3, 5: temperature, current, overload
    Register("LED_Alarm_Condition", 20, 1, 47),
    Register("P_Coefficient", 21, 1, 32),
    Register("D_Coefficient", 22, 1, 32),
    Register("I_Coefficient", 23, 1, 0),
    Register("Minimum_Startup_Force", 24, 2, 16, unit="0.1 %"),
    Register("CW_Dead_Zone", 26, 1, 1, unit="step"),
    Register("CCW_Dead_Zone", 27, 1, 1, unit="step"),
    Register("Protection_Current", 28, 2, 500, unit="6.5 mA"),
    Register("Angular_Resolution", 30, 1, 1),
    Register("Homing_Offset", 31, 2, 0, sign_bit=11, unit="step"),
    Register("Operating_Mode", 33, 1, 0),  # 0 position, 1 speed, 2 PWM, 3 step
    Register("Protective_Torque", 34, 1, 20, unit="%"),
    Register("Protection_Time", 35, 1, 200, unit="10 ms"),
    Register("Overload_Torque", 36, 1, 80, unit="%"),
    Register("Velocity_closed_loop_P_proportional_coefficient", 37, 1, 10),
    Register("Over_Current_Protection_Time", 38, 1, 200, unit="10 ms"),
    Register("Velocity_closed_loop_I_integral_coefficient", 39, 1, 200),
    # --- SRAM ---------------------------------------------------------------------------------
    Register("Torque_Enable", 40, 1, 0),  # 0 off, 1 on, 2 damping
    Register("Acceleration", 41, 1, 0, unit="100 step/s²"),  # 0 = no acceleration limit
    Register("Goal_Position", 42, 2, 2048, sign_bit=15, unit="step"),
    Register("Goal_Time", 44, 2, 0, unit="ms"),
    Register("Goal_Velocity", 46, 2, 0, sign_bit=15, unit="step/s"),  # 0 = firmware maximum
    Register("Torque_Limit", 48, 2, 1000, unit="0.1 %"),
    Register("Lock", 55, 1, 1),
    Register("Present_Position", 56, 2, 2048, RO, sign_bit=15, unit="step"),
    Register("Present_Velocity", 58, 2, 0, RO, sign_bit=15, unit="step/s"),
    Register("Present_Load", 60, 2, 0, RO, sign_bit=10, unit="0.1 % duty"),
    Register("Present_Voltage", 62, 1, 50, RO, unit="0.1 V"),
    Register("Present_Temperature", 63, 1, 25, RO, unit="°C"),
    Register("Status", 65, 1, 0, RO),
    Register("Moving", 66, 1, 0, RO),
    Register("Present_Current", 69, 2, 0, RO, unit="6.5 mA"),
    Register("Goal_Position_2", 71, 2, 2048, RO, unit="step"),  # the firmware's profiled target
    # --- Factory area -------------------------------------------------------------------------
    Register("Moving_Velocity_Threshold", 80, 1, 50),
    Register("DTs", 81, 1, 1),
    Register("Velocity_Unit_factor", 82, 1, 1),
    Register("Hts", 83, 1, 20),
    Register("Maximum_Velocity_Limit", 84, 1, 254),
    Register("Maximum_Acceleration", 85, 1, 254),
    Register("Acceleration_Multiplier", 86, 1, 3),
)

BY_NAME: Final[dict[str, Register]] = {register.name: register for register in REGISTERS}
TABLE_SIZE: Final = max(r.address + r.size for r in REGISTERS)

STEPS_PER_REV: Final = 4096
"""Encoder resolution of Present_Position / Goal_Position."""
CURRENT_LSB_A: Final = 0.0065
"""Present_Current and Protection_Current count (nominal 6.5 mA; see docs/servo-model.md)."""
VOLTAGE_LSB_V: Final = 0.1
LOAD_LSB: Final = 0.001
"""Present_Load, Torque_Limit, Max_Torque_Limit and Minimum_Startup_Force count 0.1 % of PWM duty."""
PRESENT_LOAD_SIGN: Final = -1
"""Present_Load = PRESENT_LOAD_SIGN · duty, the model's duty being positive when it drives toward higher positions.

The STS3215 reports the PWM duty positive (bit 10 clear) while it drives toward *lower* positions: in the public
SO-101 load sweep (Minko82/xlerobot-pro-data, A2/actuator_load, raw register words) every joint that holds above
its Goal_Position reads a positive word and every joint below it a word with bit 10 set (first tick of the 800 g
run, right arm: shoulder_pan, shoulder_lift, elbow_flex, wrist_flex above their goals read +0.026/+0.196/+0.136/
+0.050, wrist_roll 4 steps below reads −0.022). LeRobot decodes the word with its sign at bit 10, keeping it."""


def duty_from_load(load: Any) -> Any:
    """The duty (positive toward higher positions) from a Present_Load reading in duty units (the `load` channel)."""
    return PRESENT_LOAD_SIGN * load

TELEMETRY_BLOCK: Final = (56, 15)
"""Present_Position (56) to Present_Current (69–70): one SYNC_READ returns everything the driver needs."""


class StatusBit:
    """Bits of the Status register (65), also sent as the error byte of every status packet."""

    VOLTAGE: Final = 0x01
    ANGLE_SENSOR: Final = 0x02
    OVERHEAT: Final = 0x04
    OVERCURRENT: Final = 0x08
    OVERLOAD: Final = 0x20


class UnloadBit:
    """Bits of Unloading_Condition (19): which protection is allowed to act on the output."""

    OVERHEAT: Final = 0x04
    OVERCURRENT: Final = 0x08
    OVERLOAD: Final = 0x20


def encode_sign_magnitude(value: int, sign_bit: int | None) -> int:
    """Encode a signed integer the way the firmware stores it (magnitude below `sign_bit`)."""
    if sign_bit is None:
        if value < 0:
            raise ValueError(f"{value} is negative but the register is unsigned")
        return value
    magnitude = abs(value)
    if magnitude >= 1 << sign_bit:
        raise ValueError(f"|{value}| does not fit below sign bit {sign_bit}")
    return magnitude | ((1 << sign_bit) if value < 0 else 0)


def decode_sign_magnitude(raw: int, sign_bit: int | None) -> int:
    """Inverse of `encode_sign_magnitude`."""
    if sign_bit is None:
        return raw
    magnitude = raw & ((1 << sign_bit) - 1)
    return -magnitude if raw & (1 << sign_bit) else magnitude
