"""Physics of the whole twin (MuJoCo arm + six STS3215 models) against numbers from the reference notes.

Sources: TheRobotStudio SO-ARM100 `so101_new_calib.xml` (commit fda892cb) masses and centres of mass (gravity
torques of the straight arm) and the public SO-101 load sweep (GitHub Minko82/xlerobot-pro-data, `A2/actuator_load`:
12 V bus, 24.4 °C, weight on a thread 18.6 cm from shoulder_lift).
"""

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import curve_fit

from lerobot_tear.servo.variant import load_variant
from lerobot_tear.sim.scenarios import HoldScenario
from lerobot_tear.sim.session import SessionConfig, record_session
from lerobot_tear.telemetry.log import TelemetryLog, read_telemetry_log

LIFT = "shoulder_lift"
LIFT_INDEX = 1


def hold(out: Path, *, pose: str, seconds: float, payload_kg: float = 0.0, **twin) -> TelemetryLog:
    config = SessionConfig(
        duration=seconds, fps=10, out=out, scenario=HoldScenario(pose=pose, payload_kg=payload_kg), **twin
    )
    return read_telemetry_log(record_session(config, progress=False))


# --- holding the arm straight out -------------------------------------------------------------------------------

STRAIGHT_OUT_GRAVITY_NM = 0.855
"""Gravity torque on shoulder_lift with the arm straight out (computed from the link masses and centres of mass of the SO-101 model, TheRobotStudio SO-ARM100)."""


def test_holding_the_arm_straight_out_without_gear_friction_draws_gravity_over_kt(tmp_path):
    log = hold(tmp_path / "l.parquet", pose="straight_out", seconds=8, effects="-coulomb_friction,-gear_efficiency,-supply_sag")
    kt25 = load_variant("sts3215_c001").make_motor().kt25_nm_per_a
    winding_c = 25.0 + 5.0 * 0.0295 * 26.2  # idle steady state: ambient + V·I_idle × R_case→ambient
    expected_a = STRAIGHT_OUT_GRAVITY_NM / (kt25 * (1 - 0.0012 * (winding_c - 25)))  # ≈ 0.71 A in the winding
    load = log.channel("load")[-1, 1]
    resistance = 2.676 * (1 + 0.00393 * (winding_c - 25))
    motor_current = load * 5.0 / resistance  # duty·V/R at standstill, from the telemetry
    assert motor_current == pytest.approx(expected_a, rel=0.03)
    # Present_Current reports the supply-side current duty·i, quantised to 6.5 mA.
    assert log.channel("current")[-1, 1] == pytest.approx(abs(load) * expected_a, abs=0.0065 * 2)


def test_the_gears_carry_part_of_the_load_of_a_straight_arm_that_settled_with_gravity(tmp_path):
    log = hold(tmp_path / "l.parquet", pose="straight_out", seconds=8, effects="-supply_sag")
    # Gravity pulls shoulder_lift toward higher positions and the servo pushes back toward lower ones: the STS3215
    # reports that as a positive Present_Load (the public SO-101 load sweep: joints held above their goal read
    # positive words), so the twin must too.
    assert log.channel("pos")[-1, 1] > log.channel("goal_pos")[-1, 1]
    duty = log.channel("load")[-1, 1]
    assert duty > 0
    motor_torque = duty * 5.0 * 1.2116 / 2.676  # duty·V·kt/R at standstill
    # Settling into the pose with gravity leaves the joint at the back-driven edge of the gears' friction:
    # the motor holds η_b·(G − K_c) with η_b = 1/(1 + K_m) = 1/1.40 (gear_efficiency), 0.57 N·m or 67 % of G;
    # the settling motion stops a little above that edge.
    assert 0.64 <= motor_torque / STRAIGHT_OUT_GRAVITY_NM <= 0.78


# --- a hot servo sags more ----------------------------------------------------------------------------------------


