"""The model-gap workflow on a loaded hold, where the truth is known: the thermal effects the 75 s
identification session of `test_acceptance.py` cannot excite, because they need servos that heat by many °C.

One 20 min session, recorded once per module by `lerobot-tear sim-record --scenario.type=hold
--scenario.payload_kg=0.8 --variant=sts3215_c018 --supply_v=12 --fps=5 --duration=1200 --seed=3` (the
public load sweep's heaviest weight, 0.8 kg on a thread 0.186 m from shoulder_lift, on the 12 V servo),
its metadata stripped: shoulder_lift warms from 34 to 67 °C, elbow_flex to 53 °C. Each case analyses it from
a starting model with one effect changed (`--effects`, the way `test_hidden_effect.py` hides the supply
sag) that knows the weight, every registered effect a candidate, two selection rounds; the truth is the
nominal model's value, which the analysis never reads. A second session, the same hold in a room warming at
`DRIFT_K_PER_H` (`--effects=+ambient_drift,ambient_drift:rate_k_per_h=10`), tests the ambient drift: its truth is
the recorded rate. About 1 min of CPU to record each session and 1.5-2.5 min per analysis on this machine.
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

pytestmark = [pytest.mark.slow, pytest.mark.spread]

HOLD = ("sim-record", "--scenario.type=hold", "--scenario.payload_kg=0.8", "--variant=sts3215_c018", "--supply_v=12",
        "--fps=5", "--duration=1200", "--seed=3")  # fmt: skip
ANALYSIS = ("--variant=sts3215_c018", "--supply_v=12", "--ambient_c=25", "--max_terms=2", "--bootstrap=100",
            "--progress=false")  # fmt: skip
MASS_KG = 0.8
WEIGHT_KNOWN = f"+payload,payload:mass_kg={MASS_KG}"
"""A starting model that knows the weight the session hung (joint and lever are the effect's defaults)."""


DRIFT_K_PER_H = 10.0
DRIFTING_ROOM = f"+ambient_drift,ambient_drift:rate_k_per_h={DRIFT_K_PER_H:g}"
"""The second session's `--effects`: the room warms 3.3 K over the 20 min."""


@pytest.fixture(scope="module")
def hold_session(tmp_path_factory) -> Callable[[str], Path]:
    """The stripped hold recorded with `--effects=spec` ("" the nominal twin), each once per module."""
    return _recorder(tmp_path_factory.mktemp("hold"), HOLD)


@pytest.fixture(scope="module")
def analysed(hold_session, tmp_path_factory) -> Callable[[str, str], dict]:
    """The gap.json of `lerobot-tear gap` on the hold recorded with `recorded`, from `--effects=start`."""
    folder = tmp_path_factory.mktemp("hold_analyses")
    done: dict[tuple[str, str], dict] = {}

    def run(recorded: str, start: str) -> dict:
        if (recorded, start) not in done:
            out = folder / f"gap{len(done)}"
            argv = ["gap", str(hold_session(recorded)), *ANALYSIS, f"--out={out}"] + ([f"--effects={start}"] if start else [])
            assert main(argv) == 0
            done[recorded, start] = json.loads((out / "gap.json").read_text())
        return done[recorded, start]

    return run


def named(result: dict) -> list[str]:
    return [e["name"] for e in result["effects"]]


def parameter(result: dict, name: str) -> float:
    return next(e["params"][name]["value"] for e in result["effects"] if name in e["params"])


def shrank(result: dict, channel: str) -> bool:
    return result["gap"]["after"][channel]["nrmse"] < 0.8 * result["gap"]["before"][channel]["nrmse"]


THERMAL = [
    pytest.param("", f"{WEIGHT_KNOWN},thermal_rc:c_case_j_per_k=17", "thermal_rc", "thermal_rc.c_case_j_per_k",
                 float(EffectSet()["thermal_rc"].parameters()["c_case_j_per_k"]), id="thermal_rc"),
    pytest.param(DRIFTING_ROOM, WEIGHT_KNOWN, "ambient_drift", "ambient_drift.rate_k_per_h", DRIFT_K_PER_H,
                 id="ambient_drift"),
]  # fmt: skip
"""(recorded with, starting model, effect, fitted parameter, truth): the truth is the nominal value the starting
model changed, or the rate the drifting room was recorded with."""


@pytest.mark.parametrize(("recorded", "start", "effect", "qualified", "truth"), THERMAL)
def test_a_thermal_effect_changed_in_the_model_is_named_alone_and_fitted_near_the_truth(
    analysed, recorded, start, effect, qualified, truth
):
    result = analysed(recorded, start)
    assert named(result) == [effect]
    # thermal_rc: 31.1 J/K against 33.9; ambient_drift: 10.37 K/h (95 % 10.25 … 10.49) against 10
    assert parameter(result, qualified) == pytest.approx(truth, rel=0.15)
    assert shrank(result, "temperature")  # test NRMSE: thermal_rc 0.99 → 0.11; ambient_drift 0.169 → 0.091


NOT_RUN_HERE = {
    "payload": "named from a hold's static torque balance in test_statics.py (a 60 s hold of 0.5 kg); this session "
               "starts from a model that knows the weight",
    "copper_tempco": "run with -copper_tempco (2026-12-18): not named. The teacher-forced screen fits alpha 0.00386 "
                     "1/K against 0.00393 and cuts shoulder_lift's teacher-forced current error 4× (0.023 → 0.0056 A "
                     "RMS), but its training gain is 0.3 % against the screen's 2 %. Our reading: the current's likelihood "
                     "scale is the free-running replay's error, and a held joint rests anywhere in its gears' friction "
                     "band, so the replay, restarted at the measured position, misses shoulder_lift's held current by "
                     "a constant 0.07 A; weighed by that, the copper term is small beside the idle joints' noise. "
                     "Its temperature, the other claimed channel, is set aside by the noise check from this start",
    "kt_derating": "run with -kt_derating: not named, free-running training gain 0 (1e-15). A hold's duty is set by "
                   "its position error in the gears' friction band, where the replay restarts, so a weaker torque "
                   "constant changes neither; it shows only in the hold's torque balance: at the end (67 °C) the "
                   "static balance without it gives shoulder_lift's held duty 0.241 and current 0.132 A against "
                   "0.257 and 0.149 A with it (measured 0.266, 0.160 A), while copper_tempco off lowers the "
                   "balance's duty to 0.213 and leaves the teacher-forced current 4× worse: the pair is separable "
                   "there, but kt_derating is screened free-running, not by the static balance (the payload's engine)",
    "thermal_coupling": "run with -thermal_coupling: not named. The screen fits c_winding 2.6 J/K (truth 3) and "
                        "R_winding→case 3.0 K/W (truth 5), and cuts the validation temperature error 33 %, but the "
                        "winding node moves the predicted Present_Temperature by 0.44 °C RMS, under half its 1 °C "
                        "count (the winding runs about 1 K above the case at shoulder_lift's 0.2 W), so it is "
                        "refused as below what the readings resolve; thermal_rc's refit is refused the same way (0.42)",
    "thermal_friction": "a hold never moves: its regressor, velocity × warming, is zero. In motion at one temperature "
                        "its scale of friction, 1 + β·(T_case − 25 °C), is a uniform change of coulomb_friction and "
                        "viscous_friction, so it needs the same motion cool and warm; a 212 s identification session "
                        "(three episodes) warms its servos by at most 5 °C, a 2 % change of friction at β −0.004 1/K",
    "overload_protection": "a hold at 0.8 kg needs at most 0.27 duty (shoulder_lift), under Overload_Torque's 80 %: "
                           "the protection never acts here. Run once on the 212 s identification session (three "
                           "stalls: wrist_flex in overload 3.9 s from 53, 120 and 187 s) with -overload_protection: "
                           "training gain 76 %, but not named: its 10.6 s time blocks dealt the three stalls to "
                           "train, test and test (the protection regime also holds the steps' current limiting), so "
                           "the validation blocks never show an overload and switching it on changes nothing there",
}
"""Effects this session does not test, with the reason."""


@pytest.mark.parametrize("effect", sorted(NOT_RUN_HERE))
def test_an_effect_this_session_does_not_test(effect):
    pytest.skip(f"{effect}: {NOT_RUN_HERE[effect]}")
