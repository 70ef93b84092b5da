"""The compiled servo step is the Python step compiled: the same numbers to the bit, for every effect it covers.

`ServoBank.step` runs `lerobot_tear.servo.compiled.compiled_step` when every enabled effect has kernels, and
composes the effects' Python hooks otherwise. Both call the same kernels at the same hook points, so here
each scenario runs twice, once each way (`bank.compiled`), and every output must be equal, not close: numba
compiles without fast-math, so nothing is reassociated or fused. A user's pure-Python effect still runs
(through the Python step), and says once, at debug level, why.
"""

import logging
from unittest.mock import patch

import numpy as np
import pytest

from lerobot_tear.servo import effect as effect_registry
from lerobot_tear.servo.control_table import StatusBit
from lerobot_tear.servo.effect import Effect
from lerobot_tear.servo.kernel import drop_stale_caches
from lerobot_tear.servo.model import OperatingConditions, ServoBank, ServoModel
from lerobot_tear.servo.parameter import Parameter
from lerobot_tear.sim.twin import So101Twin, TwinConfig

EVERY_COMPILED_EFFECT = (
    "supply_sag:r_ohm=0.6,thermal_friction,sensor_bias:position_deg=0.4,temperature_c=1.5,"
    "ambient_drift:rate_k_per_h=20,controller_gain:p_scale=1.2"
)
"""On top of the nominal set: every effect the compiled step implements is on."""


class GritInGears(Effect):
    """Grit in the gear train: the friction budget grows with the joint's speed (a user's pure-Python effect)."""

    channels = ("velocity", "current")
    enabled_by_default = False
    per_rad_s_nm = Parameter(0.05, 0.0, 1.0, "N·m·s/rad", "user setting", "friction per rad/s")

    def friction(self, limit, bank):
        return limit + self.per_rad_s_nm * np.abs(bank.qd)


@pytest.fixture(autouse=True, scope="module")
def grit_registered():
    """Registered for this module's tests only (registered at import, every effect set of the session would hold it)."""
    with patch.dict(effect_registry._REGISTRY):
        Effect.register_subclass("grit_in_gears")(GritInGears)
        yield


def stalled_and_swept_bank(compiled: bool, effects: str = EVERY_COMPILED_EFFECT, steps: int = 600) -> dict[str, np.ndarray]:
    """Two arms on different supplies and rooms, joints swept along a path while their goals are far away: the
    current limit, the overload and overheat protections act; half-way one servo is released and one shorted."""
    model = ServoModel("sts3215_c001", effects)
    bank = ServoBank(model, n_envs=2, conditions=OperatingConditions(supply_v=[5.0, 6.0], ambient_c=[22.0, 30.0]), seed=11)
    bank.compiled = compiled
    bank.refresh()
    for registers in bank.registers:
        registers.set_many({"Protection_Current": 120, "Over_Current_Protection_Time": 10, "Protection_Time": 30,
                            "Overload_Torque": 10, "CW_Dead_Zone": 2, "CCW_Dead_Zone": 3})  # fmt: skip
        registers.write(40, b"\x01")
    bank.registers[6 + 5].set("Max_Temperature_Limit", 35)
    bank.write_goals(np.array([[2048 + 900, 2048 - 700, 2048 + 40, 2048 - 5, 3000, 1000],
                               [2048 - 900, 2048 + 300, 2048 + 10, 2048, 1500, 2600]]))  # fmt: skip
    dt = 0.002
    time = np.arange(steps) * dt
    path = 0.3 * np.sin(2 * np.pi * 0.8 * time)[:, None, None] * np.linspace(-1.0, 1.0, 6)
    speed = 0.3 * 2 * np.pi * 0.8 * np.cos(2 * np.pi * 0.8 * time)[:, None, None] * np.linspace(-1.0, 1.0, 6)
    load = np.broadcast_to(np.linspace(-0.5, 0.5, 6), bank.shape)
    rows: dict[str, list[np.ndarray]] = {"drive": [], "state": [], "registers": []}
    for k in range(steps):
        if k == steps // 2:
            bank.registers[1].set("Torque_Enable", 0)
            bank.registers[6 + 2].set("Torque_Enable", 2)
        if k == 2 * steps // 3:
            bank.write_goals(np.full(bank.shape, 2048))  # a goal write releases the overload latch
        q, qd = np.broadcast_to(path[k], bank.shape).copy(), np.broadcast_to(speed[k], bank.shape).copy()
        drive = bank.step(dt, q, qd, load.copy())
        rows["drive"].append(np.stack([np.broadcast_to(x, bank.shape) for x in drive]))
        rows["state"].append(np.stack([bank.duty, bank.motor_current_a, bank.sensed_current_a, bank.winding_c,
                                       bank.case_c, np.broadcast_to(bank.v_bus, bank.shape), bank.target_steps,
                                       np.broadcast_to(bank.resistance, bank.shape), bank.overcurrent_s]))  # fmt: skip
        if k % 10 == 0:
            rows["registers"].append(np.stack(list(bank.telemetry().values())))
    return {name: np.array(values) for name, values in rows.items()}


def assert_equal_to_the_bit(compiled: dict[str, np.ndarray], python: dict[str, np.ndarray]) -> None:
    for name, values in compiled.items():
        assert values.shape == python[name].shape, name
        differ = np.argwhere(~((values == python[name]) | (np.isnan(values) & np.isnan(python[name]))))
        assert differ.size == 0, f"{name}: {len(differ)} values differ, the first at {differ[0].tolist()}"