def test_a_hot_servo_sags_more_under_the_same_load_than_a_cold_one(tmp_path):
    frozen = "-thermal_rc,-thermal_coupling,-coulomb_friction,-gear_efficiency,-supply_sag"  # temperatures held where they start
    sag, duty = {}, {}
    for start_c in (25.0, 65.0):
        log = hold(tmp_path / f"{start_c}.parquet", pose="straight_out", seconds=6, effects=frozen, initial_temperature_c=start_c)
        sag[start_c] = log.channel("pos")[-1, 1] - log.channel("goal_pos")[-1, 1]  # degrees below the goal
        duty[start_c] = abs(log.channel("load")[-1, 1])
    # At 65 °C torque per unit duty is (1 - 0.0012·40)/(1 + 0.00393·40) = 0.82 of its 25 °C value, so the
    # position loop needs a larger error to hold. The whole arm droops a little, which lightens the
    # shoulder's load a few percent, so the rise is somewhat below the full 22 %.
    assert sag[25.0] > 5.0
    assert 1.10 <= sag[65.0] / sag[25.0] <= 1.22
    assert 1.10 <= duty[65.0] / duty[25.0] <= 1.22


# --- the public SO-101 load sweep ----------------------------------------------------------------------------------

SWEEP_PAYLOADS_KG = (0.1, 0.5, 0.8)
MEASURED_800G_C = {302: 41, 604: 48, 1302: 60, 1654: 64}
"""shoulder_lift Present_Temperature with 800 g: 33 °C at t = 0, then these (the public SO-101 load sweep, Minko82/xlerobot-pro-data)."""
MEASURED_PEAK_C = {0.1: 37, 0.5: 48}
"""Peak after the 30-minute hold (the 800 g run was stopped at 65 °C, at 27.8 min)."""
MEASURED_LOAD = {0.1: 0.050, 0.5: 0.129, 0.8: 0.217}
"""Mean Present_Load of shoulder_lift (0.1 % duty counts / 1000)."""
MEASURED_FIRST_10_S_LOAD = {0.1: (0.050, 0.044), 0.5: (0.118, 0.086), 0.8: (0.196, 0.137)}
"""Present_Load of (shoulder_lift, elbow_flex) over the first 10 s of each hold (the public raw files,
Minko82/xlerobot-pro-data `A2/actuator_load/load_{100,500,800}g/servo_telemetry.csv`, `right_*`)."""


def _sweep_hold(args: tuple[float, str]) -> tuple[float, str]:
    payload_kg, out = args
    # A static hold: 10 ms physics steps and servo updates reproduce the twin's default 2 ms run with a fifth of
    # the physics steps (at 800 g: case temperatures within 0.011 K, hold duty and current to register resolution;
    # 12.5, 15 and 20 ms steps drift 0.29, 0.30 and 0.26 K), and a 1 Hz control rate, the sweep's own logging rate,
    # the 5 Hz run within 0.037 K for about a fifth less CPU (scripts/compare_sweep_timestep.py). The numbers quoted
    # in the tests below are from the 5 Hz run.
    config = SessionConfig(
        variant="sts3215_c018", supply_v=12.0, ambient_c=24.4, initial_temperature_c=33.0,
        duration=1800, fps=1, timestep=0.01, servo_interval_s=0.01, out=Path(out),
        scenario=HoldScenario(pose="load_sweep", payload_kg=payload_kg, lever_m=0.186),
    )  # fmt: skip
    record_session(config, progress=False)
    return payload_kg, out


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> dict[float, "TelemetryLog"]:
    """Three 30-minute holds on the 12 V twin, one per payload, run in parallel processes."""
    folder = tmp_path_factory.mktemp("sweep")
    jobs = [(kg, str(folder / f"{kg}.parquet")) for kg in SWEEP_PAYLOADS_KG]
    with ProcessPoolExecutor(max_workers=3, mp_context=multiprocessing.get_context("spawn")) as pool:
        return {kg: read_telemetry_log(out) for kg, out in pool.map(_sweep_hold, jobs)}


def _lift(log, channel: str) -> tuple[np.ndarray, np.ndarray]:
    return log.frame["timestamp"].to_numpy(), log.channel(channel)[:, 1]


@pytest.mark.slow
def test_an_800_g_hold_heats_shoulder_lift_like_the_measured_arm_within_3_kelvin(sweep):
    # First generation (fps 5, 5 ms step): 40 / 46 / 57 / 61 °C against the measured 41 / 48 / 60 / 64; in the upright
    # pose 43 / 53 / 68 / 62 (an overheat cut at 70 °C before 1654 s); with shoulder_lift alone fitted 43 / 51 / 65 / 63
    # (elbow cut at 70 °C); in the load_sweep pose 41 / 48 / 59 / 62. A regression guard: the pose is fitted to the
    # 800 g run's duty and the thermal network to its temperatures (the 500 g run is the held-out one).
    t, temperature = _lift(sweep[0.8], "temperature")
    for seconds, measured in MEASURED_800G_C.items():
        assert temperature[np.searchsorted(t, seconds)] == pytest.approx(measured, abs=3), seconds


