"""The effect registry: effects are classes registered by name, and an effect defined outside the package (here,
in this test module) is listed, switched on and simulated like the library's own."""

import json
from unittest.mock import patch

import numpy as np
import pytest

from lerobot_tear.cli.main import main
from lerobot_tear.servo import effect as effect_registry
from lerobot_tear.servo.effect import HOOKS, Effect, load_effect_modules, registered_effects
from lerobot_tear.servo.effects import LIBRARY_ORDER, EffectSet
from lerobot_tear.servo.parameter import Parameter
from lerobot_tear.sim.twin import So101Twin, TwinConfig
from lerobot_tear.so101 import JOINTS

WRIST = JOINTS.index("wrist_flex")


class HarnessSpring(Effect):
    """A cable harness pulls one joint back toward a rest angle like a torsion spring: τ = −k·(q − q_rest)."""

    channels = ("load", "current", "position")
    enabled_by_default = False
    k_nm_per_rad = Parameter(0.3, 0.0, 5.0, "N·m/rad", "measured on the user's arm", "spring rate")
    rest_deg = Parameter(0.0, -180.0, 180.0, "deg", "measured on the user's arm", "angle of zero spring torque")
    choices = {"joint": JOINTS}
    defaults = {"joint": "wrist_flex"}

    def external_torque(self, torque, bank):
        joint = bank.model.servo_names.index(self.joint)
        spring = self.k_nm_per_rad * (bank.q - np.radians(self.rest_deg))  # a parameter may be [n_envs, n_servos]
        torque[:, joint] -= np.broadcast_to(spring, bank.shape)[:, joint]
        return torque


@pytest.fixture(autouse=True, scope="module")
def harness_spring_registered():
    """Registered for this module's tests only: registered at import, the effect would be a candidate of every
    model-gap run of the session (pytest imports all test modules before running any)."""
    with patch.dict(effect_registry._REGISTRY):
        Effect.register_subclass("harness_spring")(HarnessSpring)
        yield


def test_the_library_registers_every_effect_under_its_stable_name_with_its_hooks():
    registered = registered_effects()
    assert set(LIBRARY_ORDER) <= set(registered)
    for name in LIBRARY_ORDER:
        effect = registered[name]
        assert effect.name == name and effect.hooks and effect.hooks <= set(HOOKS), name
    assert registered["supply_sag"].hooks == {"bus_voltage"}
    assert registered["backlash"].hooks == {"motor_speed", "transmit"}


def test_a_second_class_under_a_taken_name_is_refused_naming_both():
    with pytest.raises(ValueError, match=r"'supply_sag' is already registered by lerobot_tear\.servo\.effects\.electrical\.SupplySag"):

        @Effect.register_subclass("supply_sag")
        class Sag(Effect):
            channels = ("voltage",)


def test_a_method_that_looks_like_an_event_but_is_no_hook_point_is_refused():
    with pytest.raises(TypeError, match=r"on_goal_writes.*no hook points"):

        @Effect.register_subclass("typo_effect")
        class Typo(Effect):
            channels = ("status",)

            def on_goal_writes(self, env, servo, bank): ...


def test_an_effect_from_a_test_module_is_in_every_effect_set_after_the_library():
    names = EffectSet.names()
    assert names[: len(LIBRARY_ORDER)] == LIBRARY_ORDER and "harness_spring" in names
    assert not EffectSet().harness_spring.enabled


def test_it_appears_in_lerobot_tear_effects_json_with_its_parameters_and_hook(capsys):
    assert main(["effects", "--json"]) == 0
    entry = {e["name"]: e for e in json.loads(capsys.readouterr().out)}["harness_spring"]
    assert entry["hooks"] == ["external_torque"] and entry["module"] == __name__
    assert entry["params"]["k_nm_per_rad"]["unit"] == "N·m/rad" and entry["choices"]["joint"] == list(JOINTS)


def test_the_effects_spec_switches_it_on_and_its_torque_acts_on_its_joint_only():
    twin = So101Twin(TwinConfig(effects="harness_spring:k_nm_per_rad=0.5,rest_deg=10"))
    assert twin.effects.harness_spring.enabled

    def spring(q):  # the spring law, by hand
        expected = np.zeros(6)
        expected[WRIST] = -0.5 * (q[WRIST] - np.radians(10))
        return expected

    before = twin.joint_positions()
    twin.step(1)  # a servo update at the start of the step applies the torque of that instant
    np.testing.assert_allclose(twin.data.qfrc_applied[:6], spring(before), atol=1e-12)  # applied to the arm
    np.testing.assert_allclose(twin.servos.external_torque()[0], spring(twin.joint_positions()), atol=1e-12)


def test_sim_record_runs_with_it_and_the_sprung_wrist_works_harder(tmp_path):
    from lerobot_tear.telemetry.log import read_telemetry_log

    loads = {}
    for label, spec in (("free", "-payload"), ("sprung", "harness_spring:k_nm_per_rad=2,rest_deg=-60")):
        out = tmp_path / f"{label}.parquet"
        argv = ["sim-record", "--duration=3", "--fps=10", f"--out={out}", "--scenario.type=hold", "--scenario.pose=ready"]
        assert main([*argv, f"--effects={spec}"]) == 0
        loads[label] = np.abs(read_telemetry_log(out).channel("load")[-5:, WRIST]).mean()
    assert loads["sprung"] > loads["free"] + 0.05


def test_effect_modules_loads_a_users_file_and_lists_its_effect(tmp_path, capsys):
    module = tmp_path / "my_effects.py"
    module.write_text(
        "from lerobot_tear.servo.effect import Effect\n"
        "from lerobot_tear.servo.parameter import Parameter\n\n"
        "@Effect.register_subclass('cogging_from_file')\n"
        "class Cogging(Effect):\n"
        "    '''Cogging of the motor, seen at the output.'''\n"
        "    channels = ('load',)\n"
        "    enabled_by_default = False\n"
        "    amplitude_nm = Parameter(0.01, 0.0, 0.1, 'N·m', 'user')\n"
        "    def transmit(self, torque, bank):\n"
        "        return torque + self.amplitude_nm\n"
    )
    assert main(["effects", "--json", f"--effect_modules={module}"]) == 0
    assert "cogging_from_file" in {e["name"] for e in json.loads(capsys.readouterr().out)}
    assert main(["effects", "--effect_modules=no_such_module_anywhere"]) == 2
    assert "cannot import 'no_such_module_anywhere'" in capsys.readouterr().err


def test_entry_points_of_installed_distributions_are_loaded_once(monkeypatch):
    import lerobot_tear.servo.effect as registry

    loaded = []

    class Point:
        name, value = "my_effects", "my_package.effects"

        def load(self):
            loaded.append(self.value)

    monkeypatch.setattr(registry, "_ENTRY_POINTS_LOADED", False)
    monkeypatch.setattr(registry, "entry_points", lambda group: [Point()] if group == "lerobot_tear.effects" else [])
    registered_effects()
    registered_effects()
    assert loaded == ["my_package.effects"]


def test_load_effect_modules_accepts_a_comma_separated_string():
    load_effect_modules(f"{__name__}, json")
    assert "harness_spring" in registered_effects()
