"""The model-gap workflow on a loaded hold, where the truth is known: the effects the 75 s identification
session of `test_acceptance.py` cannot excite, because they need a hung weight or servos that heat by
several °C.

One 20 min session, recorded once per module by `lerobot-tear sim-record --scenario.type=hold
--scenario.payload_kg=0.8 --variant=sts3215_c018 --supply_v=12 --fps=5 --duration=1200 --seed=3` (the
public load sweep's heaviest weight, 0.8 kg on a thread 0.186 m from shoulder_lift, on the 12 V servo),
its metadata stripped. shoulder_lift warms from 29 °C by several degrees while holding it. Each case
analyses the session from a starting model with one effect off or changed (`--effects`, the way
`test_hidden_effect.py` hides the supply sag), every registered effect a candidate, two selection rounds;
the truth is the nominal model's value, which the analysis never reads. The thermal cases start from a
model that knows the weight (it is the largest gap; `test_a_hidden_payload_...` names it first), so the
effect they change is the only thing missing.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from lerobot_tear.cli.main import main
from lerobot_tear.servo.effects import EffectSet

from cli.test_cli import restore_logging  # noqa: F401  (main() configures logging)
from gap.conftest import _recorder

pytestmark = pytest.mark.slow

HOLD = ("sim-record", "--scenario.type=hold", "--scenario.payload_kg=0.8", "--variant=sts3215_c018", "--supply_v=12",
        "--fps=5", "--duration=1200", "--seed=3")  # fmt: skip
ANALYSIS = ("--variant=sts3215_c018", "--supply_v=12", "--ambient_c=25", "--max_terms=2", "--bootstrap=100",
            "--progress=false")  # fmt: skip
MASS_KG, LEVER_M = 0.8, 0.186
WEIGHT_KNOWN = f"+payload,payload:mass_kg={MASS_KG}"
"""A starting model that knows the weight the session hung (joint and lever are the effect's defaults)."""


@pytest.fixture(scope="module")
def hold_session(tmp_path_factory) -> Path:
    return _recorder(tmp_path_factory.mktemp("hold"), HOLD)("")


@pytest.fixture(scope="module")
def analysed(hold_session, tmp_path_factory) -> Callable[[str], dict]:
    folder = tmp_path_factory.mktemp("hold_analyses")
    done: dict[str, dict] = {}

    def run(start: str) -> dict:
        if start not in done:
            out = folder / f"gap{len(done)}"
            argv = ["gap", str(hold_session), *ANALYSIS, f"--out={out}"] + ([f"--effects={start}"] if start else [])
            assert main(argv) == 0
            done[start] = json.loads((out / "gap.json").read_text())
        return done[start]

    return run


def named(result: dict) -> list[str]:
    return [e["name"] for e in result["effects"]]


def parameter(result: dict, name: str) -> float:
    return next(e["params"][name]["value"] for e in result["effects"] if name in e["params"])


def shrank(result: dict, channel: str) -> bool:
    return result["gap"]["after"][channel]["nrmse"] < 0.8 * result["gap"]["before"][channel]["nrmse"]


def test_a_hidden_payload_is_named_on_its_joint_with_its_torque(analysed):
    result = analysed("")
    assert named(result) == ["payload"]
    payload = result["effects"][0]
    assert payload["settings"] == {"joint": "shoulder_lift"}
    torque = payload["derived"]["value"]
    assert torque == pytest.approx(MASS_KG * 9.81 * LEVER_M, rel=0.1)
    assert shrank(result, "load")


THERMAL = [
    pytest.param(f"{WEIGHT_KNOWN},thermal_rc:c_case_j_per_k=17", "thermal_rc", "thermal_rc.c_case_j_per_k",
                 "c_case_j_per_k", id="thermal_rc"),
    pytest.param(f"{WEIGHT_KNOWN},-copper_tempco", "copper_tempco", "copper_tempco.alpha_per_k", "alpha_per_k",
                 id="copper_tempco"),
]  # fmt: skip
"""(starting model, effect, fitted parameter, its name in the effect): the truth is the nominal value."""


@pytest.mark.parametrize(("start", "effect", "qualified", "name"), THERMAL)
def test_a_thermal_effect_changed_in_the_model_is_named_alone_and_fitted_near_the_truth(analysed, start, effect, qualified, name):
    result = analysed(start)
    assert named(result) == [effect]
    truth = float(EffectSet()[effect].parameters()[name])
    assert parameter(result, qualified) == pytest.approx(truth, rel=0.15)
    assert shrank(result, "temperature" if effect == "thermal_rc" else "current")


NOT_RUN_HERE = {
    "kt_derating": "not yet run on this session: a 1.2 %/10 K change of the torque constant needs the free-running "
                   "screen of a hold, which was not run to completion",
    "thermal_coupling": "not yet run on this session (its winding time constant, ~15 s, shows only in the first "
                        "minute's 1 °C steps)",
    "ambient_drift": "not yet run on this session (off in the nominal twin; a drifting room needs its own recording)",
    "thermal_friction": "a hold never moves: its regressor, velocity × warming, is zero; it needs motion while warm",
}
"""Thermal effects this session does not test, with the reason."""


@pytest.mark.parametrize("effect", sorted(NOT_RUN_HERE))
def test_a_thermal_effect_this_session_does_not_test(effect):
    pytest.skip(f"{effect}: {NOT_RUN_HERE[effect]}")