@pytest.mark.slow
@pytest.mark.parametrize("payload_kg", [0.5, 0.8])
def test_the_heating_time_constant_is_tens_of_minutes(sweep, payload_kg):
    t, temperature = _lift(sweep[payload_kg], "temperature")
    settled = t > 10
    start = temperature[settled][0]

    def first_order(time_s, rise_c, tau_s):
        return start + rise_c * (1 - np.exp(-(time_s - t[settled][0]) / tau_s))

    (rise_c, tau_s), _ = curve_fit(first_order, t[settled], temperature[settled], p0=(20.0, 1800.0))
    # A first-order fit of the measured 800 g points gives τ ≈ 28 min (ΔT∞ ≈ 50 K); in the load_sweep pose the twin
    # gives 18.5 min (500 g) and 21 min (800 g; 14 min with shoulder_lift alone fitted, 11 min in the upright pose).
    # A 30-minute record constrains τ only loosely, hence the range.
    assert 15.0 <= tau_s / 60.0 <= 45.0
    assert rise_c > 0


@pytest.mark.slow
def test_the_steady_temperature_rises_with_load_as_in_the_measured_sweep(sweep):
    # First generation: 34 / 45 / 63 °C after 30 min; upright pose 38 / 52 / 70; load_sweep pose 36 / 48 / 64,
    # against the measured peaks 37 / 48 / 65 (the 800 g run was stopped at 65 °C after 27.8 min). The 100 g servo barely heats; its measured peak mostly reflects
    # where that servo idled (the unloaded control arm read 33-39 °C), hence the wider tolerance.
    peaks = {kg: _lift(log, "temperature")[1].max() for kg, log in sweep.items()}
    assert peaks[0.1] < peaks[0.5] < peaks[0.8]
    assert peaks[0.1] == pytest.approx(MEASURED_PEAK_C[0.1], abs=4)
    assert peaks[0.5] == pytest.approx(MEASURED_PEAK_C[0.5], abs=3)
    assert peaks[0.8] == pytest.approx(65, abs=3)


@pytest.mark.slow
def test_the_hold_duty_matches_the_measured_present_load(sweep):
    # Reproduced in the load_sweep pose (fitted to the 100 g and 800 g runs' Present_Load: a regression guard there, a
    # validation at 500 g): 0.057 / 0.138 / 0.200 duty against the measured mean Present_Load 0.050 / 0.129 / 0.217
    # (upright pose: 0.069 / 0.157 / 0.229).
    settled = {}
    for kg, log in sweep.items():
        t, load = _lift(log, "load")
        settled[kg] = load[(t > 10) & (t < 300)].mean()
        assert settled[kg] == pytest.approx(MEASURED_LOAD[kg], abs=0.03), kg
    # What the gears alone decide, whatever the arm's own weight: each 100 g more (0.18 N·m at 0.186 m) is held
    # back-driven with η_b = 1/(1 + K_m) of its torque, 0.020 duty at 12 V; K_m comes from the datasheet stall
    # torque, not from this sweep, whose 100 g → 500 g runs rise 0.0198 duty per 100 g. Reproduced: 0.0203 (10-300 s means).
    per_100_g = (settled[0.5] - settled[0.1]) / 4
    assert per_100_g == pytest.approx((MEASURED_LOAD[0.5] - MEASURED_LOAD[0.1]) / 4, rel=0.15)


@pytest.mark.slow
def test_elbow_flex_carries_the_payload_as_the_measured_elbow_does(sweep):
    # The measured elbow_flex duty rises 0.64x as fast with payload as shoulder_lift's: the payload's lever about the
    # elbow is ≈ 0.12 m against 0.19 m about the shoulder. With shoulder_lift alone fitted the twin's elbow carried it
    # as fully as the shoulder (0.061 / 0.151 / 0.226) and cut out at 70 °C; in the load_sweep pose 0.037 / 0.090 / 0.130.
    # Fitted on the 100 g and 800 g runs (a regression guard there), validated at 500 g.
    held = {}
    for kg, log in sweep.items():
        t = log.frame["timestamp"].to_numpy()
        held[kg] = log.channel("load")[(t > 10) & (t < 300), 1:3].mean(axis=0)
        assert held[kg][1] == pytest.approx(MEASURED_FIRST_10_S_LOAD[kg][1], abs=0.02), kg
    rise = held[0.8] - held[0.1]
    measured_rise = np.subtract(MEASURED_FIRST_10_S_LOAD[0.8], MEASURED_FIRST_10_S_LOAD[0.1])
    assert rise[1] / rise[0] == pytest.approx(measured_rise[1] / measured_rise[0], abs=0.1)
    assert sweep[0.8].channel("temperature")[:, 2].max() < 60  # the 800 g elbow warms to 52 °C, far from its 70 °C cut


