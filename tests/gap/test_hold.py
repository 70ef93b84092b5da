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
    """The test NRMSE of `channel` ("static_hold:load": of the held rows' torque balance) cut by a fifth at least."""
    section, _, name = channel.rpartition(":")
    gap = result["gap"][section] if section else result["gap"]
    return gap["after"][name]["nrmse"] < 0.8 * gap["before"][name]["nrmse"]


NOMINAL = EffectSet()
COPPER_OFF = f"{WEIGHT_KNOWN},-copper_tempco"
KT_OFF = f"{WEIGHT_KNOWN},-kt_derating"
THERMAL = [
    pytest.param("", f"{WEIGHT_KNOWN},thermal_rc:c_case_j_per_k=17", "thermal_rc", "thermal_rc.c_case_j_per_k",
                 float(NOMINAL["thermal_rc"].parameters()["c_case_j_per_k"]), "temperature", id="thermal_rc"),
    pytest.param(DRIFTING_ROOM, WEIGHT_KNOWN, "ambient_drift", "ambient_drift.rate_k_per_h", DRIFT_K_PER_H,
                 "temperature", id="ambient_drift"),
    pytest.param("", COPPER_OFF, "copper_tempco", "copper_tempco.alpha_per_k",
                 float(NOMINAL["copper_tempco"].parameters()["alpha_per_k"]), "current", id="copper_tempco"),
    pytest.param("", KT_OFF, "kt_derating", "kt_derating.beta_per_k",
                 float(NOMINAL["kt_derating"].parameters()["beta_per_k"]), "static_hold:load", id="kt_derating"),
]  # fmt: skip
"""(recorded with, starting model, effect, fitted parameter, truth, channel whose test gap must shrink): the truth is
the nominal value the starting model changed, or the rate the drifting room was recorded with."""


@pytest.mark.parametrize(("recorded", "start", "effect", "qualified", "truth", "channel"), THERMAL)
def test_a_thermal_effect_changed_in_the_model_is_named_alone_and_fitted_near_the_truth(
    analysed, recorded, start, effect, qualified, truth, channel
):
    result = analysed(recorded, start)
    assert named(result) == [effect]
    # thermal_rc: 31.1 J/K against 33.9; ambient_drift: 10.37 K/h (95 % 9.66 … 11.07) against 10;
    # copper_tempco: 0.00381 1/K (95 % 0.00377 … 0.00385) against 0.00393
    assert parameter(result, qualified) == pytest.approx(truth, rel=0.15)
    # test NRMSE: thermal_rc temperature 0.99 → 0.11; ambient_drift temperature 0.169 → 0.091; copper_tempco
    # free-running current 1.655 → 1.230 (teacher-forced 0.541 → 0.234)
    assert shrank(result, channel)


def test_copper_tempco_is_told_from_kt_derating_by_the_current_per_duty_of_a_warming_hold(analysed):
    """The near-aliased pair: both raise a hold's duty as it warms, so with copper's coefficient hidden the derating
    at its bound passes validation on the static balance too (0.071 nats/sample, copper 0.029 teacher-forced). On
    top of copper it no longer passes (refitted to −0.00143 1/K: held error down 0.6 %), while copper, which alone
    changes the current a held duty draws, still passes on top of it."""
    (copper,) = analysed("", COPPER_OFF)["effects"]
    (kt,) = (a for a in copper["aliases"] if a["alias"] == "kt_derating")
    assert kt["separable"] and "on top of" in kt["verdict"]


def test_kt_derating_is_told_from_copper_tempco_by_the_duty_a_warming_hold_needs(analysed):
    """The other side of the pair: with the torque constant's derating hidden, copper's refit changes nothing
    (0.0040 1/K, validation error down 0.1 %): the current per duty is right, the duty per N·m is not."""
    (kt,) = analysed("", KT_OFF)["effects"]
    (copper,) = (a for a in kt["aliases"] if a["alias"] == "copper_tempco")
    assert copper["separable"]
    low, high = kt["params"]["kt_derating.beta_per_k"]["interval_95"]
    assert low <= float(NOMINAL["kt_derating"].parameters()["beta_per_k"]) <= high  # −0.00151 … −0.00108


NOT_RUN_HERE = {
    "payload": "named from a hold's static torque balance in test_statics.py (a 60 s hold of 0.5 kg); this session "
               "starts from a model that knows the weight",
    "thermal_coupling": "run with -thermal_coupling: not named. The screen fits c_winding 2.6 J/K (truth 3) and "
                        "R_winding→case 3.0 K/W (truth 5), and cuts the validation temperature error 33 %, but the "
                        "winding node moves the predicted Present_Temperature by 0.44 °C RMS, under half its 1 °C "
                        "count (the winding runs about 1 K above the case at shoulder_lift's 0.2 W), so it is "
                        "refused as below what the readings resolve; thermal_rc's refit is refused the same way (0.42)",
    "thermal_friction": "a hold never moves: its regressor, velocity × warming, is zero. Run on motion at two "
                        "temperatures instead (2026-12-18, docs/gap.md): the 75 s identification session on the 12 V "
                        "servo recorded with +thermal_friction (β −0.004 1/K) from the idle 34 °C and again from 65 °C, "
                        "both logs analysed together from the nominal twin. At seed 3 it is named alone and the test gap "
                        "shrinks (load 0.061 → 0.042), but β is fitted −0.00187 (95 % −0.00191 … −0.00176), 53 % short "
                        "of the truth: the refit's four 5 s training windows (all in the hot log) have their output-"
                        "error minimum at −0.002 (0.790 of the nominal's cost, 0.801 at the truth), while the validation "
                        "blocks' is at the truth (0.731, 0.824 at −0.002). At seed 4 it is refused (validation −3.2 %, "
                        "under the 5 % margin); at seed 5 named with β −0.00507 (27 % over, its interval missing the "
                        "truth too) and a test gap 5× worse in velocity, all from the one test block holding the "
                        "wrist's overload (a restart does not hold the firmware's overload timer). Longer motion (40 s of "
                        "multisine, no press, 95 s sessions, the four friction candidates): at seed 3 named alone, β "
                        "−0.00381 (−0.00403 … −0.00361, holding the truth), test position error −28 % but its claimed "
                        "channels only −2 to −5 % (half the test blocks are cool); at seed 4 refused again (validation "
                        "−4.1 %). 16 % less grease friction at 65 °C is 0.031 N·m, about 0.5 % of full duty at 12 V: "
                        "at the 5 % margin of what two such sessions resolve. That case would cost ~82 s of CPU (two "
                        "recordings, 15.5 s each, and an analysis, 51 s, under load), over the ~60 s a case may spend",
    "overload_protection": "a hold at 0.8 kg needs at most 0.27 duty (shoulder_lift), under Overload_Torque's 80 %: "
                           "the protection never acts here; test_stall.py names it from a 212 s session with three stalls",
}
"""Effects this session does not test, with the reason."""


@pytest.mark.parametrize("effect", sorted(NOT_RUN_HERE))
def test_an_effect_this_session_does_not_test(effect):
    pytest.skip(f"{effect}: {NOT_RUN_HERE[effect]}")
