"""The static torque balance of holds (`lerobot_tear.gap.statics`) and the payload it identifies.

One 60 s session, `sim-record --scenario.type=hold --scenario.pose=load_sweep --scenario.payload_kg=0.5
--variant=sts3215_c018 --supply_v=12 --fps=5 --duration=60 --seed=3` (the public load sweep's 500 g hold on
the 12 V servo), metadata stripped. The twin's recorded hold comes from MuJoCo's dynamics settling under the
weight through the firmware's loop; the balance is algebra at the measured pose, so agreement between them is
not agreement of a computation with itself.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lerobot_tear.cli.main import main
from lerobot_tear.gap.data import prepare, read_sources
from lerobot_tear.gap.replay import Replayer
from lerobot_tear.gap.statics import HoldBalance
from lerobot_tear.servo.calibrated import build_servo_model

from cli.test_cli import restore_logging  # noqa: F401  (main() configures logging)
from gap.conftest import _recorder

pytestmark = pytest.mark.slow

MASS_KG = 0.5
HOLD = ("sim-record", "--scenario.type=hold", "--scenario.pose=load_sweep", f"--scenario.payload_kg={MASS_KG}",
        "--variant=sts3215_c018", "--supply_v=12", "--fps=5", "--duration=60", "--seed=3")  # fmt: skip
CONDITIONS = {"variant": "sts3215_c018", "supply_v": 12.0, "ambient_c": 25.0}
WEIGHT_TORQUE_NM = MASS_KG * 9.81 * 0.186


@pytest.fixture(scope="module")
def hold(tmp_path_factory) -> Path:
    return _recorder(tmp_path_factory.mktemp("static_hold"), HOLD)("")


@pytest.fixture(scope="module")
def balance(hold) -> HoldBalance:
    data = prepare(read_sources([str(hold)]), reference_pose=None, episodes=None, **CONDITIONS)
    return HoldBalance(data, Replayer(data).twin)


def held_means(balance: HoldBalance, effects: str) -> dict[str, np.ndarray]:
    """Per channel, [measured, predicted] mean over the held rows after the weight is hung, per joint."""
    data = balance.data
    rows = balance.rows & (data.time_s > 10.0)
    prediction = balance.predict(build_servo_model(CONDITIONS["variant"], effects, None))
    return {c: np.array([data.channel(c)[rows].mean(axis=0), prediction[c][0][rows].mean(axis=0)]) for c in prediction}


def test_the_balance_reproduces_the_twins_own_loaded_hold(balance):
    means = held_means(balance, f"+payload,payload:mass_kg={MASS_KG}")
    loaded = [balance.data.joints.index(j) for j in ("shoulder_lift", "elbow_flex")]
    measured, predicted = means["load"][:, loaded]
    # the twin's hold at the fitted load_sweep pose (docs/servo-model.md: duty 0.138, 0.090 at 500 g)
    assert measured == pytest.approx([0.138, 0.090], abs=0.02)
    assert predicted == pytest.approx(measured, abs=0.012)  # at the gears' back-driven edge: 0.137, 0.091
    measured, predicted = means["current"][:, loaded]
    assert predicted == pytest.approx(measured, abs=0.008)  # Present_Current 0.049, 0.022 A against 0.049, 0.021


def test_without_the_weight_the_balance_falls_short_by_the_weights_torque(balance):
    means = held_means(balance, "")
    shoulder = balance.data.joints.index("shoulder_lift")
    measured, predicted = means["load"][:, shoulder]
    assert measured - predicted > 0.08  # 0.139 against the bare arm's 0.037


HIDDEN_EFFECT = "payload"
"""The effect this module's hold hides and the last test names (`test_coverage.py`)."""


def test_a_hidden_payload_is_named_from_the_holds_load_with_its_torque(hold, tmp_path):
    out = tmp_path / "gap"
    argv = ["gap", str(hold), "--variant=sts3215_c018", "--supply_v=12", "--ambient_c=25", "--max_terms=1",
            "--bootstrap=100", "--progress=false", "--candidates=payload,controller_gain,gear_efficiency",
            f"--out={out}"]  # fmt: skip
    assert main(argv) == 0
    result = json.loads((out / "gap.json").read_text())
    assert [e["name"] for e in result["effects"]] == ["payload"]
    derived = result["effects"][0]["derived"]
    assert derived["on_measured_joints_nm"]["shoulder_lift"] == pytest.approx(WEIGHT_TORQUE_NM, rel=0.15)
    static = result["gap"]["static_hold"]
    assert static["after"]["load"]["nrmse"] < 0.5 * static["before"]["load"]["nrmse"]