@pytest.mark.slow
def test_present_current_reads_the_supply_side_current_measured_in_the_sweep(sweep):
    # Reproduced mean Present_Current counts 1.3 / 7.9 / 17.0 against the measured 1.5 / 9.9 / 25.6: the
    # register reads duty·i (a supply-side shunt), far below the motor current torque/kt would need.
    measured = {0.1: 1.5, 0.5: 9.9, 0.8: 25.6}
    for kg, log in sweep.items():
        t, current = _lift(log, "current")
        counts = current[t > 10].mean() / 0.0065
        assert measured[kg] / 1.6 <= counts <= measured[kg] * 1.6, kg


# --- one write path, and a batch of arms --------------------------------------------------------------------------

ELBOW = 2


def test_a_goal_set_through_the_register_file_api_moves_the_joint():
    from lerobot_tear.sim.twin import So101Twin, TwinConfig

    twin = So101Twin(TwinConfig())
    elbow = twin.servos.registers[ELBOW]
    elbow.set("Torque_Enable", 1)  # not a wire write: RegisterFile.set, which the model must see all the same
    start = twin.joint_positions()[ELBOW]
    twin.step(10)
    goal = elbow.get("Goal_Position") - 300  # 26° back out of the folded home pose
    elbow.set("Goal_Position", goal)
    twin.advance(1.5)
    assert np.degrees(twin.joint_positions()[ELBOW] - start) == pytest.approx(-300 * 360 / 4096, abs=2.0)


def test_environment_zero_of_a_batch_moves_exactly_like_a_single_twin_and_the_others_independently():
    from lerobot_tear.sim.twin import So101Twin, TwinConfig

    single, batch = So101Twin(TwinConfig()), So101Twin(TwinConfig(), n_envs=3)
    for twin in (single, batch):
        for registers in twin.servos.registers:
            registers.set("Torque_Enable", 1)
    single.step(5), batch.step(5)
    single.servos.registers[ELBOW].set("Goal_Position", 2400)
    batch.servos.registers[ELBOW].set("Goal_Position", 2400)  # env 0
    batch.servos.registers[6 + ELBOW].set("Goal_Position", 1800)  # env 1 goes the other way; env 2 holds
    single.advance(1.0), batch.advance(1.0)
    np.testing.assert_array_equal(batch.datas[0].qpos, single.data.qpos)
    elbow = [np.degrees(batch.joint_positions(env)[ELBOW]) for env in range(3)]
    assert elbow[1] < elbow[0] < elbow[2]  # 1800 steps < 2400 steps < the folded home pose (env 2 holds it)


# --- motion at LeRobot's gains, and lifting ---------------------------------------------------------------------


def lerobot_twin(variant: str, effects: str = "", pose_name: str = "ready", d_coefficient: int | None = None):
    """A twin configured as LeRobot's SOFollower.connect() leaves it (P 16, D 32, ...), torque on, at rest in a pose."""
    from lerobot_tear.drivers.twin import lerobot_configuration
    from lerobot_tear.sim.poses import pose
    from lerobot_tear.sim.twin import So101Twin, TwinConfig
    from lerobot_tear.so101 import JOINTS

    twin = So101Twin(TwinConfig(variant=variant, effects=effects))
    twin.set_joint_state(0, pose(pose_name))
    for joint, registers in zip(JOINTS, twin.servos.registers):
        registers.set_many(lerobot_configuration(joint))
        if d_coefficient is not None:
            registers.set("D_Coefficient", d_coefficient)
        registers.set("Torque_Enable", 1)
    twin.advance(1.0)
    return twin


