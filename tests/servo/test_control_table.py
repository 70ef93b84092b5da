"""The control table agrees with LeRobot's (names, addresses, sizes, sign bits) and encodes like the firmware."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from lerobot.motors.feetech.tables import MODEL_CONTROL_TABLE, MODEL_ENCODING_TABLE

from lerobot_tear.servo.control_table import BY_NAME, decode_sign_magnitude, encode_sign_magnitude

LEROBOT_ALIASES = {
    "Moving_Velocity": "Moving_Velocity_Threshold",  # two names for address 80
    "Acceleration_Multiplier ": "Acceleration_Multiplier",  # trailing space in LeRobot's table
    "Goal_Speed": "Goal_Velocity",
    "Present_Speed": "Present_Velocity",
}


@pytest.mark.parametrize("name", sorted(MODEL_CONTROL_TABLE["sts3215"]))
def test_every_lerobot_register_has_the_same_address_and_size(name):
    address, size = MODEL_CONTROL_TABLE["sts3215"][name]
    ours = BY_NAME[LEROBOT_ALIASES.get(name, name)]
    assert (ours.address, ours.size) == (address, size)


@pytest.mark.parametrize("name", sorted(MODEL_ENCODING_TABLE["sts3215"]))
def test_sign_bits_match_lerobots_encoding(name):
    assert BY_NAME[LEROBOT_ALIASES.get(name, name)].sign_bit == MODEL_ENCODING_TABLE["sts3215"][name]


@given(st.integers(-2047, 2047))
def test_sign_magnitude_round_trips(value):
    assert decode_sign_magnitude(encode_sign_magnitude(value, 11), 11) == value


def test_negative_values_set_the_sign_bit_above_the_magnitude():
    assert encode_sign_magnitude(-5, 15) == 0x8005
    assert encode_sign_magnitude(-5, 10) == 0x0405


def test_values_that_do_not_fit_are_refused():
    with pytest.raises(ValueError):
        encode_sign_magnitude(1024, 10)
    with pytest.raises(ValueError):
        encode_sign_magnitude(-1, None)


def test_the_sampled_registers_are_stored_as_the_firmware_encodes_them_for_every_servo_at_once():
    from lerobot_tear.servo.model import SAMPLED, TABLE_SIZE

    tables = np.zeros((2, TABLE_SIZE), dtype=np.uint8)
    values = np.zeros((len(SAMPLED.registers), 2))
    named = {"Present_Position": (4095, 2048), "Present_Velocity": (-5, 300), "Present_Load": (-300, 1000),
             "Present_Temperature": (41, 0), "Status": (0x24, 0), "Goal_Position_2": (7, 4000)}  # fmt: skip
    for row, register in enumerate(SAMPLED.registers):
        values[row] = named.get(register.name, (0, 0))
    SAMPLED.encode(tables, values)
    assert bytes(tables[0, 56:60]) == bytes([0xFF, 0x0F, 0x05, 0x80])  # 4095; −5 as sign-magnitude, bit 15
    assert bytes(tables[0, 60:62]) == bytes([0x2C, 0x05])  # −300: 300 | 1 << 10
    for servo, table in enumerate(tables):
        for name, pair in named.items():
            assert BY_NAME[name].decode(bytes(table)) == pair[servo], name


def test_the_telemetry_registers_decode_for_every_servo_at_once_as_each_register_alone():
    from lerobot_tear.servo.model import TABLE_SIZE, TELEMETRY, decode_column

    tables = np.random.default_rng(0).integers(0, 256, (64, TABLE_SIZE), dtype=np.uint8)  # every sign and byte
    decoded = TELEMETRY.decode(tables)
    for register, row in zip(TELEMETRY.registers, decoded):
        np.testing.assert_array_equal(row, decode_column(tables, register), err_msg=register.name)
        assert row.dtype == np.int64
