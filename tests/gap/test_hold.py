"""The model-gap workflow on a loaded hold, where the truth is known: the thermal effects the 75 s
identification session of `test_acceptance.py` cannot excite, because they need servos that heat by many °C.

One 20 min session, recorded once per module by `lerobot-tear sim-record --scenario.type=hold
--scenario.payload_kg=0.8 --variant=sts3215_c018 --supply_v=12 --fps=5 --duration=1200 --seed=3` (the
public load sweep's heaviest weight, 0.8 kg on a thread 0.186 m from shoulder_lift, on the 12 V servo),
its metadata stripped: shoulder_lift warms from 34 to 67 °C, elbow_flex to 53 °C. Each case analyses it from
a starting model with one effect changed (`--effects`, the way `test_hidden_effect.py` hides the supply
sag) that knows the weight, every registered effect a candidate, two selection rounds; the truth is the
nominal model's value, which the analysis never reads. About 2 min of CPU to record and 2.5 min per
analysis on this machine (a quarter of the model-gap tests' cost).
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
MASS_KG = 0.8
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


THERMAL = [
    pytest.param(f"{WEIGHT_KNOWN},thermal_rc:c_case_j_per_k=17", "thermal_rc", "thermal_rc.c_case_j_per_k",
                 "c_case_j_per_k", id="thermal_rc"),
]  # fmt: skip
"""(starting model, effect, fitted parameter, its name in the effect): the truth is the nominal value."""


@pytest.mark.parametrize(("start", "effect", "qualified", "name"), THERMAL)
def test_a_thermal_effect_changed_in_the_model_is_named_alone_and_fitted_near_the_truth(analysed, start, effect, qualified, name):
    result = analysed(start)
    assert named(result) == [effect]
    truth = float(EffectSet()[effect].parameters()[name])
    assert parameter(result, qualified) == pytest.approx(truth, rel=0.15)  # thermal_rc: 31.1 J/K against 33.9
    assert shrank(result, "temperature")  # thermal_rc: test NRMSE 0.99 → 0.11


NOT_RUN_HERE = {
    "payload": "named from a hold's static torque balance in test_statics.py (a 60 s hold of 0.5 kg); this session "
               "starts from a model that knows the weight",
    "copper_tempco": "not yet run on this session (on the thermal_rc case it was screened and refused: it made "
                     "the current worse on validation data, as it should when nothing is hidden in it)",
    "kt_derating": "not yet run on this session: a 1.2 %/10 K change of the torque constant needs the free-running "
                   "screen of a hold, which was not run to completion",
    "thermal_coupling": "not yet run on this session (its winding time constant, ~15 s, shows only in the first "
                        "minute's 1 °C steps)",
    "ambient_drift": "not yet run on this session (off in the nominal twin; a drifting room needs its own recording)",
    "thermal_friction": "a hold never moves: its regressor, velocity × warming, is zero; it needs motion while warm",
}
"""Effects this session does not test, with the reason."""


@pytest.mark.parametrize("effect", sorted(NOT_RUN_HERE))
def test_an_effect_this_session_does_not_test(effect):
    pytest.skip(f"{effect}: {NOT_RUN_HERE[effect]}")