def step_overshoot(twin, joint: int, degrees: float) -> float:
    """Overshoot [%] of a step of Goal_Position by `degrees`, past where the joint settles."""
    from lerobot_tear.servo.model import encoder_steps

    start = twin.joint_positions()[joint]
    twin.servos.registers[joint].set("Goal_Position", int(round(encoder_steps(start + np.radians(degrees)))))
    path = []
    for _ in range(150):
        twin.advance(0.01)
        path.append(twin.joint_positions()[joint])
    path = np.array(path) - start
    final = path[-20:].mean()
    assert abs(np.degrees(final) - degrees) < 5.0  # it got there (gravity sag aside)
    return 100.0 * max(0.0, (path.max() - final) / final if degrees > 0 else (path.min() - final) / final)


@pytest.mark.parametrize("variant", ["sts3215_c001", "sts3215_c018"])
@pytest.mark.parametrize("degrees", [30.0, -30.0])
def test_a_30_degree_elbow_step_at_lerobots_gains_is_well_damped(variant, degrees):
    # A real STS3215 at LeRobot's P 16 / D 32 settles without ringing; phase 1's model overshot 6-28 %.
    assert step_overshoot(lerobot_twin(variant), ELBOW, degrees) < 10.0


def test_the_d_term_damps_a_step_on_a_joint_gravity_and_gears_do_not_hold():
    # Without gear friction and with no gravity load (shoulder_pan turns about the vertical), what damps the
    # step is the back-EMF and the D term; LeRobot's D 32 must take a clear share of the overshoot away.
    loose = "-gear_efficiency,-coulomb_friction"
    without_d = step_overshoot(lerobot_twin("sts3215_c001", loose, d_coefficient=0), 0, 30.0)
    with_d = step_overshoot(lerobot_twin("sts3215_c001", loose), 0, 30.0)
    assert without_d > 3.0
    assert with_d < 0.5 * without_d


def test_the_12_v_twin_raises_shoulder_lift_with_half_a_kilo_at_18_6_cm():
    # Phase 1's model could not: its gear band took a second loss on top of the datasheet torque constant, the
    # arm did not move and the overload protection tripped. Lifting, the gears cost half the motor's torque,
    # so LeRobot's proportional-only loop (P 16) stops ~10° short of a 20° step under this 1.45 N·m load.
    from lerobot_tear.servo.control_table import StatusBit
    from lerobot_tear.servo.model import encoder_steps

    twin = lerobot_twin("sts3215_c018", "payload:mass_kg=0.5,lever_m=0.186", pose_name="upright")
    twin.attach_payload()
    twin.advance(2.0)
    start = twin.joint_positions()[LIFT_INDEX]
    goal = start - np.radians(20.0)  # negative shoulder_lift raises the arm out of the upright pose
    twin.servos.registers[LIFT_INDEX].set("Goal_Position", int(round(encoder_steps(goal))))
    twin.advance(3.0)
    assert np.degrees(twin.joint_positions()[LIFT_INDEX] - start) < -8.0
    assert not twin.servos.status()[0, LIFT_INDEX] & StatusBit.OVERLOAD


def test_a_12_v_servo_lifts_1_5_kg_on_a_10_cm_lever_at_lerobots_gains():
    # SO-ARM100#134: a 12 V STS3215 lifts 1.5 kg on a 10 cm lever (overload at 2 kg). On the one-servo bench
    # with the SO-101 arm's registers (Protection_Current 310) and LeRobot's P 16 / D 32.
    from lerobot_tear.servo.control_table import StatusBit
    from lerobot_tear.servo.model import ServoModel
    from lerobot_tear.sim.testbench import ServoBench

    bench = ServoBench(ServoModel("sts3215_c018", servo_names=["servo"]), 12.0, lever_m=0.10, mass_kg=1.5)
    bench.registers.set_many({"P_Coefficient": 16, "D_Coefficient": 32, "Acceleration": 254})
    bench.data.qpos[0] = 0.0  # lever horizontal: the full 1.47 N·m
    bench.command(np.radians(-3.0))  # hold it just above horizontal first
    bench.run(2.0)
    start = bench.angle_rad
    bench.command(np.radians(-25.0))  # then lift it (the hinge's +y axis: negative angles raise the weight)
    bench.run(3.0)
    assert np.degrees(bench.angle_rad - start) < -10.0  # most of the 22° step: P 16 leaves a steady error
    assert not bench.bank.status()[0, 0] & StatusBit.OVERLOAD