def test_a_bank_through_every_compiled_effect_and_protection_steps_to_the_same_bits_both_ways():
    compiled, python = stalled_and_swept_bank(True), stalled_and_swept_bank(False)
    assert_equal_to_the_bit(compiled, python)
    status = compiled["registers"][:, -1]
    for bit, protection in ((StatusBit.OVERCURRENT, "over-current"), (StatusBit.OVERLOAD, "overload"), (StatusBit.OVERHEAT, "overheat")):
        assert (status & bit).any(), f"the {protection} protection acted"
    assert np.count_nonzero(compiled["state"][:, 7] != compiled["state"][0, 7]) > 0, "R follows the winding temperature"


def test_a_batch_of_twins_with_a_payload_and_backlash_steps_to_the_same_bits_both_ways():
    def run(compiled: bool) -> dict[str, np.ndarray]:
        effects = "payload:mass_kg=0.5,lever_m=0.15,backlash," + EVERY_COMPILED_EFFECT
        twin = So101Twin(TwinConfig(variant="sts3215_c018", effects=effects, seed=5), n_envs=2)
        twin.servos.compiled = compiled
        twin.servos.refresh()
        assert (twin.servos._compiled is not None) == compiled
        rng = np.random.default_rng(7)
        goals = 2048 + rng.integers(-300, 300, size=(25, *twin.servos.shape))
        registers, angles = [], []
        for goal in goals:
            twin.servos.write_goals(goal)
            twin.step(17)
            registers.append(np.stack(list(twin.servos.telemetry().values())))
            angles.append(np.stack([twin.joint_positions(env) for env in range(twin.n_envs)]))
        return {"registers": np.array(registers), "angles": np.array(angles)}

    assert_equal_to_the_bit(run(True), run(False))


def test_a_users_pure_python_effect_runs_through_the_python_step_and_it_says_so_once(caplog):
    with caplog.at_level(logging.DEBUG, logger="lerobot_tear.servo.model"):
        bank = ServoBank(ServoModel("sts3215_c001", "grit_in_gears"))
        bank.refresh()
        bank.model.effects.grit_in_gears.per_rad_s_nm = 0.1  # a parameter change refreshes the bank again
        bank.step(0.002, np.zeros(bank.shape), np.full(bank.shape, 2.0), np.zeros(bank.shape))
    assert bank._compiled is None
    said = [r.getMessage() for r in caplog.records if "Python step" in r.getMessage()]
    assert said == [f"servo bank {bank.shape}: the Python step runs (no compiled kernel for grit_in_gears (friction))"]
    plain = ServoBank(ServoModel("sts3215_c001"))
    for _ in range(2):
        drive = plain.step(0.002, np.zeros(bank.shape), np.full(bank.shape, 2.0), np.zeros(bank.shape))
    gritty = bank.step(0.002, np.zeros(bank.shape), np.full(bank.shape, 2.0), np.zeros(bank.shape))
    assert gritty.friction_nm == pytest.approx(drive.friction_nm + 0.1 * 2.0), "the user's hook acts"


def test_effects_that_act_outside_the_step_keep_it_compiled_and_latency_does_not():
    assert ServoBank(ServoModel("sts3215_c001", "payload"))._compiled is not None  # external torque: the simulator's
    assert ServoBank(ServoModel("sts3215_c001", "backlash"))._compiled is not None
    bank = ServoBank(ServoModel("sts3215_c001", "latency"))
    assert bank._compiled is None
    assert bank._python_step_reason == "no compiled kernel for latency (goal)"


def test_backlash_steps_to_the_same_bits_both_ways_and_opens_its_gap():
    effects = EVERY_COMPILED_EFFECT + ",backlash:gap_deg=2.5"
    compiled, python = stalled_and_swept_bank(True, effects), stalled_and_swept_bank(False, effects)
    assert_equal_to_the_bit(compiled, python)
    torque = compiled["drive"][:, 0]
    plain = stalled_and_swept_bank(True)["drive"][:, 0]
    assert np.count_nonzero((torque == 0.0) & (plain != 0.0)) > 0, "inside the gap no torque reaches the joint"


@pytest.mark.parametrize("compiled", [True, False])
def test_a_backlash_without_play_drives_the_joint_as_no_backlash_does(compiled):
    """At 0° the teeth always touch: every torque reaches the joint, either way (it once passed only positive ones)."""
    no_play = stalled_and_swept_bank(compiled, EVERY_COMPILED_EFFECT + ",backlash:gap_deg=0")
    np.testing.assert_array_equal(no_play["drive"], stalled_and_swept_bank(compiled)["drive"])


def test_cached_machine_code_is_dropped_when_any_source_of_the_package_changes(tmp_path):
    """numba checks only the file of the function it loads, not those of the kernels it inlined
    (numba/numba#1833): an edit to any source of the package must drop every cached `.nbi`/`.nbc`."""
    package = tmp_path / "servo"
    (package / "effects" / "__pycache__").mkdir(parents=True)
    (package / "__pycache__").mkdir()
    (package / "kernel.py").write_text("A = 1\n")
    (package / "effects" / "friction.py").write_text("B = 1\n")

    def cache_files() -> list[str]:
        for name in ("__pycache__/step.nbi", "__pycache__/step.1.nbc", "effects/__pycache__/f.nbc"):
            (package / name).write_bytes(b"machine code")
        return sorted(str(path.relative_to(package)) for path in package.rglob("*.nb[ic]"))

    assert len(cache_files()) == 3
    assert drop_stale_caches(package)  # no record of what the cache was compiled from: dropped
    assert list(package.rglob("*.nb[ic]")) == []
    cache_files()
    assert not drop_stale_caches(package)  # nothing changed: the cache stays
    assert len(list(package.rglob("*.nb[ic]"))) == 3
    (package / "effects" / "friction.py").write_text("B = 2\n")  # a kernel in another file is edited
    assert drop_stale_caches(package)
    assert list(package.rglob("*.nb[ic]")) == []
